"""The K -> level rule on hand-made statistics."""

from __future__ import annotations

import numpy as np

from terracld.config import TerraConfig
from terracld.data.ontology import Level
from terracld.learning.levels import (
    class_statistics,
    driven_quantile,
    explicit_levels,
    level_map,
    levels_from_config,
    levels_from_statistics,
)

# The configuration without ``levels.push_through``: the other lines, read alone.
PLAIN = TerraConfig.model_validate({"levels": {"push_through": False}})

CH = ("mu_obs", "var_obs", "dz", "normal_angle", "observed")


def frame(dz: float, std: float, slope: float) -> np.ndarray:
    f = np.zeros((5, 4, 4), np.float32)
    f[1], f[2], f[3], f[4] = std**2, dz, slope, 1.0
    return f


def one_class_per_frame(*feats: np.ndarray):
    """The statistics of frames each holding one class: class c is ``feats[c]``."""
    return class_statistics(
        list(feats), [np.full((4, 4), c) for c in range(len(feats))], CH, len(feats)
    )


def a_track(channel: int, driven: list[float], beside: float) -> tuple[np.ndarray, np.ndarray]:
    """A frame whose first row the wheels drove (``driven`` in ``channel``) beside a row of
    ``beside`` that was not driven, and the driven cells."""
    f = frame(0.05, 0.01, 0.0)
    f[channel, 0, :] = driven
    f[channel, 1, :] = beside
    driven_cells = np.zeros((4, 4), bool)
    driven_cells[0] = True
    return f, driven_cells


def test_rule_on_four_classes() -> None:
    # class 0 grass, 1 low bush (compliant, low), 2 tall bush, 3 tree trunk (rigid, tall)
    feats = [
        frame(0.05, 0.01, 0.05),
        frame(0.4, 0.12, 0.1),
        frame(0.9, 0.25, 0.1),
        frame(0.5, 0.02, 0.1),
    ]
    classes = [np.full((4, 4), c) for c in range(4)]
    stats = class_statistics(feats, classes, CH, k=4)
    assert stats.cells.tolist() == [16, 16, 16, 16]
    assert np.isclose(stats.height[2], 0.9)
    levels = levels_from_statistics(
        stats, max_step=0.25, max_push_height=0.6, max_slope=0.35, rigid_penetration=0.15
    )
    assert levels == [Level.TRAVERSABLE, Level.RISKY, Level.NON_TRAVERSABLE, Level.NON_TRAVERSABLE]
    # a rigid surface (returns bunched: ρ 0.04) steeper than max_slope
    steep = class_statistics([frame(0.05, 0.002, 0.5)], [np.ones((4, 4), int)], CH, k=2)
    assert levels_from_statistics(steep, 0.25, 0.6, 0.35, 0.15)[1] == Level.NON_TRAVERSABLE


def test_empty_class_and_missing_channels_never_block() -> None:
    f = np.ones((2, 3, 3), np.float32)
    stats = class_statistics([f], [np.zeros((3, 3), int)], ("mu_obs", "observed"), k=3)
    assert stats.cells.tolist() == [9, 0, 0]
    assert levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15) == [
        Level.TRAVERSABLE,
        Level.RISKY,
        Level.RISKY,
    ]


def test_explicit_mapping_and_level_map() -> None:
    levels = explicit_levels(["traversable", "non_traversable", "risky"], 3)
    classes = np.array([[0, 1], [2, 255]], np.uint8)
    assert level_map(classes, levels).tolist() == [[0, 2], [1, 255]]


def test_a_class_no_taller_than_the_driven_one_is_traversable() -> None:
    # class 0 the driven track, 1 flat grass the prototypes split off it, 2 low bush
    feats = [frame(0.10, 0.02, 0.05), frame(0.03, 0.01, 0.03), frame(0.4, 0.12, 0.1)]
    classes = [np.full((4, 4), c) for c in range(3)]
    stats = class_statistics(feats, classes, CH, k=3)
    assert levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15) == [
        Level.TRAVERSABLE,
        Level.TRAVERSABLE,
        Level.RISKY,
    ]
    assert levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, driven_like=False)[1] == (
        Level.RISKY
    )
    steep = class_statistics([feats[0], frame(0.03, 0.001, 0.5)], classes[:2], CH, k=2)
    assert levels_from_statistics(steep, 0.25, 0.6, 0.35, 0.15)[1] == Level.NON_TRAVERSABLE


def test_flat_ground_is_traversable_however_flat_the_track() -> None:
    # class 0 the track (2.4 cm), 1 plain gravel a few mm taller, 2 a low bush
    feats = [frame(0.024, 0.005, 0.05), frame(0.027, 0.006, 0.05), frame(0.3, 0.09, 0.1)]
    classes = [np.full((4, 4), c) for c in range(3)]
    stats = class_statistics(feats, classes, CH, k=3)
    strict = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15)
    assert strict == [Level.TRAVERSABLE, Level.RISKY, Level.RISKY]
    flat = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, flat_height=0.05)
    assert flat == [Level.TRAVERSABLE, Level.TRAVERSABLE, Level.RISKY]
    off = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, False, flat_height=0.05)
    assert off[1] == Level.RISKY  # flat_height acts only with driven_like


def test_flat_height_defaults_to_the_platforms_step() -> None:
    # class 0 the track (2 cm), 1 grass of 20 cm (under max_step 0.25 m), 2 a 40 cm bush
    feats = [frame(0.02, 0.005, 0.05), frame(0.2, 0.06, 0.1), frame(0.4, 0.12, 0.1)]
    stats = class_statistics(feats, [np.full((4, 4), c) for c in range(3)], CH, k=3)
    cfg = PLAIN
    assert cfg.levels.flat_height is None
    assert levels_from_config(stats, cfg.vehicle, cfg.levels) == [
        Level.TRAVERSABLE,
        Level.TRAVERSABLE,
        Level.RISKY,
    ]
    low = cfg.model_copy(update={"levels": cfg.levels.model_copy(update={"flat_height": 0.05})})
    assert levels_from_config(stats, low.vehicle, low.levels)[1] == Level.RISKY
    small = cfg.vehicle.model_copy(update={"max_step": 0.1})  # a smaller platform
    assert levels_from_config(stats, small, cfg.levels)[1] == Level.RISKY


def test_compliant_brush_taller_than_the_push_height_is_risky() -> None:
    # class 0 grass; 1 a bush of 1.1 m (returns through its height, steep foliage θ_n);
    # 2 a tree of 4.5 m (compliant too, taller than any brush); 3 a rigid block of 1.1 m
    feats = [
        frame(0.05, 0.01, 0.05),
        frame(1.1, 0.33, 0.7),
        frame(4.5, 1.2, 0.8),
        frame(1.1, 0.05, 0.7),
    ]
    stats = class_statistics(feats, [np.full((4, 4), c) for c in range(4)], CH, k=4)
    brush = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, max_compliant_height=2.0)
    assert brush == [
        Level.TRAVERSABLE,
        Level.RISKY,  # its steep θ_n is the foliage's: no slope test
        Level.NON_TRAVERSABLE,
        Level.NON_TRAVERSABLE,  # rigid: a step, however tall
    ]
    assert levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, max_compliant_height=1.0)[1] == (
        Level.NON_TRAVERSABLE
    )
    off = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15)  # None: the rule without brush
    assert off[1] == Level.NON_TRAVERSABLE
    cfg = TerraConfig()
    assert cfg.levels.max_compliant_height == 2.0
    assert levels_from_config(stats, cfg.vehicle, cfg.levels) == brush
    low = cfg.levels.model_copy(update={"max_compliant_height": None})
    assert levels_from_config(stats, cfg.vehicle, low) == off


def test_a_class_no_steeper_than_the_driven_cells_is_not_too_steep() -> None:
    # class 0 the track; 1 a rigid surface on a hillside (ρ 0.05; θ_n 0.42 rad, above
    # max_slope 0.35): the slope test reads rigid classes only
    stats = one_class_per_frame(frame(0.05, 0.01, 0.1), frame(0.1, 0.005, 0.42))
    assert levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15)[1] == Level.NON_TRAVERSABLE
    # the vehicle drove cells as steep: by its own driving the class is ground
    driven = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, driven_slope=0.45)
    assert driven[1] == Level.RISKY  # not blocked; taller than the track, flat_height 0 here
    flat = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, driven_slope=0.1)  # flat world
    assert flat[1] == Level.NON_TRAVERSABLE
    # θ_driven: the quantile of θ_n over the observed driven cells only
    f, driven_cells = a_track(3, [0.1, 0.2, 0.3, 0.4], beside=1.5)  # a wall beside the track
    assert np.isclose(driven_quantile([f], [driven_cells], CH, "normal_angle", 1.0), 0.4)
    assert np.isclose(driven_quantile([f], [driven_cells], CH, "normal_angle", 0.0), 0.1)
    f[-1, 0, 3] = 0.0  # an unobserved driven cell does not count
    assert np.isclose(driven_quantile([f], [driven_cells], CH, "normal_angle", 1.0), 0.3)
    assert np.isnan(driven_quantile([f], [np.zeros((4, 4), bool)], CH, "normal_angle", 0.95))
    assert np.isnan(
        driven_quantile([f[[0, 1, 2, 4]]], [driven_cells], CH[:3] + CH[4:], "normal_angle", 0.95)
    )
    cfg = TerraConfig()
    assert cfg.levels.driven_slope_quantile == 0.95
    assert levels_from_config(stats, cfg.vehicle, cfg.levels, 0.45)[1] == Level.TRAVERSABLE
    off = cfg.levels.model_copy(update={"driven_slope_quantile": None})
    assert levels_from_config(stats, cfg.vehicle, off, 0.45)[1] == Level.NON_TRAVERSABLE


def test_a_class_no_taller_than_the_driven_cells_is_ground() -> None:
    # class 0 the track's grass (δz 0.26 m); 1 taller grass beside it (0.48 m, compliant, under
    # max_push_height): risky by the rule alone, ground once the wheels drove grass as tall
    stats = one_class_per_frame(
        frame(0.26, 0.05, 0.1), frame(0.48, 0.1, 0.1), frame(0.58, 0.15, 0.1)
    )
    alone = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, flat_height=0.25)
    assert alone[1:] == [Level.RISKY, Level.RISKY]
    driven = levels_from_statistics(
        stats, 0.25, 0.6, 0.35, 0.15, flat_height=0.25, driven_height=0.5
    )
    assert driven[1:] == [Level.TRAVERSABLE, Level.RISKY]  # 0.58 m: taller than what was driven
    off = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.15, False, 0.25, driven_height=0.5)
    assert off[1:] == [Level.RISKY, Level.RISKY]  # driven_like off: no ground but class 0
    # never past the platform: a rigid step or a tall class stays blocked whatever was driven
    rigid = one_class_per_frame(frame(0.26, 0.05, 0.1), frame(0.4, 0.01, 0.1))
    assert levels_from_statistics(rigid, 0.25, 0.6, 0.35, 0.15, driven_height=0.5)[1] == (
        Level.NON_TRAVERSABLE
    )
    # h_driven: the quantile of δz over the observed driven cells only
    f, driven_cells = a_track(2, [0.1, 0.2, 0.3, 0.4], beside=3.0)  # a tree beside the track
    assert np.isclose(driven_quantile([f], [driven_cells], CH, "dz", 1.0), 0.4)
    cfg = PLAIN
    assert cfg.levels.driven_height_quantile == 0.95
    assert levels_from_config(stats, cfg.vehicle, cfg.levels, driven_h=0.5)[1] == Level.TRAVERSABLE
    none = cfg.levels.model_copy(update={"driven_height_quantile": None})
    assert levels_from_config(stats, cfg.vehicle, none, driven_h=0.5)[1] == Level.RISKY


def test_the_slope_test_skips_compliant_classes() -> None:
    # class 0 the track; 1 low bushes whose foliage reads θ_n 0.5 rad (compliant, 0.41 m);
    # 2 grass of 0.1 m as steep (compliant: θ_n is the grass tops', not the ground's);
    # 3 a rigid 0.2 m slab as steep (returns bunched at its surface: the slope is the slab's)
    stats = one_class_per_frame(
        frame(0.05, 0.01, 0.1), frame(0.41, 0.11, 0.5), frame(0.1, 0.03, 0.5), frame(0.2, 0.01, 0.5)
    )
    levels = levels_from_statistics(stats, 0.25, 0.6, 0.35, 0.12, flat_height=0.25)
    assert levels[1:] == [Level.RISKY, Level.TRAVERSABLE, Level.NON_TRAVERSABLE]
    # a platform that climbs 0.30 rad on a grassy hillside (issue 12's second check world): two
    # classes of short grass (δz 0.12–0.15 m, ρ 0.27–0.30) read θ_n 0.36–0.41 rad, above
    # θ_max = max(0.30, θ_driven 0.317); they are ground, not too steep
    check = one_class_per_frame(
        frame(0.36, 0.07, 0.16), frame(0.145, 0.039, 0.41), frame(0.118, 0.035, 0.36)
    )
    platform = dict(flat_height=0.30, driven_slope=0.317, driven_height=0.53)
    levels = levels_from_statistics(check, 0.30, 0.8, 0.30, 0.12, **platform)
    assert levels[1:] == [Level.TRAVERSABLE, Level.TRAVERSABLE]
    # taller than max_push_height it is blocked by height, brush line off
    tall = one_class_per_frame(frame(0.05, 0.01, 0.1), frame(0.9, 0.25, 0.5))
    assert levels_from_statistics(tall, 0.25, 0.6, 0.35, 0.12)[1] == Level.NON_TRAVERSABLE


def test_compliant_vegetation_under_the_push_height_is_driven_through() -> None:
    # check world 3's small UGV (max_step 0.15 m, max_push_height 0.4 m): class 0 the track
    # (δz 0.013 m); 1 its common grass (0.165 m, ρ 0.23), just over the ground line 0.15 m;
    # 2 a rigid slab as tall (ρ 0.03): a step; 3 a bush of 0.59 m (brush, risky)
    stats = one_class_per_frame(
        frame(0.013, 0.003, 0.03),
        frame(0.165, 0.038, 0.26),
        frame(0.165, 0.005, 0.05),
        frame(0.59, 0.15, 0.33),
    )
    ugv = (0.15, 0.4, 0.40, 0.12)
    line = dict(flat_height=0.15, max_compliant_height=2.0)
    before = levels_from_statistics(stats, *ugv, **line)
    assert before[1:] == [Level.RISKY, Level.NON_TRAVERSABLE, Level.RISKY]
    after = levels_from_statistics(stats, *ugv, **line, push_through=True)
    assert after[1:] == [Level.TRAVERSABLE, Level.NON_TRAVERSABLE, Level.RISKY]
    # the configuration's default is on; off gives the rule of the earlier passes
    small = TerraConfig().vehicle.model_copy(update={"max_step": 0.15, "max_push_height": 0.4})
    assert TerraConfig().levels.push_through is True
    assert levels_from_config(stats, small, TerraConfig().levels)[1:] == after[1:]
    assert levels_from_config(stats, small, PLAIN.levels)[1:] == before[1:]
