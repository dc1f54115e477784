"""Label generation (eq. 1, quadrilateral rasterisation): known answers and a slow reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import straight_poses
from terracld.config import VehicleConfig
from terracld.labels.footprint import (
    QUAD_ORDER,
    body_poses,
    grid_for_pose,
    interval,
    positive_mask,
    rasterise_quads,
    relative_contacts,
    world_contacts,
)
from terracld.mapping.grid import LocalGrid

CELL = 0.2


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return Rotation.from_euler("xyz", (roll, pitch, yaw)).as_matrix()


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(*rpy)
    t[:3, 3] = (x, y, z)
    return t


def square(half: float) -> np.ndarray:
    """Contacts (lf, rf, lr, rr) of a square footprint of side 2·half."""
    return np.array([[half, half], [half, -half], [-half, half], [-half, -half]])


def reference_mask(quads: np.ndarray, grid: LocalGrid) -> np.ndarray:
    """Cell-by-cell point-in-convex-polygon test, the slow reference."""
    cx, cy = grid.centres()
    out = np.zeros((grid.n, grid.n), bool)
    for quad in quads:
        for i in range(grid.n):
            for j in range(grid.n):
                signs = []
                for k in range(4):
                    (ax, ay), (bx, by) = quad[k], quad[(k + 1) % 4]
                    signs.append((bx - ax) * (cy[i, j] - ay) - (by - ay) * (cx[i, j] - ax))
                if all(s >= -1e-9 for s in signs) or all(s <= 1e-9 for s in signs):
                    out[i, j] = True
    return out


def test_square_footprint_at_origin_fills_36_cells():
    grid = LocalGrid.centred(0.0, 0.0, CELL, 20)
    mask = positive_mask(pose()[None], 0, grid, square(0.6), past=0, future=0)
    # centres at ±0.1, ±0.3, ±0.5 lie inside |x|, |y| < 0.6: 6 × 6 cells
    assert mask.sum() == 36
    ii, jj = np.nonzero(mask)
    assert (ii.min(), ii.max(), jj.min(), jj.max()) == (7, 12, 7, 12)


def test_square_footprint_at_a_known_pose_lands_where_it_should():
    grid = LocalGrid.centred(0.0, 0.0, CELL, 40)
    mask = positive_mask(pose(2.0, -1.0, 0.3)[None], 0, grid, square(0.6), 0, 0)
    assert mask.sum() == 36
    cx, cy = grid.centres()
    assert np.allclose([cx[mask].mean(), cy[mask].mean()], [2.0, -1.0])


def test_rotated_square_equals_the_slow_reference():
    grid = LocalGrid.centred(0.0, 0.0, CELL, 24)
    p = pose(0.33, -0.21, 0.0, rpy=(0.0, 0.0, math.radians(45)))
    mask = positive_mask(p[None], 0, grid, square(0.6), 0, 0)
    quads = world_contacts(p[None], square(0.6))[:, QUAD_ORDER, :2]
    assert np.array_equal(mask, reference_mask(quads, grid))
    # a 1.44 m² square covers about 36 cells of 0.04 m²
    assert abs(int(mask.sum()) - 36) <= 4


def test_many_random_quads_equal_the_slow_reference():
    rng = np.random.default_rng(3)
    grid = LocalGrid.centred(0.0, 0.0, CELL, 16)
    yaw = rng.uniform(-np.pi, np.pi, 12)
    poses = np.stack([pose(*rng.uniform(-1.8, 1.8, 2), 0.0, (0.0, 0.0, a)) for a in yaw])
    contacts = np.array([[0.5, 0.4], [0.6, -0.3], [-0.4, 0.5], [-0.5, -0.4]])  # not a rectangle
    quads = world_contacts(poses, contacts)[:, QUAD_ORDER, :2]
    assert np.array_equal(rasterise_quads(quads, grid), reference_mask(quads, grid))


def test_quads_outside_the_grid_are_dropped():
    grid = LocalGrid.centred(0.0, 0.0, CELL, 10)
    mask = positive_mask(pose(50.0, 0.0)[None], 0, grid, square(0.6), 0, 0)
    assert not mask.any()


def test_a_straight_drive_gives_a_band_of_the_vehicle_track():
    vehicle = VehicleConfig()  # wheelbase 1.1 m, track 1.2 m
    poses = straight_poses(41, step=0.1)  # body poses along world x, 0 … 4 m
    grid = LocalGrid.centred(2.0, 0.0, CELL, 40)
    mask = positive_mask(poses, 20, grid, np.asarray(vehicle.contact_points()), 20, 20)
    rows = np.nonzero(mask.any(axis=1))[0]
    cols = np.nonzero(mask.any(axis=0))[0]
    assert len(cols) == round(vehicle.track / CELL)  # 6 cells across: the band's width
    assert mask[rows].sum(axis=1).tolist() == [6] * len(rows)  # full width all along
    cx, _ = grid.centres()
    # along x from the rear axle of the first pose to the front axle of the last
    assert cx[rows[0], 0] == pytest.approx(-0.5) and cx[rows[-1], 0] == pytest.approx(4.5)


def test_a_drive_along_y_turns_the_band():
    poses = straight_poses(21, step=0.1)
    poses[:, :3, :3] = rpy_matrix(0.0, 0.0, math.pi / 2)
    poses[:, :3, 3] = poses[:, [1, 0, 2], 3]  # drive along +y
    grid = LocalGrid.centred(0.0, 1.0, CELL, 30)
    mask = positive_mask(poses, 10, grid, square(0.6), 10, 10)
    assert len(np.nonzero(mask.any(axis=1))[0]) == 6  # 6 cells across x


def test_interval_is_clipped_to_the_sequence():
    assert interval(2, 5, 3, 10).tolist() == [0, 1, 2, 3, 4, 5]
    assert interval(8, 1, 5, 10).tolist() == [7, 8, 9]
    assert interval(4, 0, 0, 10).tolist() == [4]


def test_past_and_future_select_the_poses_used():
    poses = straight_poses(21, step=0.5)
    grid = LocalGrid.centred(5.0, 0.0, CELL, 100)
    only_t = positive_mask(poses, 10, grid, square(0.6), 0, 0)
    past = positive_mask(poses, 10, grid, square(0.6), 4, 0)
    both = positive_mask(poses, 10, grid, square(0.6), 4, 4)
    assert only_t.sum() < past.sum() < both.sum()
    assert (only_t <= past).all() and (past <= both).all()
    cx, _ = grid.centres()
    assert cx[past].max() < cx[both].max()  # the future poses lie ahead


def test_eq1_round_trips_with_the_world_placement():
    rng = np.random.default_rng(0)
    rpys = np.column_stack([rng.uniform(-0.3, 0.3, (7, 2)), rng.uniform(-3, 3, 7)])  # (7, 3)
    poses = np.stack([pose(*rng.normal(0, 5, 3), rpy=tuple(rpy)) for rpy in rpys])
    contacts = np.asarray(VehicleConfig().contact_points())
    t = 3
    rel = relative_contacts(poses[t], poses, contacts)  # (T, 4, 3) in {B_t}
    back = np.einsum("ab,tkb->tka", poses[t][:3, :3], rel) + poses[t][:3, 3]  # T^WB_t · P
    assert np.allclose(back, world_contacts(poses, contacts))
    # at τ = t eq. 1 is the identity: the contacts themselves, on the ground (z = 0)
    assert np.allclose(rel[t, :, :2], contacts) and np.allclose(rel[t, :, 2], 0.0)


def test_body_pose_and_grid_from_a_lidar_pose():
    t_bl = VehicleConfig(lidar_xyz=(0.2, 0.0, 1.4)).body_to_lidar()
    lidar = pose(10.2, -3.0, 101.4)[None]  # LiDAR 1.4 m above and 0.2 m ahead of the body
    wb = body_poses(lidar, t_bl)
    assert np.allclose(wb[0, :3, 3], [10.0, -3.0, 100.0])
    grid = grid_for_pose(lidar[0], t_bl, CELL, 200)
    assert grid == LocalGrid.centred(10.0, -3.0, CELL, 200)
    i, j, inside = grid.cell_of(np.array([[10.0, -3.0]]))
    assert inside[0] and (i[0], j[0]) == (100, 100)
