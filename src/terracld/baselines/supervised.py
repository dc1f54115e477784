"""The supervised upper bound: a classifier on the same features, trained on ground truth.

Not a method of the paper: it shows how much of the ground truth the feature map F_t can explain
at all when labels are free. Each cell is described by its channels and their means over
neighbourhoods of ``scales`` cells (a cheap stand-in for a patch's context); a gradient-boosted
tree ensemble (scikit-learn's ``HistGradientBoostingClassifier``) learns the three levels from the
ground truth of the *training* frames, and is scored on the test frames like every method.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter
from sklearn.ensemble import HistGradientBoostingClassifier

from terracld.baselines.rule import valid_cells
from terracld.data.ontology import Level


def cell_descriptors(features: np.ndarray, scales: tuple[int, ...] = (5, 11)) -> np.ndarray:
    """Per-cell descriptors ``(n·n, C·(1 + len(scales)))`` of a map ``(C, n, n)``."""
    layers = [features]
    for size in scales:
        layers.append(uniform_filter(features, size=(1, size, size), mode="nearest"))
    stacked = np.concatenate(layers, axis=0)  # (C·(1 + S), n, n)
    return stacked.reshape(len(stacked), -1).T  # (n·n, C·(1 + S))


@dataclass
class SupervisedModel:
    classifier: HistGradientBoostingClassifier
    scales: tuple[int, ...]

    def predict(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        """Level map ``(n, n)`` uint8; cells with no elevation get no level."""
        n = features.shape[-1]
        level = self.classifier.predict(cell_descriptors(features, self.scales)).astype(np.uint8)
        level = level.reshape(n, n)
        level[~valid_cells(features, channels)] = Level.UNKNOWN
        return level


def fit_supervised(
    maps: list[np.ndarray],
    ground_truth: list[np.ndarray],
    scales: tuple[int, ...] = (5, 11),
    max_cells: int = 200_000,
    seed: int = 0,
) -> SupervisedModel:
    """Fit on the cells of ``maps`` (each ``(C, n, n)``) whose ground truth is known."""
    xs, ys = [], []
    for features, gt in zip(maps, ground_truth, strict=True):
        known = (gt != Level.UNKNOWN).ravel()
        xs.append(cell_descriptors(features, scales)[known])
        ys.append(gt.ravel()[known])
    x, y = np.concatenate(xs), np.concatenate(ys)
    if len(y) == 0:
        raise ValueError("no cell with a known ground truth to fit the supervised classifier")
    rng = np.random.default_rng(seed)
    if len(y) > max_cells:
        keep = rng.choice(len(y), max_cells, replace=False)
        x, y = x[keep], y[keep]
    classifier = HistGradientBoostingClassifier(max_iter=200, random_state=seed)
    classifier.fit(x, y)
    return SupervisedModel(classifier, scales)
