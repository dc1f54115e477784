"""Cells beyond the drive (learning/levels.py): non-traversable whatever their class."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from terracld.config import TerraConfig
from terracld.data.ontology import Level
from terracld.learning.inputs import FrameInputs
from terracld.learning.levels import (
    DriveLimit,
    brush_cells,
    cell_levels,
    drive_limit,
    drive_limit_problem,
)
from terracld.learning.runner import drive_limit_of, fit_drive_limit, frame_levels
from terracld.mapping.features import CHANNELS

N = 12


def ground(seed: int = 0) -> np.ndarray:
    """A flat, slightly rough F_t ``(C, N, N)`` with every cell observed and predicted."""
    rng = np.random.default_rng(seed)
    f = np.zeros((len(CHANNELS), N, N), np.float32)
    layer = {name: i for i, name in enumerate(CHANNELS)}
    f[layer["mu"]] = rng.normal(0.0, 0.005, (N, N))
    f[layer["mu_obs"]] = f[layer["mu"]]
    f[layer["var"]] = 1e-4
    f[layer["var_obs"]] = rng.uniform(0.5e-4, 1.5e-4, (N, N))
    f[layer["dz"]] = rng.uniform(0.01, 0.04, (N, N))
    f[layer["normal_angle"]] = rng.uniform(0.0, 0.05, (N, N))
    f[layer["observed"]] = 1.0
    return f


def driven() -> np.ndarray:
    track = np.zeros((N, N), bool)
    track[:, 2:5] = True
    return track


def test_a_cell_far_beyond_the_drive_is_non_traversable_whatever_its_class() -> None:
    limit = drive_limit([ground(0), ground(1)], [driven(), driven()], CHANNELS, 0.99)
    assert limit is not None and limit.quantile == 0.99 and limit.threshold > 0
    f = ground(2)
    mu = CHANNELS.index("mu")
    f[mu, 8, 8] += 0.5  # a rock: a 0.5 m step to its neighbours
    classes = np.zeros((N, N), np.uint8)  # the partition calls every cell ground
    classes[0, 0] = 255  # a cell with no class stays unknown
    table = cell_levels(classes, [Level.TRAVERSABLE], f, CHANNELS)  # no limit: the table
    assert set(np.unique(table)) == {Level.TRAVERSABLE, Level.UNKNOWN}
    out = cell_levels(classes, [Level.TRAVERSABLE], f, CHANNELS, limit, 4.0)
    blocked = out == Level.NON_TRAVERSABLE
    assert blocked[7:10, 7:10].all()  # the rock and the cells stepping down from it
    assert blocked.sum() == 9  # plain ground, however it differs from the track, is not
    assert out[0, 0] == Level.UNKNOWN
    f[mu, 0, 0] += 0.5  # beyond the drive but unknown: stays unknown
    assert cell_levels(classes, [Level.TRAVERSABLE], f, CHANNELS, limit, 4.0)[0, 0] == 255
    # the factor: a 0.3 m step is past 4x the driven quantile of the cost, not past 1000x
    g = ground(3)
    g[mu, 5, 5] += 0.3
    assert (cell_levels(classes, [0], g, CHANNELS, limit, 4.0) == 2).any()
    assert not (cell_levels(classes, [0], g, CHANNELS, limit, 1000.0) == 2).any()


def test_the_limit_round_trips_and_is_off_without_one() -> None:
    limit = drive_limit([ground(0)], [driven()], CHANNELS, 0.95)
    assert DriveLimit.from_dict(limit.as_dict()) == limit
    assert drive_limit([ground(0)], [np.zeros((N, N), bool)], CHANNELS, 0.95) is None
    cfg = TerraConfig()
    assert cfg.levels.beyond_drive_factor == 2.0 and cfg.levels.beyond_drive_quantile == 0.99
    meta = {"channels": list(CHANNELS), "drive_limit": limit.as_dict()}
    assert drive_limit_of(meta, cfg) == (limit, 2.0)
    # a model written before the limit (no drive_limit), or the option off: the table alone
    assert drive_limit_of({"channels": list(CHANNELS)}, cfg) == (None, None)
    off = cfg.model_copy(deep=True)
    off.levels.beyond_drive_factor = None
    assert drive_limit_of(meta, off) == (None, None)
    f = ground(2)
    f[CHANNELS.index("mu"), 6, 6] += 1.0
    classes = np.zeros((N, N), np.uint8)
    assert (frame_levels(classes, [0], f, meta, cfg) == 2).sum() == 9
    assert (frame_levels(classes, [0], f, meta, off) == 0).all()


def test_brush_of_a_risky_class_stays_risky_beyond_the_drive() -> None:
    limit = drive_limit([ground(0), ground(1)], [driven(), driven()], CHANNELS, 0.99)
    layer = {name: i for i, name in enumerate(CHANNELS)}
    f = ground(2)
    f[layer["mu"], 3:6, 8:11] += 0.8  # a bush: 0.8 m of foliage, returns spread through it
    f[layer["dz"], 3:6, 8:11] = 0.8
    f[layer["var_obs"], 3:6, 8:11] = 0.22**2  # √Σ̂ / δz = 0.275: compliant
    f[layer["mu"], 8, 3] += 0.8  # a rock as tall: returns bunched at its top
    f[layer["dz"], 8, 3] = 0.8
    f[layer["var_obs"], 8, 3] = 0.03**2  # 0.04: rigid
    brush = brush_cells(f, CHANNELS, 0.15, 2.0)
    assert brush[3:6, 8:11].all() and not brush[8, 3]
    classes = np.zeros((N, N), np.uint8)
    classes[2:7, 7:12] = 1  # the bush's class, which the table calls risky
    classes[8, 3] = 1  # the rock shares it
    table = [Level.TRAVERSABLE, Level.RISKY]
    out = cell_levels(classes, table, f, CHANNELS, limit, 2.0, (0.15, 2.0))
    assert (out[3:6, 8:11] == Level.RISKY).all()  # brush of a risky class: as the table says
    assert out[8, 3] == Level.NON_TRAVERSABLE  # rigid: beyond the drive, blocked
    # without the brush line, or in a class called traversable, the bush is blocked too
    assert (cell_levels(classes, table, f, CHANNELS, limit, 2.0)[3:6, 8:11] == 2).all()
    out = cell_levels(classes, [0, 0], f, CHANNELS, limit, 2.0, (0.15, 2.0))
    assert (out[3:6, 8:11] == Level.NON_TRAVERSABLE).all()
    # the configuration's brush line reaches it through frame_levels
    meta = {"channels": list(CHANNELS), "drive_limit": limit.as_dict()}
    cfg = TerraConfig()
    assert (frame_levels(classes, table, f, meta, cfg)[3:6, 8:11] == Level.RISKY).all()
    cfg.levels.max_compliant_height = None
    assert (frame_levels(classes, table, f, meta, cfg)[3:6, 8:11] == 2).all()


@pytest.mark.parametrize("value", [0.0, -1.0])
def test_a_factor_must_be_positive(value: float) -> None:
    with pytest.raises(ValidationError):
        TerraConfig.model_validate({"levels": {"beyond_drive_factor": value}})


def test_a_drive_far_smoother_than_its_terrain_leaves_the_limit_off() -> None:
    # the wheels drove a perfectly flat pad (issue 12's third check world: 23 m on concrete,
    # scales of a few mm); the rest of the map is ordinary rough ground, a class of its own
    frames = [ground(s) for s in range(3)]
    layer = {name: i for i, name in enumerate(CHANNELS)}
    pad = driven()
    for f in frames:
        f[layer["mu"]][pad] = 0.0
        f[layer["mu_obs"]][pad] = 0.0
        f[layer["var_obs"]][pad] = 1e-8
        f[layer["dz"]][pad] = 1e-3
        f[layer["normal_angle"]][pad] = 1e-3
    classes = [np.where(pad, 0, 1).astype(np.uint8)] * 3
    ground_table = [Level.TRAVERSABLE, Level.TRAVERSABLE]  # the table: both are ground
    limit = drive_limit(frames, [pad] * 3, CHANNELS, 0.99)
    assert limit is not None
    problem = drive_limit_problem(limit, frames, classes, ground_table, CHANNELS, 2.0, 0.5)
    assert problem is not None and "leaves it off" in problem
    share = float(problem.split("set ")[1].split("%")[0]) / 100
    assert share > 0.9  # of the rough class's cells; the pad's class 0 does not count
    # a key frame mostly pad (as near a vehicle parked on it): the rough ground is still
    # most of the ground beyond class 0, however little of the frame it covers
    wide = driven()
    wide[:, :9] = True
    big = [np.where(wide[None], frames[0], ground(9))]
    assert drive_limit_problem(
        limit, big, [np.where(wide, 0, 1).astype(np.uint8)], ground_table, CHANNELS, 2.0, 0.5
    )
    loose = drive_limit_problem(limit, frames, classes, ground_table, CHANNELS, 2.0, 1.0)
    assert loose is None
    # where the table itself calls the rough class risky, the limit contradicts no ground
    risky_table = [Level.TRAVERSABLE, Level.RISKY]
    assert drive_limit_problem(limit, frames, classes, risky_table, CHANNELS, 2.0, 0.5) is None
    # the runner: the model gets no limit, and says why; off by config: the limit is kept
    inputs = FrameInputs([0, 1, 2], frames, [pad] * 3, CHANNELS, [None] * 3)
    cfg = TerraConfig()
    assert cfg.levels.beyond_drive_max_share == 0.5
    kept, why = fit_drive_limit(inputs, cfg, frames, classes, ground_table)
    assert kept is None and why == problem
    never = cfg.model_copy(
        update={"levels": cfg.levels.model_copy(update={"beyond_drive_max_share": None})}
    )
    kept, why = fit_drive_limit(inputs, never, frames, classes, ground_table)
    assert kept == limit and why is None
    # a drive over the same rough ground as the rest: the limit stays
    rough = [ground(s) for s in range(3)]
    plain, why = fit_drive_limit(
        FrameInputs([0, 1, 2], rough, [pad] * 3, CHANNELS, []), cfg, rough, classes, ground_table
    )
    assert plain is not None and why is None
