"""The refined pseudo labels y_n of paper eqs. (7)–(8), one per training sample.

A sample is a cell of a key frame (the centre of a patch): the store is keyed by (key frame,
centre cell), ``labels: (F, n, n, K)``, initialised to the candidate set normalised, y / Σy.

Gathered y_n is always restricted to the token's own candidate set and renormalised, so a positive
(candidates {0}) reads one-hot class 0, and only ambiguous tokens update the store (the caller
filters them). Update (eq. 7): y_n ← m_l · y_n + (1 − m_l) · ξ, with ξ the one-hot of the prototype
argmax within the candidate set; a key's first update sets y_n ← ξ. A key drawn more than once in a
step gets one update with the mean of its ξ (order-free, equal on every rank).
"""

from __future__ import annotations

import torch
from torch import nn


class PseudoLabelStore(nn.Module):
    labels: torch.Tensor
    started: torch.Tensor
    visits: torch.Tensor

    def __init__(self, candidates: torch.Tensor) -> None:
        """``candidates: (F, n, n, K)`` 0/1 candidate sets of every cell of every key frame."""
        super().__init__()
        cand = candidates.float()
        self.register_buffer("labels", cand / cand.sum(-1, keepdim=True).clamp_min(1.0))
        # (F, n, n) whether each key's y_n has been updated yet (its first update takes ξ)
        self.register_buffer("started", torch.zeros(cand.shape[:-1], dtype=torch.bool))
        # (F, n, n) updates of each key since the last reset_visits(); not in the state dict
        self.register_buffer("visits", torch.zeros(cand.shape[:-1]), persistent=False)

    def reset_visits(self) -> None:
        self.visits.zero_()

    def visit_rate(self) -> float:
        """Mean updates per updated key since the last :meth:`reset_visits` (0 if none)."""
        touched = self.visits > 0
        return float(self.visits[touched].mean()) if bool(touched.any()) else 0.0

    def _flat(self, rows: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
        n = self.labels.shape[1]
        return (rows * n + cells[:, 0]) * n + cells[:, 1]  # (N,) index into (F*n*n,)

    def gather(
        self, rows: torch.Tensor, cells: torch.Tensor, candidates: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``(N, K)`` y_n of cells ``cells: (N, 2)`` (i, j) of key-frame rows ``rows: (N,)``,
        restricted to ``candidates: (N, K)`` when given."""
        flat = self.labels.view(-1, self.labels.shape[-1])  # (F*n*n, K)
        y = flat[self._flat(rows, cells)]  # (N, K)
        if candidates is None:
            return y
        y = y * candidates
        return y / y.sum(dim=1, keepdim=True).clamp_min(1e-12)

    @torch.no_grad()
    def update(self, rows: torch.Tensor, cells: torch.Tensor, xi: torch.Tensor, m_l: float):
        """Eq. (7) for the cells named, ``xi: (N, K)`` one-hot (or any rows summing to 1)."""
        if len(rows) == 0:
            return
        flat = self.labels.view(-1, self.labels.shape[-1])  # (F*n*n, K)
        uniq, inverse = torch.unique(self._flat(rows, cells), return_inverse=True)  # (U,), (N,)
        mean_xi = torch.zeros(len(uniq), xi.shape[1], dtype=flat.dtype, device=flat.device)
        mean_xi.index_add_(0, inverse, xi.to(flat.dtype))  # (U, K)
        mean_xi /= torch.bincount(inverse, minlength=len(uniq)).to(flat.dtype)[:, None]
        started = self.started.view(-1)
        m = torch.where(started[uniq], m_l, 0.0)[:, None]  # (U, 1): 0 on a key's first update
        flat[uniq] = m * flat[uniq] + (1.0 - m) * mean_xi
        started[uniq] = True
        self.visits.view(-1)[uniq] += 1.0
