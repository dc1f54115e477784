"""One training step of the label disambiguation (paper III-D), on a batch of windows.

Order within a step:

1. query z_q and classifier logits from view 1; momentum update of f_k, then keys z_k from
   view 2; both aligned to the original patch order by ``token_index``;
2. masked predicted labels ỹ_q = argmax(softmax(f_c(z_q)) · y) (eq. 5) on the valid tokens;
3. prototypes updated with the queries of each predicted label (eq. 7, all ranks' queries);
4. pseudo labels y_n updated (eq. 9) toward ξ, the batch's balanced assignment to the
   prototypes within the candidate sets (eq. 8 balanced by Sinkhorn to the class prior,
   ``LabelDisambiguation.assign_labels``; also ỹ in the warm-up);
5. L_cls against the updated y_n (eq. 10), L_cont of the queries against this rank's keys and
   the queue (eq. 6), L_sum = L_cls + λ L_cont (eq. 11);
6. the keys of all ranks and their predicted labels enqueued (FIFO).

During the warm-up epochs (PiCO's ``prot_start``) L_cont has only the query's own key as
positive (MoCo's InfoNCE), ỹ is the prototype argmax and y_n is not updated; once the
prototypes are seeded L_cls fits f_c to the prototype argmax ξ instead of y_n, and each key's
first y_n update after the warm-up takes ξ outright (``PseudoLabelStore.update``).

With ``loss="cont"`` the predicted labels of step 2 are the prototype argmax; ``loss="cls"``
skips L_cont.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from terracld.config import LearningConfig
from terracld.learning import schedule
from terracld.learning.classification import classification_loss
from terracld.learning.contrastive import TAU, contrastive_loss, instance_contrastive_loss
from terracld.learning.pico import LabelDisambiguation, masked_argmax
from terracld.learning.pseudo_labels import PseudoLabelStore
from terracld.model.windows import patchify

Gather = Callable[[torch.Tensor], torch.Tensor]

PROTOTYPE_SEED_EPOCH = 2  # the epoch at whose first step ψ is seeded from the data, then updated
M_P = 0.99  # m_p, the prototypes' momentum (the paper's)
LAMBDA = 0.5  # λ, the weight of L_cont in L_sum (the paper's)


@dataclass(frozen=True)
class StepParams:
    """What a step reads: the ``learning`` settings (``loss``, ``seed``), the patch side M, the
    values of the schedules at the step's epoch (:meth:`at_epoch`) and the paper's constants."""

    learning: LearningConfig
    patch: int  # M
    m_theta: float  # key-encoder momentum of eq. (4) at this epoch
    m_l: float  # pseudo-label momentum of eq. (7) at this epoch
    m_p: float = M_P
    tau: float = TAU
    lam: float = LAMBDA
    warmup: bool = False  # PiCO's epochs before prot_start: instance positives
    seeded: bool = True  # prototypes may be seeded / updated (False: early warm-up)

    @classmethod
    def at_epoch(
        cls, learning: LearningConfig, patch: int, epoch: int, total_steps: int
    ) -> StepParams:
        """The parameters of every step of ``epoch`` in a run of ``total_steps`` steps."""
        lc = learning
        return cls(
            learning=lc,
            patch=patch,
            m_theta=schedule.key_momentum(schedule.M_THETA, schedule.M_THETA_HORIZON, total_steps),
            m_l=schedule.m_l_at(
                epoch,
                schedule.M_L_START,
                schedule.M_L_DECAY_START,
                lc.epochs,
                schedule.M_L_END,
                schedule.M_L_POWER,
            ),
            warmup=epoch < lc.warmup_epochs,
            seeded=epoch >= PROTOTYPE_SEED_EPOCH,
        )


def align(z: torch.Tensor, token_index: torch.Tensor) -> torch.Tensor:
    """Reorder ``z: (B, T, D)`` of one view into the original patch order; ``token_index:
    (B, T)`` is the original patch held at each of the view's token positions."""
    inverse = token_index.argsort(dim=1)  # (B, T): view position of each original patch
    return z.gather(1, inverse[..., None].expand(-1, -1, z.shape[-1]))


def seed_prototypes(
    core: LabelDisambiguation,
    q: torch.Tensor,
    x: torch.Tensor,
    cand: torch.Tensor,
    p: StepParams,
    gather: Gather = lambda t: t,
) -> None:
    """Seed ψ and the class prior by k-means of the input tokens from this rank's queries
    ``q: (N, D)``, their input tokens ``x: (N, C*M*M)`` and candidate sets, gathered over ranks."""
    draws = torch.Generator(device=q.device).manual_seed(p.learning.seed)
    core.seed_prototypes_by_token_kmeans(gather(q), gather(x), gather(cand), draws)


@torch.no_grad()
def seed_from_batches(
    core: LabelDisambiguation,
    batches: Iterable[dict[str, torch.Tensor]],
    p: StepParams,
    gather: Gather = lambda t: t,
    tokenize: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> int:
    """Seed ψ from the first views of several batches at once (``trainer.SEED_WINDOWS``):
    the queries, input tokens and candidate sets of every valid token, as
    :func:`train_step` would see them one batch at a time. Returns the tokens used."""
    if tokenize is None:
        tokenize = lambda v: patchify(v, p.patch)  # noqa: E731
    qs, xs, cands = [], [], []
    for batch in batches:
        tokens = tokenize(batch["views"][:, 0])  # (B, T, C*M*M)
        order, valid = batch["token_index"][:, 0], batch["valid"]
        z, _ = core(tokens)
        qs.append(align(z, order)[valid])
        xs.append(align(core.token_input(tokens), order)[valid])
        cands.append(batch["candidates"][valid])
    if not qs:
        return 0
    seed_prototypes(core, torch.cat(qs), torch.cat(xs), torch.cat(cands), p, gather)
    return sum(len(q) for q in qs)


def train_step(
    learner: torch.nn.Module,
    core: LabelDisambiguation,
    store: PseudoLabelStore,
    batch: dict[str, torch.Tensor],
    rows: torch.Tensor,
    p: StepParams,
    gather: Gather = lambda t: t,
    tokenize: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Loss of one batch (to back-propagate) and its parts for logging.

    ``learner`` is ``core`` or its DistributedDataParallel wrapper; ``rows: (B,)`` the
    store's key-frame rows of the windows; ``gather`` concatenates a tensor over ranks.
    ``tokenize`` turns one view into tokens (default ``patchify`` with M = ``p.patch``)."""
    if tokenize is None:
        tokenize = lambda v: patchify(v, p.patch)  # noqa: E731
    views = batch["views"]  # (B, 2, C, W*M, W*M)
    token_index = batch["token_index"]  # (B, 2, T)
    tokens_q = tokenize(views[:, 0])  # (B, T, C*M*M)
    z_q, logits = learner(tokens_q)  # (B, T, D), (B, T, K)
    z_q, logits = align(z_q, token_index[:, 0]), align(logits, token_index[:, 0])
    core.momentum_update_key_encoder(p.m_theta)
    z_k = align(core.encode_keys(tokenize(views[:, 1])), token_index[:, 1])

    valid = batch["valid"]  # (B, T)
    q, lo, k = z_q[valid], logits[valid], z_k[valid]  # (N, D), (N, K), (N, D)
    cand = batch["candidates"][valid]  # (N, K)
    cells = batch["centres"][valid]  # (N, 2)
    cell_rows = rows[:, None].expand_as(valid)[valid]  # (N,)

    lc = p.learning
    if p.seeded and not bool(core.prototypes_seeded):  # unless the trainer seeded first
        with torch.no_grad():
            x = align(core.token_input(tokens_q), token_index[:, 0])[valid]  # (N, C*M*M)
        seed_prototypes(core, q.detach(), x, cand, p, gather)

    def prototype_labels() -> torch.Tensor:  # (N,) ξ as an index, eq. (8) balanced
        return core.assign_labels(q.detach(), cand)

    by_classifier = masked_argmax(F.softmax(lo.detach(), dim=1) * cand, cand)  # (N,), eq. (5)
    by_prototypes = prototype_labels()
    pred = by_prototypes if lc.loss == "cont" or p.warmup else by_classifier
    if p.seeded:
        core.update_prototypes(gather(q.detach()), gather(pred), p.m_p)
    xi = F.one_hot(prototype_labels(), core.k).float()  # (N, K), eq. (8)
    amb = cand.sum(dim=1) > 1  # (N,) positives' y_n is fixed: one-hot class 0
    if p.seeded and not p.warmup:
        store.update(gather(cell_rows[amb]), gather(cells[amb]), gather(xi[amb]), p.m_l)

    stats: dict[str, float] = {}
    if len(cand):
        stats["positives"] = float((cand.sum(dim=1) == 1).float().mean())
    loss = q.sum() * 0.0
    y_n = store.gather(cell_rows, cells, cand)  # (N, K)
    target = xi if p.warmup and p.seeded else y_n  # (N, K)
    if bool(amb.any()):  # how far the ambiguous tokens' y_n has left uniform (1/K)
        stats["yn_max"] = float(y_n[amb].max(dim=1).values.mean())
        stats["pred0"] = float((pred[amb] == 0).float().mean())
        stats["agree"] = float((by_classifier[amb] == by_prototypes[amb]).float().mean())
    if lc.loss in ("sum", "cls") and len(lo):
        l_cls = classification_loss(lo, target)
        loss = loss + l_cls
        stats["l_cls"] = float(l_cls.detach())
    if lc.loss in ("sum", "cont") and len(q):
        queue, queue_labels = core.queue_bank()
        bank = torch.cat([k, queue])  # (N + L, D)
        bank_labels = torch.cat([pred, queue_labels])  # (N + L,)
        if p.warmup:
            l_cont = instance_contrastive_loss(q, k, bank, p.tau)
        else:
            l_cont = contrastive_loss(q, pred, bank, bank_labels, p.tau, core.k)
        loss = loss + (p.lam if lc.loss == "sum" else 1.0) * l_cont
        stats["l_cont"] = float(l_cont.detach())
    core.dequeue_and_enqueue(gather(k), gather(pred))
    stats["loss"] = float(loss.detach())
    return loss, stats
