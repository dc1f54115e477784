"""Novelty-weighted training windows: rare geometry drawn more often.

Over the observed cells of all key frames the δz values are put in ``bins`` quantile bins of
log(δz + 1 cm); a cell of bin b weighs p_b^(−α) (α = ``power``: 0 uniform, 1 every bin equally
often), each lattice window of a frame weighs the mean of its token centres' weights, and the
windows of a frame are drawn with probability proportional to that. Each frame keeps
``windows_per_frame`` windows.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from terracld.labels.windows import lattice_origins


def cell_weights(
    features: Sequence[np.ndarray], channels: Sequence[str], power: float, bins: int = 16
) -> list[np.ndarray]:
    """Per-cell weights ``(n, n)`` of each frame (0 on unobserved cells)."""
    names = list(channels)
    if "dz" not in names or power <= 0:
        return [np.asarray(f[-1] > 0, np.float64) for f in features]
    dz = [np.log(np.maximum(f[names.index("dz")], 0.0) + 0.01) for f in features]
    obs = [f[-1] > 0 for f in features]
    values = np.concatenate([d[o] for d, o in zip(dz, obs, strict=True)])  # (P,)
    if values.size == 0:
        return [np.zeros(o.shape) for o in obs]
    edges = np.unique(np.quantile(values, np.linspace(0, 1, bins + 1)[1:-1]))
    share = np.bincount(np.searchsorted(edges, values), minlength=len(edges) + 1) / values.size
    weight = np.where(share > 0, share, 1.0) ** -power  # (bins,)
    return [
        np.where(o, weight[np.searchsorted(edges, d)], 0.0) for d, o in zip(dz, obs, strict=True)
    ]


def lattice_window_weights(
    weights: np.ndarray, m: int, w: int, phase: tuple[int, int], border_pad: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corners along each axis ``(A,)``, ``(B,)`` and the probability ``(A, B)`` of each
    lattice window of one frame: proportional to its token centres' mean weight."""
    n = weights.shape[0]
    rows, cols = (lattice_origins(n, m, w, p, border_pad) for p in phase)
    offsets = np.arange(w) * m + m // 2  # (W,) token centres from a corner
    ci = rows[:, None] + offsets  # (A, W)
    cj = cols[:, None] + offsets  # (B, W)
    padded = np.pad(weights, border_pad)  # centres may lie in the padding: weight 0
    score = padded[np.ix_(ci.ravel() + border_pad, cj.ravel() + border_pad)]  # (A·W, B·W)
    mean = score.reshape(len(rows), w, len(cols), w).mean(axis=(1, 3))  # (A, B)
    total = mean.sum()
    prob = mean / total if total > 0 else np.full(mean.shape, 1.0 / mean.size)
    return rows, cols, prob
