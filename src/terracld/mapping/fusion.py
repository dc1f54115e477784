"""Recursive fusion of scans into a memory-bounded global grid of per-cell z statistics.

Every point ``(x, y, z)`` (world frame) falls in the global lattice cell
``(I, J) = (floor(x / s), floor(y / s))``. Per cell the map keeps

- ``count`` n, ``mean`` μ̂ and ``m2`` M2 = Σ (z - μ̂)² of z (Welford's recursive update,
  one point after the other)::

      n ← n + 1;   d = z - μ̂;   μ̂ ← μ̂ + d / n;   M2 ← M2 + d (z - μ̂)

  so the observed variance is Σ̂ = M2 / n (population variance of the cell's points).
- ``zmin``, ``zmax``: the extremes of z.

Storage: square tiles of ``tile × tile`` cells in one pool ``(P, tile, tile, 5)``, found by
their tile index ``(I // tile, J // tile)`` in a dict. Tiles whose nearest point lies farther
than ``keep_radius`` from the vehicle are evicted and their slots reused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from terracld.mapping.grid import LocalGrid

STAT_NAMES = ("count", "mean", "m2", "zmin", "zmax")


@dataclass
class CellStats:
    """Per-cell statistics of z on a dense window ``(H, W)`` indexed ``[i, j]``."""

    count: np.ndarray  # (H, W) int64, points fused
    mean: np.ndarray  # (H, W) float64, m; 0 where count == 0
    m2: np.ndarray  # (H, W) float64, m², Σ (z - mean)²
    zmin: np.ndarray  # (H, W) float64, m; +inf where count == 0
    zmax: np.ndarray  # (H, W) float64, m; -inf where count == 0

    @property
    def observed(self) -> np.ndarray:
        return self.count > 0

    @property
    def var(self) -> np.ndarray:
        """Σ̂ = M2 / n, 0 where unobserved (m²)."""
        return self.m2 / np.maximum(self.count, 1)

    @classmethod
    def empty(cls, shape: tuple[int, ...]) -> CellStats:
        return cls(
            np.zeros(shape, np.int64),
            np.zeros(shape),
            np.zeros(shape),
            np.full(shape, np.inf),
            np.full(shape, -np.inf),
        )


@nb.njit(cache=True, nogil=True)
def welford_into(flat, z, count, mean, m2, zmin, zmax):  # pragma: no cover - compiled
    """Fuse points ``z: (N,)`` into the flat cells ``flat: (N,)`` (−1: skip), in place."""
    for k in range(z.shape[0]):
        c = flat[k]
        if c < 0:
            continue
        zk = z[k]
        n = count[c] + 1
        count[c] = n
        d = zk - mean[c]
        mean[c] += d / n
        m2[c] += d * (zk - mean[c])
        if zk < zmin[c]:
            zmin[c] = zk
        if zk > zmax[c]:
            zmax[c] = zk


def dense_cell_stats(points: np.ndarray, grid: LocalGrid) -> CellStats:
    """Statistics of the points ``(N, 3)`` (world) falling in ``grid``, no fusion (S-BEV)."""
    i, j, inside = grid.cell_of(points[:, :2])
    flat = np.where(inside, i * grid.n + j, -1)  # (N,) row-major cell index
    stats = CellStats.empty((grid.n * grid.n,))
    welford_into(flat, np.ascontiguousarray(points[:, 2], np.float64), *_arrays(stats))
    shape = (grid.n, grid.n)
    return CellStats(*(a.reshape(shape) for a in _arrays(stats)))


def _arrays(stats: CellStats) -> tuple[np.ndarray, ...]:
    return stats.count, stats.mean, stats.m2, stats.zmin, stats.zmax


@nb.njit(cache=True, nogil=True)
def _points_to_cells(
    pts, rot, trans, centre, inv_cell, min_r2, max_r2, shift, occ, ti0, tj0
):  # pragma: no cover - compiled
    """World cell indices and z of the points ``pts: (N, ≥3)`` mapped by ``rot · p + trans``
    and kept by the range gate about ``centre``, and the cells' bounding box; the tiles of
    kept points are marked in ``occ`` (tile ``(ti0, tj0)`` at ``[0, 0]``) unless it is empty
    (an unbounded gate: :func:`_tile_occupancy` marks them once the box is known)."""
    n = pts.shape[0]
    ci = np.empty(n, np.int64)
    cj = np.empty(n, np.int64)
    z = np.empty(n)
    keep = np.zeros(n, np.bool_)
    lo_i = lo_j = np.iinfo(np.int64).max
    hi_i = hi_j = np.iinfo(np.int64).min
    for k in range(n):
        px, py, pz = np.float64(pts[k, 0]), np.float64(pts[k, 1]), np.float64(pts[k, 2])
        x = rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz + trans[0]
        y = rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz + trans[1]
        zk = rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz + trans[2]
        dx, dy, dz = x - centre[0], y - centre[1], zk - centre[2]
        r2 = dx * dx + dy * dy + dz * dz
        if not (min_r2 <= r2 <= max_r2):  # also drops NaN
            continue
        a = np.int64(math.floor(x * inv_cell))
        b = np.int64(math.floor(y * inv_cell))
        ci[k] = a
        cj[k] = b
        z[k] = zk
        keep[k] = True
        lo_i = min(lo_i, a)
        hi_i = max(hi_i, a)
        lo_j = min(lo_j, b)
        hi_j = max(hi_j, b)
        if occ.size:
            occ[(a >> shift) - ti0, (b >> shift) - tj0] = True
    return ci, cj, z, keep, lo_i, hi_i, lo_j, hi_j


@nb.njit(cache=True, nogil=True)
def _tile_occupancy(ci, cj, keep, shift, ti0, tj0, nti, ntj):  # pragma: no cover - compiled
    occ = np.zeros((nti, ntj), np.bool_)
    for k in range(ci.shape[0]):
        if keep[k]:
            occ[(ci[k] >> shift) - ti0, (cj[k] >> shift) - tj0] = True  # floor division by tile
    return occ


@nb.njit(cache=True, nogil=True)
def _fuse_into_pool(ci, cj, z, keep, lut, shift, ti0, tj0, pool):  # pragma: no cover - compiled
    """Welford's update of the cells of ``pool: (P, tile, tile, 5)`` for every kept point."""
    mask = (1 << shift) - 1
    for k in range(ci.shape[0]):
        if not keep[k]:
            continue
        a, b = ci[k], cj[k]
        cell = pool[lut[(a >> shift) - ti0, (b >> shift) - tj0], a & mask, b & mask]  # (5,)
        zk = z[k]
        n = cell[0] + 1.0
        cell[0] = n
        d = zk - cell[1]
        cell[1] += d / n
        cell[2] += d * (zk - cell[1])
        cell[3] = min(cell[3], zk)
        cell[4] = max(cell[4], zk)


@nb.njit(cache=True, nogil=True)
def _gather(pool, lut, shift, ti0, tj0, i0, j0, count, mean, m2, zmin, zmax):  # pragma: no cover
    """Copy cells ``[i0, i0 + H) × [j0, j0 + W)`` of the pool into the dense ``(H, W)`` arrays
    (left at their empty values where no tile is held)."""
    h, w = count.shape
    mask = (1 << shift) - 1
    for a in range(h):
        gi = i0 + a
        ti = (gi >> shift) - ti0
        li = gi & mask
        for b in range(w):
            gj = j0 + b
            slot = lut[ti, (gj >> shift) - tj0]
            if slot >= 0:
                cell = pool[slot, li, gj & mask]
                count[a, b] = np.int64(cell[0])
                mean[a, b] = cell[1]
                m2[a, b] = cell[2]
                zmin[a, b] = cell[3]
                zmax[a, b] = cell[4]


_GATE_BOX_TILES = 256  # tiles a side up to which the range gate's box is marked while binning
_EMPTY_CELL = np.array([0.0, 0.0, 0.0, np.inf, -np.inf])  # count, mean, m2, zmin, zmax


class FusedGrid:
    """The global grid of fused cell statistics, chunked into tiles and bounded in memory."""

    def __init__(
        self,
        cell_size: float,  # m
        keep_radius: float,  # m, tiles farther than this from the vehicle are evicted
        min_range: float = 0.0,  # m, points nearer the sensor are dropped (the vehicle itself)
        max_range: float = math.inf,  # m, points farther from the sensor are dropped
        tile: int = 32,  # cells along a tile side, a power of two
    ) -> None:
        if tile < 1 or tile & (tile - 1):
            raise ValueError(f"tile must be a power of two, got {tile}")
        self._shift = tile.bit_length() - 1
        self.cell_size = cell_size
        self.keep_radius = keep_radius
        self.min_range = min_range
        self.max_range = max_range
        self.tile = tile
        self.slots: dict[tuple[int, int], int] = {}  # tile index (TI, TJ) -> pool slot
        self._free: list[int] = []
        self._pool = np.zeros((0, tile, tile, len(STAT_NAMES)))  # (P, tile, tile, 5) float64

    @property
    def n_tiles(self) -> int:
        return len(self.slots)

    @property
    def nbytes(self) -> int:
        """Bytes held by the tile pool."""
        return self._pool.nbytes

    def fuse(self, points: np.ndarray, sensor_pose: np.ndarray, sensor_frame: bool = False) -> int:
        """Fuse one scan ``points: (N, ≥3)`` (world frame, or with ``sensor_frame`` that of
        ``sensor_pose`` (4, 4)); returns the points kept by the range gate."""
        pose = np.asarray(sensor_pose, np.float64)
        centre = np.ascontiguousarray(pose[:3, 3])
        rot, trans = (pose[:3, :3], centre) if sensor_frame else (np.eye(3), np.zeros(3))
        pts = points if points.flags.c_contiguous else np.ascontiguousarray(points)
        sh, inv_cell = self._shift, 1.0 / self.cell_size
        max_r2 = float(self.max_range) ** 2 if math.isfinite(self.max_range) else np.inf
        ti0, tj0, occ = 0, 0, np.zeros((0, 0), np.bool_)
        side = 2.0 * self.max_range / (self.tile * self.cell_size) + 2  # tiles across the gate
        if side <= _GATE_BOX_TILES:  # the gate's box of tiles, marked in the same pass
            lo = np.floor((centre[:2] - self.max_range) * inv_cell).astype(np.int64) >> sh
            hi = np.floor((centre[:2] + self.max_range) * inv_cell).astype(np.int64) >> sh
            ti0, tj0 = int(lo[0]), int(lo[1])
            occ = np.zeros((hi[0] - lo[0] + 1, hi[1] - lo[1] + 1), np.bool_)
        ci, cj, z, keep, lo_i, hi_i, lo_j, hi_j = _points_to_cells(
            pts, np.ascontiguousarray(rot), trans, centre, inv_cell,
            float(self.min_range) ** 2, max_r2, sh, occ, ti0, tj0,
        )  # fmt: skip
        self.evict(centre[0], centre[1])
        if lo_i > hi_i:  # nothing kept
            return 0
        if not occ.size:  # tile bounding box of the kept points
            ti0, tj0 = lo_i >> sh, lo_j >> sh
            shape = ((hi_i >> sh) - ti0 + 1, (hi_j >> sh) - tj0 + 1)
            occ = _tile_occupancy(ci, cj, keep, sh, ti0, tj0, *shape)
        lut = self._lut(ti0, tj0, occ.shape, create=occ)
        _fuse_into_pool(ci, cj, z, keep, lut, sh, ti0, tj0, self._pool)
        return int(np.count_nonzero(keep))

    def evict(self, x: float, y: float) -> None:
        """Drop the tiles whose nearest point is farther than ``keep_radius`` from ``(x, y)``."""
        span = self.tile * self.cell_size
        far = []
        for ti, tj in self.slots:  # over tiles (a few hundred), not cells
            dx = max(ti * span - x, 0.0, x - (ti + 1) * span)
            dy = max(tj * span - y, 0.0, y - (tj + 1) * span)
            if dx * dx + dy * dy > self.keep_radius**2:
                far.append((ti, tj))
        for key in far:
            self._free.append(self.slots.pop(key))

    def window(self, i0: int, j0: int, h: int, w: int) -> CellStats:
        """Statistics of global cells ``[i0, i0 + h) × [j0, j0 + w)``, dense ``(h, w)``."""
        t = self.tile
        ti0, tj0 = i0 // t, j0 // t
        lut = self._lut(ti0, tj0, ((i0 + h - 1) // t - ti0 + 1, (j0 + w - 1) // t - tj0 + 1))
        out = CellStats.empty((h, w))
        _gather(self._pool, lut, self._shift, ti0, tj0, i0, j0, *_arrays(out))
        return out

    def _lut(
        self, ti0: int, tj0: int, shape: tuple[int, int], create: np.ndarray | None = None
    ) -> np.ndarray:
        """Slots of the tiles from ``(ti0, tj0)`` (−1: absent); allocates where ``create``."""
        lut = np.full(shape, -1, np.int64)
        for a in range(shape[0]):
            for b in range(shape[1]):
                key = (ti0 + a, tj0 + b)
                slot = self.slots.get(key, -1)
                if slot < 0 and create is not None and create[a, b]:
                    slot = self._allocate(key)
                lut[a, b] = slot
        return lut

    def _allocate(self, key: tuple[int, int]) -> int:
        if not self._free:
            self._grow()
        slot = self._free.pop()
        self.slots[key] = slot
        self._pool[slot] = _EMPTY_CELL
        return slot

    def _grow(self) -> None:
        old = self._pool.shape[0]
        new = max(64, 2 * old)
        pool = np.empty((new, *self._pool.shape[1:]))  # (P', tile, tile, 5)
        pool[:old] = self._pool
        self._pool = pool
        self._free.extend(range(new - 1, old - 1, -1))
