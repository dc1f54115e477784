"""Vehicle and LiDAR poses that follow the terrain, and the errors of a real pose source.

At each frame the four wheel contacts, rotated by the heading, sit on the ground; a plane
``z = a + b x + c y`` fitted to them (least squares, in the heading-aligned frame) gives the
body: origin at height ``a`` between the wheels, x axis along (1, 0, b), z axis along the plane
normal (-b, -c, 1); every pose is an exact rigid transform.
"""

from __future__ import annotations

import numpy as np

from terracld.sim.terrain import Grid


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation ``(3, 3)`` = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def body_poses(
    grid: Grid, height: np.ndarray, xy: np.ndarray, yaw: np.ndarray, contacts: np.ndarray
) -> np.ndarray:
    """World-from-body poses ``(F, 4, 4)`` of frames at ``xy: (F, 2)``, ``yaw: (F,)``, with the
    wheel contacts ``contacts: (4, 2)`` in {B}."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]  # (F, 1)
    wx = xy[:, :1] + c * contacts[None, :, 0] - s * contacts[None, :, 1]  # (F, 4)
    wy = xy[:, 1:] + s * contacts[None, :, 0] + c * contacts[None, :, 1]  # (F, 4)
    z = grid.sample(height, wx, wy)  # (F, 4) ground under each wheel
    design = np.c_[np.ones(4), contacts]  # (4, 3): 1, x, y
    abc = np.linalg.lstsq(design, z.T, rcond=None)[0].T  # (F, 3) plane per frame
    a, b, cc = abc[:, 0], abc[:, 1], abc[:, 2]
    ex = np.stack([np.ones_like(b), np.zeros_like(b), b], axis=1)  # (F, 3) heading frame
    ez = np.stack([-b, -cc, np.ones_like(b)], axis=1)
    ex /= np.linalg.norm(ex, axis=1, keepdims=True)
    ez /= np.linalg.norm(ez, axis=1, keepdims=True)
    ey = np.cross(ez, ex)
    tilt = np.stack([ex, ey, ez], axis=2)  # (F, 3, 3), columns are the body axes
    rz = np.zeros((len(yaw), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = c[:, 0], -s[:, 0], s[:, 0], c[:, 0]
    rz[:, 2, 2] = 1.0
    poses = np.tile(np.eye(4), (len(yaw), 1, 1))
    poses[:, :3, :3] = rz @ tilt
    poses[:, :3, 3] = np.c_[xy, a]
    return poses


def relative_to_first(poses: np.ndarray) -> np.ndarray:
    """KITTI convention: every pose ``(F, 4, 4)`` expressed in the first one's frame."""
    return np.linalg.inv(poses[0])[None] @ poses


def _rz(yaw: np.ndarray) -> np.ndarray:
    """Rotations about z ``(F, 3, 3)`` of angles ``yaw: (F,)``."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((len(yaw), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def add_pose_noise(
    rng: np.random.Generator,
    poses: np.ndarray,
    position_std: float,
    yaw_std: float,
    drift_per_metre: float,
    yaw_drift_per_metre: float,
) -> np.ndarray:
    """A real pose source's view of world ``poses: (F, 4, 4)``: drift as dead reckoning has.

    The heading error is a random walk of ``yaw_drift_per_metre * sqrt(D)`` rad after ``D``
    metres and turns every later motion increment; the position gains its own random walk of
    ``drift_per_metre * sqrt(D)`` m; white noise (``position_std``, ``yaw_std``) is added on top."""
    delta = np.diff(poses[:, :3, 3], axis=0)  # (F-1, 3) true motion increments
    step = np.r_[0.0, np.linalg.norm(delta, axis=1)]  # (F,) metres driven each frame
    yaw_err = np.cumsum(rng.normal(0, 1, len(poses)) * np.sqrt(step)) * yaw_drift_per_metre
    walk = np.cumsum(rng.normal(0, 1, (len(poses), 3)) * np.sqrt(step)[:, None], axis=0)
    turned = np.einsum("fij,fj->fi", _rz(yaw_err[1:]), delta)  # (F-1, 3)
    position = poses[0, :3, 3] + np.vstack([np.zeros(3), np.cumsum(turned, axis=0)])
    position += walk * drift_per_metre + rng.normal(0, position_std, (len(poses), 3))
    out = poses.copy()
    out[:, :3, :3] = _rz(yaw_err + rng.normal(0, yaw_std, len(poses))) @ poses[:, :3, :3]
    out[:, :3, 3] = position
    return out
