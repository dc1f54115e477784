"""A toy disambiguation: positives from one cluster, unlabeled samples from three.

K = 3; the positives' own cluster (A) must go to class 0 with them, the two other clusters to
classes 1 and 2 (either way round). Any encoder module works: here an MLP over the feature
vector, and each "window" is 16 samples, both views the sample plus a little noise.
"""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F
from torch import nn

from terracld.config import LearningConfig
from terracld.learning.pico import LabelDisambiguation
from terracld.learning.pseudo_labels import PseudoLabelStore
from terracld.learning.step import StepParams, train_step


class MLP(nn.Module):
    def __init__(self, d_in: int, d: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_in, 32), nn.ReLU(), nn.Linear(32, d))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.net(x), dim=-1)


def test_toy_problem_is_disambiguated() -> None:
    g = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    k, n, d_in, t, b = 3, 24, 4, 16, 4
    count = n * n  # samples, one per cell of a 24 x 24 "map"
    means = 2.0 * torch.eye(3, d_in)
    cluster = torch.randint(0, 3, (count,), generator=g)
    x = means[cluster] + 0.4 * torch.randn(count, d_in, generator=g)  # (S, 4)
    positive = (cluster == 0) & (torch.rand(count, generator=g) < 0.5)
    cand = torch.ones(count, k)
    cand[positive] = torch.tensor([1.0, 0.0, 0.0])
    cells = torch.stack([torch.arange(count) // n, torch.arange(count) % n], dim=1)  # (S, 2)

    store = PseudoLabelStore(cand.view(1, n, n, k))
    core = LabelDisambiguation(MLP(d_in, 8), dim=8, k=k, queue_size=256, classifier_hidden=16)
    opt = torch.optim.SGD([p for p in core.parameters() if p.requires_grad], lr=0.1, momentum=0.9)
    learning = LearningConfig(loss="sum")  # m_p 0.99, τ 0.07, λ 0.5: the paper's
    for epoch in range(30):
        params = StepParams(
            learning, patch=1, m_theta=0.99, m_l=0.5, warmup=epoch < 5, seeded=epoch >= 2
        )
        perm = torch.randperm(count, generator=g)
        for s in range(0, count - t * b + 1, t * b):
            idx = perm[s : s + t * b]
            xs = x[idx].view(b, t, d_in)
            noise = 0.05 * torch.randn((b, 2, t, d_in), generator=g)
            batch = {
                "views": xs[:, None] + noise,  # (B, 2, T, 4)
                "token_index": torch.arange(t).expand(b, 2, t),
                "candidates": cand[idx].view(b, t, k),
                "centres": cells[idx].view(b, t, 2),
                "valid": torch.ones(b, t, dtype=torch.bool),
            }
            rows = torch.zeros(b, dtype=torch.long)
            loss, _ = train_step(core, core, store, batch, rows, params, tokenize=lambda v: v)
            opt.zero_grad()
            loss.backward()
            opt.step()
            # positives keep pseudo label class 0 for the whole run
            y = store.gather(torch.zeros(int(positive.sum()), dtype=torch.long), cells[positive])
            assert torch.equal(y, torch.tensor([[1.0, 0.0, 0.0]]).expand_as(y))

    with torch.no_grad():
        pred = core.classifier(core.encoder_q(x)).argmax(dim=1)  # (S,)
    unlabeled = ~positive
    best = 0.0
    for a, c in itertools.permutations([1, 2]):
        target = torch.tensor([0, a, c])[cluster]
        best = max(best, float((pred[unlabeled] == target[unlabeled]).float().mean()))
    assert best >= 0.95
    assert bool((pred[positive] == 0).all())
