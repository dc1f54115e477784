"""``terracld stream`` on a 64 x 1024 sequence: per-stage latency, achieved rate per dense stride.

Streams the same frames at each dense stride (one fresh terrain model each), prints the median
and p95 of every stage, the achieved rate against the 100 ms LiDAR period, and how often the
level (and class) of a cell differs from stride 1's (stride 1 is what ``terracld predict``
gives by default; ``tests/test_stream.py`` shows stream == batch at equal strides).

    .venv/bin/python benchmarks/stream_speed.py [--data runs/demo/data --seq 00001]
        [--model runs/demo/experiment/runs/cld/model.pt] [--frames 0-49] [--strides 1 2 3]
        [--threads 1]

Data: ``terracld simulate --world meadow --frames 100 --sequences 1 --columns 1024`` or the
demo's. On a CPU shared with other processes the numbers are those of the share it got.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch

from terracld.config import load_config
from terracld.data.selection import parse_selection
from terracld.learning.inputs import open_sequence
from terracld.stream.export import export_filename, load_export
from terracld.stream.runner import make_stream
from terracld.stream.session import run_stream


def stream_once(data: Path, seq: str, model: Path, frames: str, stride: int, out: Path) -> dict:
    cfg = load_config(overrides=[f"stream.dense_stride={stride}"])
    sequence = open_sequence(cfg, data, seq)
    predictor = make_stream(cfg, model, has_poses=sequence.poses is not None)
    chosen = parse_selection(frames, sequence.indices)
    out.mkdir(parents=True, exist_ok=True)
    log = run_stream(sequence, predictor, chosen, out, cfg.stream.rate)
    return log.summary() | {"chosen": chosen}


def disagreement(a: Path, b: Path, frames: list[int]) -> tuple[float, float]:
    """Fractions of the classified cells whose level, and class, differ between two runs."""
    level = cls = cells = 0
    for f in frames:
        x, y = load_export(a / export_filename(f)), load_export(b / export_filename(f))
        known = x.arrays["class"] != 255
        cells += int(known.sum())
        level += int((x.level != y.level)[known].sum())
        cls += int((x.arrays["class"] != y.arrays["class"])[known].sum())
    return level / max(cells, 1), cls / max(cells, 1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=Path("runs/demo/data"))
    p.add_argument("--seq", default="00001")
    p.add_argument("--model", type=Path, default=Path("runs/demo/experiment/runs/cld/model.pt"))
    p.add_argument("--frames", default="0-49")
    p.add_argument("--strides", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch threads {args.threads}; {args.data} sequence {args.seq}, frames {args.frames}")
    with tempfile.TemporaryDirectory() as tmp:
        outs, chosen = {}, []
        for stride in args.strides:
            outs[stride] = Path(tmp) / f"s{stride}"
            s = stream_once(args.data, args.seq, args.model, args.frames, stride, outs[stride])
            chosen = s["chosen"]
            period = s["lidar_period_ms"]
            print(f"\nstride {stride}: {s['frames']} frames, achieved {s['achieved_hz']:.2f} Hz")
            print(f"  {'stage':9s} {'median ms':>10s} {'p95 ms':>8s} {'median/100ms':>13s}")
            for stage, row in s["stages"].items():
                med, p95 = row["median_ms"], row["p95_ms"]
                print(f"  {stage:9s} {med:10.1f} {p95:8.1f} {med / period:13.2f}")
            verdict = "keeps up" if s["keeps_up"] else "does not keep up"
            print(f"  {verdict} with {s['lidar_rate_hz']:g} Hz")
        if 1 in outs:
            for stride in args.strides:
                if stride != 1:
                    lv, cl = disagreement(outs[stride], outs[1], chosen)
                    print(
                        f"stride {stride} vs stride 1: level differs on {100 * lv:.2f}% "
                        f"of the classified cells, class on {100 * cl:.2f}%"
                    )
    print(f"\nload average {np.round(np.loadtxt('/proc/loadavg', usecols=(0, 1, 2)), 2)}")


if __name__ == "__main__":
    main()
