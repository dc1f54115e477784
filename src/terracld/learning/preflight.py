"""Checks before training: the key frames' valid tokens with a positive centre cell (under the
wheels' tracks and observed), from which class 0 is learned."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from terracld.mapping.features import observed_mask


@dataclass(frozen=True)
class PositiveCount:
    frames: int  # key frames
    positive: int  # wheel-track cells (G_p) over all key frames
    valid_positive: int  # of them, the centres of valid tokens (observed)


def count_positives(
    features: Sequence[np.ndarray],  # each (C, n, n), last channel the observed mask
    positives: Sequence[np.ndarray],  # each (n, n) bool
) -> PositiveCount:
    """How many positive cells the key frames hold, and how many can be a valid token."""
    positive = valid = 0
    for f, p in zip(features, positives, strict=True):
        p = np.asarray(p, bool)  # (n, n)
        positive += int(p.sum())
        valid += int((p & observed_mask(f)).sum())
    return PositiveCount(len(positives), positive, valid)


def positives_problem(count: PositiveCount, minimum: int) -> str | None:
    """Why ``count`` is too few to train on (fewer than ``minimum`` valid positives), or None."""
    if count.valid_positive >= minimum:
        return None
    if count.positive == 0:
        return (
            f"the wheels' tracks cover no cell of the {count.frames} key frames' maps, so class 0 "
            "(driven terrain) has no example: check the poses and vehicle.contacts, or label "
            "more frames around each key frame (labels.past_frames, labels.future_frames)"
        )
    return (
        f"only {count.valid_positive} of the {count.positive} wheel-track cells of the "
        f"{count.frames} key frames are observed in F_t (learning.min_positives={minimum}), so "
        "class 0 (driven terrain) has next to no example: the cells under the vehicle are never "
        "seen by the scans fed; use more past frames (terrain.kind=full fuses the drive so far, "
        "m_bev more terrain.m_bev_scans) or key frames later in the drive"
    )
