"""L_cont's log-sum-exp over the bank: the tiled function against plain autograd, as ratios.

One training step's shape at the paper's settings: 3 200 anchors (32 windows × 100 tokens)
against 85 120 bank entries (the queue of 81 920 and the batch's keys), D = 32. Times the
value and gradient of ``bank_logsumexp`` and of ``torch.logsumexp`` over the whole logit
matrix (1 GB of logits, ~3 GB at its peak), checks they agree, and prints both and their
ratio; then the two sweeps the tiled form is built from (``exp`` and ``exp2`` of one tile) to
show why it computes in base 2.

    .venv/bin/python benchmarks/contrastive_speed.py [--anchors 3200] [--bank 85120] [--reps 3]
"""

from __future__ import annotations

import argparse
import time

import torch
import torch.nn.functional as F

from terracld.learning.contrastive import BLOCK, CHUNK, bank_logsumexp


def best_of(reps: int, fn) -> float:
    fn()  # warm the allocator
    times = []
    for _ in range(reps):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--anchors", type=int, default=3200)
    ap.add_argument("--bank", type=int, default=85120)
    ap.add_argument("--dim", type=int, default=32)
    ap.add_argument("--tau", type=float, default=0.07)
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    torch.manual_seed(0)
    q = F.normalize(torch.randn(a.anchors, a.dim), dim=1).requires_grad_(True)
    bank = F.normalize(torch.randn(a.bank, a.dim), dim=1)
    w = torch.rand(a.anchors)  # an upstream gradient

    def tiled():
        return torch.autograd.grad((bank_logsumexp(q, bank, a.tau) * w).sum(), q)[0]

    def plain():
        lse = torch.logsumexp(q @ bank.T / a.tau, dim=1)
        return torch.autograd.grad((lse * w).sum(), q)[0]

    g_tiled, g_plain = tiled(), plain()
    err = float((g_tiled - g_plain).abs().max() / g_plain.abs().max())
    t_tiled, t_plain = best_of(a.reps, tiled), best_of(a.reps, plain)
    print(
        f"{a.anchors} anchors x {a.bank} bank entries x D {a.dim}, "
        f"threads {torch.get_num_threads()}"
    )
    print(f"tiled bank_logsumexp : {t_tiled:.3f} s (value and gradient)")
    print(f"plain autograd       : {t_plain:.3f} s")
    print(f"tiled / plain        : {t_tiled / t_plain:.2f}  (gradients agree to {err:.1e})")
    tile = torch.rand(CHUNK, BLOCK) * 28 - 14  # one tile of logits, |q·b/τ| ≤ 1/τ
    out = torch.empty_like(tile)
    n = -(-a.anchors // CHUNK) * -(-a.bank // BLOCK)  # tiles a step
    t_exp = best_of(a.reps, lambda: [torch.exp(tile, out=out) for _ in range(n)])
    t_exp2 = best_of(a.reps, lambda: [torch.exp2(tile, out=out) for _ in range(n)])
    print(f"exp2 / exp of a step's {n} tiles: {t_exp2 / t_exp:.2f} ({t_exp2:.3f} / {t_exp:.3f} s)")


if __name__ == "__main__":
    main()
