"""What every map picture for a person carries: a legend, a scale bar, the vehicle.

A map picture that terracld writes for a person (not the map_server cost image) shows the legend
of its levels (or a colour bar), a scale bar in metres and the vehicle's position with an arrow
along its heading; helpers for matplotlib axes and for arrays drawn with PIL.

Headings are world yaws (rad, counter-clockwise from world x); the drawing helpers take
directions in the picture's own coordinates (``data_direction``, ``pixel_direction``).
"""

from __future__ import annotations

import colorsys
import functools
import math
from collections.abc import Sequence

import numpy as np

VEHICLE_COLOUR = (0.85, 0.0, 0.85)  # the vehicle's arrow: magenta, unlike any level or colour map


def nice_length(span: float) -> float:
    """A round length (1, 2 or 5 × 10^k) near a fifth of ``span`` (m) for a scale bar."""
    target = max(span, 1e-9) / 5.0
    power = 10.0 ** math.floor(math.log10(target))
    candidates = [m * power for m in (1.0, 2.0, 5.0, 10.0)]
    return min(candidates, key=lambda c: abs(math.log(c / target)))


def yaw_of(pose: np.ndarray) -> float:
    """rad, the world yaw of the x axis of ``pose: (4, 4)`` (the heading of a body pose)."""
    return math.atan2(float(pose[1, 0]), float(pose[0, 0]))


# --- matplotlib ----------------------------------------------------------------------------


def draw_scale_bar(ax, length: float | None = None) -> float:
    """A scale bar of ``length`` m (a round fifth of the view by default) at the lower left."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    length = nice_length(abs(x1 - x0)) if length is None else length
    sx = math.copysign(1.0, x1 - x0)
    start = x0 + 0.05 * (x1 - x0)
    y = y0 + 0.05 * (y1 - y0)
    for width, colour in ((5, "white"), (3, "black")):
        ax.plot([start, start + sx * length], [y, y], color=colour, lw=width,
                solid_capstyle="butt", zorder=6)  # fmt: skip
    ax.text(start + sx * length / 2, y + 0.025 * (y1 - y0), f"{length:g} m", ha="center",
            va="bottom", fontsize=7, zorder=6,
            bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1})  # fmt: skip
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    return length


def draw_vehicle(ax, x: float, y: float, direction: tuple[float, float] | None,
                 size: float, label: str | None = "vehicle") -> None:  # fmt: skip
    """The vehicle at data ``(x, y)``, an arrow ``size`` long along ``direction`` (data axes)."""
    if direction is None:
        ax.plot([x], [y], marker="o", color=VEHICLE_COLOUR, markeredgecolor="white",
                markersize=6, zorder=7, label=label)  # fmt: skip
        return
    dx, dy = direction
    norm = math.hypot(dx, dy) or 1.0
    dx, dy = dx / norm * size, dy / norm * size
    ax.arrow(x - dx / 2, y - dy / 2, dx, dy, width=size * 0.12, head_width=size * 0.5,
             head_length=size * 0.45, length_includes_head=True, facecolor=VEHICLE_COLOUR,
             edgecolor="black", linewidth=0.5, zorder=7, label=label)  # fmt: skip


def data_direction(yaw: float, axes: str = "xy") -> tuple[float, float]:
    """The heading ``yaw`` as a direction in data axes: ``"xy"`` (world x right, y up) or
    ``"yx"`` (horizontal = world y, vertical = world x, the feature-map panels)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return (c, s) if axes == "xy" else (s, c)


def legend_handles(entries: Sequence[tuple[Sequence[float], str]]) -> list:
    """Patches for a legend of ``(rgb in [0, 1], name)`` entries."""
    from matplotlib.patches import Patch

    return [Patch(facecolor=rgb, edgecolor="0.4", label=name) for rgb, name in entries]


# --- PIL -----------------------------------------------------------------------------------


def pixel_direction(yaw: float, layout: str) -> tuple[float, float]:
    """The heading ``yaw`` as ``(dcol, drow)`` in an image of ``layout``.

    ``"north_up"``: columns along world x, rows from +y down (the stream's map images);
    ``"x_up"``: rows from +x down, columns from +y (to the left) to −y (the predict pictures)."""
    c, s = math.cos(yaw), math.sin(yaw)
    if layout == "north_up":
        return c, -s
    if layout == "x_up":
        return -s, -c
    raise ValueError(f"unknown image layout {layout!r}")


@functools.lru_cache(maxsize=4)
def _font(size: int):  # loading a FreeType font costs more than drawing a picture
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def annotate_image(
    rgb: np.ndarray,  # (H, W, 3) uint8, the map
    metres_per_pixel: float,  # of ``rgb``
    legend: Sequence[tuple[Sequence[int], str]],  # (rgb 0-255, name) per level
    vehicle: tuple[float, float] | None = None,  # (col, row) of the vehicle in ``rgb``'s pixels
    direction: tuple[float, float] | None = None,  # (dcol, drow), the vehicle's heading
    title: str | None = None,
    scale: int = 1,  # the map is drawn ``scale`` pixels a pixel of ``rgb`` (nearest)
) -> np.ndarray:
    """The map with its scale bar and vehicle drawn on it, and a legend panel at its right; the
    legend panel and the labels (FreeType text, the costly part) are drawn once and reused."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.ascontiguousarray(rgb))
    if scale != 1:
        image = image.resize((image.width * scale, image.height * scale), Image.Resampling.NEAREST)
        metres_per_pixel /= scale
        if vehicle is not None:
            vehicle = (vehicle[0] * scale, vehicle[1] * scale)
    w, h = image.size
    key = tuple((tuple(int(c) for c in colour), str(name)) for colour, name in legend)
    panel = _legend_panel(key, vehicle is not None, direction is not None)
    top = 20 if title else 0
    canvas = Image.new("RGB", (w + panel.width, max(h, panel.height) + top), "white")
    canvas.paste(image, (0, top))
    canvas.paste(panel, (w, top))
    draw = ImageDraw.Draw(canvas)
    if title:
        canvas.paste(_text(title), (4, 3))
    # scale bar: a round length, lower left of the map
    length = nice_length(w * metres_per_pixel)
    px = length / metres_per_pixel
    x0, y = 10, top + h - 14
    label = _text(f"{length:g} m")
    draw.rectangle((x0 - 3, y - 17, x0 + max(px, label.width) + 3, y + 5), fill=(255, 255, 255))
    draw.rectangle((x0, y - 1, x0 + px, y + 2), fill="black")
    canvas.paste(label, (int(x0 + px / 2 - label.width / 2), y - 16))
    if vehicle is not None:
        _vehicle_marker(draw, vehicle[0], vehicle[1] + top, direction, max(8.0, w / 25))
    return np.asarray(canvas)


@functools.lru_cache(maxsize=64)
def _text(text: str):
    """``text`` in black on white, as a small PIL image."""
    from PIL import Image, ImageDraw

    font = _font(12)
    _, _, right, lower = font.getbbox(text)
    image = Image.new("RGB", (right + 2, lower + 2), "white")
    ImageDraw.Draw(image).text((1, 1), text, fill="black", font=font)
    return image


@functools.lru_cache(maxsize=16)
def _legend_panel(legend: tuple[tuple[tuple[int, ...], str], ...], vehicle: bool, heading: bool):
    """The legend: a swatch and a name per level, then the vehicle's marker."""
    from PIL import Image, ImageDraw

    rows = len(legend) + int(vehicle)
    panel = Image.new("RGB", (150, 22 * rows + 16), "white")
    draw = ImageDraw.Draw(panel)
    lx, ly = 10, 8
    for colour, name in legend:
        draw.rectangle((lx, ly, lx + 14, ly + 14), fill=colour, outline=(100, 100, 100))
        panel.paste(_text(name), (lx + 20, ly))
        ly += 22
    if vehicle:
        _vehicle_marker(draw, lx + 7, ly + 8, (1.0, 0.0) if heading else None, 9.0)
        panel.paste(_text("vehicle, heading" if heading else "vehicle"), (lx + 20, ly))
    return panel


def _vehicle_marker(draw, cx: float, cy: float, direction, size: float) -> None:
    fill = tuple(int(255 * c) for c in VEHICLE_COLOUR)
    if direction is None:
        r = size / 3
        draw.ellipse((cx - r, cy - r, cx + r, cy + r), fill=fill, outline="white")
        return
    dx, dy = direction
    norm = math.hypot(dx, dy) or 1.0
    dx, dy = dx / norm, dy / norm
    tip = (cx + dx * size * 0.6, cy + dy * size * 0.6)
    back = (cx - dx * size * 0.4, cy - dy * size * 0.4)
    left = (back[0] - dy * size * 0.35, back[1] + dx * size * 0.35)
    right = (back[0] + dy * size * 0.35, back[1] - dx * size * 0.35)
    draw.polygon([tip, left, right], fill=fill, outline="white")


CLASS_COLOURS = [
    (40, 170, 60),
    (240, 200, 40),
    (230, 120, 30),
    (150, 60, 160),
    (40, 120, 210),
    (120, 80, 40),
    (0, 170, 170),
    (200, 200, 200),
]  # classes 0-7; further classes get hues spread by the golden ratio (class_colour)


def class_colour(c: int) -> tuple[int, int, int]:
    """The colour of class ``c``: the fixed eight first, then distinct hues for any K."""
    if c < len(CLASS_COLOURS):
        return CLASS_COLOURS[c]
    r, g, b = colorsys.hsv_to_rgb((0.13 + 0.618034 * c) % 1.0, 0.75, 0.9)
    return (round(r * 255), round(g * 255), round(b * 255))
