"""Novelty-weighted windows (labels/sampling.py): rare δz drawn more often, uniform at α = 0."""

from __future__ import annotations

import numpy as np

from terracld.labels.dataset import WindowDataset
from terracld.labels.sampling import cell_weights, lattice_window_weights
from terracld.labels.windows import Augmentation

CHANNELS = ("dz", "observed")


def frame_with_a_rock(n: int = 40) -> np.ndarray:
    f = np.zeros((2, n, n), np.float32)
    f[0] = 0.02  # flat ground everywhere
    f[0, 30:34, 30:34] = 0.8  # one rock: 1 % of the cells
    f[1] = 1.0
    return f


def test_rare_cells_weigh_more_and_alpha_zero_is_uniform() -> None:
    f = frame_with_a_rock()
    (w,) = cell_weights([f], CHANNELS, power=1.0)
    assert w[31, 31] > 20 * w[5, 5]
    (u,) = cell_weights([f], CHANNELS, power=0.0)
    assert np.all(u == 1.0)


def test_windows_over_the_rock_are_drawn_more_often() -> None:
    f = frame_with_a_rock()
    m, w = 3, 4
    (cw,) = cell_weights([f], CHANNELS, power=1.0)
    rows, cols, prob = lattice_window_weights(cw, m, w, (0, 0), border_pad=1)
    assert prob.shape == (len(rows), len(cols)) and np.isclose(prob.sum(), 1.0)
    over = (rows[:, None] + w * m > 31) & (rows[:, None] <= 31)
    over = over & (cols[None, :] + w * m > 31) & (cols[None, :] <= 31)
    assert prob[over].mean() > 3 * prob[~over].mean()

    def rock_share(weights) -> float:
        ds = WindowDataset(
            [f], [np.zeros(f.shape[1:], bool)], m=m, w=w, k=2, windows_per_frame=200,
            augmentation=Augmentation(rotations=False, flips=False), border_pad=1,
            offsets="lattice", cell_weights=weights,
        )  # fmt: skip
        ds.phase = lambda frame: (0, 0)
        if weights is not None:
            ds.window_choice = [lattice_window_weights(weights[0], m, w, (0, 0), 1)]
        hits = [float((ds[i]["views"][0, 0] > 0.5).any()) for i in range(len(ds))]
        return float(np.mean(hits))

    assert rock_share([cw]) > 2 * rock_share(None)
