"""A run killed after an epoch and resumed ends with the same weights as an uninterrupted one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import tiny_settings
from terracld.config import load_config
from terracld.labels.dataset import make_window_dataset
from terracld.learning.build import learner_args, make_learner, make_store
from terracld.learning.trainer import Trainer, TrainingHooks

TINY = tiny_settings(queue=96, batch_size=3, epochs=3)


@pytest.fixture(autouse=True)
def short_schedule(tiny_schedule: None, monkeypatch: pytest.MonkeyPatch) -> None:
    """ψ seeded from epoch 1 and m_l decaying from epoch 1."""
    from terracld.learning import schedule

    monkeypatch.setattr(schedule, "M_L_DECAY_START", 1)


def tiny_frames(n: int = 24, frames: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    features, positives = [], []
    for _ in range(frames):
        f = rng.normal(size=(4, n, n)).astype(np.float32)
        f[-1] = 1.0  # observed mask
        p = np.zeros((n, n), bool)
        p[n // 2 - 2 : n // 2 + 2] = True
        features.append(f)
        positives.append(p)
    return features, positives


def make_trainer(out: Path, stop_after: int | None = None) -> Trainer:
    cfg = load_config(overrides=TINY)
    features, positives = tiny_frames()
    dataset = make_window_dataset(features, positives, ("a", "b", "c", "observed"), cfg)
    torch.manual_seed(cfg.learning.seed)
    core = make_learner(**learner_args(cfg, in_channels=4))
    store = make_store(np.stack(positives), cfg.learning.k)

    def stop(epoch: int) -> None:
        if stop_after is not None and epoch == stop_after:
            raise KeyboardInterrupt

    return Trainer(
        core,
        store,
        dataset,
        cfg.learning,
        cfg.patch.m,
        torch.device("cpu"),
        out,
        TrainingHooks(on_epoch_end=stop),
    )


def test_resume_equals_uninterrupted(tmp_path: Path) -> None:
    full = make_trainer(tmp_path / "full")
    log = full.run()
    assert [r["epoch"] for r in log] == [0, 1, 2]
    assert (tmp_path / "full" / "log.csv").read_text().count("\n") == 4
    header = (tmp_path / "full" / "log.csv").read_text().splitlines()[0].split(",")
    assert {"positives", "pred0", "agree", "yn_max", "yn_updates"} <= set(header)
    assert log[0]["yn_updates"] == 0.0  # no pseudo-label update before the seed epoch
    assert log[2]["yn_updates"] >= 1.0 and log[2]["yn_max"] > 1 / 4  # y_n leaves uniform

    killed = make_trainer(tmp_path / "killed", stop_after=0)
    with pytest.raises(KeyboardInterrupt):
        killed.run()
    resumed = make_trainer(tmp_path / "killed")
    resumed.resume(tmp_path / "killed" / "checkpoint.pt")
    assert resumed.start_epoch == 1
    resumed.run()
    a, b = full.core.state_dict(), resumed.core.state_dict()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert torch.equal(full.store.labels, resumed.store.labels)
    assert (tmp_path / "killed" / "log.csv").read_text().count("\n") == 4


def test_key_encoder_forgets_its_random_init_within_the_run(tmp_path: Path) -> None:
    """Issue 12 (a): the key momentum is sized to the run's steps, so after training the key
    encoder holds at most e^{-1/h} of its initialisation (0.999 over a short run kept ~half)."""
    from terracld.learning.schedule import M_THETA, M_THETA_HORIZON, key_momentum

    trainer = make_trainer(tmp_path)
    lc = trainer.learning
    steps = lc.epochs * trainer.steps_per_epoch
    assert trainer.steps_per_epoch == -(-len(trainer.dataset) // lc.batch_size)
    m = trainer.step_params(0).m_theta
    assert m == key_momentum(M_THETA, M_THETA_HORIZON, steps)
    assert m**steps <= np.exp(-1.0 / M_THETA_HORIZON) + 1e-12
    assert key_momentum(0.999, 0.05, 650) ** 650 < 1e-6  # the default run's ~650 steps
    assert key_momentum(0.999, 0.0, 650) == 0.999  # 0: the paper's value as given
    assert key_momentum(0.999, 0.05, 10**6) == 0.999  # long runs keep the paper's value
