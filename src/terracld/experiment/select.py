"""Choices made on the validation route: the candidate of best validation mIoU (docs/design.md §10).

A method that has something to choose (a threshold, a band) offers candidates, each a level
predictor; the one whose level maps score the best mIoU over the validation frames is kept, the
first on a tie (a method lists its configured value first). The test route never reaches this.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from terracld.evaluation.metrics import ConfusionMatrix
from terracld.experiment.inputs import FrameData

Predictor = Callable[[FrameData], np.ndarray]  # frame -> level map (n, n) uint8


def best_on_validation(
    frames: Sequence[FrameData], candidates: Sequence[Predictor]
) -> tuple[int, list[float]]:
    """Index of the candidate of best mIoU over ``frames`` (first on a tie), and every mIoU."""
    if not candidates:
        raise ValueError("no candidate to choose from")
    if any(f.levels is None for f in frames):
        raise ValueError("validation frames need their ground truth")
    scores = []
    for predict in candidates:
        confusion = ConfusionMatrix()
        for frame in frames:
            confusion.update(frame.levels, predict(frame))
        miou = confusion.scores().miou
        scores.append(float(miou) if np.isfinite(miou) else -1.0)
    return int(np.argmax(scores)), scores  # argmax keeps the first of equal maxima


def distinct(values: Sequence[Any]) -> list[Any]:
    """``values`` without repeats, in order (the configured value first)."""
    out: list[Any] = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def choice_record(values: Sequence[Any], scores: Sequence[float], best: int) -> dict[str, Any]:
    """What ``metrics.json`` keeps of one choice: the value kept and every candidate's mIoU."""
    return {
        "value": values[best],
        "candidates": [
            {"value": v, "validation_miou": s} for v, s in zip(values, scores, strict=True)
        ],
    }
