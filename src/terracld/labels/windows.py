"""Patches, windows, candidates, augmentation, dense tiling (paper III-B/C, docs/design.md §5-6).

The contract the learner consumes
---------------------------------
- A **feature map** is ``(C, n, n)`` float32 indexed ``[c, i, j]`` (grid.py) whose LAST channel
  is the observed mask (1 observed, 0 not). Outside the map it is padded with zeros (mask 0).
- A **patch** is ``M × M`` cells (M odd); its label is the label of its centre cell. A
  **window** is ``W × W`` non-overlapping patches, ``W·M`` cells a side; token ``p`` of a window
  is patch ``(p // W, p % W)`` (row-major), its cells ``[a·M, (a+1)·M) × [b·M, (b+1)·M)`` of the
  window.
- **Candidate labels** (eq. 2): ``(K,)`` one-hot class 0 for a positive centre cell, all ones
  otherwise.
- A **training sample** (:class:`terracld.labels.dataset.WindowDataset`) is a dict:

  ============== ======================== =====================================================
  key            dtype, shape             meaning
  ============== ======================== =====================================================
  ``views``      float32 (2, C, WM, WM)   two augmented views of one window
  ``token_index`` int64 (2, W·W)          view v's token p holds original patch
                                          ``token_index[v, p]``: ``tok2[argsort(idx2)]`` puts
                                          view 2's tokens in the original order
  ``candidates`` float32 (W·W, K)         candidate set of each ORIGINAL patch
  ``centres``    int64 (W·W, 2)           cell (i, j) of F_t at each original patch's centre
  ``valid``      bool (W·W,)              centre inside the map and observed (mask 1)
  ``frame``      int                      position of the key frame in the dataset's list
  ============== ======================== =====================================================

  Augmentations (:class:`Augmentation`, :func:`augment_window`), never crops: elevation noise
  on the height channels (observed cells only), random cell dropout (features to the fill value,
  mask to 0; never a patch's centre cell, so its label stays valid), then a 90°·k rotation and
  an optional flip of the whole window, which permutes the patches and rotates the cells inside
  each patch; M odd keeps every patch centre a patch centre.
- **Window offsets** (:func:`sample_lattice_origins`): a key frame has one fixed patch lattice
  (a phase per frame, drawn once from the seed) and a window's corner is a lattice point,
  ``lo + phase + q·M``, inside the map extended by :data:`BORDER_PAD` cells of zero padding.
- **Dense tiling** (:func:`dense_tiling`, :func:`scatter_tokens`): for every shift
  ``(a, b)``, ``a, b ∈ {0, s, 2s, …} < M``, the map is cut into patches starting at cell
  ``−a + q·M`` (so every map cell lies in exactly one patch of each shift), grouped into windows
  of W×W patches (every window that overlaps the map is kept). At stride 1 every
  map cell is the centre of exactly one token over all shifts; at stride ``s > 1`` the cells
  that are no centre take the value of the nearest computed cell along each axis.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from terracld.mapping.features import observed_mask

HEIGHT_CHANNELS = ("mu_obs", "mu", "z_min", "z_max")  # channels in metres of elevation
BORDER_PAD = 5  # cells a training window may reach past the map edge (zero-padded)


def height_channel_indices(channels: Sequence[str]) -> tuple[int, ...]:
    """Indices of the elevation channels (:data:`HEIGHT_CHANNELS`) among ``channels``."""
    return tuple(c for c, name in enumerate(channels) if name in HEIGHT_CHANNELS)


def window_centres(i0: int, j0: int, m: int, w: int) -> np.ndarray:
    """Cells ``(W·W, 2)`` int64 of the patch centres of the window whose corner is ``(i0, j0)``."""
    offsets = np.arange(w) * m + m // 2  # (W,)
    ii, jj = np.meshgrid(i0 + offsets, j0 + offsets, indexing="ij")  # (W, W) each
    return np.stack([ii.ravel(), jj.ravel()], axis=1)  # (W·W, 2), row-major token order


def candidate_labels(positive: np.ndarray, k: int) -> np.ndarray:
    """Eq. 2: ``(P, K)`` float32, one-hot class 0 where ``positive: (P,)`` else all ones."""
    out = np.ones((len(positive), k), np.float32)
    out[positive, 1:] = 0.0
    return out


def centre_values(grid_map: np.ndarray, centres: np.ndarray, fill: float | bool = 0) -> np.ndarray:
    """``grid_map: (n, n)`` at the cells ``centres: (P, 2)``; ``fill`` where outside the map."""
    n_i, n_j = grid_map.shape
    inside = (
        (centres[:, 0] >= 0) & (centres[:, 0] < n_i) & (centres[:, 1] >= 0) & (centres[:, 1] < n_j)
    )
    out = np.full(len(centres), fill, grid_map.dtype)
    out[inside] = grid_map[centres[inside, 0], centres[inside, 1]]
    return out


def crop_window(features: np.ndarray, i0: int, j0: int, size: int) -> np.ndarray:
    """The ``(C, size, size)`` crop with corner cell ``(i0, j0)``, zero outside the map."""
    c, n_i, n_j = features.shape
    out = np.zeros((c, size, size), features.dtype)
    si, sj = max(i0, 0), max(j0, 0)
    ei, ej = min(i0 + size, n_i), min(j0 + size, n_j)
    if ei > si and ej > sj:
        out[:, si - i0 : ei - i0, sj - j0 : ej - j0] = features[:, si:ei, sj:ej]
    return out


def origin_range(n: int, m: int, w: int, border_pad: int) -> tuple[int, int]:
    """Inclusive range of window corners along one axis of an ``n``-cell map."""
    lo, hi = -border_pad, n - w * m + border_pad
    if hi < lo:
        raise ValueError(f"a {w * m}-cell window does not fit a {n}-cell map (pad {border_pad})")
    return lo, hi


def lattice_origins(n: int, m: int, w: int, phase: int, border_pad: int = 0) -> np.ndarray:
    """``(A,)`` int64 window corners along one axis on the patch lattice of ``phase``.

    The corners ``lo + (phase mod M) + q·M`` inside :func:`origin_range`; every patch of every
    such window starts at a lattice cell, so all windows of a frame share one set of patches."""
    lo, hi = origin_range(n, m, w, border_pad)
    first = lo + phase % m
    if first > hi:  # a map barely larger than a window: the lattice through lo
        first = lo
    return np.arange(first, hi + 1, m, dtype=np.int64)


def sample_lattice_origins(
    n: int,
    m: int,
    w: int,
    count: int,
    phase: tuple[int, int],
    rng: np.random.Generator,
    border_pad: int = 0,
) -> np.ndarray:
    """``count`` window corners ``(count, 2)`` int64, uniform over the lattice corners of
    ``phase`` (one per axis, :func:`lattice_origins`)."""
    axes = [lattice_origins(n, m, w, p, border_pad) for p in phase]
    return np.stack([a[rng.integers(len(a), size=count)] for a in axes], axis=1)


# -- augmentation -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Augmentation:
    """The label-preserving augmentations of one view (docs/design.md §6)."""

    height_channels: tuple[int, ...] = ()  # channels that get elevation noise
    elevation_noise: float = 0.02  # m, std of the Gaussian noise added to observed heights
    cell_dropout: float = 0.05  # probability in [0, 1) that a (non-centre) cell is dropped
    rotations: bool = True  # a random multiple of 90°
    flips: bool = True  # a random flip
    fill_value: float = 0.0  # features of dropped cells


def _centre_cells(size: int, m: int) -> np.ndarray:
    """``(size, size)`` bool, True at the centre cell of every patch of a window."""
    line = np.arange(size) % m == m // 2
    return line[:, None] & line[None, :]


def augment_window(
    window: np.ndarray, m: int, w: int, aug: Augmentation, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """One augmented view ``(C, WM, WM)`` of ``window`` and its token index ``(W·W,)`` int64:
    ``token_index[p]`` is the original patch that token ``p`` of the view holds."""
    view = window.copy()
    observed = observed_mask(view)  # (WM, WM)
    if aug.elevation_noise > 0 and aug.height_channels:
        noise = rng.normal(0.0, aug.elevation_noise, (len(aug.height_channels), *observed.shape))
        view[list(aug.height_channels)] += (noise * observed).astype(view.dtype)
    if aug.cell_dropout > 0:
        drop = (rng.random(observed.shape) < aug.cell_dropout) & ~_centre_cells(len(view[0]), m)
        view[:-1, drop] = aug.fill_value
        view[-1, drop] = 0.0
    index = np.arange(w * w).reshape(w, w)  # (W, W) original patch of each patch position
    k = int(rng.integers(4)) if aug.rotations else 0
    flip = bool(rng.integers(2)) if aug.flips else False
    view, index = np.rot90(view, k, axes=(1, 2)), np.rot90(index, k)
    if flip:
        view, index = view[:, :, ::-1], index[:, ::-1]
    return np.ascontiguousarray(view), index.reshape(-1).copy()


# -- dense tiling for inference -----------------------------------------------------------------


@dataclass(frozen=True)
class DenseTiling:
    """Every shifted window of a map, batched, and where each token's prediction goes."""

    windows: torch.Tensor  # (B, C, W·M, W·M) float, zero-padded crops
    centres: torch.Tensor  # (B, W·W, 2) int64 cell (i, j) each token predicts; -1 outside
    shifts: torch.Tensor  # (B, 2) int64 shift (a, b) of each window's tiling
    nearest_i: torch.Tensor  # (n,) int64, nearest computed row of every row
    nearest_j: torch.Tensor  # (n,) int64, nearest computed column of every column
    n: int


def axis_window_starts(n: int, m: int, w: int, shift: int) -> list[int]:
    """First cells of the windows of one axis for the tiling of phase ``shift`` (may be < 0).

    The patches of the tiling start at −shift + q·M; those whose centre lies in ``[0, n)`` are
    grouped into windows of W from the first of them, and the last window is pulled back to
    end at the last of them (it may overlap the one before). No window reaches more than
    M // 2 cells past the map.
    """
    h = m // 2
    first = -shift + -(-(shift - h) // m) * m  # the first patch start >= −h
    last = -shift + ((n - 1 - h + shift) // m) * m  # the last patch start <= n − 1 − h
    span = (w - 1) * m  # from a window's first patch start to its last one's
    starts = list(range(first, last - span, w * m))
    starts.append(max(last - span, first))
    return starts


def axis_windows(
    n: int, m: int, w: int, shifts: Sequence[int]
) -> tuple[list[int], list[int], np.ndarray]:
    """Window corners along one axis (map coordinates), their shifts and token centres ``(A, W)``
    of the windows of :func:`axis_window_starts` of each shift, which cover every cell."""
    corners, of_shift, centres = [], [], []
    for a in shifts:
        done = np.zeros(n, bool)  # cells already a centre of this shift's windows
        for start in axis_window_starts(n, m, w, a):
            c = start + np.arange(w) * m + m // 2
            keep = (c >= 0) & (c < n)
            keep[keep] &= ~done[c[keep]]  # an overlapped window predicts only its new cells
            done[c[keep]] = True
            corners.append(start)
            of_shift.append(a)
            centres.append(np.where(keep, c, -1))
    return corners, of_shift, np.stack(centres)


def _nearest_computed(n: int, m: int, shifts: Sequence[int]) -> np.ndarray:
    """For every cell of an axis ``(n,)`` the nearest cell that is a token centre."""
    cells = np.arange(n)
    residues = [(m // 2 - a) % m for a in shifts]
    computed = cells[np.isin(cells % m, residues)]  # sorted
    if len(computed) == 0:
        raise ValueError(f"no cell of a {n}-cell axis is a patch centre")
    k = np.searchsorted(computed, cells)  # first computed cell >= each cell
    left = computed[np.clip(k - 1, 0, len(computed) - 1)]
    right = computed[np.clip(k, 0, len(computed) - 1)]
    return np.where(np.abs(cells - left) <= np.abs(right - cells), left, right)


def dense_tiling(
    features: torch.Tensor | np.ndarray, m: int, w: int, stride: int = 1
) -> DenseTiling:
    """All shifted windows of ``features: (C, n, n)`` for a dense per-cell prediction, gathered
    by one indexing of a strided view of the zero-padded map on the input's device (no Python
    loop over windows)."""
    x = torch.as_tensor(features)
    c, n, n_j = x.shape
    if n != n_j:
        raise ValueError(f"a feature map is square, got {n} x {n_j}")
    if not 1 <= stride <= m:
        raise ValueError(f"stride must lie in [1, M={m}], got {stride}")
    shifts = list(range(0, m, stride))
    size = w * m
    corners, axis_shifts, axis_centres = axis_windows(n, m, w, shifts)
    lo = -min(corners)  # padding before and after the map
    hi = max(corners) + size - n
    padded = torch.nn.functional.pad(x, (lo, max(hi, 0), lo, max(hi, 0)))  # (C, P, P)
    dev = x.device
    starts = torch.as_tensor(corners, device=dev) + lo  # (A,) corners in padded coordinates
    a_n = len(corners)
    every = padded.unfold(1, size, 1).unfold(2, size, 1)  # (C, P−WM+1, P−WM+1, WM, WM) view
    every = every.permute(1, 2, 0, 3, 4)  # (·, ·, C, WM, WM) view
    crops = every[starts[:, None], starts[None, :]]  # (A, A, C, WM, WM), the one copy
    windows = crops.reshape(a_n * a_n, c, size, size)  # (B, C, WM, WM)
    ci = torch.as_tensor(axis_centres, device=dev)  # (A, W)
    gi = ci[:, None, :, None].expand(a_n, a_n, w, w)  # (A, A, W, W) row of token (p // W)
    gj = ci[None, :, None, :].expand(a_n, a_n, w, w)  # column of token (p % W)
    outside = (gi < 0) | (gj < 0)
    centres = torch.stack([gi.masked_fill(outside, -1), gj.masked_fill(outside, -1)], dim=-1)
    centres = centres.reshape(a_n * a_n, w * w, 2)  # (B, W·W, 2)
    sa = torch.as_tensor(axis_shifts, device=dev)  # (A,)
    window_shifts = torch.stack(torch.meshgrid(sa, sa, indexing="ij"), dim=-1).reshape(-1, 2)
    nearest = torch.as_tensor(_nearest_computed(n, m, shifts), device=dev)
    return DenseTiling(windows, centres, window_shifts, nearest, nearest, n)


def scatter_tokens(values: torch.Tensor, tiling: DenseTiling) -> torch.Tensor:
    """Per-token outputs ``(B, W·W, ...)`` as a map ``(n, n, ...)`` (nearest-filled, stride > 1)."""
    n = tiling.n
    flat_centres = tiling.centres.reshape(-1, 2)  # (B·W·W, 2)
    flat_values = values.reshape(-1, *values.shape[2:])  # (B·W·W, ...)
    keep = flat_centres[:, 0] >= 0
    out = torch.zeros((n, n, *values.shape[2:]), dtype=values.dtype, device=values.device)
    out[flat_centres[keep, 0], flat_centres[keep, 1]] = flat_values[keep]
    return out[tiling.nearest_i][:, tiling.nearest_j]
