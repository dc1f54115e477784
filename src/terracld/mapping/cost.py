"""The geometric travel cost of a cell of F_t: slope, step height and roughness.

    c(cell) = θ_n / q_θ + s / q_s + r / q_r

θ_n is the normal angle of the predicted surface, s the step height (largest absolute difference
of the predicted elevation μ to its 8 neighbours), r the roughness (observed standard deviation
√Σ̂); q_θ, q_s, q_r are scales, taken from the driven cells (:func:`fit_scales`). The rule-based
baseline thresholds it; the level policy's ``beyond_drive`` stage compares it with the drive's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# Channel names of F_t this baseline reads (terracld.mapping.features.CHANNELS).
NORMAL_ANGLE, MU, MU_OBS, VAR, VAR_OBS = "normal_angle", "mu", "mu_obs", "var", "var_obs"
DZ, OBSERVED = "dz", "observed"


def step_height(mu: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Largest |μ − μ_neighbour| over the 8 neighbours with a valid elevation, ``(n, n)``."""
    padded = np.pad(np.where(valid, mu, np.nan), 1, constant_values=np.nan)  # (n + 2, n + 2)
    n, m = mu.shape
    step = np.zeros_like(mu, dtype=np.float64)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == dj == 0:
                continue
            neighbour = padded[1 + di : 1 + di + n, 1 + dj : 1 + dj + m]
            diff = np.abs(mu - neighbour)
            step = np.fmax(step, np.where(np.isnan(diff), 0.0, diff))
    return np.where(valid, step, 0.0)


def valid_cells(features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
    """Cells that carry a measured or predicted elevation, ``(n, n)`` bool."""
    valid = features[channels.index(OBSERVED)] > 0.5
    if VAR in channels:  # the full model predicts elevation in holes too
        valid |= features[channels.index(VAR)] > 0
    return valid


def cost_terms(features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
    """The raw cost terms (slope, step, roughness) of every cell, ``(3, n, n)``; on BEV inputs
    the step is taken on the observed mean and the slope is zero."""
    layer = dict(zip(channels, features, strict=True))
    valid = valid_cells(features, channels)
    if MU in layer:
        slope, step = layer[NORMAL_ANGLE], step_height(layer[MU], valid)
    else:
        slope, step = np.zeros_like(layer[DZ]), step_height(layer[MU_OBS], valid)
    rough = np.sqrt(np.maximum(layer[VAR_OBS], 0.0))
    return np.stack([slope, step, rough]).astype(np.float64)  # (3, n, n)


def scaled_cost(
    features: np.ndarray, channels: tuple[str, ...], scales: Sequence[float]
) -> np.ndarray:
    """``(n, n)`` the cost c of every cell with the scales (q_θ, q_s, q_r)."""
    terms = cost_terms(features, channels)  # (3, n, n)
    return (terms / np.asarray(scales)[:, None, None]).sum(axis=0)


def fit_scales(
    maps: Sequence[np.ndarray],
    positives: Sequence[np.ndarray],
    channels: tuple[str, ...],
    quantile: float,
    eps: float = 1e-3,
) -> tuple[tuple[float, float, float], float]:
    """The scales (the ``quantile`` of each term over the driven cells with an elevation, at
    least ``eps``) and the same quantile of the scaled cost over those cells; a ValueError
    without such a cell."""
    terms = []
    for features, positive in zip(maps, positives, strict=True):
        mask = positive & valid_cells(features, channels)
        terms.append(cost_terms(features, channels)[:, mask])  # (3, P)
    stacked = np.concatenate(terms, axis=1) if terms else np.zeros((3, 0))  # (3, ΣP)
    if stacked.shape[1] == 0:
        raise ValueError("no driven cell with an elevation: the rule cannot be fitted")
    scales = tuple(float(max(np.quantile(row, quantile), eps)) for row in stacked)
    driven = (stacked / np.asarray(scales)[:, None]).sum(axis=0)
    return scales, float(np.quantile(driven, quantile))  # type: ignore[return-value]
