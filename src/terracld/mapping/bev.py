"""The BEV inputs of the paper's ablation (IV-D, Table II): S-BEV and M-BEV.

A BEV grid map holds simple statistics of the points in each cell, with no fusion model and no
inference: S-BEV from the current scan alone, M-BEV from the last ``scans`` scans (the current
one included) put together in the world frame by their poses. Both use the
:class:`~terracld.mapping.grid.LocalGrid` of the full model and the same interface
(:class:`~terracld.mapping.terrain.TerrainModel`).

Channel layout (``BEV_CHANNELS``), heights relative to the vehicle's ground height:

``mu_obs`` mean z (m), ``var_obs`` variance of z (m²), ``z_min``, ``z_max`` (m),
``dz`` = z_max − z_min (m), ``log_count`` = ln(1 + points in the cell), ``observed`` (0/1).
Empty cells carry ``fill_value`` and ``observed = 0``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from terracld.mapping.fusion import dense_cell_stats
from terracld.mapping.grid import LocalGrid
from terracld.mapping.terrain import FeatureMap, to_world

BEV_CHANNELS = ("mu_obs", "var_obs", "z_min", "z_max", "dz", "log_count", "observed")


def range_gate(
    points_world: np.ndarray, sensor_xyz: np.ndarray, min_range: float, max_range: float
) -> np.ndarray:
    """The points ``(N, 3)`` (float64) within ``[min_range, max_range]`` of the sensor."""
    xyz = np.asarray(points_world[:, :3], np.float64)
    r2 = np.sum((xyz - sensor_xyz) ** 2, axis=1)  # (N,)
    return xyz[(r2 >= min_range**2) & (r2 <= max_range**2)]


def bev_channels(points_world: np.ndarray, grid: LocalGrid, z_ground: float, fill: float):
    """The BEV layers ``(7, n, n)`` float32 of the points ``(N, 3)`` on ``grid``."""
    st = dense_cell_stats(points_world, grid)
    obs = st.observed
    layers = (st.mean, st.var, st.zmin, st.zmax)
    rel = (True, False, True, True)
    out = np.empty((len(BEV_CHANNELS), grid.n, grid.n), np.float32)
    for c, (layer, relative) in enumerate(zip(layers, rel, strict=True)):
        out[c] = np.where(obs, layer - z_ground if relative else layer, fill)
    out[4] = np.where(obs, st.zmax - st.zmin, fill)
    out[5] = np.log1p(st.count)
    out[6] = obs
    return out


class MultiScanBev:
    """M-BEV: simple statistics of the last ``scans`` scans (1 scan: S-BEV)."""

    channels = BEV_CHANNELS

    def __init__(
        self,
        cell_size: float = 0.2,  # m
        n_cells: int = 200,  # cells a side of the map
        scans: int = 10,  # scans put together, the current one included
        min_range: float = 0.0,  # m
        max_range: float = 40.0,  # m
        fill_value: float = 0.0,
    ) -> None:
        if scans < 1:
            raise ValueError(f"an M-BEV needs at least one scan, got {scans}")
        self.cell_size = cell_size
        self.n_cells = n_cells
        self.min_range = min_range
        self.max_range = max_range
        self.fill_value = fill_value
        self.history = scans - 1
        self._scans: deque[np.ndarray] = deque(maxlen=scans)  # each (N_k, 3) float64, world

    def update(self, points_world: np.ndarray, sensor_pose: np.ndarray) -> None:
        kept = range_gate(points_world, sensor_pose[:3, 3], self.min_range, self.max_range)
        self._scans.append(kept)

    def update_sensor(self, points: np.ndarray, sensor_pose: np.ndarray) -> None:
        self.update(to_world(points, sensor_pose), sensor_pose)

    def reset(self) -> None:
        self._scans.clear()

    def feature_map(self, ground_xyz: np.ndarray) -> FeatureMap:
        grid = LocalGrid.centred(
            float(ground_xyz[0]), float(ground_xyz[1]), self.cell_size, self.n_cells
        )
        pts = np.concatenate(list(self._scans)) if self._scans else np.zeros((0, 3))  # (ΣN_k, 3)
        z_g = float(ground_xyz[2])
        return FeatureMap(bev_channels(pts, grid, z_g, self.fill_value), self.channels, grid, z_g)


class SingleScanBev(MultiScanBev):
    """S-BEV: simple statistics of the current scan alone."""

    def __init__(
        self,
        cell_size: float = 0.2,
        n_cells: int = 200,
        min_range: float = 0.0,
        max_range: float = 40.0,
        fill_value: float = 0.0,
    ) -> None:
        super().__init__(cell_size, n_cells, 1, min_range, max_range, fill_value)
