"""The oracle diagnostic: is it the partition or the mapping that loses? USES GROUND TRUTH.

Separates the two places a method of K learned classes can lose: the partition (classes
mixing ground-truth levels) and the class → level mapping. From the per-cell ``class`` and
``level`` maps of a prediction (:func:`terracld.learning.training.prediction_arrays`):

- per class c: the scored cells it holds by ground-truth level, ``counts[c, g]``;
- the *oracle* mapping: each class to its majority ground-truth level (first on a tie), and
  its PA / mIoU: the best PA any class → level table reaches with this partition (not the best
  mIoU, which can fall below the method's own);
- per class: its share of the classified cells, the medians of δz, √Σ̂ / δz and θ_n over its
  observed cells, its level, the share of its cells given another level per cell, and the
  ground-truth levels of its cells.

The oracle maps classes alone and is chosen with the ground truth of the frames it is scored
on: a diagnostic, never a result. A method without learned classes is diagnosed with its three
levels as the partition.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from terracld.data.ontology import LEVEL_NAMES, NO_CLASS, Level
from terracld.evaluation.metrics import N_LEVELS, NO_PREDICTION, ConfusionMatrix

NOTE = (
    "diagnostic that uses ground truth: each learned class mapped to the level most of its "
    "cells have in the ground truth of these very frames; never a result"
)


def class_level_counts(classes: np.ndarray, gt: np.ndarray, k: int) -> np.ndarray:
    """Scored cells ``(k + 1, 3)`` int64 by class (row ``k``: unclassified) and ground truth."""
    scored = gt != Level.UNKNOWN
    c = classes[scored].astype(np.int64)
    g = gt[scored].astype(np.int64)
    c = np.where(c == NO_CLASS, k, c)
    if c.size and (c.max() > k or c.min() < 0 or g.max() >= N_LEVELS):
        raise ValueError(f"classes outside 0..{k - 1} (and {NO_CLASS}) or levels outside 0..2")
    return np.bincount(c * N_LEVELS + g, minlength=(k + 1) * N_LEVELS).reshape(k + 1, N_LEVELS)


def oracle_levels(counts: np.ndarray, fallback: Sequence[int]) -> list[int]:
    """Per class the majority ground-truth level of its scored cells (first on a tie); a class
    with no scored cell keeps its ``fallback`` level (it changes no score)."""
    k = counts.shape[0] - 1
    return [int(np.argmax(counts[c])) if counts[c].sum() else int(fallback[c]) for c in range(k)]


def mapped_confusion(counts: np.ndarray, levels: Sequence[int]) -> ConfusionMatrix:
    """The confusion matrix of mapping class c to ``levels[c]`` (unclassified: no prediction)."""
    k = counts.shape[0] - 1
    out = np.zeros((N_LEVELS, N_LEVELS + 1), np.int64)
    for c in range(k):
        level = int(levels[c])
        out[:, NO_PREDICTION if level == Level.UNKNOWN else level] += counts[c]
    out[:, NO_PREDICTION] += counts[k]
    return ConfusionMatrix(out)


def _median(values: list[np.ndarray]) -> float:
    v = np.concatenate(values) if values else np.zeros(0)
    return float(np.median(v)) if v.size else float("nan")


@dataclass
class OracleAccumulator:
    """Adds frames one at a time; ``result()`` gives the diagnostic of all of them. ``k``:
    classes 0..k-1; ``per_frame``: observed cells of a class a frame that enter the medians."""

    k: int
    per_frame: int = 5000
    counts: np.ndarray = field(init=False)  # (k + 1, 3) scored cells, class x ground truth
    cells: np.ndarray = field(init=False)  # (k,) classified cells of each class
    given: np.ndarray = field(init=False)  # (k,) level given to each class, -1: not seen
    overridden: np.ndarray = field(init=False)  # (k,) cells whose level is not their class's
    samples: dict[str, list[list[np.ndarray]]] = field(init=False)

    def __post_init__(self) -> None:
        self.counts = np.zeros((self.k + 1, N_LEVELS), np.int64)
        self.cells = np.zeros(self.k, np.int64)
        self.given = np.full(self.k, -1, np.int64)
        self.overridden = np.zeros(self.k, np.int64)
        self.samples = {name: [[] for _ in range(self.k)] for name in ("dz", "pen", "slope")}

    def update(
        self,
        prediction: Mapping[str, np.ndarray],
        gt: np.ndarray,
        features: np.ndarray,
        channels: Sequence[str],
    ) -> None:
        """One frame: ``prediction["class"]``, ``prediction["level"]`` ``(n, n)`` (as written
        by ``terracld predict``), ground-truth levels ``gt: (n, n)``, F_t ``(C, n, n)``.

        A class's level is ``prediction["levels"][c]`` (the class table) where the prediction
        has one; its cells whose level differs (set per cell, e.g. beyond the drive,
        levels/policy.py) are counted apart. Without a table each class must have one level.
        """
        classes = np.asarray(prediction["class"])
        levels = np.asarray(prediction["level"])
        if classes.shape != gt.shape or levels.shape != gt.shape:
            raise ValueError(f"class {classes.shape}, level {levels.shape}, gt {gt.shape} differ")
        self.counts += class_level_counts(classes, gt, self.k)
        names = list(channels)
        layer = {
            n: features[names.index(n)] for n in ("dz", "var_obs", "normal_angle") if n in names
        }
        observed = features[names.index("observed")] > 0.5 if "observed" in names else None
        flat_cls = classes.ravel()
        classified = flat_cls != NO_CLASS
        self.cells += np.bincount(flat_cls[classified].astype(np.int64), minlength=self.k)[: self.k]
        table = prediction.get("levels")
        for c in np.unique(flat_cls[classified]):
            sel = flat_cls == c
            if table is not None:
                given = np.asarray(table).ravel()[c : c + 1]
                self.overridden[c] += int((levels.ravel()[sel] != given[0]).sum())
            else:
                given = np.unique(levels.ravel()[sel])
            if len(given) != 1 or (self.given[c] >= 0 and self.given[c] != given[0]):
                raise ValueError(f"class {c} is given more than one level")
            self.given[c] = int(given[0])
            if observed is not None:
                sel &= observed.ravel()
            idx = np.flatnonzero(sel)
            if len(idx) > self.per_frame:
                idx = idx[np.linspace(0, len(idx) - 1, self.per_frame).astype(np.int64)]
            if "dz" in layer:
                dz = layer["dz"].ravel()[idx]
                self.samples["dz"][c].append(dz)
                if "var_obs" in layer:
                    var = np.maximum(layer["var_obs"].ravel()[idx], 0.0)
                    self.samples["pen"][c].append(np.sqrt(var) / np.maximum(dz, 1e-3))
            if "normal_angle" in layer:
                self.samples["slope"][c].append(layer["normal_angle"].ravel()[idx])

    def result(self) -> dict[str, Any]:
        """The diagnostic as plain data (``metrics.json``'s ``oracle``)."""
        given = [int(g) if g >= 0 else int(Level.UNKNOWN) for g in self.given]
        oracle = oracle_levels(self.counts, given)
        scores = mapped_confusion(self.counts, oracle).scores()
        total = max(int(self.cells.sum()), 1)
        classes = []
        for c in range(self.k):
            scored = int(self.counts[c].sum())
            classes.append(
                {
                    "class": c,
                    "share": float(self.cells[c] / total),
                    "median_dz": _median(self.samples["dz"][c]),
                    "penetration": _median(self.samples["pen"][c]),
                    "slope": _median(self.samples["slope"][c]),
                    "level_given": _level_name(given[c]),
                    "share_set_per_cell": float(self.overridden[c] / max(int(self.cells[c]), 1)),
                    "oracle_level": _level_name(oracle[c]) if scored else None,
                    "scored_cells": scored,
                    "ground_truth": {
                        LEVEL_NAMES[Level(g)]: float(self.counts[c, g] / scored) if scored else None
                        for g in range(N_LEVELS)
                    },
                }
            )
        return {
            "uses_ground_truth": True,
            "note": NOTE,
            "oracle_pa": scores.pa,
            "oracle_miou": scores.miou,
            "oracle_iou": {
                "traversable": scores.traversable,
                "risky": scores.risky,
                "non_traversable": scores.non_traversable,
            },
            "levels_given": [_level_name(g) for g in given],
            "share_set_per_cell": float(self.overridden.sum() / total),
            "oracle_levels": [_level_name(g) for g in oracle],
            "unclassified_scored_cells": int(self.counts[self.k].sum()),
            "classes": classes,
        }


def _level_name(level: int) -> str | None:
    return LEVEL_NAMES.get(Level(level)) if level in {lv.value for lv in Level} else None
