"""Compiled kernels of the bilateral BGK inference (equations in :mod:`terracld.mapping.bgk`).

The exponentials dominate the cost, and a scalar ``exp`` (a libm call) in a compiled loop
costs ~6 ns and stops the loop from vectorising. Observed cells (most of a fused map) are
therefore summed densely, row by row, with an arithmetic :func:`exp_neg` that vectorises. Holes
(few, and each needing its own reference) are passed as a list: a compiled pass writes their
exponents into one array ``(holes, K)``, NumPy's SIMD ``exp`` evaluates them at once, and a
compiled pass accumulates the sums.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def exponents(mu_obs, observed, ci, cj, ref, di, dj, inv_2sr2, relative):  # pragma: no cover
    """Exponents ``(n, K)`` −(μ̂_j − r)²/(2σ_r²) of cell p's offset q; −inf where no datum.

    With ``relative``, each row is shifted so that its largest exponent is 0.
    """
    h, w = mu_obs.shape
    n, k = ci.shape[0], di.shape[0]
    u = np.empty((n, k))
    for p in range(n):
        top = -np.inf
        for q in range(k):
            ii, jj = ci[p] + di[q], cj[p] + dj[q]
            if 0 <= ii < h and 0 <= jj < w and observed[ii, jj]:
                d = mu_obs[ii, jj] - ref[p]
                u[p, q] = -d * d * inv_2sr2
                top = max(top, u[p, q])
            else:
                u[p, q] = -np.inf
        if relative and top > -np.inf:
            for q in range(k):
                u[p, q] -= top
    return u


_VEC = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": {"contract"}}
U_MAX = 36.0  # range-term exponents beyond this (weights < 2.4e-16) count as 0


@nb.njit(inline="always", **_VEC)
def exp_neg(u):  # pragma: no cover - compiled
    """exp(−u) for u in [0, U_MAX] in plain arithmetic, so that the loop calling it vectorises:
    exp(−u/64)^64, with exp(−u/64) from its Taylor series to degree 12 (relative error < 1e-11,
    measured against NumPy's exp in the tests)."""
    x = -u * (1.0 / 64.0)
    p = 1.0 / 479001600.0
    for c in (39916800.0, 3628800.0, 362880.0, 40320.0, 5040.0, 720.0, 120.0, 24.0, 6.0, 2.0):
        p = 1.0 / c + x * p
    p = 1.0 + x * (1.0 + x * p)
    for _ in range(6):
        p = p * p
    return p


@nb.njit(cache=True, nogil=True)
def runs(mask):  # pragma: no cover - compiled
    """Runs of True in each row of ``mask: (H, W)``: row ``(R,)``, first and end column ``(R,)``."""
    h, w = mask.shape
    n = 0
    for i in range(h):
        for j in range(w):
            if mask[i, j] and (j == 0 or not mask[i, j - 1]):
                n += 1
    row = np.empty(n, np.int64)
    first = np.empty(n, np.int64)
    end = np.empty(n, np.int64)
    r = 0
    for i in range(h):
        j = 0
        while j < w:
            if mask[i, j]:
                a = j
                while j < w and mask[i, j]:
                    j += 1
                row[r], first[r], end[r] = i, a, j
                r += 1
            else:
                j += 1
    return row, first, end


@nb.njit(**_VEC)
def observed_sums(
    mu_obs, var_obs, obsf, di, dj, kw, inv_2sr2, m, row, first, end
):  # pragma: no cover
    """Sums s0, s1, s2 ``(H − 2m, W − 2m)`` of w, w d, w (Σ̂ + d²) over the full stencil
    ``di, dj, kw``, with r = μ̂ of the cell itself (meaningful for observed cells only), on the
    runs ``row, [first, end)`` of output cells (0 elsewhere).

    Dense and branch-free along each run, so that the inner loop vectorises; a cell's sums do
    not depend on the run it lies in. ``obsf`` is the observed mask as 0/1 floats and
    ``mu_obs`` must be finite everywhere.
    """
    h, w = mu_obs.shape
    s0 = np.zeros((h - 2 * m, w - 2 * m))
    s1 = np.zeros_like(s0)
    s2 = np.zeros_like(s0)
    for r in range(row.shape[0]):
        i, j0, j1 = row[r] + m, first[r] + m, end[r] + m
        n = j1 - j0
        # views of the run, indexed from 0: offsets that may be negative would make numba
        # emit a wrap-around test on every access, which stops the loop from vectorising
        r0, r1, r2 = (
            s0[i - m, j0 - m : j1 - m],
            s1[i - m, j0 - m : j1 - m],
            s2[i - m, j0 - m : j1 - m],
        )
        mi = mu_obs[i, j0:j1]
        for q in range(di.shape[0]):
            a, b, kq = di[q], dj[q], kw[q]
            mq = mu_obs[i + a, j0 + b : j1 + b]  # the neighbours' row
            vq = var_obs[i + a, j0 + b : j1 + b]
            oq = obsf[i + a, j0 + b : j1 + b]
            for t in range(n):
                d = mq[t] - mi[t]
                u = min(d * d * inv_2sr2, U_MAX)
                wq = kq * oq[t] * exp_neg(u) * (u < U_MAX)
                r0[t] += wq
                r1[t] += wq * d
                r2[t] += wq * (vq[t] + d * d)
    return s0, s1, s2


@nb.njit(cache=True, nogil=True)
def finish_observed(s0, s1, s2, mu_obs, m, todo, hole, mu, var, ok):  # pragma: no cover
    """μ = μ̂ + s1/s0 and Σ = max(s2/s0 − (s1/s0)², 0) of the ``todo`` cells (observed), in
    place; ``hole`` cells are reset to no prediction (their own pass follows)."""
    for i in range(todo.shape[0]):
        for j in range(todo.shape[1]):
            if todo[i, j]:
                mean_d = s1[i, j] / s0[i, j]
                mu[i, j] = mu_obs[i + m, j + m] + mean_d
                v = s2[i, j] / s0[i, j] - mean_d * mean_d
                var[i, j] = v if v > 0.0 else 0.0
                ok[i, j] = True
            elif hole[i, j]:
                mu[i, j] = 0.0
                var[i, j] = 0.0
                ok[i, j] = False


@nb.njit(cache=True, nogil=True)
def hole_references(mu_obs, observed, ci, cj, di, dj, kw, min_weight=0.0):  # pragma: no cover
    """Plain kernel weight W⁰ ``(n,)`` and the kernel-weighted median of the observed
    neighbours' μ̂ ``(n,)`` of the cells ``ci, cj`` (the smallest value whose cumulative weight,
    in ascending order of value, reaches half of W⁰); the median is left 0 where W⁰ is below
    ``min_weight`` (no prediction there)."""
    h, w = mu_obs.shape
    n, k = ci.shape[0], di.shape[0]
    sw = np.zeros(n)
    med = np.zeros(n)
    vals = np.empty(k)
    wts = np.empty(k)
    for p in range(n):
        total = 0.0
        for q in range(k):
            ii, jj = ci[p] + di[q], cj[p] + dj[q]
            if 0 <= ii < h and 0 <= jj < w and observed[ii, jj]:
                total += kw[q]
        if total < min_weight:  # unsupported: skip the sort
            sw[p] = total
            continue
        m = 0
        for q in range(k):
            ii, jj = ci[p] + di[q], cj[p] + dj[q]
            if 0 <= ii < h and 0 <= jj < w and observed[ii, jj]:
                v, wt = mu_obs[ii, jj], kw[q]
                r = m  # insertion sort by value, stable
                while r > 0 and vals[r - 1] > v:
                    vals[r] = vals[r - 1]
                    wts[r] = wts[r - 1]
                    r -= 1
                vals[r] = v
                wts[r] = wt
                sw[p] += wt
                m += 1
        acc = 0.0
        for r in range(m):
            acc += wts[r]
            if acc >= 0.5 * sw[p]:
                med[p] = vals[r]
                break
    return sw, med


@nb.njit(cache=True, nogil=True)
def cell_sums(e, mu_obs, var_obs, ci, cj, ref, di, dj, kw):  # pragma: no cover
    """Sums s0, s1, s2 ``(n,)`` of w, w d, w (Σ̂ + d²) of the cells ``ci, cj`` (d = μ̂_j − r)."""
    n = ci.shape[0]
    s0 = np.zeros(n)
    s1 = np.zeros(n)
    s2 = np.zeros(n)
    for p in range(n):
        for q in range(di.shape[0]):
            if e[p, q] == 0.0:
                continue
            wq = kw[q] * e[p, q]
            ii, jj = ci[p] + di[q], cj[p] + dj[q]
            d = mu_obs[ii, jj] - ref[p]
            s0[p] += wq
            s1[p] += wq * d
            s2[p] += wq * (var_obs[ii, jj] + d * d)
    return s0, s1, s2
