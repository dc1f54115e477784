"""KISS-ICP over every scan of a sequence, in order; a scan it cannot register stops the run
with one InputError naming the scan's file, its frame and the problem."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from terracld.errors import InputError
from terracld.odometry.checks import ScanRejected

if TYPE_CHECKING:
    from terracld.config import TerraConfig


@dataclass(frozen=True)
class OdometryRun:
    poses: np.ndarray  # (S, 4, 4) sensor -> the first scan's frame, row k: frame k
    register_s: float  # s in KISS-ICP and its checks
    total_s: float  # s, reading the scans included
    deskewed: int  # scans registered with per-point times (a frame's ``times``, where it has them)

    @property
    def scans_per_s(self) -> float:
        """Scans registered a second, reading excluded."""
        return len(self.poses) / self.register_s if self.register_s > 0 else 0.0


def odometry_kwargs(cfg: TerraConfig) -> dict[str, Any]:
    """KissOdometry's keyword arguments from a TerraConfig's ``odometry`` section (all but
    ``poses``, which says where commands take poses from)."""
    return cfg.odometry.model_dump(exclude={"poses"})


def scan_periods(stamps: np.ndarray | None, n: int, rate: float) -> np.ndarray:
    """``(n,)`` s from each scan's predecessor: from ``stamps: (n,)`` ns where they rise, else
    the nominal period ``1 / rate`` (``rate`` in Hz); the first scan gets the nominal one."""
    periods = np.full(n, 1.0 / rate)
    if stamps is not None and len(stamps) == n and n > 1:
        gaps = np.diff(np.asarray(stamps, dtype=np.int64)) * 1e-9  # (n - 1,) s
        periods[1:] = np.where(gaps > 0, gaps, periods[1:])
    return periods


def run_odometry(
    sequence: Any,
    kwargs: dict[str, Any],
    rate: float,  # Hz, the LiDAR's scan rate where the recording has no stamps
    on_scan: Callable[[int, np.ndarray], None] | None = None,
) -> OdometryRun:
    """Poses of every frame of ``sequence`` (frames numbered 0 … S−1) from its scans alone;
    ``on_scan(frame, pose)`` after each one."""
    from terracld.odometry.kiss import KissOdometry

    indices = list(sequence.indices)
    if indices != list(range(len(indices))):
        raise InputError(
            sequence.path,
            f"its frames run {indices[0]} … {indices[-1]} with gaps or an offset ({len(indices)} "
            "frames): odometry needs frames 0 … S−1 (pose line k is frame k)",
        )
    odometry = KissOdometry(**kwargs)
    periods = scan_periods(getattr(sequence, "stamps", None), len(indices), rate)
    poses = np.empty((len(indices), 4, 4))
    register_s, deskewed, start = 0.0, 0, time.perf_counter()
    for k, frame in enumerate(sequence.frames(indices)):
        times = getattr(frame, "times", None)  # (N,) per-point times, where the reader has them
        deskewed += times is not None
        t0 = time.perf_counter()
        try:
            poses[k] = odometry.register(frame.points, float(periods[k]), times)
        except ScanRejected as exc:
            raise InputError(
                frame.path, f"KISS-ICP cannot register frame {frame.index}: {exc}"
            ) from None
        register_s += time.perf_counter() - t0
        if on_scan is not None:
            on_scan(frame.index, poses[k])
    return OdometryRun(poses, register_s, time.perf_counter() - start, deskewed)
