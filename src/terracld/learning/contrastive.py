"""L_cont: the prototype-free supervised contrastive loss of paper eq. (6), as in PiCO.

For an anchor query z_q with predicted label ỹ, the contrast set is the bank of key
embeddings (this batch's keys, then the queue Q_e) with their predicted labels; the positives
A(x) are the bank entries whose label equals ỹ (the anchor's own key among them):

    L_cont(x) = −1/|A| Σ_{z⁺∈A} log( exp(z_q·z⁺/τ) / Σ_{z_j∈bank} exp(z_q·z_j/τ) )
              = logsumexp_j(z_q·z_j/τ) − z_q · (Σ_{z⁺∈A} z⁺) / (|A| τ).

The second form is computed: the positive term needs only the per-class sums of the bank
(K × D), and the log-sum-exp runs over tiles of anchors × bank entries with its gradient formed
in the same pass, so memory stays at one tile instead of ``N × len(bank)``. The bank carries no
gradient (keys come from the momentum encoder), as in MoCo and PiCO.
"""

from __future__ import annotations

import torch

_LOG2_E = 1.4426950408889634  # log₂(e): exp(x) = 2^(x log₂ e)
TAU = 0.07  # τ, the temperature of L_cont and of the prototypes' softmax (the paper's)
CHUNK, BLOCK = 2048, 512  # the default tile: anchors × bank entries (4 MB of float32)


class _BankLogSumExp(torch.autograd.Function):
    """``lse_i = logsumexp_j(q_i · b_j / τ)`` over tiles; gradient to ``q`` only.

    Rows of ``q`` and ``bank`` are unit vectors, so every logit lies in [−1/τ, 1/τ] and no max
    pass is needed (a constant shift of 1/τ for very small τ). The gradient, softmax @ bank / τ,
    is formed in the same pass and kept for ``backward``, which only scales it. The anchors are
    scaled by log₂(e)/τ so that the exponential is ``exp2``.
    """

    @staticmethod
    def forward(ctx, q: torch.Tensor, bank: torch.Tensor, tau: float, chunk: int, block: int):  # type: ignore[override]
        out = torch.empty(q.shape[0], dtype=q.dtype, device=q.device)  # (N,)
        grad = torch.empty_like(q)  # (N, D), d lse / d q
        # exp(1/τ) · L must stay finite: unshifted up to 1/τ = 60 (exp(60) = 1e26), else by 1/τ
        shift = 1.0 / tau if 1.0 / tau > 60.0 else 0.0
        bank_t = bank.T.contiguous()  # (D, L)
        for s in range(0, q.shape[0], chunk):
            qs = q[s : s + chunk] * (_LOG2_E / tau)  # (c, D): logits in base 2
            acc = q.new_zeros(qs.shape)  # (c, D): Σ_j p_j b_j
            total = q.new_zeros(qs.shape[0])  # (c,): Σ_j p_j
            for t in range(0, bank.shape[0], block):  # (c, block) tiles stay in cache
                p = qs @ bank_t[:, t : t + block]  # (c, b)
                if shift:
                    p.sub_(shift * _LOG2_E)
                p.exp2_()  # p_j = exp(q·b_j / τ − shift)
                acc.addmm_(p, bank[t : t + block])
                total += p.sum(dim=1)
            out[s : s + chunk] = total.log() + shift
            grad[s : s + chunk] = acc / (total[:, None] * tau)  # (c, D)
        ctx.save_for_backward(grad)
        return out

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):  # type: ignore[override]
        (grad,) = ctx.saved_tensors
        return grad * grad_out[:, None], None, None, None, None


def bank_logsumexp(
    q: torch.Tensor, bank: torch.Tensor, tau: float, chunk: int = CHUNK, block: int = BLOCK
):
    """``(N,)`` log-sum-exp of unit ``q: (N, D)`` against unit ``bank: (L, D)`` at τ, over
    tiles of ``chunk`` anchors × ``block`` bank entries."""
    return _BankLogSumExp.apply(q, bank.detach(), tau, chunk, block)


def contrastive_loss(
    q: torch.Tensor,
    q_labels: torch.Tensor,
    bank: torch.Tensor,
    bank_labels: torch.Tensor,
    tau: float,
    num_classes: int,
    chunk: int = CHUNK,
) -> torch.Tensor:
    """Mean of eq. (6) over the anchors that have at least one positive: unit queries
    ``q: (N, D)`` with labels ỹ_q ``q_labels: (N,)``, unit keys ``bank: (L, D)`` (no gradient)
    with ``bank_labels: (L,)``, temperature ``tau``, K = ``num_classes``."""
    bank = bank.detach()
    d = q.shape[1]
    sums = torch.zeros(num_classes, d, dtype=bank.dtype, device=bank.device)  # (K, D)
    sums.index_add_(0, bank_labels, bank)
    counts = torch.bincount(bank_labels, minlength=num_classes).to(bank.dtype)  # (K,)
    n_pos = counts[q_labels]  # (N,)
    has = n_pos > 0
    pos_mean = (q * sums[q_labels]).sum(dim=1) / (n_pos.clamp_min(1) * tau)  # (N,)
    lse = bank_logsumexp(q, bank, tau, chunk)  # (N,)
    per_anchor = lse - pos_mean
    if not bool(has.any()):
        return q.sum() * 0.0
    return per_anchor[has].mean()


def instance_contrastive_loss(
    q: torch.Tensor, k: torch.Tensor, bank: torch.Tensor, tau: float, chunk: int = CHUNK
) -> torch.Tensor:
    """The warm-up form (PiCO before ``prot_start``): each query's only positive is its key.
    ``q, k: (N, D)`` a query and its own key per row, ``bank: (L, D)`` the contrast set (which
    holds ``k``): ``mean_i [logsumexp_j(q_i·b_j/τ) − q_i·k_i/τ]`` (MoCo's InfoNCE)."""
    pos = (q * k.detach()).sum(dim=1) / tau  # (N,)
    return (bank_logsumexp(q, bank, tau, chunk) - pos).mean()
