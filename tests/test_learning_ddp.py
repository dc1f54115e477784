"""Two CPU processes under torchrun (gloo) train a tiny configuration and stay consistent."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import torch

from conftest import tiny_settings

WORKER = textwrap.dedent(
    """
    import sys
    from pathlib import Path

    import numpy as np
    import torch

    from terracld.config import load_config
    from terracld.labels.dataset import make_window_dataset
    from terracld.learning import distributed as dist
    from terracld.learning import step
    from terracld.learning.build import learner_args, make_learner, make_store
    from terracld.learning.trainer import Trainer

    step.PROTOTYPE_SEED_EPOCH = 0  # ψ seeded at the first step, gathered over the ranks
    torch.set_num_threads(1)
    out = Path(sys.argv[1])
    dist.init_from_env(torch.device("cpu"))
    cfg = load_config(overrides=sys.argv[2:])
    rng = np.random.default_rng(0)
    features = [rng.normal(size=(4, 24, 24)).astype(np.float32) for _ in range(3)]
    for f in features:
        f[-1] = 1.0
    positives = [np.zeros((24, 24), bool) for _ in range(3)]
    for p in positives:
        p[10:14] = True
    dataset = make_window_dataset(features, positives, ("a", "b", "c", "observed"), cfg)
    torch.manual_seed(0)
    core = make_learner(**learner_args(cfg, in_channels=4))
    store = make_store(np.stack(positives), cfg.learning.k)
    trainer = Trainer(core, store, dataset, cfg.learning, cfg.patch.m, torch.device("cpu"),
                      out if dist.rank() == 0 else None)
    log = trainer.run()
    torch.save({"learner": core.state_dict(), "store": store.labels, "log": log,
                "world": dist.world_size()}, out / f"rank{dist.rank()}.pt")
    dist.shutdown()
    """
)

TINY = tiny_settings(queue=64, batch_size=2, epochs=2)


def test_two_process_ddp_keeps_ranks_consistent(tmp_path: Path) -> None:
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        str(script),
        str(tmp_path),
        *TINY,
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=False)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=False)
    assert r0["world"] == 2 and r1["world"] == 2
    for key, value in r0["learner"].items():  # weights, key encoder, queues, prototypes
        assert torch.equal(value, r1["learner"][key]), key
    assert torch.equal(r0["store"], r1["store"])
    assert int((r0["learner"]["queue_labels"] >= 0).sum()) > 0
    norms = r0["learner"]["prototypes"].norm(dim=1)
    assert torch.allclose(norms, torch.ones_like(norms), atol=1e-5)
    # each rank drew half of the 6 windows an epoch; the log counts all of them
    assert [row["windows"] for row in r0["log"]] == [6.0, 6.0]
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "log.csv").exists()
