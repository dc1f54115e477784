"""PNG pictures of a prediction, like the paper's Fig. 9b (green / yellow / red levels).

Seen from above with world x up and world y to the left, as the feature-map pictures; one
pixel a cell, scaled by ``scale``; the vehicle at the centre marked by a black cross.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.io import atomic_path

LEVEL_COLOURS = {0: (40, 170, 60), 1: (240, 200, 40), 2: (210, 40, 40), 255: (60, 60, 60)}
CLASS_COLOURS = [
    (40, 170, 60),
    (240, 200, 40),
    (230, 120, 30),
    (150, 60, 160),
    (40, 120, 210),
    (120, 80, 40),
    (0, 170, 170),
    (200, 200, 200),
]


def _to_image(rgb: np.ndarray, scale: int) -> np.ndarray:
    img = rgb[::-1, ::-1]  # rows: i (world x) upward; columns: j (world y) to the left
    img = img.repeat(scale, axis=0).repeat(scale, axis=1)
    c, r = img.shape[0] // 2, max(2, 2 * scale)
    img[c - r : c + r + 1, c] = 0
    img[c, c - r : c + r + 1] = 0
    return np.ascontiguousarray(img)


def colour_levels(level: np.ndarray) -> np.ndarray:
    out = np.zeros((*level.shape, 3), np.uint8)
    for value, colour in LEVEL_COLOURS.items():
        out[level == value] = colour
    return out


def colour_classes(cls: np.ndarray) -> np.ndarray:
    out = np.full((*cls.shape, 3), LEVEL_COLOURS[255], np.uint8)
    for c, colour in enumerate(CLASS_COLOURS):
        out[cls == c] = colour
    return out


def write_png(path: str | Path, rgb: np.ndarray, scale: int = 2) -> None:
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(_to_image(rgb, scale)).save(tmp, format="PNG")
