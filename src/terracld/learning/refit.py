"""The prototypes refitted to the trained encoder (docs/learning.md).

``refit_prototypes`` runs eqs. (7)–(8) to their fixed point over the key frames' embeddings,
without the balancing: ξ = argmax_{c ∈ candidates} z·ψ_c (positives: class 0 only), then
ψ_c = the normalised mean of the embeddings of class c, repeated ``iters`` times (spherical
k-means with the positives fixed to class 0). ψ_0 starts at the positives' mean, ψ_1… at
k-means++ draws among the other tokens (generator seeded by ``learning.seed``). The map is then
predicted from the prototypes (``class_from = "prototypes"``).

``consensus_refit`` runs ``restarts`` draws and keeps the *medoid* partition, the one that
agrees best with the others (summed adjusted Rand index over a sample of the tokens).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from sklearn.metrics import adjusted_rand_score

from terracld.learning.pico import LabelDisambiguation
from terracld.learning.predict import token_embeddings
from terracld.limits import PREDICT_CHUNK

REFIT_FRAMES = 16  # key frames (spread) whose token embeddings the refit sees
REFIT_ITERS = 20  # Lloyd iterations of a refit draw
REFIT_RESTARTS = 5  # refit draws; the one agreeing best with the others is kept


@torch.no_grad()
def key_frame_tokens(
    core: LabelDisambiguation,
    features: Sequence[np.ndarray],  # each (C, n, n), last channel the observed mask
    positives: Sequence[np.ndarray],  # each (n, n) bool, the driven cells
    m: int,
    w: int,
    stride: int,
    chunk: int = PREDICT_CHUNK,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit embeddings ``(N, D)`` of the observed token centres of every frame at ``stride``
    (each such cell once), and whether each centre is a positive ``(N,)``."""
    zs, pos = [], []
    device = next(core.parameters()).device
    for f, p in zip(features, positives, strict=True):
        x = torch.from_numpy(np.ascontiguousarray(f)).to(device, torch.float32)
        z, geo = token_embeddings(core, x, m, w, stride, chunk)  # (B, W*W, D)
        centres = geo.token_centres().reshape(-1, 2)  # (B*W*W, 2)
        flat = z.reshape(-1, z.shape[-1])
        inside = centres[:, 0] >= 0
        i, j = centres[inside, 0], centres[inside, 1]
        seen = x[-1][i, j] > 0
        zs.append(flat[inside][seen].cpu())
        pos.append(torch.from_numpy(np.asarray(p, bool))[i[seen].cpu(), j[seen].cpu()])
    return torch.cat(zs), torch.cat(pos)


@torch.no_grad()
def refit_prototypes(
    z: torch.Tensor,  # (N, D) unit embeddings
    positive: torch.Tensor,  # (N,) bool
    k: int,
    generator: torch.Generator,
    iters: int = REFIT_ITERS,
) -> torch.Tensor:
    """``(K, D)`` unit prototypes: spherical k-means of ``z`` with the positives fixed to class
    0 (module docstring). A class left without tokens keeps its draw."""
    z = z.to(torch.float64)
    other = z[~positive] if bool((~positive).any()) else z
    first = z[positive].mean(dim=0) if bool(positive.any()) else other.mean(dim=0)
    psi = [F.normalize(first, dim=0)]
    for _ in range(1, k):  # k-means++ on the cosine distance
        d = (1.0 - (other @ torch.stack(psi).T).max(dim=1).values).clamp_min(0.0) ** 2  # (A,)
        pick = torch.multinomial(d + 1e-12, 1, generator=generator)
        psi.append(other[int(pick)])
    centres = torch.stack(psi)  # (K, D)
    for _ in range(iters):
        labels = (z @ centres.T).argmax(dim=1)
        labels[positive] = 0
        sums = torch.zeros_like(centres).index_add_(0, labels, z)
        filled = sums.norm(dim=1) > 0
        centres[filled] = F.normalize(sums[filled], dim=1)
    return centres.to(torch.float32)


def partition(z: torch.Tensor, positive: torch.Tensor, psi: torch.Tensor) -> torch.Tensor:
    """``(N,)`` class of each token under prototypes ``psi``, positives class 0 (eq. 8)."""
    labels = (z.to(psi) @ psi.T).argmax(dim=1)
    labels[positive] = 0
    return labels


@torch.no_grad()
def consensus_refit(
    z: torch.Tensor,
    positive: torch.Tensor,
    k: int,
    generator: torch.Generator,
    iters: int = REFIT_ITERS,
    restarts: int = REFIT_RESTARTS,
    sample: int = 20_000,
) -> torch.Tensor:
    """The :func:`medoid` of ``restarts`` draws of :func:`refit_prototypes` on ``sample`` tokens."""
    draws = [refit_prototypes(z, positive, k, generator, iters) for _ in range(restarts)]
    if restarts < 3:
        return draws[0]
    pick = torch.randperm(len(z), generator=generator)[:sample]
    return draws[medoid([partition(z[pick], positive[pick], psi).numpy() for psi in draws])]


def medoid(labels: Sequence[np.ndarray]) -> int:
    """Index of the partition with the largest summed adjusted Rand index with the others
    (ties: the first)."""
    n = len(labels)
    agree = np.zeros((n, n))
    for a in range(n):
        for b in range(a + 1, n):
            agree[a, b] = agree[b, a] = adjusted_rand_score(labels[a], labels[b])
    return int(agree.sum(axis=1).argmax())
