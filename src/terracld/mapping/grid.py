"""The local grid of F_t: where a world point falls, and where a cell lies.

Convention used by every module (mapping, labels, ground truth, prediction):

- The grid is gravity-aligned and its axes run along the world's x and y (it is *not* rotated
  with the vehicle's yaw).
- A map is an array ``(..., H, W)`` indexed ``[i, j]``: ``i`` counts cells along world x,
  ``j`` along world y. Cell ``(i, j)`` covers ``[x0 + i*s, x0 + (i+1)*s) × [y0 + j*s, ...)``.
- Grids are centred on the vehicle with the origin snapped to the global cell lattice
  (multiples of the cell size), so consecutive F_t share cells exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LocalGrid:
    """An axis-aligned grid of ``n × n`` square cells whose corner is at ``(x0, y0)``."""

    x0: float  # m, world x of the corner of cell (0, 0)
    y0: float  # m, world y of the corner of cell (0, 0)
    cell_size: float  # m
    n: int  # cells a side

    @classmethod
    def centred(cls, x: float, y: float, cell_size: float, n: int) -> LocalGrid:
        """The grid of ``n`` cells a side around ``(x, y)``, snapped to the global lattice."""
        ci = math.floor(x / cell_size)  # global index of the cell holding (x, y)
        cj = math.floor(y / cell_size)
        return cls((ci - n // 2) * cell_size, (cj - n // 2) * cell_size, cell_size, n)

    @property
    def origin_index(self) -> tuple[int, int]:
        """Global lattice index of cell (0, 0)."""
        return round(self.x0 / self.cell_size), round(self.y0 / self.cell_size)

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices ``(i, j)`` of world points ``xy: (N, 2)`` and a mask of those inside."""
        i = np.floor((xy[:, 0] - self.x0) / self.cell_size).astype(np.int64)
        j = np.floor((xy[:, 1] - self.y0) / self.cell_size).astype(np.int64)
        inside = (i >= 0) & (i < self.n) & (j >= 0) & (j < self.n)
        return i, j, inside

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y of every cell centre, each ``(n, n)`` indexed ``[i, j]``."""
        c = (np.arange(self.n) + 0.5) * self.cell_size
        return np.meshgrid(self.x0 + c, self.y0 + c, indexing="ij")
