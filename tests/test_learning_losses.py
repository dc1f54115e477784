"""Each loss equals a hand computation on tiny inputs; schedules hit their end points."""

from __future__ import annotations

import itertools
import math

import torch
import torch.nn.functional as F

from terracld.learning.classification import classification_loss
from terracld.learning.contrastive import bank_logsumexp, contrastive_loss
from terracld.learning.schedule import lr_at, m_l_at


def test_contrastive_equals_hand_computation() -> None:
    q = F.normalize(torch.tensor([[1.0, 0.0], [0.6, 0.8]]), dim=1)
    bank = F.normalize(torch.tensor([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]), dim=1)
    q_labels = torch.tensor([0, 1])
    bank_labels = torch.tensor([0, 1, 0])
    tau = 0.5
    expect = 0.0
    for i in range(2):
        s = [float(q[i] @ bank[j]) / tau for j in range(3)]
        denom = sum(math.exp(v) for v in s)
        pos = [j for j in range(3) if bank_labels[j] == q_labels[i]]
        expect += -sum(math.log(math.exp(s[j]) / denom) for j in pos) / len(pos)
    got = contrastive_loss(q, q_labels, bank, bank_labels, tau, num_classes=2)
    assert abs(float(got) - expect / 2) < 1e-5


def test_contrastive_gradient_matches_plain_autograd() -> None:
    torch.manual_seed(0)
    q = F.normalize(torch.randn(7, 4), dim=1).requires_grad_(True)
    bank = F.normalize(torch.randn(11, 4), dim=1)
    q_labels = torch.randint(0, 3, (7,))
    bank_labels = torch.cat([q_labels, torch.randint(0, 3, (4,))])
    got = contrastive_loss(q, q_labels, bank, bank_labels, 0.07, 3, chunk=3)
    (g_got,) = torch.autograd.grad(got, q)
    logits = q @ bank.T / 0.07  # (7, 11)
    pos = (q_labels[:, None] == bank_labels[None]).float()
    log_prob = logits - torch.logsumexp(logits, dim=1, keepdim=True)
    ref = (-(log_prob * pos).sum(1) / pos.sum(1)).mean()
    (g_ref,) = torch.autograd.grad(ref, q)
    assert torch.allclose(got, ref, atol=1e-5)
    assert torch.allclose(g_got, g_ref, atol=1e-4)


def test_bank_logsumexp_chunks_agree() -> None:
    q = F.normalize(torch.randn(10, 3), dim=1)
    bank = F.normalize(torch.randn(6, 3), dim=1)
    ref = torch.logsumexp(q @ bank.T / 0.3, dim=1)
    for chunk, block in ((1, 1), (4, 4), (100, 5), (3, 100)):
        assert torch.allclose(bank_logsumexp(q, bank, 0.3, chunk, block), ref, atol=1e-5)
    small_tau = bank_logsumexp(q, bank, 0.01, 4, 4)  # 1/τ > 60: the shifted form
    assert torch.allclose(small_tau, torch.logsumexp(q @ bank.T / 0.01, dim=1), atol=1e-4)


def test_bank_logsumexp_gradient_over_tiles() -> None:
    """The gradient formed in the forward pass is autograd's, for any tiling and both forms."""
    torch.manual_seed(1)
    q = F.normalize(torch.randn(9, 32), dim=1).requires_grad_(True)
    bank = F.normalize(torch.randn(23, 32), dim=1)
    w = torch.randn(9)  # a non-uniform upstream gradient
    for tau in (0.07, 0.01):
        (g_ref,) = torch.autograd.grad((torch.logsumexp(q @ bank.T / tau, dim=1) * w).sum(), q)
        for chunk, block in ((2, 5), (9, 23), (4, 1000)):
            (g,) = torch.autograd.grad((bank_logsumexp(q, bank, tau, chunk, block) * w).sum(), q)
            assert torch.allclose(g, g_ref, rtol=1e-4, atol=1e-4 * float(g_ref.abs().max()))


def test_classification_equals_hand_computation() -> None:
    logits = torch.tensor([[2.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    y = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.5, 0.5]])
    expect = 0.0
    for i in range(2):
        z = sum(math.exp(v) for v in logits[i].tolist())
        expect += -sum(y[i, j] * math.log(math.exp(logits[i, j]) / z) for j in range(3))
    assert abs(float(classification_loss(logits, y)) - float(expect) / 2) < 1e-6


def test_schedules() -> None:
    assert lr_at(0, 0.02, 0.95) == 0.02
    assert abs(lr_at(2, 0.02, 0.95) - 0.02 * 0.9025) < 1e-12
    assert m_l_at(0, 0.99, 10, 50, 0.8, 2.0) == 0.99
    assert m_l_at(10, 0.99, 10, 50, 0.8, 2.0) == 0.99
    assert abs(m_l_at(49, 0.99, 10, 50, 0.8, 2.0) - 0.8) < 1e-12
    values = [m_l_at(e, 0.99, 10, 50, 0.8, 2.0) for e in range(10, 50)]
    assert all(a >= b for a, b in itertools.pairwise(values))
