"""Dense per-cell prediction of a feature map F_t (docs/design.md §5).

Tiling: that of :func:`terracld.labels.windows.dense_tiling`.

Fast path (LW-Transformer): the linear patch embedding E = W·x + b is a convolution of the
zero-padded map with the ``(D, C, M, M)`` kernel W, so it is computed once per cell by one
``conv2d`` and each token's embedding is gathered from it; no ``(B, C, W·M, W·M)`` crops are made.
Only the transformer blocks then run per window, in chunks of ``chunk`` (default ``PREDICT_CHUNK``).
Other encoders take the plain path: crops → tokens → encoder. Both give the same result.

Per cell: class = argmax of the classifier's softmax (or of softmax(z·ψ/τ) over the
prototypes), confidence = its maximum. Cells whose observed mask is 0 are unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from terracld.data.ontology import NO_CLASS
from terracld.labels.windows import axis_windows
from terracld.learning.contrastive import TAU
from terracld.learning.pico import LabelDisambiguation
from terracld.limits import PREDICT_CHUNK
from terracld.model.token_input import TokenInput
from terracld.model.transformer import LWTransformer
from terracld.model.windows import patchify


@dataclass(frozen=True)
class TilingGeometry:
    """Where the windows of the dense tiling lie, per axis (the same on both axes)."""

    starts: torch.Tensor  # (A,) int64 first cell of each window along an axis (may be < 0)
    centres: torch.Tensor  # (A, W) int64 token centres along an axis, −1 outside the map
    nearest: torch.Tensor  # (n,) int64 nearest computed centre of every cell along an axis
    n: int
    m: int
    w: int

    @property
    def windows(self) -> int:
        return len(self.starts) ** 2

    def token_centres(self) -> torch.Tensor:
        """``(A*A, W*W, 2)`` cell (i, j) of each token, −1 outside (``DenseTiling.centres``)."""
        a, w = len(self.starts), self.w
        gi = self.centres[:, None, :, None].expand(a, a, w, w)  # (A, A, W, W) row of token
        gj = self.centres[None, :, None, :].expand(a, a, w, w)  # column of token
        outside = (gi < 0) | (gj < 0)
        c = torch.stack([gi.masked_fill(outside, -1), gj.masked_fill(outside, -1)], dim=-1)
        return c.reshape(a * a, w * w, 2)


def tiling_geometry(
    n: int, m: int, w: int, stride: int = 1, device: torch.device | None = None
) -> TilingGeometry:
    shifts = list(range(0, m, stride))
    starts, _, axis_centres = axis_windows(n, m, w, shifts)
    s = torch.as_tensor(starts, dtype=torch.long, device=device)  # (A,)
    centres = torch.as_tensor(axis_centres, dtype=torch.long, device=device)  # (A, W)
    residues = torch.as_tensor([(m // 2 - a) % m for a in shifts], device=device)
    cells = torch.arange(n, device=device)
    computed = cells[torch.isin(cells % m, residues)]  # (P,) sorted
    k = torch.searchsorted(computed, cells)  # first computed cell >= each cell
    left = computed[(k - 1).clamp(0, len(computed) - 1)]
    right = computed[k.clamp(0, len(computed) - 1)]
    nearest = torch.where((cells - left).abs() <= (right - cells).abs(), left, right)
    return TilingGeometry(s, centres, nearest, n, m, w)


def embed_tokens_by_conv(
    encoder: LWTransformer,
    x: torch.Tensor,
    geo: TilingGeometry,
    token_input: torch.nn.Module | None = None,
) -> torch.Tensor:
    """E of every token of every window, ``(A*A, W*W, D)``, from convolutions of ``x``; with a
    :class:`~terracld.model.token_input.TokenInput` the tokens are seen through it, in its affine
    form E(p) = conv(x / s, W)(p) + b − r_p · conv(v / s, W_h)(p)."""
    c = x.shape[0]
    m, w, n = geo.m, geo.w, geo.n
    lo = int(-geo.starts.min().clamp(max=0))
    hi = max(int(geo.starts.max()) + w * m - n, 0)
    kernel = encoder.embed.weight.view(-1, c, m, m)  # (D, C, M, M), patchify's order
    front = token_input if isinstance(token_input, TokenInput) else None
    xs = x if front is None else x / front.scale[:, None, None]  # (C, n, n)
    padded = F.pad(xs, (lo, hi, lo, hi))  # (C, P, P), zeros outside: mask channel 0
    emb = F.conv2d(padded[None], kernel, encoder.embed.bias)[0]  # (D, P−M+1, P−M+1)
    corner = geo.starts[:, None] + torch.arange(w, device=x.device) * m + lo  # (A, W)
    a = len(geo.starts)
    ci, cj = corner[:, None, :, None], corner[None, :, None, :]  # (A, 1, W, 1), (1, A, 1, W)
    e = emb[:, ci, cj]  # (D, A, A, W, W)
    if front is not None and bool(front.height.any()):
        v = front.validity(x) / front.scale[front.height][:, None, None]  # (H, n, n)
        corr = F.conv2d(F.pad(v, (lo, hi, lo, hi))[None], kernel[:, front.height])[0]
        r = F.pad(front.reference(x.permute(1, 2, 0)), (lo, hi, lo, hi))  # (P, P)
        h = m // 2
        e = e - r[ci + h, cj + h][None] * corr[:, ci, cj]  # (D, A, A, W, W)
    return e.permute(1, 2, 3, 4, 0).reshape(a * a, w * w, -1)


def window_crops(x: torch.Tensor, geo: TilingGeometry) -> torch.Tensor:
    """The plain path's ``(A*A, C, W*M, W*M)`` zero-padded crops of ``x: (C, n, n)``."""
    size = geo.w * geo.m
    lo = int(-geo.starts.min().clamp(max=0))
    hi = max(int(geo.starts.max()) + size - geo.n, 0)
    padded = F.pad(x, (lo, hi, lo, hi))  # (C, P, P)
    every = padded.unfold(1, size, 1).unfold(2, size, 1)  # (C, ·, ·, WM, WM) view
    s = geo.starts + lo  # (A,)
    crops = every.permute(1, 2, 0, 3, 4)[s[:, None], s[None, :]]  # (A, A, C, WM, WM)
    return crops.reshape(-1, *crops.shape[2:])


@dataclass(frozen=True)
class ClassSource:
    """Where a token's class probabilities come from: ``classifier``, the classifier's softmax;
    ``prototypes``, softmax(z·ψ/τ) over the prototypes."""

    kind: str = "classifier"  # "classifier" or "prototypes"
    tau: float = TAU  # τ, temperature of the prototypes' softmax


def token_probabilities(
    core: LabelDisambiguation, z: torch.Tensor, class_from: str, tau: float
) -> torch.Tensor:
    """``(..., K)`` class probabilities of unit embeddings ``z: (..., D)``."""
    if class_from == "prototypes":
        return F.softmax(z @ core.prototypes.T / tau, dim=-1)
    return F.softmax(core.classifier(z), dim=-1)


@torch.no_grad()
def predict_probabilities(
    core: LabelDisambiguation,
    features: torch.Tensor,
    m: int,
    w: int,
    stride: int = 1,
    chunk: int = PREDICT_CHUNK,
    classes: ClassSource = ClassSource(),
    fast: bool = True,
) -> torch.Tensor:
    """``(n, n, K)`` class probabilities of every cell of ``features: (C, n, n)``."""
    z, geo = token_embeddings(core, features, m, w, stride, chunk, fast)
    probs = token_probabilities(core, z, classes.kind, classes.tau)  # (B, W*W, K)
    return scatter_to_map(probs, geo)


@torch.no_grad()
def token_embeddings(
    core: LabelDisambiguation,
    features: torch.Tensor,
    m: int,
    w: int,
    stride: int = 1,
    chunk: int = PREDICT_CHUNK,
    fast: bool = True,
) -> tuple[torch.Tensor, TilingGeometry]:
    """Unit embeddings ``(B, W*W, D)`` of every token of the dense tiling of ``features: (C, n, n)``
    at ``stride``, and the tiling (``TilingGeometry.token_centres`` gives each token's cell)."""
    core.eval()
    x = features.to(next(core.parameters()).device, torch.float32)
    geo = tiling_geometry(x.shape[-1], m, w, stride, x.device)
    encoder = core.encoder_q
    if fast and isinstance(encoder, LWTransformer):
        e = embed_tokens_by_conv(encoder, x, geo, core.token_input)  # (B, W*W, D)
        z = torch.cat([encoder.forward_embedded(c) for c in e.split(chunk)])
    else:
        crops = window_crops(x, geo)  # (B, C, WM, WM)
        z = torch.cat([core.embed(patchify(c, m)) for c in crops.split(chunk)])
    return z, geo


def scatter_to_map(values: torch.Tensor, geo: TilingGeometry) -> torch.Tensor:
    """Per-token ``(B, W*W, ...)`` -> per-cell ``(n, n, ...)``, nearest-filled at stride > 1."""
    centres = geo.token_centres().reshape(-1, 2)  # (B*W*W, 2)
    flat = values.reshape(-1, *values.shape[2:])  # (B*W*W, ...)
    keep = centres[:, 0] >= 0
    out = values.new_zeros((geo.n, geo.n, *values.shape[2:]))
    out[centres[keep, 0], centres[keep, 1]] = flat[keep]
    return out[geo.nearest][:, geo.nearest]


def classes_and_confidence(
    probs: torch.Tensor, observed: torch.Tensor
) -> tuple[np.ndarray, np.ndarray]:
    """``(n, n)`` uint8 class (255 unobserved) and float32 confidence (0 unobserved)."""
    conf, cls = probs.max(dim=-1)  # (n, n) each
    known = observed.to(probs.device) > 0
    cls = torch.where(known, cls, torch.full_like(cls, NO_CLASS))
    conf = torch.where(known, conf, torch.zeros_like(conf))
    return cls.to(torch.uint8).cpu().numpy(), conf.float().cpu().numpy()
