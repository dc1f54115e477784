"""Dense prediction: the tiling matches labels.windows, the conv fast path equals the plain one."""

from __future__ import annotations

import pytest
import torch

from terracld.labels.windows import dense_tiling
from terracld.learning.build import make_learner
from terracld.learning.predict import (
    classes_and_confidence,
    predict_probabilities,
    scatter_to_map,
    tiling_geometry,
    window_crops,
)

C, N, M, W = 3, 20, 3, 4


def learner(kind: str = "lw_transformer"):
    torch.manual_seed(0)
    args = {
        "kind": kind,
        "in_channels": C,
        "patch": M,
        "window": W,
        "dim": 8,
        "depth": 2,
        "heads": 2,
        "relative_position_bias": True,
        "cnn_width": 4,
    }
    return make_learner(args, k=3, queue=16, classifier_hidden=8)


@pytest.mark.parametrize("stride", [1, 2, 3])
def test_geometry_and_crops_match_dense_tiling(stride: int) -> None:
    x = torch.randn(C, N, N)
    ref = dense_tiling(x, M, W, stride)
    geo = tiling_geometry(N, M, W, stride)
    assert torch.equal(geo.token_centres(), ref.centres)
    assert torch.equal(window_crops(x, geo), ref.windows)
    assert torch.equal(geo.nearest, ref.nearest_i)


def test_every_cell_is_one_token_centre_at_stride_1() -> None:
    geo = tiling_geometry(N, M, W, 1)
    c = geo.token_centres().reshape(-1, 2)
    c = c[c[:, 0] >= 0]
    assert len(c) == N * N and len(torch.unique(c[:, 0] * N + c[:, 1])) == N * N
    ids = torch.arange(geo.windows * W * W, dtype=torch.float32).view(geo.windows, W * W)
    out = scatter_to_map(ids, geo)  # each cell gets the id of its own token
    flat = geo.token_centres().reshape(-1, 2)
    keep = flat[:, 0] >= 0
    assert torch.equal(out[flat[keep, 0], flat[keep, 1]], ids.reshape(-1)[keep])


@pytest.mark.parametrize(("stride", "farthest"), [(1, 0), (2, 1), (3, 1), (4, 2), (6, 3)])
def test_nearest_fill_distance_at_the_paper_patch(stride: int, farthest: int) -> None:
    """At M = 11 stride 3 fills every cell between two centres from one at most a cell away."""
    geo = tiling_geometry(200, 11, 10, stride)
    centres = geo.token_centres().reshape(-1, 2)[:, 0]
    computed = torch.unique(centres[centres >= 0])
    assert torch.equal(torch.unique(geo.nearest), computed)  # filled from computed cells only
    inside = slice(int(computed[0]), int(computed[-1]) + 1)
    assert int((geo.nearest - torch.arange(200))[inside].abs().max()) == farthest


def test_default_stride_keeps_cells_within_one_cell() -> None:
    from terracld.config import TerraConfig

    patch = TerraConfig().patch
    geo = tiling_geometry(200, patch.m, patch.w, patch.dense_stride)
    off = (geo.nearest - torch.arange(200)).abs()
    assert int(off[2:-2].max()) <= 1 and int(off.max()) <= 2  # two cells at the map's edge


@pytest.mark.parametrize("stride", [1, 2])
def test_fast_path_equals_plain_path(stride: int) -> None:
    core = learner()
    x = torch.randn(C, N, N)
    fast = predict_probabilities(core, x, M, W, stride, chunk=5, fast=True)
    plain = predict_probabilities(core, x, M, W, stride, chunk=7, fast=False)
    assert fast.shape == (N, N, 3)
    assert torch.allclose(fast, plain, atol=1e-5)


def test_cnn_encoder_and_prototype_classes() -> None:
    core = learner("alexnet")
    x = torch.randn(C, N, N)
    x[-1] = 1.0
    x[-1, 0, 0] = 0.0
    probs = predict_probabilities(core, x, M, W, class_from="prototypes")
    cls, conf = classes_and_confidence(probs, x[-1])
    assert cls.shape == (N, N) and cls.dtype.name == "uint8"
    assert cls[0, 0] == 255 and conf[0, 0] == 0.0
    assert ((conf[1:] > 1 / 3 - 1e-6) & (conf[1:] <= 1.0)).all()
