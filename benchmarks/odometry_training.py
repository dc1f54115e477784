"""Ours trained on KISS-ICP's poses against ours trained on the simulator's, on the demo's world.

1. Simulate the demo's meadow (``terracld demo``'s world, seed and routes) into ``DIR/data``,
   unless it is there.
2. ``DIR/data-kiss``: the same scans and labels, linked, with the training route's
   ``poses.txt`` left out, so ``odometry.poses=kiss-icp`` estimates that route's path; the
   validation and test routes keep the simulator's poses, so both runs are chosen and scored
   on the same maps.
3. KISS-ICP's path on the training route against the simulator's (end and largest error).
4. ``terracld experiment --method cld`` on each folder, the demo's frames; prints both test
   and validation figures and the difference (target: test mIoU within 0.02).

    .venv/bin/python benchmarks/odometry_training.py --work DIR [--epochs N] [--set k=v ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

TRAIN, VAL, TEST = "00000", "00001", "00002"
VAL_FRAMES, TEST_FRAMES = "0:100000:15", "0:100000:3"  # the demo's


def link_without_training_poses(data: Path, out: Path) -> None:
    """``out``: every entry of ``data`` linked, the training route's files but ``poses.txt``."""
    out.mkdir(parents=True, exist_ok=True)
    for entry in data.iterdir():
        target = out / entry.name
        if entry.name == TRAIN:
            target.mkdir(exist_ok=True)
            for f in entry.iterdir():
                if f.name != "poses.txt" and not (target / f.name).exists():
                    (target / f.name).symlink_to(f.resolve())
        elif not target.exists():
            target.symlink_to(entry.resolve())


def path_figures(data: Path) -> dict:
    """KISS-ICP's training route against the simulator's poses, with the world's platform."""
    from terracld.config import load_config
    from terracld.data.factory import open_from_config
    from terracld.odometry.path_error import path_errors
    from terracld.odometry.run import odometry_kwargs, run_odometry
    from terracld.sim.worlds import world_config

    cfg = load_config(data / "world_config.yaml", [], base=world_config("meadow"))
    dataset = open_from_config(data, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    seq = dataset.sequence(TRAIN)
    run = run_odometry(seq, odometry_kwargs(cfg), cfg.stream.rate)
    e = path_errors(run.poses, seq.poses)
    return {
        "length_m": e.length,
        "end_m": e.end,
        "largest_m": e.largest,
        "end_share": e.share(e.end),
        "scans_per_s": run.scans_per_s,
    }


def experiment(data: Path, out: Path, extra: list[str]) -> dict:
    """``terracld experiment --method cld`` on ``data``; its metrics (reused when present)."""
    metrics = out / "metrics.json"
    if not metrics.is_file():
        exe = Path(sys.executable).parent / "terracld"
        args = [
            str(exe), "experiment", "--data", str(data), "--train-seq", TRAIN,
            "--val-seq", VAL, "--test-seq", TEST, "--method", "cld", "--val-frames",
            VAL_FRAMES, "--test-frames", TEST_FRAMES, "--no-tsne", "--no-student",
            "--out", str(out), "-q", *extra,
        ]  # fmt: skip
        subprocess.run(args, check=True)
    return json.loads(metrics.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--epochs", type=int, help="learning.epochs of both runs (default: 50)")
    ap.add_argument("--set", action="append", default=[], help="override for both runs")
    args = ap.parse_args()
    from terracld.cli.demo import simulate_once

    data = simulate_once(args.work / "data", "meadow", 0, 300, 1024, True)
    kiss_data = args.work / "data-kiss"
    link_without_training_poses(data, kiss_data)
    tic = time.perf_counter()
    path = path_figures(data)
    print(
        f"KISS-ICP on the training route: end error {path['end_m']:.3f} m "
        f"({100 * path['end_share']:.2f} % of {path['length_m']:.1f} m), largest "
        f"{path['largest_m']:.3f} m, {path['scans_per_s']:.1f} scans/s "
        f"({time.perf_counter() - tic:.0f} s)"
    )
    extra = [a for s in args.set for a in ("--set", s)]
    if args.epochs:
        extra += ["--epochs", str(args.epochs)]
    runs = {
        "simulator": experiment(data, args.work / "recorded", extra),
        "kiss-icp": experiment(
            kiss_data, args.work / "kiss-icp", [*extra, "--set", "odometry.poses=kiss-icp"]
        ),
    }
    print("\n| training poses | test PA | test mIoU | validation mIoU |")
    print("|---|---|---|---|")
    for name, m in runs.items():
        print(f"| {name} | {m['pa']:.4f} | {m['miou']:.4f} | {m['validation']['miou']:.4f} |")
    diff = runs["kiss-icp"]["miou"] - runs["simulator"]["miou"]
    verdict = "met" if abs(diff) <= 0.02 else "not met"
    print(f"\ntest mIoU, KISS-ICP − simulator: {diff:+.4f} (target within 0.02: {verdict})")
    settings = {"epochs": args.epochs, "set": args.set}
    result = {"path": path, "runs": runs, "difference": diff, "settings": settings}
    (args.work / "odometry_training.json").write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
