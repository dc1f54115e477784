"""Map pictures for a person: scale bar, vehicle and heading, legend (terracld.picture)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from terracld.data.ontology import Level
from terracld.picture import (
    VEHICLE_COLOUR,
    annotate_image,
    data_direction,
    nice_length,
    pixel_direction,
    yaw_of,
)
from terracld.stream.export import COLOUR_SCALE, colour_picture, level_colours, north_up


@pytest.mark.parametrize(("span", "want"), [(40.0, 10.0), (20.0, 5.0), (7.0, 1.0), (300.0, 50.0)])
def test_scale_bars_are_round_lengths_near_a_fifth_of_the_view(span, want):
    assert nice_length(span) == want


def test_headings_point_the_same_way_in_every_layout():
    yaw = math.radians(90.0)  # facing world +y
    np.testing.assert_allclose(data_direction(yaw), (0.0, 1.0), atol=1e-12)
    np.testing.assert_allclose(data_direction(yaw, "yx"), (1.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(pixel_direction(yaw, "north_up"), (0.0, -1.0), atol=1e-12)  # up
    np.testing.assert_allclose(pixel_direction(yaw, "x_up"), (-1.0, 0.0), atol=1e-12)  # left
    pose = np.eye(4)
    pose[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
    assert yaw_of(pose) == pytest.approx(yaw)


def test_annotated_picture_keeps_the_map_and_adds_a_legend_panel():
    rgb = np.full((100, 120, 3), 200, np.uint8)
    legend = [((0, 255, 0), "traversable"), ((255, 0, 0), "non-traversable")]
    out = annotate_image(rgb, 0.1, legend, vehicle=(60.0, 50.0), direction=(1.0, 0.0))
    assert out.shape[0] >= 100 and out.shape[1] > 120
    assert (out[:100, 120:] != 255).any()  # the legend's swatches and names
    np.testing.assert_array_equal(out[0, 0], (200, 200, 200))  # the map's corner untouched
    vehicle = np.asarray([round(255 * c) for c in VEHICLE_COLOUR])
    assert (np.abs(out[45:56, 55:66].astype(int) - vehicle).sum(axis=2) < 10).any()
    assert (out[80:100, :60] == 0).any()  # the black scale bar, lower left


def test_the_stream_colour_picture_marks_the_vehicle_where_it_is():
    level = np.full((50, 40), Level.TRAVERSABLE, np.uint8)  # (nx, ny), 0.5 m cells
    pose = np.eye(4)
    pose[:2, 3] = (5.0 + 12.25, -3.0 + 7.25)  # cell (24, 14) of a map with corner (5, -3)
    image = colour_picture(level, 0.5, 5.0, -3.0, pose)
    s = COLOUR_SCALE
    col, row = 24 * s + s // 2, (40 - 1 - 14) * s + s // 2
    vehicle = np.asarray([round(255 * c) for c in VEHICLE_COLOUR])
    assert np.abs(image[row, col].astype(int) - vehicle).sum() < 10
    np.testing.assert_array_equal(image[0, 0], north_up(level_colours(level))[0, 0])
