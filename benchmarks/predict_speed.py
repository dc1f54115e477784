"""Dense prediction of one 200 x 200 feature map at the paper's configuration, with a breakdown.

Every shifted window of the tiling in one batched pass (chunks of ``PREDICT_CHUNK`` windows,
``terracld/limits.py``); the linear embedding by one convolution of the map (the fast path of
``learning/predict.py``). Reports the total and its parts (tiling + embedding, transformer
blocks, heads + scatter) for dense strides 1, 2 and 3, the plain crop path for comparison, and
torch.compile of the blocks where it helps, ONNX Runtime where it is installed (``--onnx``;
not a dependency of terracld: ``.venv/bin/pip install onnxruntime==1.30.0 onnx==1.23.1
onnxscript==0.7.2`` to try it), and the floor that the attention alone sets at stride 1
(``--floor``: softmax(QKᵀ)V of every head of every window of all blocks, nothing else).

    .venv/bin/python benchmarks/predict_speed.py [--threads 2] [--repeat 5] [--compile]
        [--onnx] [--floor]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F

from terracld.config import load_config
from terracld.learning.build import learner_args, make_learner
from terracld.learning.contrastive import TAU
from terracld.learning.predict import (
    embed_tokens_by_conv,
    predict_probabilities,
    scatter_to_map,
    tiling_geometry,
    token_probabilities,
)
from terracld.limits import PREDICT_CHUNK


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
    ap.add_argument("--onnx", action="store_true", help="also time the blocks in ONNX Runtime")
    ap.add_argument("--floor", action="store_true", help="time the attention alone (stride 1)")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    cfg = load_config(overrides=a.set)
    n, m, w, chunk = cfg.grid.n_cells, cfg.patch.m, cfg.patch.w, PREDICT_CHUNK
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
            probs = token_probabilities(core, z, "classifier", TAU)
            t_embed = best_ms(lambda g=geo: embed_tokens_by_conv(enc, x, g), a.repeat)
            t_blocks = best_ms(
                lambda e=e: [enc.forward_embedded(c) for c in e.split(chunk)], a.repeat
            )
            t_head = best_ms(
                lambda z=z, g=geo: scatter_to_map(
                    token_probabilities(core, z, "classifier", TAU), g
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
        if a.onnx:
            print(f"stride 1, ONNX Runtime blocks: {onnx_ms(enc, n, m, w, x, chunk, a):7.1f} ms")
        if a.floor:
            print(
                f"stride 1, attention alone (floor): {attention_ms(cfg, n, m, w, chunk, a):7.1f} ms"
            )


def onnx_ms(enc, n: int, m: int, w: int, x: torch.Tensor, chunk: int, a) -> float:
    """The blocks exported to ONNX (TorchScript exporter, dynamic batch), run by ONNX Runtime."""
    import tempfile

    import numpy as np

    try:
        import onnxruntime as ort
    except ImportError:
        raise SystemExit(
            "--onnx: onnxruntime is not installed (see the module docstring)"
        ) from None

    class Blocks(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.enc = enc

        def forward(self, e: torch.Tensor) -> torch.Tensor:
            return self.enc.forward_embedded(e)

    e = embed_tokens_by_conv(enc, x, tiling_geometry(n, m, w, 1))
    with tempfile.TemporaryDirectory() as tmp:
        path = f"{tmp}/blocks.onnx"
        torch.onnx.export(
            Blocks().eval(),
            (e[:chunk],),
            path,
            input_names=["e"],
            output_names=["z"],
            dynamic_axes={"e": {0: "b"}, "z": {0: "b"}},
            dynamo=False,
        )
        options = ort.SessionOptions()
        options.intra_op_num_threads = a.threads
        session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    chunks = [c.numpy() for c in e.split(chunk)]
    z = np.concatenate([session.run(None, {"e": c})[0] for c in chunks])
    ref = torch.cat([enc.forward_embedded(c) for c in e.split(chunk)]).numpy()
    print(f"  ONNX Runtime vs torch: max |dz| {np.abs(z - ref).max():.1e}")
    return best_ms(lambda: [session.run(None, {"e": c}) for c in chunks], a.repeat)


def attention_ms(cfg, n: int, m: int, w: int, chunk: int, a) -> float:
    """softmax(QKᵀ/√d)V over every head of every stride-1 window, for all the blocks."""
    windows = tiling_geometry(n, m, w, 1).windows
    heads, hs = cfg.model.heads, cfg.model.dim // cfg.model.heads
    q = torch.randn(chunk, heads, w * w, hs)
    calls = cfg.model.depth * -(-windows // chunk)
    return calls * best_ms(lambda: F.scaled_dot_product_attention(q, q, q), a.repeat)


if __name__ == "__main__":
    main()
