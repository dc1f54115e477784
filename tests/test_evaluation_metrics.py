"""PA, IoU, mIoU and coverage on hand-made confusion matrices, checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from terracld.data.ontology import Level
from terracld.evaluation.metrics import ConfusionMatrix

U = Level.UNKNOWN


def maps_of(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Level maps (gt, pred) realising ``counts: (3, 4)`` (column 3: no prediction)."""
    gt, pred = [], []
    for g in range(3):
        for p in range(4):
            gt += [g] * int(counts[g, p])
            pred += [p if p < 3 else U] * int(counts[g, p])
    return np.array(gt, np.uint8)[None], np.array(pred, np.uint8)[None]


def test_a_hand_made_matrix():
    counts = np.array([[50, 5, 5, 0], [2, 10, 8, 0], [3, 2, 15, 0]])
    cm = ConfusionMatrix()
    cm.update(*maps_of(counts))
    assert np.array_equal(cm.counts, counts)
    s = cm.scores()
    assert s.pa == pytest.approx(75 / 100)
    assert s.traversable == pytest.approx(50 / (60 + 55 - 50))  # 50 / 65
    assert s.risky == pytest.approx(10 / (20 + 17 - 10))  # 10 / 27
    assert s.non_traversable == pytest.approx(15 / (20 + 28 - 15))  # 15 / 33
    assert s.miou == pytest.approx((50 / 65 + 10 / 27 + 15 / 33) / 3)
    assert s.coverage == 1.0 and s.n_scored == 100


def test_unpredicted_cells_count_as_wrong_and_lower_coverage():
    counts = np.array([[40, 0, 0, 10], [0, 20, 0, 0], [0, 0, 20, 10]])
    cm = ConfusionMatrix()
    cm.update(*maps_of(counts))
    s = cm.scores()
    assert s.pa == pytest.approx(80 / 100)
    assert s.coverage == pytest.approx(80 / 100)
    assert s.traversable == pytest.approx(40 / 50)  # the 10 unpredicted are false negatives
    assert s.risky == 1.0
    assert s.non_traversable == pytest.approx(20 / 30)


def test_unknown_ground_truth_is_not_scored():
    gt = np.array([[0, 1, U, U]], np.uint8)
    pred = np.array([[0, 2, 1, U]], np.uint8)
    cm = ConfusionMatrix()
    cm.update(gt, pred)
    s = cm.scores()
    assert s.n_scored == 2 and s.pa == 0.5
    assert s.risky == 0.0 and s.non_traversable == 0.0 and s.traversable == 1.0


def test_a_level_absent_from_both_has_no_iou_and_leaves_the_mean():
    gt = np.array([[0, 0, 2, 2]], np.uint8)
    pred = np.array([[0, 2, 2, 2]], np.uint8)
    cm = ConfusionMatrix()
    cm.update(gt, pred)
    s = cm.scores()
    assert math.isnan(s.risky)
    assert s.miou == pytest.approx((1 / 2 + 2 / 3) / 2)


def test_accumulating_frames_equals_one_update_of_all_cells():
    rng = np.random.default_rng(0)
    gts = rng.choice([0, 1, 2, U], (5, 20, 20)).astype(np.uint8)
    preds = rng.choice([0, 1, 2, U], (5, 20, 20)).astype(np.uint8)
    per_frame = ConfusionMatrix()
    for g, p in zip(gts, preds, strict=True):
        per_frame.update(g, p)
    once = ConfusionMatrix()
    once.update(gts.reshape(-1), preds.reshape(-1))
    assert np.array_equal(per_frame.counts, once.counts)
    halves = ConfusionMatrix()
    halves.update(gts[:2], preds[:2])
    other = ConfusionMatrix()
    other.update(gts[2:], preds[2:])
    assert np.array_equal((halves + other).counts, once.counts)
    assert once.scores().as_dict()["pa"] == pytest.approx(np.mean((gts == preds)[gts != U]))


def test_empty_matrix_and_bad_values():
    s = ConfusionMatrix().scores()
    assert math.isnan(s.pa) and math.isnan(s.miou) and s.n_scored == 0
    with pytest.raises(ValueError):
        ConfusionMatrix().update(np.zeros(3, np.uint8), np.full(3, 7, np.uint8))
    with pytest.raises(ValueError):
        ConfusionMatrix().update(np.zeros(3, np.uint8), np.zeros(4, np.uint8))
