"""A rolling world-frame mosaic of the latest known level per cell (``--global-map``).

Tiles of ``tile × tile`` cells on the global cell lattice, created as the vehicle's maps reach
them and dropped once farther than ``radius`` from it. A cell keeps the level of the latest map
that knew it.
"""

from __future__ import annotations

import math

import numpy as np

from terracld.data.ontology import Level
from terracld.mapping.grid import LocalGrid

RADIUS = 500.0  # m: the drive's neighbourhood, (1 km)² of 0.2 m cells at most: 25 MB


class LevelMosaic:
    """``tiles[(ti, tj)]: (tile, tile)`` uint8 Level codes; tile (ti, tj) starts at cell ti·tile."""

    def __init__(self, cell_size: float, radius: float = RADIUS, tile: int = 64) -> None:
        self.cell_size = cell_size  # m
        self.radius = radius  # m, tiles whose every cell is farther from the vehicle are dropped
        self.tile = tile  # cells a side
        self.tiles: dict[tuple[int, int], np.ndarray] = {}

    def add(self, level: np.ndarray, grid: LocalGrid) -> None:
        """Paste ``level: (n, n)`` of ``grid`` (its known cells) into the mosaic."""
        t = self.tile
        oi, oj = grid.origin_index
        n = grid.n
        for ti in range(oi // t, (oi + n - 1) // t + 1):
            for tj in range(oj // t, (oj + n - 1) // t + 1):
                # overlap of the tile with the map, in global cells
                i0, i1 = max(ti * t, oi), min((ti + 1) * t, oi + n)
                j0, j1 = max(tj * t, oj), min((tj + 1) * t, oj + n)
                patch = level[i0 - oi : i1 - oi, j0 - oj : j1 - oj]
                known = patch != Level.UNKNOWN
                if not known.any():
                    continue
                block = self.tiles.setdefault((ti, tj), np.full((t, t), Level.UNKNOWN, np.uint8))
                view = block[i0 - ti * t : i1 - ti * t, j0 - tj * t : j1 - tj * t]
                view[known] = patch[known]

    def evict(self, x: float, y: float) -> None:
        """Drop the tiles farther than ``radius`` from the vehicle at world ``(x, y)``."""
        side = self.tile * self.cell_size
        reach = self.radius + side / math.sqrt(2.0)  # from the tile's centre
        for key in list(self.tiles):
            cx, cy = (key[0] + 0.5) * side, (key[1] + 0.5) * side
            if math.hypot(cx - x, cy - y) > reach:
                del self.tiles[key]

    def mosaic(self) -> tuple[np.ndarray, float, float]:
        """The level map ``(nx, ny)`` over the kept tiles and the world x0, y0 of its corner."""
        t = self.tile
        if not self.tiles:
            return np.full((0, 0), Level.UNKNOWN, np.uint8), 0.0, 0.0
        keys = np.asarray(list(self.tiles))  # (T, 2)
        lo, hi = keys.min(axis=0), keys.max(axis=0)
        out = np.full(tuple((hi - lo + 1) * t), Level.UNKNOWN, np.uint8)  # (nx, ny)
        for (ti, tj), block in self.tiles.items():
            a, b = (ti - lo[0]) * t, (tj - lo[1]) * t
            out[a : a + t, b : b + t] = block
        return out, float(lo[0] * t * self.cell_size), float(lo[1] * t * self.cell_size)
