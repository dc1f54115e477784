"""A long drive through ``terracld stream``: memory, latency and frames lost over 10 000 scans.

A simulated route is replayed end to end with advancing poses (each pass 1 km further along x,
so the terrain model keeps evicting what it leaves behind, as on a long drive), through the
stream loop with its files written. The resident memory is sampled every 100 frames.

    .venv/bin/python benchmarks/soak.py [--work DIR] [--scans 10000]

Prints: RSS growth after the first 500 frames (target ≤ 5 %), frames lost (target 0), and the
p95 latency of the last 1 000 frames over the first 1 000's (target within 10 %).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

PASS_SHIFT_M = 1000.0  # m along x between two passes of the route


class ReplayedSequence:
    """``inner``'s frames over and over, ``scans`` in all, each pass shifted along x."""

    def __init__(self, inner, scans: int) -> None:
        self.inner, self.n = inner, len(inner.indices)
        self.name, self.path = f"{inner.name}-replayed", inner.path
        self.indices = list(range(scans))
        poses = inner.require_poses()[inner.indices]
        self.poses = np.empty((scans, 4, 4))
        for k in range(scans):
            self.poses[k] = poses[k % self.n]
            self.poses[k, 0, 3] += PASS_SHIFT_M * (k // self.n)

    def frames(self, selection: Sequence[int]) -> Iterator:
        for k in selection:
            frame = self.inner.frame(self.inner.indices[k % self.n])
            yield dataclasses.replace(frame, index=k, pose=self.poses[k])


def rss_mb() -> float:
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main() -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from contention import prepare_stream
    from terracld.config import load_config
    from terracld.learning.inputs import open_sequence
    from terracld.learning.model_settings import with_model_settings
    from terracld.stream.predictor import make_stream
    from terracld.stream.session import run_stream

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None, help="folder of the drive and model")
    ap.add_argument("--scans", type=int, default=10_000)
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="terracld-soak-"))
    data, model = prepare_stream(work, 60)
    cfg = with_model_settings(load_config(), model)
    import torch

    torch.set_num_threads(cfg.stream.threads)
    sequence = ReplayedSequence(open_sequence(cfg, data, "00001"), a.scans)
    predictor = make_stream(cfg, model)
    out = work / "soak"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    memory: list[tuple[int, float]] = []

    def sample(_result, log) -> None:
        if log.frames % 100 == 0:
            memory.append((log.frames, rss_mb()))
            if log.frames % 1000 == 0:
                print(f"{log.frames:6d} frames  RSS {memory[-1][1]:7.1f} MB", flush=True)

    log = run_stream(sequence, predictor, sequence.indices, out, cfg.stream.rate,
                     cfg.stream.map_frame, on_frame=sample)  # fmt: skip
    written = len(list(out.glob("P_*.npz")))
    shutil.rmtree(out)
    totals = log.totals()
    base = next(m for f, m in memory if f >= 500)
    growth = max(m for f, m in memory if f >= 500) / base - 1.0
    first, last = np.percentile(totals[:1000], 95), np.percentile(totals[-1000:], 95)
    print(f"{predictor.description}; {a.scans} scans of {data}/00001 replayed")
    print(f"RSS at frame 500 {base:.1f} MB, growth after it {100 * growth:+.2f} % (≤ 5 %)")
    print(f"frames lost {a.scans - log.frames} streamed, {a.scans - written} written (0)")
    print(f"p95 first 1000 {first:.1f} ms, last 1000 {last:.1f} ms: ratio {last / first:.3f}")


if __name__ == "__main__":
    main()
