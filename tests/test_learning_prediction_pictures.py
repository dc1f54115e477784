"""Prediction pictures: every class of any K gets a colour of its own (K = 12 by default)."""

import numpy as np

from terracld.learning.prediction_pictures import LEVEL_COLOURS, class_legend, colour_classes


def test_every_class_of_twelve_is_painted_and_in_the_legend():
    cls = np.arange(12, dtype=np.uint8).reshape(3, 4)
    cls[0, 0] = 255  # unknown
    rgb = colour_classes(cls)
    colours = {tuple(int(v) for v in rgb[i, j]) for i in range(3) for j in range(4)}
    assert len(colours) == 12  # eleven classes and the unknown grey, all different
    assert tuple(rgb[2, 3]) != LEVEL_COLOURS[255]  # class 11 is not painted as unknown
    legend = class_legend(12)
    assert len(legend) == 13 and len({c for c, _ in legend}) == 13
    assert legend[11][1] == "class 11" and legend[0][1] == "class 0 (driven)"
    assert {c for c, _ in legend[:12]} >= colours - {LEVEL_COLOURS[255]}
