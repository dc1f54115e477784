"""Queue FIFO order, unit-norm prototypes, the pseudo-label store."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from terracld.config import LearningConfig
from terracld.learning.pico import Classifier, LabelDisambiguation, masked_argmax
from terracld.learning.pseudo_labels import PseudoLabelStore
from terracld.learning.step import StepParams, train_step


class Unit(nn.Module):
    def __init__(self, d_in: int, d: int) -> None:
        super().__init__()
        self.lin = nn.Linear(d_in, d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.lin(x), dim=-1)


def learner(q: int = 5, k: int = 3, d: int = 4) -> LabelDisambiguation:
    torch.manual_seed(0)
    return LabelDisambiguation(Unit(6, d), dim=d, k=k, queue_size=q)


def step_params(m: float = 0.99, warmup: bool = False, **learning: object) -> StepParams:
    """The parameters of a test step on 1×1-cell tokens: every momentum ``m``, τ = 0.1, λ = 0.5,
    L_sum, unless ``learning`` sets the loss otherwise."""
    lc = LearningConfig.model_validate({"loss": "sum", **learning})
    return StepParams(lc, patch=1, m_theta=m, m_l=m, m_p=m, tau=0.1, lam=0.5, warmup=warmup)


def test_queue_is_fifo_with_wraparound() -> None:
    m = learner(q=5)
    assert m.queue_bank()[0].shape[0] == 0  # empty slots are not in the bank
    keys = F.normalize(torch.randn(8, 4), dim=1)
    labels = torch.arange(8)
    m.dequeue_and_enqueue(keys[:3], labels[:3])
    assert m.queue_labels.tolist() == [0, 1, 2, -1, -1] and int(m.queue_ptr) == 3
    m.dequeue_and_enqueue(keys[3:7], labels[3:7])  # wraps: 3, 4 at the end, 5, 6 at the start
    assert m.queue_labels.tolist() == [5, 6, 2, 3, 4] and int(m.queue_ptr) == 2
    assert torch.equal(m.queue[0], keys[5])
    m.dequeue_and_enqueue(keys, labels)  # more than Q: only the newest Q stay
    assert sorted(m.queue_labels.tolist()) == [3, 4, 5, 6, 7]
    bank, bank_labels = m.queue_bank()
    assert bank.shape == (5, 4) and torch.equal(bank_labels, m.queue_labels)


def test_prototypes_stay_unit_norm_and_match_eq7_for_one_sample() -> None:
    m = learner()
    for _ in range(20):
        z = F.normalize(torch.randn(16, 4), dim=1)
        m.update_prototypes(z, torch.randint(0, 3, (16,)), 0.9)
        assert torch.allclose(m.prototypes.norm(dim=1), torch.ones(3), atol=1e-6)
    before = m.prototypes.clone()
    z = F.normalize(torch.randn(1, 4), dim=1)
    m.update_prototypes(z, torch.tensor([2]), 0.9)
    expect = F.normalize(0.9 * before[2] + 0.1 * z[0], dim=0)  # eq. (7), one query
    assert torch.allclose(m.prototypes[2], expect, atol=1e-6)
    assert torch.equal(m.prototypes[:2], before[:2])  # classes without queries are unchanged


def test_momentum_update_of_key_encoder() -> None:
    m = learner()
    with torch.no_grad():
        m.encoder_q.lin.weight.add_(1.0)
    wk, wq = m.encoder_k.lin.weight.clone(), m.encoder_q.lin.weight.clone()
    m.momentum_update_key_encoder(0.99)
    assert torch.allclose(m.encoder_k.lin.weight, 0.99 * wk + 0.01 * wq)
    assert not m.encoder_k.lin.weight.requires_grad


def test_masked_argmax_stays_in_candidates() -> None:
    scores = torch.tensor([[0.1, 0.9, 0.5], [0.1, 0.9, 0.5]])
    cand = torch.tensor([[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    assert masked_argmax(scores, cand).tolist() == [0, 1]


def test_store_init_gather_update() -> None:
    cand = torch.ones(2, 3, 3, 4)
    cand[1, 0, 0] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    store = PseudoLabelStore(cand)
    rows = torch.tensor([1, 0, 0])
    cells = torch.tensor([[0, 0], [2, 1], [2, 1]])  # a cell twice: one update with mean ξ
    assert torch.allclose(store.gather(rows, cells)[0], torch.tensor([1.0, 0, 0, 0]))
    assert torch.allclose(store.gather(rows, cells)[1], torch.full((4,), 0.25))
    xi = torch.tensor([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0]])
    store.update(rows, cells, xi, 0.5)  # a key's first update takes ξ outright
    assert torch.allclose(store.gather(rows, cells)[1], torch.tensor([0.0, 0.5, 0.5, 0.0]))
    store.update(rows, cells, xi[[0, 0, 0]], 0.5)  # then eq. (7) with m_l
    assert torch.allclose(store.gather(rows, cells)[1], torch.tensor([0.5, 0.25, 0.25, 0.0]))
    assert torch.allclose(store.gather(rows, cells)[0], torch.tensor([1.0, 0, 0, 0]))
    assert torch.allclose(store.labels.sum(-1), torch.ones(2, 3, 3))


def test_store_counts_updates_per_key_outside_its_state() -> None:
    store = PseudoLabelStore(torch.ones(1, 3, 3, 2))
    assert "visits" not in store.state_dict()  # a log diagnostic, not checkpointed state
    assert store.visit_rate() == 0.0
    xi = torch.tensor([[1.0, 0.0]])
    for cell in ([0, 0], [0, 0], [0, 0], [1, 2]):  # one key three times, another once
        store.update(torch.zeros(1, dtype=torch.long), torch.tensor([cell]), xi, 0.9)
    assert store.visit_rate() == 2.0
    store.reset_visits()
    assert store.visit_rate() == 0.0


def test_classifier_fits_soft_labels_of_unit_embeddings_in_a_few_steps() -> None:
    """f_c sees √D·z: on raw unit vectors it needed ~100 SGD steps at the paper's lr."""
    torch.manual_seed(0)
    d, k = 32, 4
    centre = F.normalize(torch.randn(k, d), dim=1)
    cls = torch.randint(0, k, (512,))
    z = F.normalize(centre[cls] + 0.3 * torch.randn(512, d) / d**0.5, dim=1)  # (N, D) unit
    y = torch.full((512, k), 0.6 / (k - 1))
    y[torch.arange(512), cls] = 0.4  # soft targets, as y_n early in training
    f_c = Classifier(d, k, hidden=64)
    opt = torch.optim.SGD(f_c.parameters(), lr=0.02, momentum=0.9)
    for _ in range(25):
        loss = -(y * F.log_softmax(f_c(z), dim=1)).sum(dim=1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert (f_c(z).argmax(dim=1) == cls).float().mean() > 0.9


def test_step_with_no_valid_token_is_a_zero_loss() -> None:
    m = learner()
    store = PseudoLabelStore(torch.ones(1, 4, 4, 3))
    batch = {
        "views": torch.randn(2, 2, 4, 6),
        "token_index": torch.arange(4).expand(2, 2, 4),
        "candidates": torch.ones(2, 4, 3),
        "centres": torch.zeros(2, 4, 2, dtype=torch.long),
        "valid": torch.zeros(2, 4, dtype=torch.bool),
    }
    p = step_params()
    loss, _ = train_step(
        m, m, store, batch, torch.zeros(2, dtype=torch.long), p, tokenize=lambda v: v
    )
    loss.backward()
    assert float(loss.detach()) == 0.0 and not bool(m.prototypes_seeded)


def test_prototype_momentum_applies_once_a_step_however_many_queries() -> None:
    """Issue 12 (b): with hundreds of queries of a class in one step, m_p = 0.99 still keeps
    99 % of the old prototype (the per-query form m_p^{n_c} made it the batch mean)."""
    m = learner()
    before = m.prototypes.clone()
    target = F.normalize(-before[1], dim=0)  # far from the old prototype
    z = target.expand(500, -1)  # (500, D) queries of class 1
    m.update_prototypes(z, torch.full((500,), 1), 0.99)
    expect = F.normalize(0.99 * before[1] + 0.01 * target, dim=0)
    assert torch.allclose(m.prototypes[1], expect, atol=1e-6)
    assert float(m.prototypes[1] @ before[1]) > 0.9  # moved a little, not to the batch mean


def test_pseudo_labels_are_not_updated_during_the_warm_up() -> None:
    """Issue 12 (c): y_n stays at its initial value through the warm-up (PiCO's prot_start),
    f_c learns the prototype argmax meanwhile; after it, y_n moves."""
    torch.manual_seed(0)
    m = learner(q=64, k=3, d=4)
    store = PseudoLabelStore(torch.ones(1, 4, 4, 3))
    b, t = 2, 8
    batch = {
        "views": torch.randn(b, 2, t, 6),
        "token_index": torch.arange(t).expand(b, 2, t),
        "candidates": torch.ones(b, t, 3),
        "centres": torch.stack([torch.arange(16) // 4, torch.arange(16) % 4], 1).view(b, t, 2),
        "valid": torch.ones(b, t, dtype=torch.bool),
    }
    rows = torch.zeros(b, dtype=torch.long)
    before = store.labels.clone()
    for _ in range(3):
        loss, _ = train_step(
            m, m, store, batch, rows, step_params(0.9, warmup=True), tokenize=lambda v: v
        )
        assert float(loss.detach()) > 0.0
    assert torch.equal(store.labels, before)
    train_step(m, m, store, batch, rows, step_params(0.9, warmup=False), tokenize=lambda v: v)
    assert not torch.equal(store.labels, before)
    assert bool(store.started.all())
