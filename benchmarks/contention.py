"""Training and streaming beside busy processes: speed as a ratio of the speed alone.

Each measurement runs in a fresh process, alone and then beside one and two busy processes
(a Python loop at full CPU each, the load of a driver or a navigation stack):

- training: windows/s of one epoch of the real loop (``Trainer.run_epoch``) on synthetic
  feature maps at the default configuration, with the threads ``terracld train`` uses;
- streaming: p95 of the per-frame latency of ``terracld stream`` on a simulated drive (a quick
  model and its student, made first), as a ratio of the LiDAR period and of the p95 alone.

    .venv/bin/python benchmarks/contention.py [--work DIR] [--frames 60] [--key-frames 20]
        [--repeat 3]

Each training figure is the median of ``--repeat`` runs. ``OMP_WAIT_POLICY=ACTIVE`` in the
environment shows the speed with spinning OpenMP threads (terracld sets PASSIVE otherwise).

Targets (2 cores): training beside one busy process ≥ 0.45 of the speed alone; stream p95
beside one ≤ 1.2 of the LiDAR period.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TERRACLD = [sys.executable, "-m", "terracld"]
BUSY = [sys.executable, "-c", "while True: pass"]


def measure_training(key_frames: int) -> dict:
    """Windows/s of one epoch of the training loop (run in a child process)."""
    from terracld.threads import configure_threads

    configure_threads()  # before torch is imported, as the terracld command does
    import torch

    from terracld.config import load_config
    from terracld.labels.dataset import make_window_dataset
    from terracld.learning.build import learner_args, make_learner, make_store
    from terracld.learning.trainer import Trainer

    channels = ("mu_obs", "var_obs", "mu", "var", "dz", "normal_angle", "concavity", "observed")
    cfg = load_config(overrides=[f"learning.key_frames={key_frames}"])
    n, lc = cfg.grid.n_cells, cfg.learning
    rng = np.random.default_rng(0)
    feats = [rng.normal(size=(len(channels), n, n)).astype(np.float32) for _ in range(key_frames)]
    pos = [np.zeros((n, n), bool) for _ in feats]
    for f, p in zip(feats, pos, strict=True):
        f[-1] = 1.0
        p[n // 2 - 5 : n // 2 + 5] = True
    dataset = make_window_dataset(feats, pos, channels, cfg)
    torch.manual_seed(0)
    core = make_learner(**learner_args(cfg, len(channels)))
    trainer = Trainer(core, make_store(np.stack(pos), lc.k), dataset, lc, cfg.patch.m,
                      torch.device("cpu"))  # fmt: skip
    trainer.run_epoch(lc.epochs - 1)  # warm-up: allocator, queue
    row = trainer.run_epoch(lc.epochs - 1)
    return {"windows_per_s": row["windows_per_s"], "threads": torch.get_num_threads()}


def run_child(args: list[str], busy: int) -> dict:
    """Run ``args`` (printing JSON last) beside ``busy`` busy processes; its JSON."""
    spinners = [subprocess.Popen(BUSY) for _ in range(busy)]
    try:
        time.sleep(0.5 if busy else 0.0)
        done = subprocess.run(args, capture_output=True, text=True, check=False)
        if done.returncode:
            raise SystemExit(f"{' '.join(args)} failed:\n{done.stderr[-2000:]}")
        return json.loads(done.stdout.strip().splitlines()[-1])
    finally:
        for p in spinners:
            p.kill()
            p.wait()


def prepare_stream(work: Path, frames: int) -> tuple[Path, Path]:
    """A simulated drive, a model trained for one epoch and its student (ten epochs)."""
    data, run = work / "data", work / "run"

    def call(*args: str) -> None:
        done = subprocess.run([*TERRACLD, *args, "-q"], capture_output=True, text=True)
        if done.returncode:
            raise SystemExit(f"terracld {args[0]} failed:\n{done.stderr[-2000:]}")

    if not (data / "00001").is_dir():
        call("simulate", "--out", str(data), "--frames", str(max(frames, 60)), "--sequences", "2")
    if not (run / "model.pt").exists():
        call("train", str(data), "--seq", "00000", "--out", str(run), "--epochs", "1",
             "--set", "learning.key_frames=10")  # fmt: skip
    if not (run / "student.pt").exists():
        call("distill", str(data), "--model", str(run / "model.pt"), "--seq", "00000",
             "--val-seq", "00001", "--epochs", "10")  # fmt: skip
    return data, run / "model.pt"


def stream_p95(data: Path, model: Path, frames: int, out: Path, busy: int) -> dict:
    args = [*TERRACLD, "stream", str(data), "--seq", "00001", "--model", str(model),
            "--frames", f"0-{frames - 1}", "--out", str(out), "--png-every", "0", "-q"]  # fmt: skip
    spinners = [subprocess.Popen(BUSY) for _ in range(busy)]
    try:
        time.sleep(0.5 if busy else 0.0)
        done = subprocess.run(args, capture_output=True, text=True, check=False)
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    if done.returncode:
        raise SystemExit(f"terracld stream failed:\n{done.stderr[-2000:]}")
    summary = json.loads((out / "latency.json").read_text())
    summary = summary.get("summary", summary)
    return {
        "p95_ms": summary["stages"]["total"]["p95_ms"],
        "period_ms": summary["lidar_period_ms"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None, help="folder kept between runs")
    ap.add_argument("--frames", type=int, default=60, help="frames streamed")
    ap.add_argument("--key-frames", type=int, default=20, help="key frames of the epoch timed")
    ap.add_argument("--repeat", type=int, default=3, help="training runs per condition")
    ap.add_argument("--child-train", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child_train is not None:
        print(json.dumps(measure_training(a.child_train)))
        return
    work = a.work or Path(tempfile.mkdtemp(prefix="terracld-contention-"))
    child = [sys.executable, __file__, "--child-train", str(a.key_frames)]
    train = {}
    for busy in (0, 1, 2):
        runs = [run_child(child, busy) for _ in range(a.repeat)]
        speed = float(np.median([r["windows_per_s"] for r in runs]))
        train[busy] = {"windows_per_s": speed, "threads": runs[0]["threads"]}
    data, model = prepare_stream(work, a.frames)
    stream = {b: stream_p95(data, model, a.frames, work / f"stream{b}", b) for b in (0, 1, 2)}
    alone_w, alone_p = train[0]["windows_per_s"], stream[0]["p95_ms"]
    policy = os.environ.get("OMP_WAIT_POLICY", "PASSIVE (terracld's)")
    print(f"training threads {train[0]['threads']}, OMP_WAIT_POLICY {policy}, median of "
          f"{a.repeat}; stream on {data} (00001, {a.frames} frames)")  # fmt: skip
    print("busy | training windows/s  ratio | stream p95 ms  / period  / alone")
    for busy in (0, 1, 2):
        w, p = train[busy]["windows_per_s"], stream[busy]["p95_ms"]
        print(
            f"{busy:4d} | {w:17.1f} {w / alone_w:6.2f} | {p:13.1f} "
            f"{p / stream[busy]['period_ms']:8.2f} {p / alone_p:7.2f}"
        )


if __name__ == "__main__":
    main()
