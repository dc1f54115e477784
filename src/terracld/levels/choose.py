"""Choosing the policy's settings leave-one-world-out, on recorded cells.

A trained model's key-frame cells (``key_cells.npz``, ``driven_cells.npz``) and its scored cells
(``cells_validation.npz``, ``cells_test.npz``, ``levels/evidence.py``) hold everything the
policy reads, so any setting of it is scored on a world without predicting again
(:func:`relevel`). :func:`leave_one_world_out` picks, for each world in turn, the candidate of
the best summed score over the other worlds and reports what it scores on the world left out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from terracld.evaluation.metrics import N_LEVELS, ConfusionMatrix
from terracld.levels.drive import DriveLimit
from terracld.levels.evidence import CellTable
from terracld.levels.fit import LevelPolicy, PolicyFit, fit_policy
from terracld.levels.policy import apply_stages, cell_kinds


@dataclass(frozen=True)
class RecordedModel:
    """One world's trained partition: its key-frame cells, the drive and its platform."""

    key: CellTable
    driven: CellTable
    k: int
    vehicle: Any  # max_step, max_slope, max_brush_height
    limit: DriveLimit | None


def fit_recorded(model: RecordedModel, levels: Any) -> PolicyFit:
    """The policy the model gets with the ``levels`` settings."""
    return fit_policy(model.key, model.driven, model.k, model.vehicle, levels, model.limit)


def relevel(cells: CellTable, fit: PolicyFit, levels: Any) -> np.ndarray:
    """uint8 level of each recorded cell under ``fit`` and the ``levels`` settings' stages."""
    policy = fit.policy
    kinds = cell_kinds(cells.dz, cells.penetration, cells.slope, policy.lines)
    cost = cells.cost if policy.limit is not None else None
    return apply_stages(
        cells.cls, policy.levels, kinds, cost, levels.stages, levels.beyond_drive_factor
    )


def confusion_of(
    cells: CellTable, predicted: np.ndarray, unpredicted: Sequence[int] = (0, 0, 0)
) -> ConfusionMatrix:
    """The confusion matrix of ``predicted`` against the cells' ground truth, with
    ``unpredicted[g]`` further cells of ground truth g that had no class."""
    m = ConfusionMatrix()
    m.update(cells.truth, predicted)
    m.counts[:, N_LEVELS] += np.asarray(unpredicted, np.int64)
    return m


def leave_one_world_out(
    scores: Mapping[str, Mapping[str, float]], tolerance: float = 0.0
) -> dict[str, tuple[str, float]]:
    """``scores[world][candidate]``: a validation figure (higher is better). For each world,
    the first listed candidate whose sum over the other worlds is within ``tolerance`` of the
    best sum, and its figure on the world left out."""
    worlds = list(scores)
    candidates = list(next(iter(scores.values())))
    out = {}
    for w in worlds:
        others = [o for o in worlds if o != w]
        totals = np.array([sum(scores[o][c] for o in others) for c in candidates])
        best = candidates[int(np.flatnonzero(totals >= totals.max() - tolerance)[0])]
        out[w] = (best, float(scores[w][best]))
    return out


def stage_attribution(
    cells: CellTable,
    policy: LevelPolicy,
    factor: float,
    unpredicted: Sequence[int] = (0, 0, 0),
) -> dict[str, dict[str, float]]:
    """PA, mIoU and risky IoU of the class table alone, with each per-cell stage, and with
    both, on recorded cells: what the learned classes carry and what each stage adds."""
    kinds = cell_kinds(cells.dz, cells.penetration, cells.slope, policy.lines)
    cost = cells.cost if policy.limit is not None else None
    out = {}
    for name, stages in ATTRIBUTION.items():
        levels = apply_stages(cells.cls, policy.levels, kinds, cost, stages, factor)
        s = confusion_of(cells, levels, unpredicted).scores()
        out[name] = {"pa": s.pa, "miou": s.miou, "risky_iou": s.risky}
    return out


ATTRIBUTION = {
    "table": (),
    "table+beyond_drive": ("beyond_drive",),
    "table+risky_cells": ("risky_cells",),
    "table+risky_fallback": ("risky_fallback",),
    "table+beyond_drive+risky_fallback": ("beyond_drive", "risky_fallback"),
}
