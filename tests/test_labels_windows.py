"""Patches, windows, augmentation and the dense tiling: properties and known answers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from terracld.labels.windows import (
    Augmentation,
    augment_window,
    axis_window_starts,
    candidate_labels,
    centre_values,
    crop_window,
    dense_tiling,
    height_channel_indices,
    lattice_origins,
    origin_range,
    sample_lattice_origins,
    scatter_tokens,
    window_centres,
)

M, W = 3, 4  # small patches and windows keep the tests fast; the code does not care


def cell_id_map(n: int, channels: int = 2) -> np.ndarray:
    """A feature map whose channel 0 is 1 + the flat cell id, the last the mask (all 1)."""
    f = np.ones((channels, n, n), np.float32)
    f[0] = 1 + np.arange(n * n).reshape(n, n)
    return f


def test_window_centres_are_the_patch_centres_row_major():
    c = window_centres(10, 20, m=11, w=2)
    assert c.tolist() == [[15, 25], [15, 36], [26, 25], [26, 36]]


def test_candidate_labels_are_one_hot_class_0_or_all_ones():
    y = candidate_labels(np.array([True, False, True]), k=4)
    assert y.dtype == np.float32
    assert y.tolist() == [[1, 0, 0, 0], [1, 1, 1, 1], [1, 0, 0, 0]]


def test_centre_values_fill_outside_the_map():
    grid = np.arange(9).reshape(3, 3)
    out = centre_values(grid, np.array([[0, 0], [2, 1], [-1, 0], [1, 3]]), fill=-7)
    assert out.tolist() == [0, 7, -7, -7]


def test_crop_window_pads_with_zeros():
    f = cell_id_map(8)
    crop = crop_window(f, -2, 5, 6)
    assert crop.shape == (2, 6, 6)
    assert np.array_equal(crop[:, 2:, :3], f[:, :4, 5:8])
    assert not crop[:, :2].any() and not crop[:, :, 3:].any()  # mask 0 in the padding


def test_window_origin_range():
    lo, hi = origin_range(20, M, W, border_pad=0)
    assert (lo, hi) == (0, 8)  # 9 positions of a 12-cell window along 20 cells
    assert origin_range(20, M, W, border_pad=1) == (-1, 9)
    with pytest.raises(ValueError):
        origin_range(10, M, W, 0)


def test_lattice_origins_are_the_corners_of_one_patch_lattice():
    assert lattice_origins(20, M, W, phase=0).tolist() == [0, 3, 6]  # range [0, 8]
    assert lattice_origins(20, M, W, phase=2).tolist() == [2, 5, 8]
    assert lattice_origins(20, M, W, phase=4).tolist() == [1, 4, 7]  # phase mod M
    assert lattice_origins(20, M, W, phase=1, border_pad=1).tolist() == [0, 3, 6, 9]
    o = sample_lattice_origins(20, M, W, 2000, (1, 2), np.random.default_rng(0))
    assert set(o[:, 0].tolist()) == {1, 4, 7} and set(o[:, 1].tolist()) == {2, 5, 8}


def test_height_channels_by_name():
    assert height_channel_indices(["mu_obs", "var_obs", "mu", "dz", "observed"]) == (0, 2)


@pytest.mark.parametrize("seed", range(8))
def test_augmentation_keeps_centre_cells_with_their_patches(seed):
    rng = np.random.default_rng(seed)
    window = cell_id_map(M * W)
    aug = Augmentation(cell_dropout=0.5)
    view, index = augment_window(window, M, W, aug, rng)
    assert view.shape == window.shape and sorted(index.tolist()) == list(range(W * W))
    h = M // 2
    for p in range(W * W):
        a, b = divmod(p, W)
        oa, ob = divmod(int(index[p]), W)
        # the centre cell of token p is the centre of the original patch it holds, never dropped
        assert view[0, a * M + h, b * M + h] == window[0, oa * M + h, ob * M + h]
        assert view[-1, a * M + h, b * M + h] == 1
        # and the token's cells are the original patch's cells (rotated), less dropped ones
        patch = view[0, a * M : (a + 1) * M, b * M : (b + 1) * M]
        orig = window[0, oa * M : (oa + 1) * M, ob * M : (ob + 1) * M]
        kept = view[-1, a * M : (a + 1) * M, b * M : (b + 1) * M] > 0
        assert set(patch[kept].tolist()) <= set(orig.ravel().tolist())


def test_all_eight_symmetries_are_drawn():
    window = cell_id_map(M * W)
    seen = {
        tuple(augment_window(window, M, W, Augmentation(), np.random.default_rng(s))[1])
        for s in range(200)
    }
    assert len(seen) == 8


def test_dropout_zeroes_features_and_mask_but_never_centres():
    window = cell_id_map(M * W, channels=3)
    view, _ = augment_window(
        window,
        M,
        W,
        Augmentation(
            elevation_noise=0.0, cell_dropout=0.6, rotations=False, flips=False, fill_value=-1.0
        ),
        np.random.default_rng(1),
    )
    dropped = view[-1] == 0
    assert 0.4 < dropped.mean() < 0.6  # 0.6 of the 8/9 non-centre cells
    assert (view[:-1, dropped] == -1.0).all()
    assert not dropped[M // 2 :: M, M // 2 :: M].any()


def test_elevation_noise_touches_observed_heights_only():
    window = np.zeros((3, M * W, M * W), np.float32)
    window[-1, :, : M * W // 2] = 1.0  # half observed
    aug = Augmentation(
        height_channels=(0,), elevation_noise=0.05, cell_dropout=0.0, rotations=False, flips=False
    )
    view, _ = augment_window(window, M, W, aug, np.random.default_rng(2))
    half = M * W // 2
    assert view[0, :, :half].std() == pytest.approx(0.05, rel=0.2)
    assert not view[0, :, half:].any() and not view[1].any()


# -- dense tiling ----------------------------------------------------------------------------


@pytest.mark.parametrize(("n", "m", "w"), [(20, 3, 4), (23, 5, 2), (30, 3, 10)])
def test_every_shift_holds_every_cell_of_its_token_centres(n, m, w):
    f = cell_id_map(n)
    tiling = dense_tiling(f, m, w)
    ids = tiling.windows[:, 0]  # (B, WM, WM); 0 in the padding
    shifts = {tuple(s) for s in tiling.shifts.tolist()}
    assert len(shifts) == m * m
    for shift in shifts:
        chosen = (tiling.shifts == torch.tensor(shift)).all(dim=1)
        values = ids[chosen].reshape(-1)
        values = values[values > 0].long() - 1
        seen = torch.bincount(values, minlength=n * n).view(n, n)  # windows may overlap
        rows = torch.arange(n)[(torch.arange(n) + shift[0]) % m == m // 2]
        cols = torch.arange(n)[(torch.arange(n) + shift[1]) % m == m // 2]
        assert bool((seen[rows[:, None], cols[None, :]] >= 1).all())


@pytest.mark.parametrize(("n", "m", "w"), [(20, 3, 4), (23, 5, 2), (200, 11, 10)])
def test_stride_1_makes_every_cell_the_centre_of_exactly_one_token(n, m, w):
    f = cell_id_map(n)
    tiling = dense_tiling(f, m, w, stride=1)
    c = tiling.centres.reshape(-1, 2)  # (B·W·W, 2)
    c = c[c[:, 0] >= 0]
    counts = torch.bincount(c[:, 0] * n + c[:, 1], minlength=n * n)
    assert torch.equal(counts, torch.ones(n * n, dtype=torch.long))
    # each token's centre cell holds the features of the cell it predicts
    h = m // 2
    centre_ids = tiling.windows[:, 0, h::m, h::m].reshape(len(tiling.windows), w * w)  # (B, W·W)
    ok = tiling.centres[..., 0] >= 0
    expect = 1 + tiling.centres[..., 0] * n + tiling.centres[..., 1]
    assert torch.equal(centre_ids[ok].long(), expect[ok])
    # scattering the centres gives back every cell's own index
    back = scatter_tokens(tiling.centres, tiling)  # (n, n, 2)
    ii, jj = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    assert torch.equal(back[..., 0], ii) and torch.equal(back[..., 1], jj)


def test_border_tokens_see_the_padding_as_unobserved():
    tiling = dense_tiling(cell_id_map(20), 3, 4)
    assert tiling.windows[:, -1].min() == 0  # mask 0 in the padding
    assert set(tiling.windows[:, -1].unique().tolist()) == {0.0, 1.0}


@pytest.mark.parametrize("stride", [2, 3])
def test_stride_fills_the_other_cells_from_the_nearest_centre(stride):
    n, m, w = 25, 5, 3
    tiling = dense_tiling(cell_id_map(n), m, w, stride=stride)
    assert len({tuple(s) for s in tiling.shifts.tolist()}) == len(range(0, m, stride)) ** 2
    back = scatter_tokens(tiling.centres, tiling)  # (n, n, 2): cell each one was filled from
    ii = torch.arange(n)
    di = (back[..., 0] - ii[:, None]).abs()
    dj = (back[..., 1] - ii[None, :]).abs()
    assert di.max() <= stride - 1 and dj.max() <= stride - 1  # gaps between centres ≤ stride
    computed = tiling.centres.reshape(-1, 2)
    computed = computed[computed[:, 0] >= 0]
    assert (back.reshape(-1, 2)[:, None] == computed[None]).all(-1).any(-1).all()


def test_scatter_keeps_trailing_dimensions():
    tiling = dense_tiling(cell_id_map(20), 3, 4)
    values = torch.randn(len(tiling.windows), 16, 5)  # (B, W·W, K)
    out = scatter_tokens(values, tiling)
    assert out.shape == (20, 20, 5)
    b, p = 0, 5
    i, j = tiling.centres[b, p].tolist()
    if i >= 0:
        assert torch.equal(out[i, j], values[b, p])


@pytest.mark.parametrize(("n", "m", "w"), [(200, 11, 10), (24, 3, 4), (50, 5, 3), (121, 11, 11)])
def test_inference_windows_reach_no_further_past_the_map_than_half_a_patch(n, m, w) -> None:
    """Inference windows reach at most M // 2 cells past the map (training windows
    BORDER_PAD); every cell is still a centre."""
    for stride in (1, 2, 3):
        tiling = dense_tiling(cell_id_map(n), m, w, stride=stride)
        for a in range(0, m, stride):
            starts = axis_window_starts(n, m, w, a)
            assert min(starts) >= -(m // 2)
            assert max(starts) + w * m <= n + m // 2
        centres = tiling.centres.reshape(-1, 2)
        keep = centres[:, 0] >= 0
        if stride == 1:
            hit = torch.zeros(n, n, dtype=torch.bool)
            hit[centres[keep, 0], centres[keep, 1]] = True
            assert bool(hit.all())
