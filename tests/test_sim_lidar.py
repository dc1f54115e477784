"""Known answers of the LiDAR simulator on hand-made scenes."""

from __future__ import annotations

import numpy as np
import pytest

from terracld.config import VehicleConfig
from terracld.sim.config import LidarConfig, quick_config
from terracld.sim.lidar import SensorModel, beam_directions, build_scene, scan
from terracld.sim.objects import BOX, CYLINDER, ELLIPSOID, SOLID, Primitives
from terracld.sim.simulate import lidar_extrinsic, make_sensor, make_world
from terracld.sim.terrain import Grid, Ground, class_id
from terracld.sim.world import blocked, clearance

HEIGHT = 1.4  # m, sensor above flat ground


def flat_ground(size: float = 100.0, cell: float = 0.25, cls: str = "concrete") -> Ground:
    grid = Grid.centred(size, cell)
    shape = (grid.n, grid.n)
    return Ground(
        grid=grid,
        height=np.zeros(shape),
        classes=np.full(shape, class_id(cls), np.uint16),
        grass=np.zeros(shape),
        pad_centre=None,
    )


def ideal_sensor(**changes: object) -> SensorModel:
    """No noise, no dropout, every echo detected, no body box."""
    values = dict(
        min_range=0.0,
        max_range=200.0,
        range_noise=0.0,
        dropout=np.zeros(65536),
        intensity=np.full(65536, 0.003),
        intensity_spread=0.0,
        reflectivity=np.ones(65536),
        detection_threshold=0.0,
        detection_spread=0.0,
        body_min=np.full(3, 1e9),
        body_max=np.full(3, 1e9),
    )
    values.update(changes)
    return SensorModel(**values)


def sensor_pose(z: float = HEIGHT) -> np.ndarray:
    pose = np.eye(4)
    pose[2, 3] = z
    return pose


def primitives(rows: list[tuple[int, tuple, tuple, float, str, float]]) -> Primitives:
    """Rows of (shape, centre, half, yaw, class, extinction)."""
    return Primitives(
        shape=np.array([r[0] for r in rows], np.int64),
        centre=np.array([r[1] for r in rows], float),
        half=np.array([r[2] for r in rows], float),
        yaw=np.array([r[3] for r in rows], float),
        label=np.array([class_id(r[4]) for r in rows], np.uint16),
        extinction=np.array([r[5] for r in rows], float),
        obstacle=np.ones(len(rows), bool),
    )


def test_beam_layout_is_column_major_starting_forward() -> None:
    elev = np.array([10.0, 0.0, -10.0])
    dirs = beam_directions(elev, 4, np.zeros(0))  # (4 * 3, 3)
    assert dirs.shape == (12, 3)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
    np.testing.assert_allclose(np.degrees(np.arcsin(dirs[:3, 2])), elev, atol=1e-9)
    np.testing.assert_allclose(dirs[1], [1, 0, 0], atol=1e-12)  # column 0, level beam: +x
    np.testing.assert_allclose(dirs[4], [0, -1, 0], atol=1e-12)  # column 1: clockwise, -y


def test_ring_spacing_on_flat_ground_matches_beam_geometry() -> None:
    lidar = LidarConfig(columns=512)
    elev = np.array(lidar.elevation_table())
    dirs = beam_directions(elev, lidar.columns, np.array(lidar.azimuth_offsets))
    scene = build_scene(flat_ground(), Primitives.empty(), grass_extinction=5.0)
    points, labels = scan(scene, ideal_sensor(), dirs, sensor_pose(), np.eye(4), seed=1)
    beam = np.arange(len(points)) % lidar.beams
    rho = np.hypot(points[:, 0], points[:, 1])
    for b in range(lidar.beams):
        rows = beam == b
        if elev[b] >= 0:
            assert not points[rows, :3].any(), "rays above the horizon hit nothing"
            assert (labels[rows] == class_id("void")).all()
            continue
        expected = HEIGHT / np.tan(np.radians(-elev[b]))
        inside = expected < 49.0  # the flat world is 100 m wide
        if inside:
            np.testing.assert_allclose(rho[rows], expected, rtol=1e-4)
            np.testing.assert_allclose(points[rows, 2], -HEIGHT, atol=1e-4)
            assert (labels[rows] == class_id("concrete")).all()
    # Neighbouring rings: spacing h/tan(e_b+1) - h/tan(e_b), checked at the 8 lowest beams.
    low = np.arange(lidar.beams - 8, lidar.beams)
    ring = np.array([np.median(rho[beam == b]) for b in low])
    np.testing.assert_allclose(
        np.diff(ring), np.diff(HEIGHT / np.tan(np.radians(-elev[low]))), atol=1e-3
    )


def test_grass_returns_lie_within_the_grass_and_some_reach_the_ground() -> None:
    ground = flat_ground(cls="grass")
    ground.grass[:] = 0.5
    dirs = beam_directions(np.linspace(-16, -8, 16), 256, np.zeros(0))
    scene = build_scene(ground, Primitives.empty(), grass_extinction=3.0)
    points, labels = scan(scene, ideal_sensor(), dirs, sensor_pose(), np.eye(4), seed=3)
    z = points[:, 2] + HEIGHT  # height above the ground
    assert (labels == class_id("grass")).all()
    assert z.min() >= -1e-3 and z.max() <= 0.5 + 1e-3
    assert 0.0 < np.mean(z < 0.01) < 0.5  # partial penetration down to the ground


def test_vegetation_passes_with_probability_exp_minus_sigma_chord() -> None:
    sigma, thickness = 0.7, 1.0
    wall = primitives([(BOX, (10.0, 0.0, 5.0), (thickness / 2, 40.0, 20.0), 0.0, "bush", sigma)])
    ground = flat_ground()
    dirs = beam_directions(np.linspace(-2, 8, 20), 2048, np.zeros(0))
    front = dirs[:, 0] > 0.5  # rays through the wall, all of it in front of them
    dirs = dirs[front]
    scene = build_scene(ground, wall, grass_extinction=5.0)
    points, labels = scan(scene, ideal_sensor(), dirs, sensor_pose(), np.eye(4), seed=5)
    chord = thickness / dirs[:, 0]
    passed = labels != class_id("bush")
    expected = np.exp(-sigma * chord).mean()
    assert abs(passed.mean() - expected) < 4 * np.sqrt(expected * (1 - expected) / len(dirs))
    hit_x = points[~passed, 0]
    assert hit_x.min() >= 9.5 - 1e-6 and hit_x.max() <= 10.5 + 1e-6


def test_water_drops_out_at_its_rate() -> None:
    dirs = beam_directions(np.linspace(-16, -5, 24), 512, np.zeros(0))
    scene = build_scene(flat_ground(cls="water"), Primitives.empty(), grass_extinction=5.0)
    dropout = np.zeros(65536)
    dropout[class_id("water")] = 0.9
    points, _ = scan(scene, ideal_sensor(dropout=dropout), dirs, sensor_pose(), np.eye(4), 7)
    kept = np.any(points[:, :3] != 0, axis=1).mean()
    assert abs(kept - 0.1) < 0.02


def _solid_intervals(o: np.ndarray, d: np.ndarray, prims: Primitives) -> np.ndarray:
    """Reference (numpy): entry and exit ``(R, P, 2)`` of rays ``o + t d`` through solids."""
    p = o[None, None, :] - prims.centre[None]  # (1, P, 3)
    d = d[:, None, :]  # (R, 1, 3)
    h = prims.half[None]
    out = np.full((d.shape[0], len(prims), 2), [np.inf, -np.inf])
    with np.errstate(divide="ignore", invalid="ignore"):
        # ellipsoid
        q, e = p / h, d / h
        a, b, c = (e * e).sum(-1), (q * e).sum(-1), (q * q).sum(-1) - 1
        disc = b * b - a * c
        s = np.sqrt(np.maximum(disc, 0))
        ell = np.where(disc[..., None] >= 0, np.stack([(-b - s) / a, (-b + s) / a], -1), out)
        # cylinder (xy quadratic, z slab)
        a2 = (d[..., :2] ** 2).sum(-1)
        b2 = (p[..., :2] * d[..., :2]).sum(-1)
        c2 = (p[..., :2] ** 2).sum(-1) - h[..., 0] ** 2
        disc2 = b2 * b2 - a2 * c2
        s2 = np.sqrt(np.maximum(disc2, 0))
        tz = np.sort(
            np.stack(
                [(-h[..., 2] - p[..., 2]) / d[..., 2], (h[..., 2] - p[..., 2]) / d[..., 2]], -1
            ),
            -1,
        )
        cyl = np.stack(
            [np.maximum((-b2 - s2) / a2, tz[..., 0]), np.minimum((-b2 + s2) / a2, tz[..., 1])], -1
        )
        cyl = np.where(disc2[..., None] >= 0, cyl, out)
        # box (slabs in the yawed frame)
        cy, sy = np.cos(prims.yaw)[None], np.sin(prims.yaw)[None]
        lp = np.stack(
            [
                cy * p[..., 0] + sy * p[..., 1],
                -sy * p[..., 0] + cy * p[..., 1],
                np.broadcast_to(p[..., 2], cy.shape),
            ],
            -1,
        )
        ld = np.stack(
            [
                cy * d[..., 0] + sy * d[..., 1],
                -sy * d[..., 0] + cy * d[..., 1],
                np.broadcast_to(d[..., 2], (d.shape[0], len(prims))),
            ],
            -1,
        )
        ta, tb = (-h - lp) / ld, (h - lp) / ld
        box = np.stack([np.minimum(ta, tb).max(-1), np.maximum(ta, tb).min(-1)], -1)
    shape = prims.shape[None, :, None]
    return np.where(shape == ELLIPSOID, ell, np.where(shape == CYLINDER, cyl, box))


@pytest.mark.parametrize("style", ["meadow", "gobi", "hills"])
def test_no_return_lies_in_the_shadow_of_a_solid_object(style: str) -> None:
    config = quick_config(seed=11, style=style)
    config.world.density = 6.0  # crowd the world with objects
    world = make_world(config)
    scene = build_scene(world.ground, world.objects, config.lidar.extinction["grass"])
    clear = clearance(world, blocked(world, max_slope=1.0))
    i, j = np.unravel_index(np.argmax(clear), clear.shape)  # the most open spot
    x, y = world.grid.coords()
    elev = np.array(config.lidar.elevation_table())
    dirs = beam_directions(elev, config.lidar.columns, np.array(config.lidar.azimuth_offsets))
    sensor = make_sensor(config.lidar, config.vehicle)
    pose = sensor_pose(world.ground.height[i, j] + HEIGHT)
    pose[:2, 3] = x[i, j], y[i, j]
    points, _ = scan(scene, sensor, dirs, pose, lidar_extrinsic(config.vehicle), seed=2)
    valid = np.any(points[:, :3] != 0, axis=1)
    world_pts = points[valid, :3] @ pose[:3, :3].T + pose[:3, 3]  # (N, 3)
    ray = world_pts - pose[:3, 3]
    dist = np.linalg.norm(ray, axis=1)
    solid = np.flatnonzero(world.objects.extinction == SOLID)
    prims = Primitives(*(getattr(world.objects, f)[solid] for f in Primitives.__dataclass_fields__))
    assert len(prims) > 10
    iv = _solid_intervals(pose[:3, 3], ray / dist[:, None], prims)  # (N, P, 2)
    # Range noise may move a return a few cm; a shadowed one would lie far behind an entry.
    blocking = (
        (iv[..., 0] <= iv[..., 1])
        & (iv[..., 1] > 0)
        & (np.maximum(iv[..., 0], 0) < dist[:, None] - 0.1)
    )
    assert not blocking.any(), f"{blocking.any(axis=1).sum()} returns behind a solid object"


def test_returns_inside_the_vehicle_body_are_removed() -> None:
    vehicle = VehicleConfig()
    lidar = LidarConfig(columns=512)
    # A solid block on the vehicle's bonnet, inside its body box, in front of the LiDAR.
    block = primitives([(BOX, (0.6, 0.0, 0.6), (0.1, 0.5, 0.3), 0.0, "object", SOLID)])
    scene = build_scene(flat_ground(), block, grass_extinction=5.0)
    extrinsic = lidar_extrinsic(vehicle)
    sensor = make_sensor(lidar, vehicle)
    dirs = beam_directions(np.array(lidar.elevation_table()), 512, np.zeros(0))
    points, labels = scan(scene, sensor, dirs, extrinsic, extrinsic, seed=1)  # body at origin
    assert not (labels == class_id("object")).any()
    valid = np.any(points[:, :3] != 0, axis=1)
    body = points[valid, :3] @ extrinsic[:3, :3].T + extrinsic[:3, 3]
    assert not (
        np.all(np.abs(body[:, :2]) < [vehicle.length / 2, vehicle.width / 2], axis=1)
        & (body[:, 2] < lidar.body_height)
    ).any()
    assert (points[~valid] == 0).all() and (labels[~valid] == class_id("void")).all()
