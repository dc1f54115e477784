"""Routes keep off obstacles, water, rubble and slopes past the platform's limit; poses are
continuous rigid transforms; the hills world has the relief, slopes and cover it promises."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from terracld.data.poses import check_rigid
from terracld.sim.config import quick_config
from terracld.sim.objects import BOX
from terracld.sim.poses import add_pose_noise, body_poses, relative_to_first
from terracld.sim.simulate import make_world, plan_sequences
from terracld.sim.terrain import Grid, class_id, slope


@pytest.fixture(scope="module", params=["meadow", "gobi", "hills"])
def planned(request: pytest.FixtureRequest):
    config = quick_config(seed=4, style=request.param, frames=150)
    world = make_world(config)
    return config, world, plan_sequences(config, world)


def _footprint_points(
    xy: np.ndarray, yaw: np.ndarray, length: float, width: float, step: float = 0.1
) -> np.ndarray:
    """Points ``(F, K, 2)`` covering each frame's vehicle footprint rectangle."""
    u, v = np.meshgrid(
        np.arange(-length / 2, length / 2 + 1e-9, step),
        np.arange(-width / 2, width / 2 + 1e-9, step),
    )
    u, v = u.ravel(), v.ravel()  # (K,)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([xy[:, :1] + c * u - s * v, xy[:, 1:] + s * u + c * v], axis=-1)


def test_route_never_crosses_a_non_traversable_object(planned) -> None:
    config, world, sequences = planned
    o = world.objects
    obstacles = np.flatnonzero(o.obstacle)
    assert len(obstacles) > 0
    for seq in sequences:
        pts = _footprint_points(
            seq.route.xy, seq.route.yaw, config.vehicle.length, config.vehicle.width
        ).reshape(-1, 2)  # (F * K, 2)
        for k in obstacles:
            d = pts - o.centre[k, :2]
            if o.shape[k] == BOX:
                c, s = np.cos(o.yaw[k]), np.sin(o.yaw[k])
                inside = (np.abs(c * d[:, 0] + s * d[:, 1]) <= o.half[k, 0]) & (
                    np.abs(-s * d[:, 0] + c * d[:, 1]) <= o.half[k, 1]
                )
            else:
                inside = (d[:, 0] / o.half[k, 0]) ** 2 + (d[:, 1] / o.half[k, 1]) ** 2 <= 1
            assert not inside.any(), f"sequence {seq.name} drives through object {k}"
        i, j = world.grid.index(pts[:, 0], pts[:, 1])
        assert not (world.ground.classes[i, j] == class_id("water")).any()
        assert not (world.ground.classes[i, j] == class_id("rubble")).any()


@pytest.mark.parametrize("planned", ["meadow"], indirect=True)
def test_meadow_has_no_rubble_ground(planned) -> None:
    """The meadow's style lays no rubble patches, so none of its ground is rubble."""
    config, world, _ = planned
    assert config.world.style == "meadow"
    assert (world.ground.classes == class_id("rubble")).sum() == 0


@pytest.mark.parametrize("style", ["gobi", "hills"])
def test_rubble_ground_is_rough(style: str) -> None:
    """Rubble ground (gobi beds, hills scree) is a bed of stones, not a colour on flat ground."""
    world = make_world(quick_config(seed=4, style=style))
    rubble = world.ground.classes == class_id("rubble")
    assert rubble.mean() > 0.005
    from scipy import ndimage

    h = world.ground.height
    detail = np.abs(h - ndimage.gaussian_filter(h, 1.0 / world.grid.cell))  # under a metre
    ground = np.isin(world.ground.classes, [class_id("dirt"), class_id("grass")])
    assert np.median(detail[rubble]) > 2 * np.median(detail[ground])


def test_routes_keep_to_slopes_the_platform_climbs(planned) -> None:
    config, world, sequences = planned
    steep = slope(world.ground) > config.vehicle.max_slope
    for seq in sequences:
        pts = _footprint_points(
            seq.route.xy, seq.route.yaw, config.vehicle.length, config.vehicle.width
        ).reshape(-1, 2)  # (F * K, 2)
        i, j = world.grid.index(pts[:, 0], pts[:, 1])
        assert not steep[i, j].any(), f"sequence {seq.name} drives a slope past the limit"
        tilt = np.arccos(np.clip(seq.body_world[:, 2, 2], -1, 1))  # body z from vertical
        assert tilt.max() <= config.vehicle.max_slope


def test_hills_relief_slopes_and_cover() -> None:
    """Relief std ~1.5 m over 20–40 m, slopes past the limit (bare scree there), grass of
    varying height on the slopes, bushes, rocks and trees."""
    from scipy import ndimage

    from terracld.sim.config import load_sim_config
    from terracld.sim.styles import HILLS

    config = load_sim_config(seed=1, world={"style": "hills"})
    world = make_world(config)
    g = world.ground
    assert 1.2 < g.height.std() < 2.0
    # Most relief lies at 20–40 m: a Gaussian of std 2 m (which halves a 12 m wave) keeps it.
    assert np.std(ndimage.gaussian_filter(g.height, 2.0 / g.grid.cell)) > 0.8 * g.height.std()
    angle = slope(g)
    limit = config.vehicle.max_slope
    assert (angle > limit).mean() > 0.01  # beyond the platform's limit
    near_limit = (angle > 0.6 * limit) & (angle < limit)
    assert near_limit.mean() > 0.05  # up to it
    smooth = ndimage.gaussian_filter(g.height, 1.0 / g.grid.cell)
    gy, gx = np.gradient(smooth, g.grid.cell)
    steep = np.arctan(np.hypot(gx, gy))  # (n, n) rad, the hillside's slope
    # Past scree_slope the ground is bare scree (its stones, laid on after, move the slope a bit).
    assert (g.classes[steep > HILLS.scree_slope] == class_id("rubble")).mean() > 0.75
    assert (steep[g.classes == class_id("grass")] > HILLS.scree_slope + 0.05).mean() < 0.005
    on_slopes = g.grass[near_limit]
    assert (on_slopes > 0).mean() > 0.6 and np.std(on_slopes[on_slopes > 0]) > 0.1
    labels = set(np.unique(world.objects.label).tolist())
    assert {class_id("bush"), class_id("tree"), class_id("rubble")} <= labels
    cover = world.class_raster()
    assert (cover == class_id("bush")).mean() > 0.01


def test_three_routes_train_validate_test(planned) -> None:
    _, _, sequences = planned
    assert [s.name for s in sequences] == ["00000", "00001", "00002"]
    from terracld.sim.simulate import sequence_role

    assert [sequence_role(k, 3) for k in range(3)] == ["training", "validation", "test"]
    assert [sequence_role(k, 2) for k in range(2)] == ["training", "test"]


def test_poses_are_continuous_rigid_transforms(planned) -> None:
    config, _, sequences = planned
    dt = 1.0 / config.lidar.rate
    for seq in sequences:
        poses = relative_to_first(seq.lidar_world)
        np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
        for pose in poses:
            assert check_rigid(pose, tol=1e-9) is None
        step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
        assert step.max() <= config.route.speed * dt * 1.1  # cruising speed, LiDAR rate
        heading = np.diff(np.unwrap(np.arctan2(np.diff(poses[:, 1, 3]), np.diff(poses[:, 0, 3]))))
        assert np.abs(heading).max() < np.pi / 2  # never reverses
        rel = np.einsum("fji,fjk->fik", poses[:-1, :3, :3], poses[1:, :3, :3])  # R_k^T R_k+1
        angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        limit = np.degrees(config.route.max_yaw_rate * dt) * 1.5 + 1.0  # + roll and pitch
        assert angle.max() < limit  # degrees between consecutive scans


def test_train_validation_and_test_routes_cover_different_ground(planned) -> None:
    _, _, sequences = planned
    for first, second in itertools.pairwise(sequences):
        a, b = first.route.xy, second.route.xy
        gap = np.min(np.linalg.norm(a[::5, None] - b[None, ::5], axis=-1))
        assert gap > 2.0
        assert a[:, 0].max() < b[:, 0].min()  # each keeps to its own strip of the world


def test_roll_and_pitch_follow_the_wheel_contacts_on_a_known_slope() -> None:
    grid = Grid.centred(40.0, 0.2)
    x, y = grid.coords()
    height = 0.1 * x + 0.05 * y  # a plane rising along x and y
    contacts = np.array([[0.55, 0.6], [0.55, -0.6], [-0.55, 0.6], [-0.55, -0.6]])
    poses = body_poses(
        grid, height, np.array([[1.0, 2.0], [0.0, 0.0]]), np.array([0.0, 0.5]), contacts
    )
    normal = np.array([-0.1, -0.05, 1.0]) / np.linalg.norm([-0.1, -0.05, 1.0])
    for pose in poses:
        assert check_rigid(pose, tol=1e-9) is None
        np.testing.assert_allclose(pose[:3, 2], normal, atol=1e-9)  # body z = plane normal
        assert abs(pose[2, 3] - (0.1 * pose[0, 3] + 0.05 * pose[1, 3])) < 1e-9
    # Heading 0: the x axis climbs the 0.1 slope along x (nose up).
    np.testing.assert_allclose(poses[0][:3, 0], np.array([1.0, 0.0, 0.1]) / np.hypot(1, 0.1))


def test_pose_noise_drifts_but_stays_rigid(planned) -> None:
    _, _, sequences = planned
    true = sequences[0].lidar_world
    noisy = add_pose_noise(np.random.default_rng(0), true, 0.02, 0.002, 0.01, 0.001)
    err = np.linalg.norm(noisy[:, :3, 3] - true[:, :3, 3], axis=1)
    assert 0 < err.mean() < 1.0
    for pose in noisy:
        assert check_rigid(pose, tol=1e-9) is None
