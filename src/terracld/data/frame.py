"""One LiDAR frame as every reader delivers it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Frame:
    """A scan with its labels and pose; ``points`` and ``labels`` hold the valid returns only
    (non-finite rows, and unless kept all-zero rows, are dropped and counted)."""

    index: int  # frame number within its sequence (the file's stem)
    points: np.ndarray  # (N, 4) float32: x, y, z (m, sensor frame), intensity
    labels: np.ndarray | None  # (N,) uint16 semantic id, or None when not annotated
    pose: np.ndarray | None  # (4, 4) float64 sensor -> world, or None without poses.txt
    path: Path  # the scan file
    n_raw: int  # rows in the file
    n_padding: int  # all-zero no-return rows (dropped unless kept)
    n_nonfinite: int  # rows with NaN or inf coordinates (always dropped)

    @property
    def n_valid(self) -> int:
        return self.n_raw - self.n_padding - self.n_nonfinite

    def points_world(self) -> np.ndarray:
        """``(N, 3)`` float64 coordinates in the world frame (the sensor frame without a pose)."""
        xyz = self.points[:, :3].astype(np.float64)
        if self.pose is None:
            return xyz
        return xyz @ self.pose[:3, :3].T + self.pose[:3, 3]
