"""Sizes a configuration asks for: :func:`memory_problems` names each setting whose largest
buffer (a lower bound) does not fit in this machine's memory."""

from __future__ import annotations

import os
from typing import Any

FEATURE_CHANNELS = 9  # F_t: 7 features, the observed mask, and room for one more (float32)
FUSED_STATS = 5  # count, mean, M2, min, max per fused cell (float64)
FLOAT = 4  # bytes of a float32
DOUBLE = 8
PREDICT_CHUNK = 128  # windows a forward pass of dense prediction holds (learning/predict.py)


def physical_memory() -> int:
    """Bytes of memory of this machine (16 GiB when the system does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 16 * 2**30


def _size(n_bytes: float) -> str:
    gib = n_bytes / 2**30
    return f"{gib:.3g} GiB" if gib < 1e4 else f"{gib:.2e} GiB"


def memory_needs(cfg: Any) -> list[tuple[str, float]]:
    """``(what, bytes)`` of the largest buffers of ``cfg`` (a TerraConfig), one per setting."""
    g, p, lr, t = cfg.grid, cfg.patch, cfg.learning, cfg.terrain
    n = g.n_cells
    cells = float(n) * n
    window = float(p.m * p.w) ** 2
    fused_side = 2 * t.keep_radius / g.cell_size
    return [
        (
            f"grid.size {g.size:g} m of {g.cell_size:g} m cells is a map of {n}×{n} cells: "
            "one feature map F_t",
            cells * FEATURE_CHANNELS * FLOAT,
        ),
        (
            f"terrain.keep_radius {t.keep_radius:g} m keeps {fused_side:.3g}×{fused_side:.3g} "
            "fused cells",
            fused_side**2 * FUSED_STATS * DOUBLE,
        ),
        (
            f"learning.key_frames {lr.key_frames} maps of {n}×{n} cells and K = {lr.k} pseudo "
            "labels a cell",
            lr.key_frames * cells * (FEATURE_CHANNELS * FLOAT + 1 + 2 * lr.k * FLOAT),
        ),
        (
            f"learning.batch_size {lr.batch_size} windows of {p.w}×{p.w} patches of {p.m}×{p.m} "
            "cells (patch.w, patch.m), two views each",
            4 * lr.batch_size * 2 * window * FEATURE_CHANNELS * FLOAT,  # views, grads, copies
        ),
        (
            f"dense prediction's {PREDICT_CHUNK} windows a pass of {p.m * p.w}×{p.m * p.w} "
            "cells (patch.w, patch.m)",
            2 * PREDICT_CHUNK * window * FEATURE_CHANNELS * FLOAT,
        ),
        (
            f"learning.queue {lr.queue} embeddings of model.dim {cfg.model.dim}",
            float(lr.queue) * (cfg.model.dim * FLOAT + DOUBLE),
        ),
    ]


def memory_problems(cfg: Any, limit: int | None = None) -> list[str]:
    """What of ``cfg`` does not fit in ``limit`` bytes (default: this machine's memory)."""
    limit = physical_memory() if limit is None else limit
    return [
        f"{what} needs {n_bytes:.3g} bytes ({_size(n_bytes)}), more than the {_size(limit)} of "
        "memory of this machine"
        for what, n_bytes in memory_needs(cfg)
        if n_bytes > limit
    ]
