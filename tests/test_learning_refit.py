"""The prototypes refitted to the trained encoder (learning/refit.py)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from terracld.learning.pico import LabelDisambiguation
from terracld.learning.predict import tiling_geometry
from terracld.learning.refit import (
    consensus_refit,
    key_frame_tokens,
    medoid,
    partition,
    refit_prototypes,
)
from test_learning_predict import C, M, N, W, learner

D = 8


def embeddings(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Unit embeddings of four kinds of terrain on four axes: ground (80 %, a tenth of it
    driven), tall grass (12 %), trees (5 %) and bushes (3 %); their kinds and the positives."""
    g = torch.Generator().manual_seed(seed)
    kind = torch.cat([torch.full((n,), c) for c, n in enumerate((1600, 240, 100, 60))])
    z = F.normalize(torch.eye(D)[kind] + 0.15 * torch.randn(len(kind), D, generator=g), dim=1)
    positive = (kind == 0) & (torch.rand(len(kind), generator=g) < 0.1)
    return z, kind, positive


def purity(labels: torch.Tensor, kind: torch.Tensor) -> list[tuple[int, float]]:
    """Per kind: its majority class and the share of that class's tokens that are this kind."""
    out = []
    for c in range(int(kind.max()) + 1):
        major = int(labels[kind == c].mode().values)
        out.append((major, float((kind[labels == major] == c).float().mean())))
    return out


def test_refit_gives_the_rare_bushes_a_class_the_seeded_shares_left_out() -> None:
    z, kind, positive = embeddings()
    # As trained: a seeding that found two ground looks, the grass and the trees, no bushes,
    # and the balanced assignment that keeps its shares (learning/pico.py)
    core = LabelDisambiguation(torch.nn.Identity(), dim=D, k=4, queue_size=8)
    seeded = torch.eye(D)[[0, 1, 2, 0]] + 0.05 * torch.eye(D)[3] * torch.arange(4.0)[:, None]
    core.prototypes.copy_(F.normalize(seeded, dim=1))
    core.class_prior.copy_(torch.tensor([0.45, 0.12, 0.05, 0.38]))
    cand = torch.ones(len(z), 4)
    cand[positive] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    balanced = core.assign_labels(z, cand, eps=0.05)
    _, bush_purity = purity(balanced, kind)[3]
    assert bush_purity < 0.5  # the bushes share a class with other terrain

    psi = refit_prototypes(z, positive, 4, torch.Generator().manual_seed(0))
    labels = partition(z, positive, psi)
    assert bool((labels[positive] == 0).all())  # positives stay class 0
    classes = [c for c, share in purity(labels, kind)]
    assert classes[0] == 0 and len(set(classes)) == 4  # every kind a class of its own
    assert all(share > 0.95 for _, share in purity(labels, kind))
    assert torch.allclose(psi.norm(dim=1), torch.ones(4), atol=1e-5)


def test_the_medoid_leaves_out_the_odd_partition() -> None:
    rng = np.random.default_rng(0)
    typical = rng.integers(0, 4, 500)
    near = typical.copy()
    near[:20] = (near[:20] + 1) % 4  # the same partition, 4 % of it moved
    relabelled = (typical + 2) % 4  # the same partition under other class numbers
    odd = rng.integers(0, 4, 500)
    assert medoid([odd, typical, near, relabelled]) in (1, 2, 3)
    assert medoid([typical, odd, odd.copy()]) in (1, 2)  # two alike outvote one


def test_consensus_refit_is_reproducible_and_keeps_one_of_its_draws() -> None:
    z, _, positive = embeddings(1)
    a = consensus_refit(z, positive, 4, torch.Generator().manual_seed(3), restarts=5)
    b = consensus_refit(z, positive, 4, torch.Generator().manual_seed(3), restarts=5)
    assert torch.equal(a, b)
    g = torch.Generator().manual_seed(3)
    draws = [refit_prototypes(z, positive, 4, g) for _ in range(5)]
    assert any(torch.equal(a, d) for d in draws)


def test_key_frame_tokens_are_the_observed_token_centres_once_each() -> None:
    core = learner()
    stride = 2
    rng = np.random.default_rng(0)
    f = rng.normal(size=(C, N, N)).astype(np.float32)
    f[-1] = (rng.random((N, N)) < 0.7).astype(np.float32)  # the observed mask
    pos = np.zeros((N, N), bool)
    pos[5:9, 5:9] = True
    z, positive = key_frame_tokens(core, [f, f], [pos, pos], M, W, stride)
    centres = tiling_geometry(N, M, W, stride).token_centres().reshape(-1, 2)
    centres = centres[centres[:, 0] >= 0]
    i, j = centres[:, 0].numpy(), centres[:, 1].numpy()
    assert len(np.unique(i * N + j)) == len(i)  # each computed cell is one token's centre
    seen = f[-1][i, j] > 0
    assert len(z) == 2 * int(seen.sum())
    assert int(positive.sum()) == 2 * int((pos[i, j] & seen).sum())
    assert torch.allclose(z.norm(dim=1), torch.ones(len(z)), atol=1e-5)
