"""Recursive fusion into the chunked global grid: exactness against batch statistics, memory."""

from __future__ import annotations

import numpy as np
import pytest

from mapping_synth import ring_scan
from terracld.mapping.fusion import CellStats, FusedGrid, dense_cell_stats
from terracld.mapping.grid import LocalGrid
from terracld.mapping.terrain import to_world


def batch_stats(points: np.ndarray, cell: float, i0: int, j0: int, n: int) -> CellStats:
    """Two-pass statistics of all points at once on global cells [i0, i0 + n) × [j0, j0 + n)."""
    i = np.floor(points[:, 0] / cell).astype(np.int64) - i0
    j = np.floor(points[:, 1] / cell).astype(np.int64) - j0
    inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    flat, z = i[inside] * n + j[inside], points[inside, 2]
    count = np.bincount(flat, minlength=n * n)
    mean = np.bincount(flat, z, minlength=n * n) / np.maximum(count, 1)
    m2 = np.bincount(flat, (z - mean[flat]) ** 2, minlength=n * n)
    zmin = np.full(n * n, np.inf)
    zmax = np.full(n * n, -np.inf)
    np.minimum.at(zmin, flat, z)
    np.maximum.at(zmax, flat, z)
    return CellStats(*(a.reshape(n, n) for a in (count, mean, m2, zmin, zmax)))


def random_scans(n_scans: int, seed: int = 0) -> list[np.ndarray]:
    """Scans over negative and positive coordinates, crossing tile borders, at a high altitude
    with a wide spread of z within cells (a hard case for a naive sum of squares)."""
    rng = np.random.default_rng(seed)
    scans = []
    for _ in range(n_scans):
        xy = rng.uniform(-9.0, 7.0, (5000, 2))
        z = 2500.0 + 0.5 * np.sin(xy[:, 0]) + rng.normal(0, 0.3, len(xy))
        scans.append(np.column_stack([xy, z]))
    return scans


def test_recursive_fusion_equals_batch_statistics():
    cell = 0.2
    scans = random_scans(6)
    grid = FusedGrid(cell, keep_radius=1e3, tile=8)
    for scan in scans:
        grid.fuse(scan, np.eye(4))
    i0, j0, n = -50, -50, 90
    got = grid.window(i0, j0, n, n)
    want = batch_stats(np.concatenate(scans), cell, i0, j0, n)
    assert np.array_equal(got.count, want.count)
    assert want.count.sum() == sum(len(s) for s in scans)  # every point landed in the window
    obs = want.count > 0
    np.testing.assert_allclose(got.mean[obs], want.mean[obs], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.var[obs], (want.m2 / np.maximum(want.count, 1))[obs], atol=1e-9)
    np.testing.assert_array_equal(got.zmin, want.zmin)
    np.testing.assert_array_equal(got.zmax, want.zmax)


def test_bounded_gate_marks_the_same_tiles_as_the_unbounded_one():
    """A finite range gate marks the tiles while binning (its box of tiles is known before);
    an unbounded one finds the box first: the same cells either way."""
    pose = np.eye(4)
    pose[:3, 3] = (1.0, -2.0, 2500.0)  # every point within 15 m of the sensor
    bounded, unbounded = FusedGrid(0.2, 1e3, max_range=50.0, tile=8), FusedGrid(0.2, 1e3, tile=8)
    for scan in random_scans(3):
        assert bounded.fuse(scan, pose) == unbounded.fuse(scan, pose) == len(scan)
    assert bounded.slots.keys() == unbounded.slots.keys()  # no tile allocated without a point
    a, b = bounded.window(-50, -50, 90, 90), unbounded.window(-50, -50, 90, 90)
    for name in ("count", "mean", "m2", "zmin", "zmax"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_fusion_order_of_scans_does_not_matter():
    scans = random_scans(4, seed=3)
    a, b = FusedGrid(0.2, 1e3), FusedGrid(0.2, 1e3)
    for s in scans:
        a.fuse(s, np.eye(4))
    for s in reversed(scans):
        b.fuse(s, np.eye(4))
    wa, wb = a.window(-50, -50, 90, 90), b.window(-50, -50, 90, 90)
    np.testing.assert_array_equal(wa.count, wb.count)
    np.testing.assert_allclose(wa.mean, wb.mean, atol=1e-9)
    np.testing.assert_allclose(wa.var, wb.var, atol=1e-9)


def test_sensor_frame_path_equals_world_frame_path():
    scan = ring_scan(np.array([0.0, 0.0, 1.4]), rings=16, azimuths=512) - [0.0, 0.0, 1.4]
    pose = np.eye(4)
    c, s = np.cos(0.7), np.sin(0.7)
    pose[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    pose[:3, 3] = (-13.3, 7.1, 230.0)
    a, b = FusedGrid(0.2, 100.0, 1.0, 40.0), FusedGrid(0.2, 100.0, 1.0, 40.0)
    a.fuse(scan.astype(np.float32), pose, sensor_frame=True)
    b.fuse(to_world(scan.astype(np.float32), pose), pose)
    wa, wb = a.window(-300, -170, 400, 400), b.window(-300, -170, 400, 400)
    np.testing.assert_array_equal(wa.count, wb.count)
    np.testing.assert_allclose(wa.mean, wb.mean, atol=1e-9)
    np.testing.assert_allclose(wa.var, wb.var, atol=1e-9)
    assert wa.count.sum() > 0.9 * len(scan)


def test_range_gate_drops_near_and_far_points():
    pts = np.array([[0.5, 0, 0], [5.0, 0, 0], [50.0, 0, 0], [np.nan, 0, 0]])
    grid = FusedGrid(0.2, 1e3, min_range=1.0, max_range=40.0)
    assert grid.fuse(pts, np.eye(4)) == 1
    w = grid.window(0, -1, 300, 2)
    assert w.count.sum() == 1 and w.count[25, 1] == 1


def test_dense_cell_stats_equals_batch():
    pts = random_scans(1, seed=5)[0]
    g = LocalGrid.centred(0.0, 0.0, 0.2, 60)
    got = dense_cell_stats(pts, g)
    i0, j0 = g.origin_index
    want = batch_stats(pts, 0.2, i0, j0, 60)
    np.testing.assert_array_equal(got.count, want.count)
    np.testing.assert_allclose(got.mean, want.mean, atol=1e-9)
    np.testing.assert_allclose(got.m2, want.m2, atol=1e-9)


def test_tile_must_be_power_of_two():
    with pytest.raises(ValueError, match="power of two"):
        FusedGrid(0.2, 60.0, tile=30)


def test_memory_stays_flat_over_a_long_route():
    """2 km of driving, a scan every 4 m: the tiles held stay bounded by keep_radius."""
    keep = 60.0
    grid = FusedGrid(0.2, keep_radius=keep, max_range=40.0)
    scan = ring_scan(np.array([0.0, 0.0, 1.4]), rings=16, azimuths=512)  # (8192, 3)
    held, nbytes = [], []
    for k in range(500):
        pose = np.eye(4)
        pose[:3, 3] = (4.0 * k, 20.0 * np.sin(k / 20), 1.4)  # a wavy 2 km route
        grid.fuse(scan - pose[:3, 3] * [0, 0, 1], pose, sensor_frame=True)
        held.append(grid.n_tiles)
        nbytes.append(grid.nbytes)
    span = grid.tile * grid.cell_size
    bound = (2 * keep / span + 2) ** 2  # tiles of the square around the keep disc
    assert max(held) <= bound
    assert max(held[100:]) <= max(held[:100]) + 4  # flat, not growing with the route
    assert nbytes[-1] == max(nbytes[:100])  # the pool stopped growing early
