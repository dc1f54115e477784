"""PNG pictures of a prediction, like the paper's Fig. 9b (green / yellow / red levels).

World x up, world y to the left, one pixel a cell times ``scale``; the vehicle's arrow, a
scale bar and the legend (``terracld.picture``), drawn by PIL.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.data.ontology import NO_CLASS, Level
from terracld.io import atomic_path
from terracld.picture import annotate_image, class_colour, pixel_direction

LEVEL_COLOURS = {0: (40, 170, 60), 1: (240, 200, 40), 2: (210, 40, 40), Level.UNKNOWN: (60, 60, 60)}
LEVEL_NAMES = {0: "traversable", 1: "risky", 2: "non-traversable", Level.UNKNOWN: "unknown"}


def level_legend() -> list[tuple[tuple[int, int, int], str]]:
    return [(LEVEL_COLOURS[v], name) for v, name in LEVEL_NAMES.items()]


def class_legend(k: int) -> list[tuple[tuple[int, int, int], str]]:
    """The legend of ``k`` classes (class 0: the driven terrain) and of unknown cells."""
    names = [f"class {c}" + (" (driven)" if c == 0 else "") for c in range(k)]
    return [
        *((class_colour(c), n) for c, n in enumerate(names)),
        (LEVEL_COLOURS[Level.UNKNOWN], "unknown"),
    ]


def colour_levels(level: np.ndarray) -> np.ndarray:
    out = np.zeros((*level.shape, 3), np.uint8)
    for value, colour in LEVEL_COLOURS.items():
        out[level == value] = colour
    return out


def colour_classes(cls: np.ndarray) -> np.ndarray:
    out = np.full((*cls.shape, 3), LEVEL_COLOURS[Level.UNKNOWN], np.uint8)
    for c in np.unique(cls[cls != NO_CLASS]):
        out[cls == c] = class_colour(int(c))
    return out


def write_png(
    path: str | Path,
    rgb: np.ndarray,  # (n, n, 3) uint8 indexed [i, j]
    scale: int = 2,
    cell_size: float = 0.2,  # m
    legend: list[tuple[tuple[int, int, int], str]] | None = None,  # default: the levels
    yaw: float | None = None,  # rad, the vehicle's world heading; None: position only
    title: str | None = None,
) -> None:
    """The map with the vehicle (centre cell), a scale bar and a legend, as a PNG."""
    from PIL import Image

    n = rgb.shape[0]
    centre = n - 1 - n // 2 + 0.5  # the vehicle's cell n // 2, flipped
    direction = None if yaw is None else pixel_direction(yaw, "x_up")
    image = annotate_image(
        np.ascontiguousarray(rgb[::-1, ::-1]),  # rows: i (world x) upward; columns: j to the left
        cell_size,
        level_legend() if legend is None else legend,
        vehicle=(centre, centre),
        direction=direction,
        title=title,
        scale=scale,
    )
    with atomic_path(path) as tmp:
        Image.fromarray(image).save(tmp, format="PNG")
