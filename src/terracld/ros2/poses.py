"""The body's pose T_WB at a scan's stamp, interpolated (slerp, lerp) between the nearest
odometry messages on either side; none unless both lie within the tolerance."""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

CAPACITY = 4000  # odometry messages kept: 40 s at 100 Hz
JUMP_BACK_S = 1.0  # s, a stamp this far before the newest restarts the buffer (a replay's loop)


class NoPose(LookupError):
    """A stamp the odometry does not bracket within the tolerance (the message says why)."""


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def pose_matrix(position: Any, orientation: Any) -> np.ndarray:
    """``(4, 4)`` of a ``geometry_msgs/Pose``; :class:`ValueError` for a non-finite value or a
    zero quaternion."""
    quat = np.array([orientation.x, orientation.y, orientation.z, orientation.w], float)
    xyz = np.array([position.x, position.y, position.z], float)
    if not (np.isfinite(quat).all() and np.isfinite(xyz).all()):
        raise ValueError("the pose holds a value that is not finite")
    norm = float(np.linalg.norm(quat))
    if norm < 1e-9:
        raise ValueError("the orientation quaternion is zero")
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(quat / norm).as_matrix()
    pose[:3, 3] = xyz
    return pose


def interpolate_pose(
    t0_ns: int, pose0: np.ndarray, t1_ns: int, pose1: np.ndarray, t_ns: int
) -> np.ndarray:
    """``(4, 4)`` pose at ``t_ns`` in [``t0_ns``, ``t1_ns``]: slerp rotation, lerp translation."""
    if t1_ns == t0_ns:
        return pose0.copy()
    alpha = (t_ns - t0_ns) / (t1_ns - t0_ns)
    rotations = Rotation.from_matrix(np.stack([pose0[:3, :3], pose1[:3, :3]]))
    pose = np.eye(4)
    pose[:3, :3] = Slerp([0.0, 1.0], rotations)(alpha).as_matrix()
    pose[:3, 3] = (1 - alpha) * pose0[:3, 3] + alpha * pose1[:3, 3]
    return pose


@dataclass(frozen=True)
class PoseSample:
    stamp_ns: int
    pose: np.ndarray  # (4, 4) T_WB, body -> world


class OdometryBuffer:
    """The latest odometry in stamp order; thread-safe (the executor adds, the worker reads)."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        self.capacity = capacity
        self._stamps: list[int] = []  # ns, ascending
        self._poses: list[np.ndarray] = []  # (4, 4) T_WB, one a stamp
        self._changed = threading.Condition()
        self.restarts = 0  # times a stamp far before the newest emptied the buffer

    def __len__(self) -> int:
        with self._changed:
            return len(self._stamps)

    @property
    def newest_ns(self) -> int | None:
        with self._changed:
            return self._stamps[-1] if self._stamps else None

    def add(self, sample: PoseSample) -> None:
        """Insert ``sample`` at its stamp (one at an equal stamp replaces it); the oldest
        beyond ``capacity`` are dropped. A stamp more than ``JUMP_BACK_S`` before the newest
        (a recording played again from its start) empties the buffer first."""
        with self._changed:
            stamps = self._stamps
            if stamps and sample.stamp_ns < stamps[-1] - JUMP_BACK_S * 1e9:
                stamps.clear()
                self._poses.clear()
                self.restarts += 1
            k = bisect.bisect_left(stamps, sample.stamp_ns)
            if k < len(stamps) and stamps[k] == sample.stamp_ns:
                self._poses[k] = sample.pose
            else:
                stamps.insert(k, sample.stamp_ns)
                self._poses.insert(k, sample.pose)
            if len(stamps) > self.capacity:
                del stamps[: len(stamps) - self.capacity]
                del self._poses[: len(self._poses) - self.capacity]
            self._changed.notify_all()

    def wait_past(self, t_ns: int, timeout_s: float) -> bool:
        """Whether a message at or after ``t_ns`` came within ``timeout_s`` s."""
        with self._changed:
            return self._changed.wait_for(
                lambda: bool(self._stamps) and self._stamps[-1] >= t_ns, timeout=timeout_s
            )

    def pose_at(self, t_ns: int, tolerance_s: float) -> np.ndarray:
        """``(4, 4)`` T_WB at ``t_ns``, interpolated between the nearest messages before and
        after it; :class:`NoPose` unless both lie within ``tolerance_s`` s of it."""
        tolerance_ns = tolerance_s * 1e9
        with self._changed:
            stamps = self._stamps
            after = bisect.bisect_left(stamps, t_ns)  # the first stamp >= t
            if after < len(stamps) and stamps[after] == t_ns:
                return self._poses[after].copy()
            before = after - 1
            if before < 0 or t_ns - stamps[before] > tolerance_ns:
                gap = "none held" if before < 0 else f"{(t_ns - stamps[before]) * 1e-9:.3f} s"
                raise NoPose(f"no odometry within {tolerance_s:g} s before the scan ({gap})")
            if after >= len(stamps) or stamps[after] - t_ns > tolerance_ns:
                gap = (
                    "none yet" if after >= len(stamps) else f"{(stamps[after] - t_ns) * 1e-9:.3f} s"
                )
                raise NoPose(f"no odometry within {tolerance_s:g} s after the scan ({gap})")
            t0, p0, t1, p1 = stamps[before], self._poses[before], stamps[after], self._poses[after]
        return interpolate_pose(t0, p0, t1, p1, t_ns)


@dataclass(frozen=True)
class OdometryPoses:
    """A scan's LiDAR pose T_WL from the odometry topic: the body's pose at its stamp, waited
    for up to ``tolerance_s``, times the mounting T_BL."""

    buffer: OdometryBuffer
    t_body_lidar: np.ndarray  # (4, 4) T_BL
    tolerance_s: float  # s, odometry this near the stamp on both sides
    name: str = "/odom"  # the odometry topic, said in the status line

    def lidar_pose(self, stamp_ns: int, points: np.ndarray) -> np.ndarray:
        self.buffer.wait_past(stamp_ns, self.tolerance_s)  # odometry may trail the scan
        return self.buffer.pose_at(stamp_ns, self.tolerance_s) @ self.t_body_lidar

    def close(self) -> None:
        pass
