"""Compiled kernels of the bilateral BGK inference (equations in :mod:`terracld.mapping.bgk`):
observed cells summed densely row by row, holes one by one (:func:`hole_predict`)."""

from __future__ import annotations

import numba as nb
import numpy as np

_VEC = {"cache": True, "nogil": True, "error_model": "numpy", "fastmath": {"contract"}}
U_MAX = 36.0  # range-term exponents beyond this (weights < 2.4e-16) count as 0


@nb.njit(inline="always", **_VEC)
def exp_neg(u):  # pragma: no cover - compiled
    """exp(−u) for u in [0, U_MAX] in plain arithmetic, so that the loop calling it vectorises:
    exp(−u/64)^64, with exp(−u/64) from its Taylor series to degree 12 (relative error < 1e-11)."""
    x = -u * (1.0 / 64.0)
    p = 1.0 / 479001600.0
    for c in (39916800.0, 3628800.0, 362880.0, 40320.0, 5040.0, 720.0, 120.0, 24.0, 6.0, 2.0):
        p = 1.0 / c + x * p
    p = 1.0 + x * (1.0 + x * p)
    for _ in range(6):
        p = p * p
    return p


@nb.njit(cache=True, nogil=True)
def runs(mask, gap=0):  # pragma: no cover - compiled
    """Runs of True in each row of ``mask: (H, W)``: row ``(R,)``, first and end column ``(R,)``;
    runs of a row less than ``gap`` cells apart are joined (the cells between are computed too)."""
    h, w = mask.shape
    row = np.empty(h * ((w + 1) // 2), np.int64)
    first = np.empty_like(row)
    end = np.empty_like(row)
    r = 0
    for i in range(h):
        j = 0
        while j < w:
            if mask[i, j]:
                a = j
                while j < w and mask[i, j]:
                    j += 1
                if r > 0 and row[r - 1] == i and a - end[r - 1] < gap:
                    end[r - 1] = j
                else:
                    row[r], first[r], end[r] = i, a, j
                    r += 1
            else:
                j += 1
    return row[:r], first[:r], end[:r]


RUN_GAP = 8  # cells: holes shorter than this inside a row of observed cells are summed through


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
def split_cells(mu_obs, observed, need, m):  # pragma: no cover - compiled
    """The inputs of the two passes, in one: μ̂ with 0 where unobserved ``(H, W)``, the observed
    mask as 0/1 floats ``(H, W)``, the observed output cells to compute ``(H − 2m, W − 2m)``,
    and the window coordinates ``(n,)`` of the holes to compute (``need`` output-sized)."""
    h, w = mu_obs.shape
    mu0 = np.zeros((h, w))
    obsf = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            if observed[i, j]:
                mu0[i, j] = mu_obs[i, j]
                obsf[i, j] = 1.0
    todo = np.zeros(need.shape, np.bool_)
    n_holes = 0
    for i in range(need.shape[0]):
        for j in range(need.shape[1]):
            o = observed[i + m, j + m]
            todo[i, j] = need[i, j] and o
            n_holes += need[i, j] and not o
    hi = np.empty(n_holes, np.int64)
    hj = np.empty(n_holes, np.int64)
    k = 0
    for i in range(need.shape[0]):
        for j in range(need.shape[1]):
            if need[i, j] and not observed[i + m, j + m]:
                hi[k], hj[k] = i + m, j + m
                k += 1
    return mu0, obsf, todo, hi, hj


@nb.njit(cache=True, nogil=True)
def finish_observed(s0, s1, s2, mu_obs, m, todo, mu, var, ok):  # pragma: no cover
    """μ = μ̂ + s1/s0 and Σ = max(s2/s0 − (s1/s0)², 0) of the ``todo`` cells (observed), in
    place."""
    for i in range(todo.shape[0]):
        for j in range(todo.shape[1]):
            if todo[i, j]:
                mean_d = s1[i, j] / s0[i, j]
                mu[i, j] = mu_obs[i + m, j + m] + mean_d
                v = s2[i, j] / s0[i, j] - mean_d * mean_d
                var[i, j] = v if v > 0.0 else 0.0
                ok[i, j] = True


@nb.njit(**_VEC)
def hole_predict(
    mu_obs, var_obs, observed, ci, cj, di, dj, kw, inv_2sr2, min_weight, m, mu, var, ok
):  # pragma: no cover - compiled
    """μ, Σ and the mask of the holes ``ci, cj`` (window coordinates, at least the stencil's radius
    from the border; the inputs C-contiguous) written at ``(ci − m, cj − m)`` of ``mu, var, ok``:
    plain kernel weight W⁰ (no prediction below ``min_weight``), reference r = the kernel-weighted
    median of the observed neighbours' μ̂ (the smallest value whose cumulative weight, in ascending
    order of value, reaches half of W⁰), range terms exp(−(u_j − min u)) with
    u_j = (μ̂_j − r)²/(2σ_r²), then the sums of :mod:`~terracld.mapping.bgk` relative to r."""
    w = mu_obs.shape[1]
    k = di.shape[0]
    flat_mu, flat_var, flat_obs = mu_obs.ravel(), var_obs.ravel(), observed.ravel()
    offset = di * w + dj  # (K,) the stencil in flat indices (the margin keeps it inside)
    vals = np.empty(k)  # the observed neighbours' μ̂, Σ̂, k(d), in stencil order
    vars_ = np.empty(k)
    wts = np.empty(k)
    order_v = np.empty(k)  # the same values and weights sorted by value (stable)
    order_w = np.empty(k)
    for p in range(ci.shape[0]):
        a, b = ci[p] - m, cj[p] - m
        n = 0
        total = 0.0
        base = ci[p] * w + cj[p]
        for q in range(k):
            f = base + offset[q]
            if flat_obs[f]:
                vals[n] = flat_mu[f]
                vars_[n] = flat_var[f]
                wts[n] = kw[q]
                total += kw[q]
                n += 1
        if total < min_weight or n == 0:
            mu[a, b] = 0.0
            var[a, b] = 0.0
            ok[a, b] = False
            continue
        for t in range(n):  # insertion sort by value, stable
            v, wt = vals[t], wts[t]
            r = t
            while r > 0 and order_v[r - 1] > v:
                order_v[r] = order_v[r - 1]
                order_w[r] = order_w[r - 1]
                r -= 1
            order_v[r] = v
            order_w[r] = wt
        ref = order_v[n - 1]
        acc = 0.0
        for t in range(n):
            acc += order_w[t]
            if acc >= 0.5 * total:
                ref = order_v[t]
                break
        u_min = np.inf
        for t in range(n):
            d = vals[t] - ref
            u_min = min(u_min, d * d * inv_2sr2)
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for t in range(n):
            d = vals[t] - ref
            u = d * d * inv_2sr2 - u_min
            if u < U_MAX:
                wq = wts[t] * exp_neg(u)
                s0 += wq
                s1 += wq * d
                s2 += wq * (vars_[t] + d * d)
        mean_d = s1 / s0
        mu[a, b] = ref + mean_d
        v = s2 / s0 - mean_d * mean_d
        var[a, b] = v if v > 0.0 else 0.0
        ok[a, b] = True
