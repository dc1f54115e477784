"""Prototype-based contrastive label disambiguation (paper III-D), built like MoCo's builder.

State, all registered buffers with an explicit layout:

- ``queue: (Q, D)`` key embeddings Q_e, ``queue_labels: (Q,)`` their masked predicted labels
  Q_l (−1 while a slot is still empty), ``queue_ptr: (1,)`` the next slot, FIFO;
- ``prototypes: (K, D)`` unit vectors ψ_c, seeded from the data by k-means of the input
  tokens, and ``class_prior: (K,)`` the class shares the balanced assignment of ξ keeps
  (``assign_labels``; the seeding partition's shares).

The query path (``forward``) is the only one with gradients: query encoder f_q, then the MLP
classifier f_c on z_q. The key encoder f_k is a momentum copy (eq. 4). Every update is a short
``@torch.no_grad()`` method with its momentum passed in; the schedules live in the trainer.

Prototype update (eq. 7), once per step, to the batch mean z̄_c of the queries predicted c:

    ψ_c ← normalise( m_p · ψ_c + (1 − m_p) · z̄_c ),   classes with n_c = 0 unchanged,

one ``index_add_`` with per-class sums and counts (all-reduced across ranks under DDP).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

# Buffers that older model and checkpoint files hold and this learner has not: dropped on loading.
OBSOLETE_BUFFERS = ("idle_steps", "token_centres", "token_weights")

SINKHORN_EPS = 0.05  # ε of the balanced assignment's exp(z·ψ / ε)


class Classifier(nn.Module):
    """f_c: a 2-layer MLP from an embedding to K class scores; its input is the unit embedding
    times √D, so each component has unit scale."""

    def __init__(self, dim: int, k: int, hidden: int = 64) -> None:
        super().__init__()
        self.scale = dim**0.5
        self.net = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(), nn.Linear(hidden, k))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z * self.scale)  # (..., K) logits


def masked_argmax(scores: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
    """``argmax_j scores[:, j]`` over the candidate set only; ``(N, K), (N, K) -> (N,)``."""
    return scores.masked_fill(candidates <= 0, float("-inf")).argmax(dim=1)


class LabelDisambiguation(nn.Module):
    """Query encoder + classifier, momentum key encoder, queues and prototypes."""

    queue: torch.Tensor
    queue_labels: torch.Tensor
    queue_ptr: torch.Tensor
    prototypes: torch.Tensor

    def __init__(
        self,
        encoder: nn.Module,
        dim: int,
        k: int,
        queue_size: int,
        classifier_hidden: int = 64,
        token_input: nn.Module | None = None,
    ) -> None:
        super().__init__()
        self.k = k
        # tokens -> what both encoders see (model/token_input.py); identity when None
        self.token_input = token_input if token_input is not None else nn.Identity()
        self.encoder_q = encoder
        self.classifier = Classifier(dim, k, classifier_hidden)
        self.encoder_k = copy.deepcopy(encoder)
        for p in self.encoder_k.parameters():
            p.requires_grad_(False)
        self.register_buffer("queue", F.normalize(torch.randn(queue_size, dim), dim=1))
        self.register_buffer("queue_labels", torch.full((queue_size,), -1, dtype=torch.long))
        self.register_buffer("queue_ptr", torch.zeros(1, dtype=torch.long))
        self.register_buffer("prototypes", F.normalize(torch.randn(k, dim), dim=1))
        self.register_buffer("prototypes_seeded", torch.zeros((), dtype=torch.bool))
        # (K,) each class's share of the ambiguous tokens in the balanced assignment
        self.register_buffer("class_prior", torch.full((k,), 1.0 / k))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):  # type: ignore[no-untyped-def]
        for name in OBSOLETE_BUFFERS:
            state_dict.pop(prefix + name, None)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Query path: ``(B, T, C*M*M) -> z_q (B, T, D), classifier logits (B, T, K)``."""
        z = self.encoder_q(self.token_input(tokens))  # (B, T, D)
        return z, self.classifier(z)

    @torch.no_grad()
    def embed(self, tokens: torch.Tensor) -> torch.Tensor:
        """Query embeddings for prediction: ``(B, T, C*M*M) -> (B, T, D)``."""
        return self.encoder_q(self.token_input(tokens))

    @torch.no_grad()
    def encode_keys(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.encoder_k(self.token_input(tokens))  # (B, T, D)

    @torch.no_grad()
    def momentum_update_key_encoder(self, m: float) -> None:
        """θ_k ← m θ_k + (1 − m) θ_q (eq. 4); buffers (BatchNorm statistics) are copied."""
        for pk, pq in zip(self.encoder_k.parameters(), self.encoder_q.parameters(), strict=True):
            pk.mul_(m).add_(pq.detach(), alpha=1.0 - m)
        for bk, bq in zip(self.encoder_k.buffers(), self.encoder_q.buffers(), strict=True):
            bk.copy_(bq)

    @torch.no_grad()
    def dequeue_and_enqueue(self, keys: torch.Tensor, labels: torch.Tensor) -> None:
        """FIFO: write ``keys: (N, D)``, ``labels: (N,)`` over the oldest entries."""
        q = self.queue.shape[0]
        keys, labels = keys[-q:], labels[-q:]  # more than Q new keys: only the newest Q stay
        ptr = int(self.queue_ptr)
        slots = (ptr + torch.arange(len(keys), device=keys.device)) % q  # (N,)
        self.queue[slots] = keys.to(self.queue.dtype)
        self.queue_labels[slots] = labels
        self.queue_ptr[0] = (ptr + len(keys)) % q

    def queue_bank(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The filled part of the queue: ``(L, D)`` embeddings and ``(L,)`` labels."""
        filled = self.queue_labels >= 0  # (Q,)
        if bool(filled.all()):
            return self.queue, self.queue_labels
        return self.queue[filled], self.queue_labels[filled]

    @torch.no_grad()
    def update_prototypes(self, z: torch.Tensor, labels: torch.Tensor, m_p: float) -> None:
        """ψ_c ← normalise(m_p ψ_c + (1 − m_p) z̄_c) for n_c > 0; ``z: (N, D)``, ``labels: (N,)``."""
        sums = torch.zeros_like(self.prototypes)  # (K, D)
        sums.index_add_(0, labels, z.to(sums.dtype))
        counts = torch.bincount(labels, minlength=self.k).to(sums.dtype)  # (K,)
        mean = sums / counts.clamp_min(1.0)[:, None]  # (K, D)
        hit = counts > 0
        moved = F.normalize(m_p * self.prototypes[hit] + (1.0 - m_p) * mean[hit], dim=1)
        self.prototypes[hit] = moved  # momentum once a step, whatever n_c

    @torch.no_grad()
    def seed_prototypes_by_token_kmeans(
        self,
        z: torch.Tensor,
        tokens: torch.Tensor,
        candidates: torch.Tensor,
        generator: torch.Generator,
        iters: int = 20,
    ) -> None:
        """First step only: ψ from k-means of the encoder's input tokens ``(N, C·M·M)``
        (k-means++ draws from ``generator``, ``iters`` Lloyd steps, class 0 the positives'
        cluster); ψ_c is the normalised mean query of cluster c, ``class_prior`` the clusters'
        shares of the ambiguous tokens (kept by ``assign_labels``; docs/learning.md)."""
        if bool(self.prototypes_seeded) or len(z) == 0:
            return
        x = token_space(tokens.to(z.dtype))
        positive = candidates.sum(dim=1) == 1  # (N,)
        amb = ~positive if bool((~positive).any()) else torch.ones_like(positive)
        xa = x[amb]
        first = x[positive].mean(dim=0) if bool(positive.any()) else xa[0]
        centres = [first]
        for _ in range(1, self.k):
            d2 = torch.cdist(xa, torch.stack(centres)).min(dim=1).values ** 2  # (A,)
            pick = torch.multinomial(d2 + 1e-12, 1, generator=generator)  # (1,)
            centres.append(xa[int(pick)])
        mu = torch.stack(centres)  # (K, C·M·M)
        for _ in range(iters):
            lab = torch.cdist(xa, mu).argmin(dim=1)  # (A,)
            sums = torch.zeros_like(mu).index_add_(0, lab, xa)
            counts = torch.bincount(lab, minlength=self.k).to(mu.dtype)
            if bool(positive.any()):
                sums[0] += x[positive].sum(dim=0)
                counts[0] += float(positive.sum())
            keep = counts > 0  # an empty cluster keeps its centre
            mu[keep] = sums[keep] / counts[keep, None]
        lab = torch.cdist(xa, mu).argmin(dim=1)
        psi = torch.zeros_like(self.prototypes).index_add_(0, lab, z[amb])
        if bool(positive.any()):
            psi[0] += z[positive].sum(dim=0)
        empty = psi.norm(dim=1) == 0
        psi[empty] = self.prototypes[empty]
        self.prototypes.copy_(F.normalize(psi, dim=1))
        share = torch.bincount(lab, minlength=self.k).to(psi.dtype) / max(len(xa), 1)
        share = share.clamp_min(1.0 / (100 * self.k))  # no class is given nothing
        self.class_prior.copy_(share / share.sum())
        self.prototypes_seeded.fill_(True)

    @torch.no_grad()
    def prototype_labels(self, z: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """ξ of eq. (8) as an index: ``argmax_c z·ψ_c`` within the candidate set, ``(N,)``."""
        return masked_argmax(z @ self.prototypes.T, candidates)

    @torch.no_grad()
    def assign_labels(
        self, z: torch.Tensor, candidates: torch.Tensor, eps: float = SINKHORN_EPS, iters: int = 3
    ) -> torch.Tensor:
        """ξ as an index, balanced: the ambiguous queries (more than one candidate) of the
        batch are shared among the classes in the proportions ``class_prior`` by a few
        Sinkhorn-Knopp iterations on exp(z·ψ / ε), then each takes its largest share; the
        positives keep the plain argmax. ``(N,)``."""
        labels = self.prototype_labels(z, candidates)
        amb = candidates.sum(dim=1) > 1
        if int(amb.sum()) < self.k:
            return labels
        plan = sinkhorn(z[amb] @ self.prototypes.T, candidates[amb], self.class_prior, eps, iters)
        labels[amb] = masked_argmax(plan, candidates[amb])
        return labels


def token_space(tokens: torch.Tensor) -> torch.Tensor:
    """Input tokens ``(N, F)`` in the space of the token k-means: heavy tails (tree tops, Σ)
    compressed by sign(x)·log(1 + |x|)."""
    return torch.sign(tokens) * torch.log1p(tokens.abs())


def sinkhorn(
    scores: torch.Tensor, candidates: torch.Tensor, prior: torch.Tensor, eps: float, iters: int
) -> torch.Tensor:
    """Transport plan ``(N, K)`` ∝ exp(scores / ε) on the candidates whose rows sum to 1 and
    whose class totals are ∝ ``prior`` (N · prior at convergence); alternating column and row
    scalings in the log domain, ending on the rows."""
    log_q = (scores / eps).masked_fill(candidates <= 0, float("-inf"))  # (N, K)
    log_r = prior.clamp_min(1e-12).log()  # (K,)
    for _ in range(iters):
        col = torch.logsumexp(log_q, dim=0)  # (K,)
        log_q = log_q + (log_r - torch.where(torch.isfinite(col), col, 0.0))[None]
        row = torch.logsumexp(log_q, dim=1, keepdim=True)  # (N, 1)
        log_q = log_q - torch.where(torch.isfinite(row), row, 0.0)
    return log_q.exp()
