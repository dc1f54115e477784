"""What ``terracld classes`` shows of a trained model's classes: their statistics, typical
cells, pictures and a markdown page, so that a person can name each class by looking at it.

The statistics come from the model (``model.pt``'s ``class_statistics``: the key frames' cells
the level policy judged); the pictures and the shares come from the frames the command
predicts. A typical cell of a class is one whose δz is closest to the class's median δz; the
picture of a class shows the height around up to :data:`TYPICAL` such cells, a side view of
them and the map of the frame holding most of the class's cells.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from terracld.levels.file import NAME_OF
from terracld.levels.fit import why
from terracld.levels.policy import Lines

TYPICAL = 6  # typical cells a class's picture shows
HALF = 5  # cells either side of a typical cell: 11 × 11 patches
NONE = 255
KINDS = ("traversable", "risky", "non_traversable")


@dataclass(frozen=True)
class PredictedFrame:
    """One predicted frame: its F_t, classes and grid, and the vehicle's heading."""

    frame: int
    features: np.ndarray  # (C, n, n), last channel the observed mask
    classes: np.ndarray  # (n, n) uint8, 255 none
    grid: Any  # LocalGrid
    yaw: float | None  # rad, the vehicle's world heading; None: unknown


@dataclass(frozen=True)
class TypicalCell:
    """A cell of a class: which predicted frame (index into the frames) and where."""

    index: int
    i: int
    j: int
    dz: float


# --- statistics ----------------------------------------------------------------------------


def _rounded(value: Any) -> float | None:
    """``value`` rounded to 3 digits; None when it is missing or NaN."""
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else round(value, 3)


def class_rows(
    statistics: dict[str, Any] | None, levels: Sequence[int], lines: Lines
) -> list[dict[str, Any]]:
    """Per class the levels file's guide fields: ``why``, ``cells``, ``median_dz``,
    ``penetration``, ``slope`` and ``shares`` (the kinds of its key-frame cells), from a model's
    ``class_statistics`` (zeros and None where it lacks them)."""
    stats = statistics or {}
    k = len(levels)

    def column(name: str, default: Any) -> list[Any]:
        values = list(stats.get(name) or [])
        return values + [default] * (k - len(values))

    cells = column("cells", 0)
    height, pen, slope = column("height", None), column("penetration", None), column("slope", None)
    shares = [list(s) if s is not None else [0.0, 0.0, 0.0] for s in column("shares", None)]
    rows = []
    for c in range(k):
        share = [float(v) for v in shares[c]]
        rows.append(
            {
                "why": why(int(levels[c]), share, int(cells[c]), lines, c),
                "cells": int(cells[c]),
                "median_dz": _rounded(height[c]),
                "penetration": _rounded(pen[c]),
                "slope": _rounded(slope[c]),
                "shares": {name: round(v, 3) for name, v in zip(KINDS, share, strict=True)},
            }
        )
    return rows


def frame_counts(frames: Sequence[PredictedFrame], k: int) -> np.ndarray:
    """``(K,)`` the observed cells of each class over ``frames``."""
    counts = np.zeros(k, np.int64)
    for f in frames:
        observed = (f.features[-1] > 0) & (f.classes < k)
        counts += np.bincount(f.classes[observed].astype(np.intp), minlength=k)[:k]
    return counts


def observed_cells(frames: Sequence[PredictedFrame]) -> int:
    """The observed cells of ``frames`` altogether."""
    return int(sum((f.features[-1] > 0).sum() for f in frames))


def _channel(features: np.ndarray, channels: Sequence[str], *names: str) -> np.ndarray | None:
    """The first of ``names`` that ``channels`` holds, as float32 ``(n, n)``; None without."""
    for name in names:
        if name in channels:
            return features[list(channels).index(name)].astype(np.float32)
    return None


def typical_cells(
    frames: Sequence[PredictedFrame],
    c: int,
    median_dz: float | None,
    channels: Sequence[str],
    count: int = TYPICAL,
) -> list[TypicalCell]:
    """Up to ``count`` cells of class ``c`` whose δz is closest to ``median_dz`` (default the
    median over the frames' cells of the class), taken from different frames where possible:
    the closest cell of each frame first, then the second closest, and so on."""
    per_frame: list[list[TypicalCell]] = []
    all_dz = []
    for index, f in enumerate(frames):
        ii, jj = np.nonzero((f.classes == c) & (f.features[-1] > 0))
        dz = _channel(f.features, channels, "dz")
        values = dz[ii, jj] if dz is not None else np.full(len(ii), np.nan, np.float32)
        all_dz.append(values)
        per_frame.append([TypicalCell(index, int(i), int(j), float(d)) for i, j, d in
                          zip(ii, jj, values, strict=True)])  # fmt: skip
    target = median_dz
    if target is None or not math.isfinite(target):
        finite = np.concatenate(all_dz) if all_dz else np.zeros(0)
        finite = finite[np.isfinite(finite)]
        target = float(np.median(finite)) if len(finite) else 0.0

    def distance(cell: TypicalCell) -> float:
        return abs(cell.dz - target) if math.isfinite(cell.dz) else math.inf

    ranked = [sorted(cells, key=distance)[:count] for cells in per_frame if cells]
    ranked.sort(key=lambda cells: distance(cells[0]))
    out: list[TypicalCell] = []
    for rank in range(count):
        for cells in ranked:
            if rank < len(cells) and len(out) < count:
                out.append(cells[rank])
    return out


def _window(array: np.ndarray, i: int, j: int, half: int = HALF) -> np.ndarray:
    """The ``(2·half+1)²`` cells of ``array`` around ``(i, j)``, NaN beyond its edges."""
    n0, n1 = array.shape
    out = np.full((2 * half + 1, 2 * half + 1), np.nan, np.float32)
    i0, i1, j0, j1 = (
        max(i - half, 0),
        min(i + half + 1, n0),
        max(j - half, 0),
        min(j + half + 1, n1),
    )
    out[i0 - i + half : i1 - i + half, j0 - j + half : j1 - j + half] = array[i0:i1, j0:j1]
    return out


def height_patch(
    features: np.ndarray, channels: Sequence[str], cell: TypicalCell
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The 11 × 11 cells around ``cell``: the height (``mu``, else ``mu_obs``) and the observed
    span's low and high edges (``mu_obs`` ∓ δz/2, NaN where unobserved), each relative to the
    centre cell's height; None without a height channel."""
    height = _channel(features, channels, "mu", "mu_obs")
    if height is None:
        return None
    observed = features[-1] > 0
    mean = _channel(features, channels, "mu_obs")
    dz = _channel(features, channels, "dz")
    if mean is None:
        mean = height
    half_span = np.zeros_like(mean) if dz is None else np.nan_to_num(dz) / 2
    low = np.where(observed, mean - half_span, np.nan)
    high = np.where(observed, mean + half_span, np.nan)
    patch = _window(height, cell.i, cell.j)
    ref = patch[HALF, HALF]
    if not math.isfinite(float(ref)):
        ref = float(np.nanmedian(patch)) if np.isfinite(patch).any() else 0.0
    return (
        patch - ref,
        _window(low, cell.i, cell.j) - ref,
        _window(high, cell.i, cell.j) - ref,
    )


def richest_frame(frames: Sequence[PredictedFrame], c: int) -> int | None:
    """The index of the frame with the most cells of class ``c`` (None: no frame has one)."""
    counts = [int((f.classes == c).sum()) for f in frames]
    if not counts or max(counts) == 0:
        return None
    return int(np.argmax(counts))


# --- pictures ------------------------------------------------------------------------------

CELL_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf")
OTHER_GREY = (0.62, 0.62, 0.62)
UNOBSERVED = (0.95, 0.95, 0.95)


def draw_class_picture(
    path: str | Path,
    c: int,
    level: int,
    frames: Sequence[PredictedFrame],
    channels: Sequence[str],
    typical: Sequence[TypicalCell],
) -> None:
    """``path``: class ``c``'s picture (matplotlib, Agg): the height around its typical cells
    on one colour scale, a side view of them and the map of the frame where it has the most
    cells, this class in its colour and the others grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from terracld.io import atomic_write_with
    from terracld.labels.positive_pictures import extent
    from terracld.picture import (
        class_colour,
        data_direction,
        draw_scale_bar,
        draw_vehicle,
        legend_handles,
    )

    name = NAME_OF.get(int(level), str(level)).replace("_", "-")
    fig = plt.figure(figsize=(12.0, 8.0), dpi=80)
    fig.suptitle(f"class {c}: {name}", fontsize=12)
    grid_spec = fig.add_gridspec(2, TYPICAL + 1, height_ratios=(1.0, 2.2),
                                 width_ratios=(*([1.0] * TYPICAL), 0.08))  # fmt: skip
    patches = [height_patch(frames[t.index].features, channels, t) for t in typical]
    cell_size = frames[0].grid.cell_size if frames else 0.2
    side = (HALF + 0.5) * cell_size
    drawn = [p for p in patches if p is not None]
    image = None
    if drawn:
        scale = max(float(np.nanmax(np.abs(p[0]))) if np.isfinite(p[0]).any() else 0.0
                    for p in drawn)  # fmt: skip
        scale = max(scale, 0.05)
        for k, (cell, patch) in enumerate(zip(typical, patches, strict=True)):
            ax = fig.add_subplot(grid_spec[0, k])
            ax.set_xticks([])
            ax.set_yticks([])
            if patch is None:
                continue
            image = ax.imshow(patch[0].T, origin="lower", extent=(-side, side, -side, side),
                              cmap="coolwarm", vmin=-scale, vmax=scale,
                              interpolation="nearest")  # fmt: skip
            ax.axhline(0.0, color=CELL_COLOURS[k], lw=1.0, ls="--")
            ax.plot([0.0], [0.0], marker="+", color="black", markersize=8)
            frame = frames[cell.index].frame
            ax.set_title(f"frame {frame}, δz {cell.dz:.2f} m", fontsize=8, color=CELL_COLOURS[k])
        colour_bar = fig.colorbar(image, cax=fig.add_subplot(grid_spec[0, TYPICAL]))
        colour_bar.set_label("height − centre (m)", fontsize=8)
    else:
        ax = fig.add_subplot(grid_spec[0, :TYPICAL])
        ax.axis("off")
        note = "no height channel" if typical else f"no cell of class {c} in the chosen frames"
        ax.text(0.5, 0.5, note, ha="center", va="center", fontsize=11)

    profile = fig.add_subplot(grid_spec[1, :3])
    offsets = (np.arange(2 * HALF + 1) - HALF) * cell_size
    for k, patch in enumerate(patches):
        if patch is None:
            continue
        surface, low, high = (a[:, HALF] for a in patch)  # along world x through the centre
        colour = CELL_COLOURS[k]
        profile.fill_between(offsets, low, high, color=colour, alpha=0.18, lw=0)
        profile.plot(offsets, surface, color=colour, lw=1.5, marker=".")
    if not drawn:
        profile.axis("off")
    profile.axhline(0.0, color="0.3", lw=0.6)
    profile.set_xlabel("world x offset from the cell (m)")
    profile.set_ylabel("height − centre (m)")
    profile.set_title("surface and observed height span (line: μ; band: μ̂ ± δz/2)", fontsize=9)

    view = fig.add_subplot(grid_spec[1, 3:])
    richest = richest_frame(frames, c)
    if richest is None:
        view.axis("off")
        view.text(0.5, 0.5, f"no cell of class {c} in the chosen frames", ha="center",
                  va="center", fontsize=11)  # fmt: skip
    else:
        f = frames[richest]
        observed = f.features[-1] > 0
        rgb = np.empty((*f.classes.shape, 3))
        rgb[:] = UNOBSERVED
        rgb[observed & (f.classes != NONE)] = OTHER_GREY
        colour = tuple(v / 255 for v in class_colour(c))
        rgb[f.classes == c] = colour
        view.imshow(rgb.transpose(1, 0, 2), origin="lower", extent=extent(f.grid),
                    interpolation="nearest")  # fmt: skip
        for k, cell in enumerate(typical):
            if cell.index == richest:
                x = f.grid.x0 + (cell.i + 0.5) * f.grid.cell_size
                y = f.grid.y0 + (cell.j + 0.5) * f.grid.cell_size
                view.plot([x], [y], marker="o", mfc="none", mec=CELL_COLOURS[k], ms=9, mew=2)
        centre = (f.grid.n // 2 + 0.5) * f.grid.cell_size
        direction = None if f.yaw is None else data_direction(f.yaw)
        size = 0.06 * f.grid.n * f.grid.cell_size
        draw_vehicle(view, f.grid.x0 + centre, f.grid.y0 + centre, direction, size,
                     label="vehicle, heading" if direction is not None else "vehicle")  # fmt: skip
        draw_scale_bar(view)
        share = 100.0 * float((f.classes == c).sum()) / max(int(observed.sum()), 1)
        entries = [(colour, f"class {c} ({share:.1f} %)"), (OTHER_GREY, "other classes"),
                   (UNOBSERVED, "unobserved")]  # fmt: skip
        handles = view.get_legend_handles_labels()[0] + legend_handles(entries)
        view.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.9)
        view.set_xlabel("world x (m)")
        view.set_ylabel("world y (m)")
        view.set_title(f"frame {f.frame}: class {c} among the classes", fontsize=9)
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


# --- text ----------------------------------------------------------------------------------


def _number(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def classes_markdown(
    model: str,
    data: str,
    sequence: str,
    frames: Sequence[int],
    levels_path: str,
    levels: Sequence[int],
    rows: Sequence[dict[str, Any]],
    counts: np.ndarray,  # (K,) the chosen frames' observed cells of each class
    observed: int,  # the chosen frames' observed cells
    lines: Lines,
    pictures: Sequence[str],  # per class, relative to the markdown file
) -> str:
    """``classes.md``: how to apply an edited levels file, then a section per class with its
    level and why, its statistics against the platform lines, its share of the chosen frames'
    observed cells and its picture."""
    shown = ", ".join(str(f) for f in frames)
    out = [
        f"# The learned classes of {model}",
        "",
        f"Each class below has the level the model gives it, and why. To give a class another "
        f"level, edit its `level` in `{levels_path}` (traversable, risky or non_traversable) "
        f"and apply the file to the model without retraining: "
        f"`terracld predict {data} --model {model} --levels {levels_path}` "
        f"(`terracld stream` and `terracld experiment` take `--levels` too).",
        "",
        f"Pictures and shares: frames {shown} of sequence {sequence} ({observed} observed "
        f"cells). Statistics: the model's key-frame cells (`class_statistics`). Platform lines: "
        f"ground g = {lines.ground:.3f} m, slope s = {lines.slope:.3f} rad, brush "
        f"b = {lines.brush:.3f} m, rigid below penetration ρ = {lines.rigid:.3f}.",
    ]
    for c, level in enumerate(levels):
        row = rows[c]
        shares = row["shares"]
        name = NAME_OF.get(int(level), str(level))
        share = 100.0 * float(counts[c]) / max(observed, 1)
        out += [
            "",
            f"## Class {c}: {name}",
            "",
            f"Why: {row['why']}.",
            "",
            "| statistic | class | platform line |",
            "|---|---:|---|",
            f"| observed key-frame cells | {row['cells']} | |",
            f"| median δz (m) | {_number(row['median_dz'])} | ground line {lines.ground:.3f} m, "
            f"brush line {lines.brush:.3f} m |",
            f"| median penetration ρ | {_number(row['penetration'])} | rigid below "
            f"{lines.rigid:.3f} |",
            f"| median normal angle θ_n (rad) | {_number(row['slope'])} | slope line "
            f"{lines.slope:.3f} rad |",
            f"| cells within the ground line | {100 * shares['traversable']:.1f} % | "
            f"δz ≤ {lines.ground:.3f} m |",
            f"| cells compliant under the brush line | {100 * shares['risky']:.1f} % | "
            f"{lines.ground:.3f} < δz ≤ {lines.brush:.3f} m, ρ ≥ {lines.rigid:.3f} |",
            f"| cells beyond the platform | {100 * shares['non_traversable']:.1f} % | "
            f"δz > {lines.brush:.3f} m, or rigid and above the ground or slope line |",
            f"| share of the chosen frames' observed cells | {share:.1f} % ({int(counts[c])}) | |",
            "",
            f"![class {c}]({pictures[c]})",
        ]
    return "\n".join(out) + "\n"


def summary_table(
    levels: Sequence[int], rows: Sequence[dict[str, Any]], counts: np.ndarray, observed: int
) -> list[str]:
    """The lines ``terracld classes`` prints: class, level, share of the chosen frames'
    observed cells, median δz and why, one line a class."""
    out = [f"{'class':>5}  {'level':<15}  {'share':>6}  {'med δz':>7}  why"]
    for c, level in enumerate(levels):
        share = 100.0 * float(counts[c]) / max(observed, 1)
        dz = rows[c]["median_dz"]
        dz_text = "–" if dz is None else f"{dz:.3f}"
        name = NAME_OF.get(int(level), str(level))
        out.append(f"{c:>5}  {name:<15}  {share:5.1f}%  {dz_text:>7}  {rows[c]['why']}")
    return out
