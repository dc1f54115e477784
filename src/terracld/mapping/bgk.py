r"""Predicted elevation by bilateral-filtering-aided Bayesian generalized kernel (BGK) inference.

Input: the observed elevation of each cell, N(μ̂_j, Σ̂_j), and a mask of observed cells.
Output: the predicted elevation N(μ_i, Σ_i) of every cell within the kernel's support of an
observed cell, holes included.

Sparse kernel (Melkumyan & Ramos 2009, as in Shan et al. 2018), d the distance between cell
centres, l the length scale, σ0 the amplitude::

    k(d) = σ0 [ (2 + cos(2π d / l)) / 3 · (1 − d / l) + sin(2π d / l) / (2π) ]   for d < l
    k(d) = 0                                                                    for d ≥ l

It is exactly zero beyond l, so the inference is a convolution over the small stencil
{(di, dj) : s·√(di² + dj²) < l} (s the cell size; 25 cells for l = 0.6 m, s = 0.2 m).

Bilateral range term on the elevation difference::

    w_ij = k(d_ij) · exp( −(μ̂_j − r_i)² / (2 σ_r²) )

with the reference r_i = μ̂_i for an observed cell, and for an unobserved cell (a hole) the
kernel-weighted median of its observed neighbours' μ̂_j (weights k(d_ij)). σ_r → ∞ gives plain BGK.

Prediction, each observed cell one datum (not weighted by point counts)::

    W_i = Σ_j w_ij
    μ_i = Σ_j w_ij μ̂_j / W_i
    Σ_i = Σ_j w_ij (Σ̂_j + (μ̂_j − μ_i)²) / W_i

Support. Cell i is predicted where the plain kernel weight W⁰_i = Σ_j k(d_ij) reaches
``min_weight``. For a hole the range term is taken relative to its largest value
(exp(−(u_ij − min_j u_ij)), u the exponent), so no hole inside the support underflows.

Implementation (:mod:`~terracld.mapping.bgk_kernels`): sums are taken relative to r_i, stable
at large altitudes; range terms below 2.4e-16 (exponent beyond 36) count as 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from terracld.mapping import bgk_kernels as K


def sparse_kernel(d: np.ndarray, length_scale: float, sigma0: float) -> np.ndarray:
    """k(d) of Melkumyan & Ramos, zero for d ≥ length_scale."""
    r = np.asarray(d, np.float64) / length_scale
    two_pi_r = 2.0 * np.pi * r
    k = sigma0 * ((2.0 + np.cos(two_pi_r)) / 3.0 * (1.0 - r) + np.sin(two_pi_r) / (2.0 * np.pi))
    return np.where(r < 1.0, k, 0.0)


def kernel_stencil(
    cell_size: float, length_scale: float, sigma0: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offsets ``di, dj: (K,)`` int64 and weights ``k: (K,)`` of the cells with k(d) > 0."""
    r = math.ceil(length_scale / cell_size)
    di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    k = sparse_kernel(cell_size * np.hypot(di, dj), length_scale, sigma0)
    keep = k > 0
    return di[keep], dj[keep], k[keep]


def stencil_radius(cell_size: float, length_scale: float) -> int:
    """Cells of margin the input window needs around the output window."""
    return math.ceil(length_scale / cell_size)


# The bilateral BGK of paper III-A (docs/terrain.md); no experiment varies these.
LENGTH_SCALE = 0.6  # m, l: support of the sparse kernel, three 0.2 m cells
SIGMA0 = 1.0  # σ0, kernel amplitude: k(0) = 1, the scale of ``min_weight``
BILATERAL_SIGMA = 0.15  # m, σ_r of the range term: a step of a few σ_r stays sharp


@dataclass(frozen=True)
class BgkKernel:
    """The settings of bilateral BGK on a lattice of square cells: the sparse kernel, its range
    term and the support a prediction needs."""

    cell_size: float = 0.2  # m, side of a lattice cell
    length_scale: float = LENGTH_SCALE  # m, l: support of the sparse kernel
    sigma0: float = SIGMA0  # σ0, kernel amplitude
    bilateral_sigma: float | None = BILATERAL_SIGMA  # m, σ_r of the range term; None: plain BGK
    min_weight: float = 1e-3  # plain kernel weight W⁰ below which a cell has no prediction


def bgk_predict(
    mu_obs: np.ndarray,
    var_obs: np.ndarray,
    observed: np.ndarray,
    kernel: BgkKernel,
    margin: int,
    need: np.ndarray | None = None,
    out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted ``mu, var`` and a mask of predicted cells, each ``(H − 2m, W − 2m)``.

    The inputs ``(H, W)`` carry ``margin`` ≥ :func:`stencil_radius` cells around the output, so
    border cells see their neighbours. With ``need`` (bool, output-sized) only those cells are
    computed and written into ``out`` (``mu, var, ok``, updated in place and returned); the
    others keep their values there. A cell depends on the inputs within the kernel's support
    only, and its value does not depend on which other cells are computed with it.
    """
    if margin < stencil_radius(kernel.cell_size, kernel.length_scale):
        raise ValueError(f"margin {margin} is smaller than the kernel's radius")
    di, dj, kw = kernel_stencil(kernel.cell_size, kernel.length_scale, kernel.sigma0)
    bilateral_sigma, min_weight = kernel.bilateral_sigma, kernel.min_weight
    inv = 0.0 if bilateral_sigma is None else 1.0 / (2.0 * bilateral_sigma**2)
    mu_obs = np.ascontiguousarray(mu_obs, np.float64)
    var_obs = np.ascontiguousarray(var_obs, np.float64)
    observed = np.ascontiguousarray(observed, np.bool_)
    h, w = mu_obs.shape
    m = margin
    if out is None:
        shape = (h - 2 * m, w - 2 * m)
        out = (np.zeros(shape), np.zeros(shape), np.zeros(shape, np.bool_))
    mu, var, ok = out
    if need is None:
        need = np.ones(mu.shape, np.bool_)

    # Observed cells: dense sums over the full stencil, reference their own μ̂.
    mu_obs, obsf, todo, hi, hj = K.split_cells(mu_obs, observed, need, m)
    s0, s1, s2 = K.observed_sums(
        mu_obs, var_obs, obsf, di, dj, kw, inv, m, *K.runs(todo, K.RUN_GAP)
    )
    K.finish_observed(s0, s1, s2, mu_obs, m, todo, mu, var, ok)

    # Holes within the kernel's support: range term about the weighted median, full stencil.
    K.hole_predict(mu_obs, var_obs, observed, hi, hj, di, dj, kw, inv, min_weight, m, mu, var, ok)
    return mu, var, ok


def _weighted_median(mu0, observed, shifted, kw, sw) -> np.ndarray:
    """Kernel-weighted median of the observed neighbours' μ̂ of every cell (NumPy)."""
    vals = np.stack(
        [np.where(shifted(observed, q), shifted(mu0, q), np.inf) for q in range(len(kw))]
    )
    wts = np.stack([kw[q] * shifted(observed, q) for q in range(len(kw))])  # (K, h, w)
    order = np.argsort(vals, axis=0, kind="stable")
    vals, wts = np.take_along_axis(vals, order, 0), np.take_along_axis(wts, order, 0)
    first = np.argmax(np.cumsum(wts, axis=0) >= 0.5 * sw, axis=0)  # (h, w)
    med = np.take_along_axis(vals, first[None], 0)[0]
    return np.where(np.isfinite(med), med, 0.0)


def bgk_predict_reference(
    mu_obs: np.ndarray,
    var_obs: np.ndarray,
    observed: np.ndarray,
    kernel: BgkKernel,
    margin: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same equations in plain NumPy (a loop over the stencil's offsets), for tests."""
    di, dj, kw = kernel_stencil(kernel.cell_size, kernel.length_scale, kernel.sigma0)
    bilateral_sigma, min_weight = kernel.bilateral_sigma, kernel.min_weight
    h, w = mu_obs.shape
    m = margin
    inner = (slice(m, h - m), slice(m, w - m))

    def shifted(a: np.ndarray, q: int) -> np.ndarray:  # (H − 2m, W − 2m) view at offset q
        return a[m + di[q] : h - m + di[q], m + dj[q] : w - m + dj[q]]

    obs = observed.astype(np.float64)
    mu0 = np.where(observed, mu_obs, 0.0)
    sw = sum(kw[q] * shifted(obs, q) for q in range(len(kw)))  # W⁰, plain kernel weight
    hole = ~observed[inner]
    ok = sw >= min_weight
    ref = np.where(hole, _weighted_median(mu0, observed, shifted, kw, sw), mu0[inner])
    inv = 0.0 if bilateral_sigma is None else 1.0 / (2.0 * bilateral_sigma**2)
    u = np.stack([(shifted(mu0, q) - ref) ** 2 * inv for q in range(len(kw))])  # (K, h, w)
    u = np.where(np.stack([shifted(observed, q) for q in range(len(kw))]), u, np.inf)
    u_min = np.where(hole & ok, np.min(u, axis=0), 0.0)
    s0 = np.zeros_like(ref)
    s1 = np.zeros_like(ref)
    s2 = np.zeros_like(ref)
    for q in range(len(kw)):
        d = shifted(mu0, q) - ref
        wq = kw[q] * np.exp(-np.minimum(u[q] - u_min, 1e300))  # 0 where unobserved
        s0 += wq
        s1 += wq * d
        s2 += wq * (shifted(var_obs, q) + d * d)
    s0 = np.where(ok, s0, 1.0)
    mean_d = s1 / s0
    mu = np.where(ok, ref + mean_d, 0.0)
    var = np.where(ok, np.maximum(s2 / s0 - mean_d**2, 0.0), 0.0)
    return mu, var, ok
