"""The rule-based baseline: a geometric travel cost with thresholds learnt from driven cells.

A cost from slope, step height and roughness of the elevation map, with its scales and
thresholds taken from the driven cells:

    c(cell) = θ_n / q_θ + s / q_s + r / q_r

where θ_n is the normal angle of the predicted surface, s the step height (largest absolute
difference of the predicted elevation μ to its 8 neighbours), r the roughness (observed standard
deviation √Σ̂), and q_θ, q_s, q_r the ``quantile`` of each term over the driven (positive)
cells of the training frames. The thresholds are

    traversable       c ≤ t₁,   t₁ = the ``quantile`` of c over driven cells
    risky        t₁ < c ≤ t₂,   t₂ = ``risky_factor`` · t₁
    non-traversable   c > t₂

Unobserved cells whose elevation was not predicted get no level (``Level.UNKNOWN``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from terracld.data.ontology import Level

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


@dataclass(frozen=True)
class RuleModel:
    """Scales and thresholds fitted on the driven cells."""

    scales: tuple[float, float, float]  # q_θ (rad), q_s (m), q_r (m)
    t_traversable: float
    t_risky: float

    def cost(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        terms = cost_terms(features, channels)  # (3, n, n)
        return (terms / np.asarray(self.scales)[:, None, None]).sum(axis=0)  # (n, n)

    def predict(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        """Level map ``(n, n)`` uint8 (``Level`` codes)."""
        cost = self.cost(features, channels)
        level = np.full(cost.shape, Level.NON_TRAVERSABLE, np.uint8)
        level[cost <= self.t_risky] = Level.RISKY
        level[cost <= self.t_traversable] = Level.TRAVERSABLE
        level[~valid_cells(features, channels)] = Level.UNKNOWN
        return level


def fit_rule(
    maps: list[np.ndarray],
    positives: list[np.ndarray],
    channels: tuple[str, ...],
    quantile: float = 0.95,
    risky_factor: float = 3.0,
    eps: float = 1e-3,
) -> RuleModel:
    """Fit the scales and thresholds on the driven cells of ``maps`` (each ``(C, n, n)``)."""
    terms = []
    for features, positive in zip(maps, positives, strict=True):
        mask = positive & valid_cells(features, channels)
        terms.append(cost_terms(features, channels)[:, mask])  # (3, P)
    stacked = np.concatenate(terms, axis=1) if terms else np.zeros((3, 0))  # (3, ΣP)
    if stacked.shape[1] == 0:
        raise ValueError("no driven cell with an elevation: the rule cannot be fitted")
    scales = tuple(float(max(np.quantile(row, quantile), eps)) for row in stacked)
    driven = (stacked / np.asarray(scales)[:, None]).sum(axis=0)
    t1 = float(np.quantile(driven, quantile))
    return RuleModel(scales=scales, t_traversable=t1, t_risky=risky_factor * t1)  # type: ignore[arg-type]
