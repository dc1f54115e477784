"""Risky cells where no class is risky (``levels.risky_cells``, learning/levels.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from terracld.config import TerraConfig
from terracld.data.ontology import Level
from terracld.learning.levels import cell_levels, ground_line
from terracld.learning.runner import frame_levels, risky_cells_line
from terracld.mapping.features import CHANNELS

N = 10
LAYER = {name: i for i, name in enumerate(CHANNELS)}


def scene() -> np.ndarray:
    """Short grass ``(C, N, N)``, every cell observed, with a bush, a rock, a tall tuft and a
    tree standing in it."""
    f = np.zeros((len(CHANNELS), N, N), np.float32)
    f[LAYER["dz"]] = 0.05
    f[LAYER["var_obs"]] = (0.28 * 0.05) ** 2  # compliant grass: √Σ̂ / δz = 0.28
    f[LAYER["observed"]] = 1.0
    for (i, j), dz, rho in (
        ((2, 2), 0.9, 0.28),  # a bush: 0.9 m of foliage, returns spread through it
        ((2, 7), 0.9, 0.04),  # a rock as tall: returns bunched at its top, rigid
        ((7, 2), 0.2, 0.28),  # a tuft of grass no taller than the ground line
        ((7, 7), 5.0, 0.28),  # a tree: taller than max_compliant_height
    ):
        f[LAYER["dz"], i, j] = dz
        f[LAYER["var_obs"], i, j] = (rho * dz) ** 2
    return f


def test_brush_taller_than_the_ground_line_is_risky_in_a_traversable_class() -> None:
    f, classes = scene(), np.zeros((N, N), np.uint8)
    classes[0, 0] = 255  # no class: stays unknown
    f[LAYER["dz"], 0, 0] = 0.9
    table = [Level.TRAVERSABLE]
    out = cell_levels(classes, table, f, CHANNELS, brush=(0.12, 2.0), risky_above=0.3)
    assert out[2, 2] == Level.RISKY  # the bush
    assert out[2, 7] == Level.TRAVERSABLE  # rigid: the per-cell limit's, not this rule's
    assert out[7, 2] == Level.TRAVERSABLE  # no taller than the line: ground
    assert out[7, 7] == Level.TRAVERSABLE  # past the brush line's top: not brush
    assert out[0, 0] == Level.UNKNOWN
    assert (out == Level.RISKY).sum() == 1
    # without the line, or without the brush line, the table alone
    assert (cell_levels(classes, table, f, CHANNELS, brush=(0.12, 2.0)) != Level.RISKY).all()
    assert (cell_levels(classes, table, f, CHANNELS, risky_above=0.3) != Level.RISKY).all()
    # a class the table blocks keeps its level: only traversable cells become risky
    out = cell_levels(classes, [Level.NON_TRAVERSABLE], f, CHANNELS, None, None, (0.12, 2.0), 0.3)
    assert out[2, 2] == Level.NON_TRAVERSABLE


def test_the_line_is_the_rules_ground_line_and_off_where_a_class_is_risky() -> None:
    cfg = TerraConfig()
    assert cfg.levels.risky_cells == "without_risky_class"
    stats = {"height": [0.1, 0.4], "driven_height": 0.42}
    meta = {"channels": list(CHANNELS), "class_statistics": stats}
    # max(h_0, flat_height = vehicle.max_step, h_driven), as the class rule's
    assert ground_line(0.1, 0.25, 0.42) == pytest.approx(0.42)
    assert ground_line(0.1, 0.25, float("nan")) == pytest.approx(0.25)
    assert risky_cells_line([0, 0], meta, cfg) == pytest.approx(0.42)
    assert risky_cells_line([0, 1], meta, cfg) is None  # a class is risky: the table decides
    cfg.levels.driven_height_quantile = None  # h_driven not used: the flat height
    assert risky_cells_line([0, 0], meta, cfg) == pytest.approx(cfg.vehicle.max_step)
    cfg.levels.risky_cells = "always"
    assert risky_cells_line([0, 1], meta, cfg) == pytest.approx(cfg.vehicle.max_step)
    cfg.levels.risky_cells = "never"
    assert risky_cells_line([0, 0], meta, cfg) is None


def test_frame_levels_applies_the_configured_rule() -> None:
    f, classes = scene(), np.zeros((N, N), np.uint8)
    meta = {
        "channels": list(CHANNELS),
        "class_statistics": {"height": [0.05], "driven_height": 0.3},
    }
    cfg = TerraConfig()
    out = frame_levels(classes, [Level.TRAVERSABLE], f, meta, cfg)
    assert out[2, 2] == Level.RISKY and (out == Level.RISKY).sum() == 1
    classes[2, 2] = 1  # the bush has a class of its own, which the table calls risky
    out = frame_levels(classes, [Level.TRAVERSABLE, Level.RISKY], f, meta, cfg)
    assert out[2, 2] == Level.RISKY and (out == Level.RISKY).sum() == 1
    f[LAYER["dz"], 4, 4] = 0.9  # another bush in a ground class: the table decides now
    f[LAYER["var_obs"], 4, 4] = (0.28 * 0.9) ** 2
    assert frame_levels(classes, [0, 1], f, meta, cfg)[4, 4] == Level.TRAVERSABLE
    cfg.levels.risky_cells = "always"
    assert frame_levels(classes, [0, 1], f, meta, cfg)[4, 4] == Level.RISKY
    cfg.levels.risky_cells = "never"
    assert (frame_levels(np.zeros((N, N), np.uint8), [0], f, meta, cfg) == 0).all()


def test_an_unknown_mode_is_refused() -> None:
    with pytest.raises(ValidationError):
        TerraConfig.model_validate({"levels": {"risky_cells": "sometimes"}})
