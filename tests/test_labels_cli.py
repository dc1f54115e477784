"""``terracld label`` and ``terracld ground-truth`` end to end, as the console script runs them."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np

from conftest import run_terracld, straight_poses, write_rellis_sequence
from terracld.labels.store import load_grid_map


def terracld(*args: str | Path) -> subprocess.CompletedProcess:
    return run_terracld(*args)


def test_label_writes_masks_pictures_and_config(tmp_path: Path):
    write_rellis_sequence(tmp_path / "data", n_frames=12, poses=straight_poses(12, step=0.3))
    out = tmp_path / "labels"
    result = terracld(
        "label", tmp_path / "data", "--seq", "00000", "--frames", "2,6", "--out", out, "-q",
        "--png-every", "1", "--set", "labels.past_frames=3",
        "--set", "labels.future_frames=3",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "labelled 2 frames" in result.stdout
    assert {p.name for p in out.iterdir()} == {"G_000002.npz", "G_000006.npz", "config.yaml", "png"}
    assert {p.name for p in (out / "png").iterdir()} == {"G_000002.png", "G_000006.png"}
    grid, arrays = load_grid_map(out / "G_000006.npz")
    assert grid.n == 200 and grid.cell_size == 0.2 and int(arrays["frame"]) == 6
    positive = arrays["positive"]
    assert positive.dtype == bool
    # poses 3 … 9 at x = 0.9 … 2.7 m: a band 6 cells wide (track 1.2 m) from x = 0.35 to
    # 3.25 m (± half the 1.1 m wheelbase), whose cell centres run 0.5 … 3.1 m: 14 cells long
    cols = np.nonzero(positive.any(axis=0))[0]
    rows = np.nonzero(positive.any(axis=1))[0]
    assert len(cols) == 6 and len(rows) == 14 and positive.sum() == 6 * 14
    assert "past_frames: 3" in (out / "config.yaml").read_text()
    assert (out / "png" / "G_000002.png").read_bytes()[:4] == b"\x89PNG"


def test_label_without_poses_is_a_one_line_error(tmp_path: Path):
    write_rellis_sequence(tmp_path, poses=None)
    result = terracld("label", tmp_path, "--out", tmp_path / "out", "-q")
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert "poses.txt: missing" in result.stderr


def test_ground_truth_writes_level_maps(tmp_path: Path):
    write_rellis_sequence(tmp_path / "data", n_frames=6)
    out = tmp_path / "gt"
    result = terracld(
        "ground-truth", tmp_path / "data", "--frames", "0:6:2", "--out", out, "-q",
        "--png-every", "2", "--set", "ground_truth.past_frames=2",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    names = {p.name for p in out.iterdir()}
    assert names == {"GT_000000.npz", "GT_000002.npz", "GT_000004.npz", "config.yaml", "png"}
    assert {p.name for p in (out / "png").iterdir()} == {"GT_000000.png", "GT_000004.png"}
    _, arrays = load_grid_map(out / "GT_000004.npz")
    levels = arrays["levels"]
    # the conftest scans hold grass and tree points around the sensor only
    assert set(np.unique(levels).tolist()) <= {0, 2, 255}
    assert (levels != 255).sum() > 0
    assert "non_traversable" in result.stdout


def test_ground_truth_on_the_real_frames(tmp_path: Path, real_data: Path):
    result = terracld("ground-truth", real_data, "--out", tmp_path, "-q", "--png-every", "1")
    assert result.returncode == 0, result.stderr
    assert "single scan" in result.stderr  # no poses: warned, one scan a frame
    for frame in ("000001", "000104"):
        _, arrays = load_grid_map(tmp_path / f"GT_{frame}.npz")
        assert set(np.unique(arrays["levels"]).tolist()) == {0, 1, 2, 255}
        assert (tmp_path / "png" / f"GT_{frame}.png").stat().st_size > 10_000


def test_ground_truth_without_labels_is_a_one_line_error(tmp_path: Path):
    write_rellis_sequence(tmp_path, labels=False)
    result = terracld("ground-truth", tmp_path, "--out", tmp_path / "out", "-q")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "has no label folder" in result.stderr


def test_label_uses_the_grid_and_elevation_of_stored_feature_maps(tmp_path: Path):
    from terracld.mapping.grid import LocalGrid
    from terracld.mapping.store import map_filename, save_feature_map
    from terracld.mapping.terrain import FeatureMap

    write_rellis_sequence(tmp_path / "data", n_frames=8, poses=straight_poses(8, step=0.3))
    maps = tmp_path / "maps"
    grid = LocalGrid(-3.0, -2.0, 0.2, 40)  # not the grid label would choose by itself
    features = np.zeros((8, 40, 40), np.float32)
    features[2] = np.linspace(0, 1, 40)[:, None]  # mu, a slope
    features[3] = 0.01  # var: predicted everywhere
    channels = ("mu_obs", "var_obs", "mu", "var", "dz", "normal_angle", "concavity", "observed")
    fmap = FeatureMap(features, channels, grid, 0.0)
    save_feature_map(maps / map_filename(4), fmap, "full", 4, np.eye(4))
    out = tmp_path / "labels"
    small = ("--set", "grid.size=8.0", "--set", "patch.w=2", "--set", "patch.m=5")
    result = terracld(
        "label", tmp_path / "data", "--frames", "3,4", "--maps", maps, "--out", out, "-q", *small
    )
    assert result.returncode == 0, result.stderr
    stored_grid, arrays = load_grid_map(out / "G_000004.npz")
    assert stored_grid == grid and arrays["positive"].shape == (40, 40)
    assert arrays["positive"].any()
    own_grid, _ = load_grid_map(out / "G_000003.npz")  # no stored map: its own grid
    assert own_grid != grid and own_grid.n == 40
