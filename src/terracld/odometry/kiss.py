"""KISS-ICP's own odometry pipeline (``kiss_icp.kiss_icp.KissICP``), scan by scan, with the
checks of ``checks.py``: every pose it returns is one KISS-ICP found and the checks accept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from kiss_icp.config import KISSConfig
from kiss_icp.config.config import DataConfig, MappingConfig, RegistrationConfig
from kiss_icp.kiss_icp import KissICP
from kiss_icp.pybind import kiss_icp_pybind

from terracld.odometry.checks import (
    MIN_OVERLAP,
    MIN_POINTS,
    ScanRejected,
    accel_problem,
    overlap_problem,
    overlap_share,
    step_problem,
    voxel_keys,
)


@dataclass(frozen=True)
class _Aligned:
    pose: np.ndarray  # (4, 4) sensor -> world
    guess: np.ndarray  # (4, 4) the motion model's prediction of it
    source: np.ndarray  # (K, 3) registration points, sensor frame
    downsampled: np.ndarray  # (M, 3) map points, sensor frame


class _CheckedKissICP(KissICP):
    """``KissICP.register_frame`` as ``align`` (refusing fewer than ``min_points`` points) and
    ``keep``, so that a scan is judged before the map and the motion model take it in."""

    def __init__(self, config: KISSConfig, min_points: int) -> None:
        super().__init__(config)
        self.min_points = min_points

    def align(self, frame: np.ndarray, timestamps: np.ndarray) -> _Aligned:
        frame = self.preprocessor.preprocess(frame, timestamps, self.last_delta)
        source, downsampled = self.voxelize(frame)
        if len(source) < self.min_points:
            data, size = self.config.data, 1.5 * self.config.mapping.voxel_size
            raise ScanRejected(
                f"{len(source)} points after voxelisation ({size:g} m voxels, returns "
                f"{data.min_range:g}–{data.max_range:g} m away), fewer than the "
                f"{self.min_points} it needs to fix six degrees of freedom"
            )
        sigma = self.adaptive_threshold.get_threshold()
        guess = self.last_pose @ self.last_delta
        pose = self.registration.align_points_to_map(
            points=source,
            voxel_map=self.local_map,
            initial_guess=guess,
            max_correspondance_distance=3 * sigma,
            kernel=sigma,
        )
        return _Aligned(pose, guess, source, downsampled)

    def keep(self, aligned: _Aligned) -> None:
        self.adaptive_threshold.update_model_deviation(np.linalg.inv(aligned.guess) @ aligned.pose)
        self.local_map.update(aligned.downsampled, aligned.pose)
        self.last_delta = np.linalg.inv(self.last_pose) @ aligned.pose
        self.last_pose = aligned.pose


class KissOdometry:
    """Poses of consecutive scans of one LiDAR, the first scan's frame as the world."""

    def __init__(
        self,
        *,
        voxel_size: float,  # m
        min_range: float,  # m
        max_range: float,  # m
        deskew: bool,
        correct_kitti: bool,
        max_speed: float,  # m/s
        max_accel: float,  # m/s²
        min_points: int = MIN_POINTS,
        min_overlap: float = MIN_OVERLAP,  # share in [0, 1]
        threads: int,  # 0: every core
    ) -> None:
        config = KISSConfig(
            data=DataConfig(max_range=max_range, min_range=min_range, deskew=deskew),
            mapping=MappingConfig(voxel_size=voxel_size),
            registration=RegistrationConfig(max_num_threads=threads),
        )
        self._icp = _CheckedKissICP(config, min_points)
        self.voxel_size = voxel_size
        self.correct_kitti = correct_kitti
        self.max_speed = max_speed
        self.max_accel = max_accel
        self.min_overlap = min_overlap
        self._last_keys: np.ndarray | None = None  # voxels of the latest scan, world frame
        self._velocity: tuple[np.ndarray, float] | None = None  # m/s of the latest step, its s

    def register(
        self, points: np.ndarray, period: float, times: np.ndarray | None = None
    ) -> np.ndarray:
        """The pose ``(4, 4)`` (sensor -> world) of the scan ``points: (N, >=3)`` (x, y, z in
        m), taken ``period`` s after the one before; ``times: (N,)`` per-point times (any
        unit and origin) deskew it. ScanRejected (the odometry as it was) for a refused scan."""
        xyz = np.ascontiguousarray(points[:, :3], dtype=np.float64)
        if self.correct_kitti:
            xyz = np.asarray(
                kiss_icp_pybind._correct_kitti_scan(kiss_icp_pybind._Vector3dVector(xyz))
            )
        before = self._icp.last_pose
        stamps = np.empty(0) if times is None else np.asarray(times, dtype=np.float64)
        aligned = self._icp.align(xyz, stamps)
        pose = aligned.pose
        step = pose[:3, 3] - before[:3, 3]  # (3,) m
        if self._last_keys is not None:
            problem = self._problem(pose, step, aligned.source, period)
            if problem is not None:
                raise ScanRejected(problem)
            self._velocity = (step / period, period)
        self._icp.keep(aligned)
        self._last_keys = voxel_keys(_moved(aligned.downsampled, pose), self.voxel_size)
        return pose.copy()

    def _problem(
        self, pose: np.ndarray, step: np.ndarray, source: np.ndarray, period: float
    ) -> str | None:
        """What makes ``pose``, ``step: (3,)`` m in ``period`` s, implausible; None if nothing."""
        velocity = step / period  # (3,) m/s
        problem = step_problem(float(np.linalg.norm(step)), period, self.max_speed)
        if problem is None and self._velocity is not None:
            previous, previous_period = self._velocity
            interval = (period + previous_period) / 2  # s, between the two steps' middles
            problem = accel_problem(velocity, previous, interval, self.max_accel)
        if problem is None:
            share = overlap_share(_moved(source, pose), self._last_keys, self.voxel_size)
            problem = overlap_problem(share, self.min_overlap)
        return problem


def _moved(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return points @ pose[:3, :3].T + pose[:3, 3]  # (N, 3)
