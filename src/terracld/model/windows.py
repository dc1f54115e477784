"""Windows of W×W patches of M×M cells, and patches as tokens (paper III-C, docs/design.md §5).

A window is a ``(C, W*M, W*M)`` crop of the feature map F_t; each of its W×W non-overlapping
M×M patches is one token. Tokens are ordered row-major over the W×W patch grid, and a token's
vector is its patch flattened channel-major, ``(C, M, M) -> C*M*M``, so that the linear
embedding's weight reshapes to a ``(D, C, M, M)`` convolution kernel (``learning/predict.py``).
"""

from __future__ import annotations

import torch


def window_partition(x: torch.Tensor, window: int) -> torch.Tensor:
    """``(B, C, H, W)`` -> ``(B·H/window·W/window, C, window, window)``: square windows of
    ``window`` cells, row-major within each map (Swin's ``window_partition``)."""
    b, c, h, w = x.shape
    if h % window or w % window:
        raise ValueError(f"map {h}x{w} is not a whole number of {window}-cell windows")
    x = x.view(b, c, h // window, window, w // window, window)  # (B, C, nh, ws, nw, ws)
    x = x.permute(0, 2, 4, 1, 3, 5)  # (B, nh, nw, C, ws, ws)
    return x.reshape(-1, c, window, window)  # (B*nh*nw, C, ws, ws)


def window_reverse(windows: torch.Tensor, window: int, h: int, w: int) -> torch.Tensor:
    """Inverse of :func:`window_partition`: windows of ``h × w`` maps -> ``(B, C, h, w)``."""
    nh, nw = h // window, w // window
    c = windows.shape[1]
    b = windows.shape[0] // (nh * nw)
    x = windows.view(b, nh, nw, c, window, window)  # (B, nh, nw, C, ws, ws)
    x = x.permute(0, 3, 1, 4, 2, 5)  # (B, C, nh, ws, nw, ws)
    return x.reshape(b, c, h, w)  # (B, C, H, W)


def patchify(windows: torch.Tensor, m: int) -> torch.Tensor:
    """Windows ``(B, C, W*M, W*M)`` -> tokens ``(B, W*W, C*M*M)`` of patches of side ``m``,
    row-major over the patch grid, each a flattened ``(C, M, M)``."""
    b, c, h, _ = windows.shape
    patches = window_partition(windows, m)  # (B*W*W, C, M, M)
    return patches.reshape(b, (h // m) ** 2, c * m * m)  # (B, W*W, C*M*M)


def unpatchify(tokens: torch.Tensor, m: int, channels: int) -> torch.Tensor:
    """Inverse of :func:`patchify`: ``(B, W*W, C*M*M) -> (B, C, W*M, W*M)``."""
    b, t, _ = tokens.shape
    w = round(t**0.5)
    patches = tokens.reshape(b * t, channels, m, m)  # (B*W*W, C, M, M)
    return window_reverse(patches, m, w * m, w * m)  # (B, C, W*M, W*M)
