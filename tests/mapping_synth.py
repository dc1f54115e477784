"""Synthetic surfaces and scans with known answers, for the mapping tests and benchmarks."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Surface = Callable[[np.ndarray, np.ndarray], np.ndarray]


def cell_points(
    surface: Surface,
    half: float,  # m, the points cover [-half, half)² around (cx, cy)
    cell: float = 0.2,  # m
    per_cell: int = 16,  # points a cell, uniform inside it
    noise: float = 0.0,  # m, std of Gaussian noise on z
    centre: tuple[float, float] = (0.0, 0.0),
    seed: int = 0,
    jitter: bool = True,  # False: a regular sub-grid, symmetric about each cell's centre
) -> np.ndarray:
    """Points ``(N, 3)`` on ``z = surface(x, y)``, ``per_cell`` in every cell of the lattice."""
    rng = np.random.default_rng(seed)
    n = round(2 * half / cell)
    i0 = np.floor((centre[0] - half) / cell)
    j0 = np.floor((centre[1] - half) / cell)
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")  # (n, n)
    base = np.stack([(i0 + ii.ravel()) * cell, (j0 + jj.ravel()) * cell], axis=1)  # (n², 2)
    if jitter:
        inside = rng.uniform(0, cell, (n * n * per_cell, 2))
    else:  # k x k points at the centres of a sub-grid (per_cell = k²)
        k = round(np.sqrt(per_cell))
        u = (np.arange(k) + 0.5) * cell / k
        sub = np.stack(np.meshgrid(u, u, indexing="ij"), axis=-1).reshape(-1, 2)  # (k², 2)
        inside = np.tile(sub, (n * n, 1))
        per_cell = k * k
    xy = np.repeat(base, per_cell, axis=0) + inside
    z = surface(xy[:, 0], xy[:, 1]) + rng.normal(0.0, noise, len(xy)) * (noise > 0)
    return np.column_stack([xy, z])


def ring_scan(
    sensor_xyz: np.ndarray,
    ground_z: float = 0.0,
    rings: int = 64,
    azimuths: int = 2048,
    fov: tuple[float, float] = (-22.5, 22.5),  # deg, vertical field of view
    max_range: float = 40.0,
    seed: int = 0,
) -> np.ndarray:
    """A LiDAR-like scan ``(rings * azimuths, 3)`` (world): the ground plane, ring by ring,
    and beams above the horizon hitting a wall of random 'vegetation' at 5-30 m."""
    rng = np.random.default_rng(seed)
    elev = np.radians(np.linspace(fov[0], fov[1], rings))[:, None]  # (R, 1)
    az = np.linspace(-np.pi, np.pi, azimuths, endpoint=False)[None, :]  # (1, A)
    h = sensor_xyz[2] - ground_z
    tan = np.tan(elev)
    d_ground = np.where(tan < -1e-3, h / -np.minimum(tan, -1e-3), np.inf)  # (R, 1) horizontal
    d_object = rng.uniform(5.0, 30.0, (rings, azimuths))
    d = np.minimum(np.minimum(d_ground, d_object), max_range)  # (R, A)
    d = d * (1.0 + rng.normal(0, 0.002, d.shape))
    pts = np.stack([d * np.cos(az), d * np.sin(az), d * tan], axis=-1)  # (R, A, 3)
    return pts.reshape(-1, 3) + sensor_xyz  # (R * A, 3) ring-major, like a scan


def plane_pose(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = (x, y, z)
    return pose
