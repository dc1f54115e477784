"""What makes a registered scan implausible: a step the platform cannot drive, a change of
velocity it cannot make, or a scan that lands off the surfaces the scan before it saw.

Each check gives None for a plausible scan, else the problem in words.
"""

from __future__ import annotations

import numpy as np

# A step may exceed top speed × scan period by this factor: the estimate's own noise (a few
# cm a scan) and scan periods that jitter by a few ms.
STEP_MARGIN = 1.5
MIN_POINTS = 300  # after voxelisation: the ground of a 15 m disc in 1.5 m voxels fixes 6 DoF
MIN_OVERLAP = 0.3  # share of a registered scan on the last one's voxels; a drive's share most
_OFFSET = 1 << 20  # voxel coordinates are packed in 21 bits an axis: ±1 048 576 voxels
_BITS = 21


class ScanRejected(Exception):
    """KISS-ICP cannot register this scan; ``str()`` says why."""


def step_problem(step: float, period: float, max_speed: float) -> str | None:
    """None when a step of ``step`` m in ``period`` s is within ``max_speed`` m/s (× margin)."""
    limit = max_speed * period * STEP_MARGIN  # m
    if step <= limit:
        return None
    return (
        f"it moves the sensor {step:.2f} m from the scan before, in {period:.3f} s "
        f"({step / period:.1f} m/s; at most {limit:.2f} m at the top speed {max_speed:g} m/s, "
        "odometry.max_speed): a jump, not a drive"
    )


def accel_problem(
    velocity: np.ndarray, previous: np.ndarray, interval: float, max_accel: float
) -> str | None:
    """None when the sensor's ``velocity: (3,)`` m/s differs from the ``previous`` one by at
    most ``max_accel`` m/s² (× margin) over ``interval`` s (between the two steps' middles)."""
    change = float(np.linalg.norm(velocity - previous))  # m/s
    if change <= max_accel * interval * STEP_MARGIN:
        return None
    return (
        f"it changes the sensor's velocity by {change:.1f} m/s in {interval:.3f} s "
        f"({change / interval:.0f} m/s²; at most {max_accel:g} m/s², odometry.max_accel): "
        "a jump, not a drive"
    )


def voxel_keys(points: np.ndarray, voxel: float) -> np.ndarray:
    """Sorted unique int64 keys ``(V,)`` of the ``voxel``-m voxels that ``points: (N, 3)`` hit."""
    return np.unique(_keys(points, voxel))


def overlap_share(points: np.ndarray, keys: np.ndarray, voxel: float) -> float:
    """Share of ``points: (N, 3)`` in a voxel of the sorted ``keys`` (``voxel_keys``)."""
    if len(points) == 0 or len(keys) == 0:
        return 0.0
    query = _keys(points, voxel)
    at = np.minimum(np.searchsorted(keys, query), len(keys) - 1)
    return float(np.mean(keys[at] == query))


def overlap_problem(share: float, min_share: float) -> str | None:
    """None when ``share`` of a scan's points lie on the previous scan's voxels, as required."""
    if share >= min_share:
        return None
    return (
        f"once registered, {100 * share:.0f} % of its points lie in voxels the scan before "
        f"saw (at least {100 * min_share:.0f} %): out of place or a jump"
    )


def _keys(points: np.ndarray, voxel: float) -> np.ndarray:
    cells = np.floor(points / voxel).astype(np.int64) + _OFFSET  # (N, 3)
    return (cells[:, 0] << (2 * _BITS)) | (cells[:, 1] << _BITS) | cells[:, 2]
