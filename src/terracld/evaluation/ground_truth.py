"""Ground-truth traversability maps from annotated scans (paper IV-B, docs/design.md §8).

Annotated scans around frame t (``past``/``future`` frames, every ``stride``-th) are placed in
the world by their poses and projected onto the LocalGrid of F_t (gravity-aligned: z dropped).
Every point carries its class's code from ``Ontology.point_level_lut``: 0 traversable, 1 risky,
2 anything else, 255 ignored (void). Per cell, over its non-ignored points:

- all traversable → ``Level.TRAVERSABLE``; all risky → ``Level.RISKY``;
- otherwise (a point of another class, or traversable and risky points mixed) →
  ``Level.NON_TRAVERSABLE``;
- no non-ignored point → ``Level.UNKNOWN``, not scored.

Points outside the map are dropped. The counts are accumulated scan by scan
(:class:`LevelCounter`), so the merged cloud is never held at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from terracld.data.ontology import Level
from terracld.mapping.grid import LocalGrid

N_CODES = 3  # point codes 0 traversable, 1 risky, 2 other; 255 is ignored


def gt_window(t: int, available: Sequence[int], past: int, future: int, stride: int) -> list[int]:
    """Frames merged for the ground truth of frame ``t``: t + k·stride within [t − past,
    t + future] that exist in ``available`` (t itself always, if it exists)."""
    have = set(int(i) for i in available)
    ks = range(-(past // stride), future // stride + 1)
    return [t + k * stride for k in ks if t + k * stride in have]


class LevelCounter:
    """Per-cell counts of the point codes, ``counts: (3, n, n)`` int64, and the rule."""

    def __init__(self, grid: LocalGrid) -> None:
        self.grid = grid
        self.counts = np.zeros((N_CODES, grid.n, grid.n), np.int64)

    def add(self, xy: np.ndarray, codes: np.ndarray) -> None:
        """Add world points ``xy: (N, ≥2)`` with their codes ``(N,)`` uint8."""
        i, j, inside = self.grid.cell_of(np.asarray(xy[:, :2], np.float64))
        keep = inside & (codes < N_CODES)
        flat = (codes[keep].astype(np.int64) * self.grid.n + i[keep]) * self.grid.n + j[keep]
        self.counts += np.bincount(flat, minlength=self.counts.size).reshape(self.counts.shape)

    def levels(self) -> np.ndarray:
        """The level map ``(n, n)`` uint8 of the counts so far."""
        return levels_from_counts(self.counts)


def levels_from_counts(counts: np.ndarray) -> np.ndarray:
    """The rule on ``counts: (3, n, n)`` (traversable, risky, other points a cell)."""
    total = counts.sum(axis=0)
    out = np.full(total.shape, Level.NON_TRAVERSABLE, np.uint8)
    out[counts[0] == total] = Level.TRAVERSABLE
    out[counts[1] == total] = Level.RISKY
    out[total == 0] = Level.UNKNOWN
    return out


def cell_levels(xy: np.ndarray, codes: np.ndarray, grid: LocalGrid) -> np.ndarray:
    """The level map ``(n, n)`` uint8 of one cloud ``xy: (N, ≥2)`` with codes ``(N,)``."""
    counter = LevelCounter(grid)
    counter.add(xy, codes)
    return counter.levels()


def level_shares(levels: np.ndarray) -> dict[str, float]:
    """Fraction of the map's cells at each level (unknown included), by name."""
    total = max(levels.size, 1)
    return {lv.name.lower(): float((levels == lv).sum() / total) for lv in Level}
