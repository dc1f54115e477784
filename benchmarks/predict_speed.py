"""Dense prediction of one 200 x 200 feature map at the paper's configuration, with a breakdown.

Every shifted window of the tiling in one batched pass (chunks of ``learning.predict_chunk``
windows); the linear embedding by one convolution of the map (the fast path of
``learning/predict.py``). Reports the total and its parts (tiling + embedding, transformer
blocks, heads + scatter) for dense strides 1, 2 and 3, the plain crop path for comparison, and
torch.compile of the blocks where it helps.

    .venv/bin/python benchmarks/predict_speed.py [--threads 2] [--repeat 5] [--compile]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

from terracld.config import load_config
from terracld.learning.build import learner_args, make_learner
from terracld.learning.predict import (
    embed_tokens_by_conv,
    predict_probabilities,
    scatter_to_map,
    tiling_geometry,
    token_probabilities,
)


def best_ms(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return 1e3 * min(times)  # best of `repeat`: the machine is shared


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--compile", action="store_true", help="also time torch.compile'd blocks")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cfg = load_config(overrides=a.set)
    n, m, w, chunk = cfg.grid.n_cells, cfg.patch.m, cfg.patch.w, cfg.learning.predict_chunk
    torch.manual_seed(0)
    core = make_learner(**learner_args(cfg, in_channels=8)).eval()
    enc = core.encoder_q
    x = torch.randn(8, n, n)
    x[-1] = 1.0
    print(
        f"threads {a.threads}, map {n}x{n}x8, M {m}, W {w}, D {cfg.model.dim}, "
        f"depth {cfg.model.depth}, chunk {chunk} windows"
    )
    with torch.inference_mode():
        for stride in (1, 2, 3):
            geo = tiling_geometry(n, m, w, stride)
            e = embed_tokens_by_conv(enc, x, geo)
            z = torch.cat([enc.forward_embedded(c) for c in e.split(chunk)])
            probs = token_probabilities(core, z, "classifier", cfg.learning.tau)
            t_embed = best_ms(lambda g=geo: embed_tokens_by_conv(enc, x, g), a.repeat)
            t_blocks = best_ms(
                lambda e=e: [enc.forward_embedded(c) for c in e.split(chunk)], a.repeat
            )
            t_head = best_ms(
                lambda z=z, g=geo: scatter_to_map(
                    token_probabilities(core, z, "classifier", cfg.learning.tau), g
                ).max(-1),
                a.repeat,
            )
            t_total = best_ms(
                lambda s=stride: predict_probabilities(core, x, m, w, s, chunk), a.repeat
            )
            print(
                f"stride {stride}: {geo.windows:4d} windows, {probs.shape[0] * probs.shape[1]:6d}"
                f" tokens | total {t_total:7.1f} ms = tiling+embedding {t_embed:6.1f}"
                f" + blocks {t_blocks:7.1f} + heads+scatter {t_head:5.1f}"
            )
        t_plain = best_ms(lambda: predict_probabilities(core, x, m, w, 1, chunk, fast=False), 2)
        print(f"stride 1, plain path (crops -> tokens -> linear): {t_plain:7.1f} ms")
        if a.compile:
            compiled = torch.compile(enc.forward_embedded, dynamic=False)
            geo = tiling_geometry(n, m, w, 1)
            e = embed_tokens_by_conv(enc, x, geo)
            t_c = best_ms(lambda: [compiled(c) for c in e.split(chunk)], a.repeat)
            print(f"stride 1, torch.compile'd blocks: {t_c:7.1f} ms")


if __name__ == "__main__":
    main()
