"""KITTI-convention pose files: one line per scan, 12 floats, the row-major 3×4 of a pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.errors import InputError

RIGID_TOL = 1e-3  # max |R^T R - I| and |det R - 1| accepted for a rigid transform


def check_rigid(pose: np.ndarray, tol: float = RIGID_TOL) -> str | None:
    """``None`` when ``pose: (4, 4)`` is a finite rigid transform; else what is wrong."""
    if not np.all(np.isfinite(pose)):
        return "is not finite"
    rot = pose[:3, :3]
    err = np.abs(rot.T @ rot - np.eye(3)).max()
    if err > tol:
        return f"is not a rigid transform (rotation is not orthonormal, error {err:.2g})"
    det = np.linalg.det(rot)
    if abs(det - 1.0) > tol:
        return f"is not a rigid transform (rotation determinant {det:.4g})"
    return None


def read_poses(path: str | Path) -> np.ndarray:
    """Poses ``(S, 4, 4)`` float64 from a KITTI pose file, each checked to be rigid."""
    path = Path(path)
    rows: list[list[float]] = []
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise InputError(
            path, f"not a text file (byte {exc.start} is not UTF-8): a KITTI pose file is text"
        ) from None
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise InputError(path, f"line {n} holds something that is not a number") from None
        if len(values) != 12:
            raise InputError(path, f"line {n} has {len(values)} values, a KITTI pose has 12")
        rows.append(values)
    if not rows:
        raise InputError(path, "holds no pose")
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :] = np.asarray(rows, dtype=np.float64).reshape(-1, 3, 4)  # (S, 3, 4)
    for n, pose in enumerate(poses, start=1):
        problem = check_rigid(pose)
        if problem:
            raise InputError(path, f"pose on line {n} {problem}")
    return poses


def write_poses(path: str | Path, poses: np.ndarray) -> None:
    """Write ``poses: (S, 4, 4)`` as a KITTI pose file (atomically)."""
    from terracld.io import atomic_write_text

    flat = np.asarray(poses, dtype=np.float64)[:, :3, :].reshape(len(poses), 12)  # (S, 12)
    lines = (" ".join(f"{v:.9e}" for v in row) for row in flat)
    atomic_write_text(path, "\n".join(lines) + "\n")


def route_length(poses: np.ndarray) -> float:
    """Metres travelled by the origin of ``poses: (S, 4, 4)``."""
    if len(poses) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum())
