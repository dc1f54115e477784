"""Prototype seeding by k-means of the input tokens and the balanced (Sinkhorn) assignment of ξ
(learning/pico.py)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from terracld.learning.pico import LabelDisambiguation, sinkhorn


def clusters(sizes: list[int], d: int = 8, spread: float = 0.05, seed: int = 0) -> torch.Tensor:
    """Unit vectors in tight clusters around random directions, ``sum(sizes)`` rows."""
    g = torch.Generator().manual_seed(seed)
    centres = F.normalize(torch.randn(len(sizes), d, generator=g), dim=1)
    rows = [
        c + spread * torch.randn(n, d, generator=g) for c, n in zip(centres, sizes, strict=True)
    ]
    return F.normalize(torch.cat(rows), dim=1)


def learner(k: int, d: int = 8) -> LabelDisambiguation:
    torch.manual_seed(0)
    return LabelDisambiguation(nn.Identity(), dim=d, k=k, queue_size=4)


def test_sinkhorn_plan_has_the_prior_as_class_marginals() -> None:
    g = torch.Generator().manual_seed(1)
    scores = torch.randn(200, 4, generator=g)
    prior = torch.tensor([0.7, 0.2, 0.05, 0.05])
    plan = sinkhorn(scores, torch.ones(200, 4), prior, eps=0.5, iters=50)
    assert torch.allclose(plan.sum(dim=1), torch.ones(200), atol=1e-4)  # rows: one sample each
    assert torch.allclose(plan.sum(dim=0) / 200, prior, atol=1e-3)


def test_balanced_assignment_keeps_a_class_that_argmax_empties() -> None:
    # a prototype slightly off its cluster loses every query to its neighbour under argmax;
    # with a prior that gives it 30 % it gets its share back (the nearest 30 %)
    z = clusters([700, 300], spread=0.02)
    m = learner(2)
    m.prototypes.copy_(torch.stack([z[:700].mean(0), -z[:700].mean(0)]))
    m.prototypes.copy_(F.normalize(m.prototypes, dim=1))
    m.class_prior.copy_(torch.tensor([0.7, 0.3]))
    cand = torch.ones(len(z), 2)
    assert int((m.prototype_labels(z, cand) == 1).sum()) < 30
    lab = m.assign_labels(z, cand, eps=0.05, iters=10)
    assert 0.25 < float((lab == 1).float().mean()) < 0.35
    pos = cand.clone()
    pos[:5] = torch.tensor([1.0, 0.0])  # positives keep their one candidate
    assert (m.assign_labels(z, pos, eps=0.05)[:5] == 0).all()


def test_token_seeding_takes_the_partition_of_the_encoders_input() -> None:
    # the queries do not tell the rare group apart (an untrained encoder), the tokens do
    g = torch.Generator().manual_seed(3)
    z = clusters([300, 630], spread=0.08)
    tokens = torch.cat([torch.zeros(300, 5), torch.zeros(600, 5), torch.full((30, 5), 4.0)])
    tokens = tokens + 0.1 * torch.randn(930, 5, generator=g)
    tokens[300:900, 0] += 2.0  # a second ground look
    cand = torch.ones(930, 3)
    cand[:300] = torch.tensor([1.0, 0.0, 0.0])  # positives
    m = learner(3)
    m.seed_prototypes_by_token_kmeans(z, tokens, cand, torch.Generator().manual_seed(0))
    assert bool(m.prototypes_seeded)
    assert torch.allclose(m.prototypes.norm(dim=1), torch.ones(3))
    prior = sorted(m.class_prior.tolist())
    # the ambiguous queries' shares: 600 of the second look, 30 of the rare group, none of class 0
    assert abs(prior[-1] - 600 / 630) < 0.02 and abs(prior[-2] - 30 / 630) < 0.02
    assert float(m.class_prior[0]) < 0.02  # class 0 = the positives' own cluster
    seeded = m.prototypes.clone()
    m.seed_prototypes_by_token_kmeans(z, -tokens, cand, torch.Generator().manual_seed(0))
    assert torch.equal(m.prototypes, seeded)  # first step only
