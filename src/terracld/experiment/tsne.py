"""t-SNE of the learned embeddings, coloured by ground-truth class, prototypes marked (Fig. 6c).

scikit-learn's ``TSNE`` embeds a sample of patch embeddings z and the K prototypes together.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from terracld.learning.model_file import ModelRecord


def tsne_points(
    embeddings: np.ndarray, prototypes: np.ndarray, seed: int = 0, perplexity: float = 30.0
) -> tuple[np.ndarray, np.ndarray]:
    """2-D coordinates of ``embeddings: (N, D)`` and ``prototypes: (K, D)``, jointly embedded."""
    from sklearn.manifold import TSNE

    data = np.concatenate([embeddings, prototypes]).astype(np.float32)  # (N + K, D)
    perplexity = min(perplexity, max(2.0, (len(data) - 1) / 3))
    tsne = TSNE(2, perplexity=perplexity, init="pca", max_iter=500, random_state=seed)
    xy = tsne.fit_transform(data)
    return xy[: len(embeddings)], xy[len(embeddings) :]


def render_tsne(
    path: str | Path,
    xy: np.ndarray,
    classes: np.ndarray,
    class_names: dict[int, str],
    prototypes_xy: np.ndarray,
    title: str,
) -> None:
    """Scatter of ``xy: (N, 2)`` coloured by ``classes: (N,)``, prototypes as numbered stars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from terracld.io import atomic_write_with

    fig, ax = plt.subplots(figsize=(7.5, 5), dpi=110)
    present = np.unique(classes)
    cmap = plt.get_cmap("tab10" if len(present) <= 10 else "tab20")  # K = 12 by default
    for k, c in enumerate(present):
        sel = classes == c
        ax.scatter(
            *xy[sel].T,
            s=4,
            alpha=0.6,
            color=cmap(k % cmap.N),
            label=f"{class_names.get(int(c), c)} ({sel.sum()})",
        )
    ax.scatter(*prototypes_xy.T, marker="*", s=260, color="black", edgecolor="white", zorder=3)
    for k, (x, y) in enumerate(prototypes_xy):
        ax.annotate(f"c{k}", (x, y), xytext=(6, 6), textcoords="offset points", fontsize=9)
    ax.legend(fontsize=7, markerscale=3, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


def cell_majority_class(
    xy: np.ndarray, labels: np.ndarray, grid: object, ignore: tuple[int, ...] = (0,)
) -> np.ndarray:
    """Per cell the most frequent semantic id of the points ``xy: (N, 2)`` (``-1`` for none)."""
    i, j, inside = grid.cell_of(xy)  # type: ignore[attr-defined]
    keep = inside & ~np.isin(labels, ignore)
    n = grid.n  # type: ignore[attr-defined]
    ids, inverse = np.unique(labels[keep].astype(np.int64), return_inverse=True)
    counts = np.zeros((n * n, max(len(ids), 1)), np.int64)
    np.add.at(counts, ((i[keep] * n + j[keep]), inverse), 1)
    best = np.where(counts.sum(axis=1) > 0, counts.argmax(axis=1), -1)
    out = np.where(best >= 0, ids[np.maximum(best, 0)] if len(ids) else -1, -1)
    return out.reshape(n, n)


def embedding_map(
    core: object, record: ModelRecord, features: np.ndarray, stride: int
) -> np.ndarray:
    """Per-cell unit embedding ``(n, n, D)`` of F_t: the dense tiling, embeddings not classes."""
    import torch

    from terracld.learning.predict import scatter_to_map, tiling_geometry, window_crops
    from terracld.model.windows import patchify

    x = torch.from_numpy(np.ascontiguousarray(features)).float()
    geo = tiling_geometry(x.shape[-1], record.patch, record.window, stride, x.device)
    with torch.no_grad():
        crops = window_crops(x, geo)  # (B, C, WM, WM)
        z = torch.cat([core.embed(patchify(c, record.patch)) for c in crops.split(64)])
    return scatter_to_map(z, geo).numpy()  # (n, n, D)
