"""Automated labels from the wheels' tracks (paper III-B, eq. 1): the positive cells G_p of F_t.

The vehicle's four wheel contacts ``P^B`` (lf, rf, lr, rr, in the body frame {B}, on the ground
plane z = 0) are carried by every body pose T^WB_τ, τ ∈ [t_p, t_f] = [t − past, t + future],
into the frame of F_t. Eq. 1 gives them in the body frame at t::

    P^B_{τ,t} = (T^WB_t)⁻¹ · T^WB_τ · P^B

The grid of F_t is gravity- and world-axis-aligned, so the contacts are placed in the world,
``T^WB_τ · P^B``, and rasterised into it with z dropped (:func:`world_contacts`);
:func:`relative_contacts` is eq. 1 itself.

The four contacts of one pose, taken in the order lf, rf, rr, lr, form a quadrilateral; a cell
is positive when its centre lies inside (or on the edge of) any quadrilateral of the interval.
Datasets give LiDAR poses T^WL; the body pose is T^WB = T^WL · (T^BL)⁻¹, with T^BL the LiDAR's
mounting in {B} (``vehicle.lidar_xyz``, ``vehicle.lidar_rpy``).
"""

from __future__ import annotations

import numpy as np

from terracld.mapping.grid import LocalGrid
from terracld.mapping.terrain import ground_point

# Polygon order of the contacts (lf, rf, lr, rr) -> lf, rf, rr, lr: around the footprint.
QUAD_ORDER = (0, 1, 3, 2)
EDGE_TOL = 1e-9  # m², cross products this close to 0 count as on the edge (inside)


def body_poses(lidar_poses: np.ndarray, t_body_lidar: np.ndarray) -> np.ndarray:
    """Body poses T^WB ``(S, 4, 4)`` of LiDAR poses T^WL ``(S, 4, 4)``: T^WL · (T^BL)⁻¹."""
    return lidar_poses @ np.linalg.inv(t_body_lidar)


def grid_for_pose(
    lidar_pose: np.ndarray, t_body_lidar: np.ndarray, cell_size: float, n: int
) -> LocalGrid:
    """The LocalGrid of F_t: ``n`` cells a side, centred on the body origin at t (world)."""
    x, y, _ = ground_point(lidar_pose, t_body_lidar)
    return LocalGrid.centred(float(x), float(y), cell_size, n)


def _homogeneous(contacts: np.ndarray) -> np.ndarray:
    """Contacts ``(4, 2)`` in {B} (on the ground, z = 0) as homogeneous points ``(4, 4)``."""
    pts = np.zeros((len(contacts), 4))
    pts[:, :2] = contacts
    pts[:, 3] = 1.0
    return pts


def world_contacts(poses_wb: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """World xyz ``(T, 4, 3)`` of the contacts ``(4, 2)`` carried by ``poses_wb: (T, 4, 4)``."""
    pts = _homogeneous(np.asarray(contacts, np.float64))
    return np.einsum("tab,kb->tka", poses_wb, pts)[..., :3]


def relative_contacts(
    pose_wb_t: np.ndarray, poses_wb: np.ndarray, contacts: np.ndarray
) -> np.ndarray:
    """Eq. 1: P^B_{τ,t} = (T^WB_t)⁻¹ T^WB_τ P^B, xyz ``(T, 4, 3)`` in the body frame at t."""
    rel = np.linalg.inv(pose_wb_t) @ poses_wb  # (T, 4, 4)
    return world_contacts(rel, contacts)


def interval(t: int, past: int, future: int, n_poses: int) -> np.ndarray:
    """The pose indices τ ∈ [t − past, t + future] that exist, ``(T,)`` int64."""
    return np.arange(max(t - past, 0), min(t + future, n_poses - 1) + 1)


def rasterise_quads(quads_xy: np.ndarray, grid: LocalGrid) -> np.ndarray:
    """Cells of ``grid`` whose centre lies in any quadrilateral of ``quads_xy: (T, 4, 2)``.

    Each quad (vertices in polygon order, either orientation, convex) is tested over its own
    bounding box of cells: all quads are batched as ``(T, bh, bw)`` blocks of candidate cells,
    ``bh × bw`` the largest box, with one half-plane test per edge. Returns ``(n, n)`` bool."""
    out = np.zeros((grid.n, grid.n), bool)
    if len(quads_xy) == 0:
        return out
    s = grid.cell_size
    # Cell index range of each box: the centres c_i = x0 + (i + 0.5) s inside [min, max].
    lo = np.ceil((quads_xy.min(axis=1) - (grid.x0, grid.y0)) / s - 0.5).astype(np.int64)  # (T, 2)
    hi = np.floor((quads_xy.max(axis=1) - (grid.x0, grid.y0)) / s - 0.5).astype(np.int64)
    keep = np.all((hi >= 0) & (lo < grid.n) & (hi >= lo), axis=1)
    quads_xy, lo, hi = quads_xy[keep], lo[keep], hi[keep]
    if len(quads_xy) == 0:
        return out
    bh, bw = (hi - lo).max(axis=0) + 1
    ii = lo[:, 0, None, None] + np.arange(bh)[None, :, None]  # (T, bh, 1)
    jj = lo[:, 1, None, None] + np.arange(bw)[None, None, :]  # (T, 1, bw)
    cx = grid.x0 + (ii + 0.5) * s  # (T, bh, 1)
    cy = grid.y0 + (jj + 0.5) * s  # (T, 1, bw)
    a = quads_xy
    b = np.roll(quads_xy, -1, axis=1)  # next vertex of each edge
    ex, ey = (b - a)[..., 0], (b - a)[..., 1]  # (T, 4)
    # cross(edge, centre - a) per edge, as (T, 4, bh, bw)
    cross = ex[:, :, None, None] * (cy[:, None] - a[:, :, 1, None, None]) - ey[:, :, None, None] * (
        cx[:, None] - a[:, :, 0, None, None]
    )
    inside = np.all(cross >= -EDGE_TOL, axis=1) | np.all(cross <= EDGE_TOL, axis=1)  # (T, bh, bw)
    inside &= (ii >= 0) & (ii < grid.n) & (ii <= hi[:, 0, None, None])
    inside &= (jj >= 0) & (jj < grid.n) & (jj <= hi[:, 1, None, None])
    t_idx, bi, bj = np.nonzero(inside)
    out[lo[t_idx, 0] + bi, lo[t_idx, 1] + bj] = True
    return out


def positive_mask(
    poses_wb: np.ndarray,
    t: int,
    grid: LocalGrid,
    contacts: np.ndarray,
    past: int,
    future: int,
) -> np.ndarray:
    """G_p of F_t: ``(n, n)`` bool, the union of the footprints of poses t − past … t + future.

    ``poses_wb: (S, 4, 4)`` are the body poses of the drive (index = frame), ``contacts: (4, 2)``
    the wheel contacts in {B} (lf, rf, lr, rr), ``grid`` the LocalGrid of F_t."""
    taus = interval(t, past, future, len(poses_wb))
    xyz = world_contacts(poses_wb[taus], contacts)
    quads = xyz[:, QUAD_ORDER, :2]  # (T, 4, 2), polygon order, gravity-aligned grid: drop z
    return rasterise_quads(quads, grid)
