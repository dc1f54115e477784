"""A level world frame: detect a tilted pose frame from the drive itself and level it.

KITTI-style poses are relative to the first scan, so the world's z is gravity's only if that
scan was level. F_t is a gravity-aligned grid (docs/design.md §1).

The drive's up direction is the mean of the vehicle's up vectors over the drive,
``u = mean_k R^WB_k e_z`` with ``R^WB_k = R^WL_k (R^BL)⁻¹``. Its tilt is ``θ = ∠(u, e_z)``. A
frame is levelled by the smallest rotation ``R_level`` that takes ``u`` to ``e_z`` (about the
axis ``u × e_z``, through the world origin), applied to every pose: ``T'_k = R_level T_k``.
In mode ``auto`` a frame is levelled only when ``θ`` exceeds :data:`LEVEL_TOLERANCE` (5°).
"""

from __future__ import annotations

import math

import numpy as np

LEVEL_TOLERANCE = math.radians(5.0)  # rad, tilt up to which mode auto leaves a frame as it is


def drive_up(lidar_poses: np.ndarray, t_body_lidar: np.ndarray | None = None) -> np.ndarray:
    """Unit mean up vector ``(3,)`` of the vehicle over ``lidar_poses: (S, 4, 4)`` (world)."""
    rot = lidar_poses[:, :3, :3]  # (S, 3, 3) R^WL
    if t_body_lidar is not None:
        rot = rot @ t_body_lidar[:3, :3].T  # R^WB = R^WL (R^BL)⁻¹, (S, 3, 3)
    up = rot[:, :, 2].mean(axis=0)  # (3,), each body's z axis in the world
    return up / np.linalg.norm(up)


def tilt_of(up: np.ndarray) -> float:
    """rad, angle between the unit vector ``up: (3,)`` and the world's z."""
    return math.acos(float(np.clip(up[2], -1.0, 1.0)))


def levelling_rotation(up: np.ndarray) -> np.ndarray:
    """``(4, 4)``: the smallest rotation taking the unit vector ``up: (3,)`` to ``e_z``."""
    from scipy.spatial.transform import Rotation

    axis = np.cross(up, (0.0, 0.0, 1.0))  # (3,), |axis| = sin θ
    s = float(np.linalg.norm(axis))
    out = np.eye(4)
    if s < 1e-12:
        if up[2] < 0:  # upside down: half a turn about x
            out[:3, :3] = np.diag([1.0, -1.0, -1.0])
        return out
    angle = math.atan2(s, float(up[2]))
    out[:3, :3] = Rotation.from_rotvec(axis / s * angle).as_matrix()
    return out


def level_poses(
    lidar_poses: np.ndarray,  # (S, 4, 4) sensor -> world
    t_body_lidar: np.ndarray | None,  # (4, 4) T_BL, or None for the identity
    mode: str = "auto",  # "auto": level when tilted more than the tolerance; "always"; "never"
    tolerance: float = LEVEL_TOLERANCE,  # rad
) -> tuple[np.ndarray, float, bool]:
    """The poses in a level frame, the drive's tilt (rad) and whether they were levelled."""
    if mode not in ("auto", "always", "never"):
        raise ValueError(f"unknown levelling mode {mode!r} (auto, always, never)")
    up = drive_up(lidar_poses, t_body_lidar)
    tilt = tilt_of(up)
    if mode == "never" or (mode == "auto" and tilt <= tolerance):
        return lidar_poses, tilt, False
    return levelling_rotation(up) @ lidar_poses, tilt, True  # (S, 4, 4)


def tilt_poses(lidar_poses: np.ndarray, angle: float, axis=(1.0, 0.0, 0.0)) -> np.ndarray:
    """``lidar_poses: (S, 4, 4)`` in a world frame rotated by ``angle`` (rad) about ``axis``."""
    from scipy.spatial.transform import Rotation

    rot = np.eye(4)
    a = np.asarray(axis, np.float64)
    rot[:3, :3] = Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix()
    return rot @ lidar_poses
