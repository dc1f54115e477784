"""``build-maps`` end to end: a synthetic drive, causality, the real RELLIS-3D frames."""

from __future__ import annotations

import json
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mapping_synth import ring_scan
from terracld.config import load_config
from terracld.data import open_dataset
from terracld.data.poses import write_poses
from terracld.mapping.build import build_maps
from terracld.mapping.features import Channel
from terracld.mapping.feed import frames_to_feed
from terracld.mapping.store import list_feature_maps, load_feature_map

SMALL_MAP = [  # an 8 m map (40 cells) and windows that fit in it
    "grid.size=8.0",
    "patch.m=5",
    "patch.w=4",
    "terrain.keep_radius=20.0",
    "terrain.max_range=15.0",
]
LIDAR_UP = np.array([0.0, 0.0, 1.4])


def write_drive(root: Path, n_frames: int = 6, step: float = 1.0) -> Path:
    """A RELLIS-3D sequence driving along x over flat ground at z = 100 (LiDAR 1.4 m up)."""
    seq = root / "00000"
    (seq / "os1_cloud_node_kitti_bin").mkdir(parents=True)
    poses = np.tile(np.eye(4), (n_frames, 1, 1))
    poses[:, 0, 3] = np.arange(n_frames) * step
    poses[:, 2, 3] = 101.4
    for k in range(n_frames):
        pts = ring_scan(LIDAR_UP, rings=16, azimuths=256, seed=k) - LIDAR_UP  # sensor frame
        scan = np.column_stack([pts, np.ones(len(pts))]).astype(np.float32)  # (N, 4)
        scan.tofile(seq / "os1_cloud_node_kitti_bin" / f"{k:06d}.bin")
    write_poses(seq / "poses.txt", poses)
    return root


def test_frames_to_feed():
    idx = list(range(10))
    assert frames_to_feed(idx, [3, 7], None, True) == list(range(8))
    assert frames_to_feed(idx, [3, 7], 0, True) == [3, 7]
    assert frames_to_feed(idx, [1, 7], 2, True) == [0, 1, 5, 6, 7]
    assert frames_to_feed(idx, [3, 7], None, False) == [3, 7]  # no poses: each alone


@pytest.mark.parametrize("kind", ["full", "m_bev", "s_bev"])
def test_a_later_frame_does_not_change_an_earlier_map(tmp_path: Path, kind: str):
    data = write_drive(tmp_path / "data")
    seq = open_dataset(data, reader="rellis3d").sequence("00000")
    cfg = load_config(overrides=[*SMALL_MAP, f"terrain.kind={kind}", "terrain.m_bev_scans=2"])
    short = build_maps(cfg, seq, [2], tmp_path / "short")
    long = build_maps(cfg, seq, [2, 5], tmp_path / "long")
    assert short.frames_written == [2] and long.frames_written == [2, 5]
    a = load_feature_map(tmp_path / "short" / "F_000002.npz")
    b = load_feature_map(tmp_path / "long" / "F_000002.npz")
    np.testing.assert_array_equal(a.features, b.features)


def test_build_maps_writes_maps_config_and_summary(tmp_path: Path):
    data = write_drive(tmp_path / "data")
    seq = open_dataset(data, reader="rellis3d").sequence("00000")
    out = tmp_path / "maps"
    summary = build_maps(load_config(overrides=SMALL_MAP), seq, [0, 3, 5], out, png=True)
    assert [p.name for p in list_feature_maps(out)] == [
        "F_000000.npz",
        "F_000003.npz",
        "F_000005.npz",
    ]
    assert (out / "config.yaml").is_file() and (out / "png" / "F_000003.png").is_file()
    assert summary.frames_fed == 6
    info = json.loads((out / "summary.json").read_text())
    assert info["channels"][Channel.OBSERVED] == "observed"
    fm = load_feature_map(out / "F_000003.npz")
    assert fm.features.shape == (8, 40, 40) and np.isfinite(fm.features).all()
    np.testing.assert_allclose(fm.grid.x0 + 20 * 0.2, 3.0, atol=0.2)  # centred on the vehicle
    obs = fm.channel("observed") > 0
    assert abs(np.median(fm.channel("mu_obs")[obs])) < 0.02  # the ground, relative to z_ground


def test_cli_build_maps(tmp_path: Path):
    data = write_drive(tmp_path / "data", n_frames=3)
    out, packed = tmp_path / "maps", tmp_path / "packed"
    sets = [a for s in SMALL_MAP for a in ("--set", s)]
    from conftest import run_terracld

    def run(*args: str) -> subprocess.CompletedProcess:
        return run_terracld("build-maps", data, "--seq", "00000", *args)

    result = run("--frames", "1-2", "--out", str(out), "--kind", "m_bev", "--no-png", "-q", *sets)
    assert result.returncode == 0, result.stderr
    assert "wrote 2 m_bev maps" in result.stderr
    assert load_feature_map(out / "F_000002.npz").kind == "m_bev"
    result = run(
        "--frames", "2", "--out", str(packed), "--kind", "m_bev", "--compress", "-q", *sets
    )
    assert result.returncode == 0, result.stderr
    for folder, method in ((out, zipfile.ZIP_STORED), (packed, zipfile.ZIP_DEFLATED)):
        with zipfile.ZipFile(folder / "F_000002.npz") as zf:  # stored by default
            assert {i.compress_type for i in zf.infolist()} == {method}
    bad = run("--frames", "9", "--out", str(out))
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


@pytest.mark.parametrize("kind", ["full", "s_bev"])
def test_real_rellis_frames(tmp_path: Path, real_data: Path, kind: str):
    """Each of the two real frames alone (no poses.txt): as S-BEV and as the full model."""
    seq = open_dataset(real_data, reader="rellis3d").sequence("00000")
    cfg = load_config(overrides=[f"terrain.kind={kind}"])
    summary = build_maps(cfg, seq, seq.indices, tmp_path / kind)
    assert summary.frames_written == [1, 104]
    for path in list_feature_maps(tmp_path / kind):
        fm = load_feature_map(path)
        assert fm.features.shape[1:] == (200, 200) and np.isfinite(fm.features).all()
        obs = fm.channel("observed") > 0
        assert 0.1 < obs.mean() < 0.9  # a single Ouster scan covers part of the 40 m map
        x, y = fm.grid.centres()
        near = (np.hypot(x, y) > 2.0) & (np.hypot(x, y) < 10.0)  # 2-10 m from the vehicle
        ground = np.median(fm.channel("mu_obs")[obs & near])
        assert abs(ground) < 0.5  # mostly ground, near z_ground (measured 0.16 m: grass)
        if kind == "full":
            pred = fm.channel("var") > 0
            assert (pred | obs).mean() > obs.mean()  # holes filled by BGK
