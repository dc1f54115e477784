"""The models behind one interface: BEV statistics, relative heights, causality, the store."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mapping_synth import cell_points, plane_pose
from terracld.errors import InputError
from terracld.mapping.bev import BEV_CHANNELS, MultiScanBev, SingleScanBev
from terracld.mapping.bgk import BgkKernel
from terracld.mapping.features import CHANNELS, Channel
from terracld.mapping.feed import TerrainFeed
from terracld.mapping.models import make_terrain_model
from terracld.mapping.store import load_feature_map, save_feature_map
from terracld.mapping.terrain import FusedTerrainModel, ground_point

SMALL = {"cell_size": 0.2, "n_cells": 40, "keep_radius": 30.0, "max_range": 100.0, "scans": 3}


def test_factory_builds_each_kind():
    full, s, m = (make_terrain_model(k, **SMALL) for k in ("full", "s_bev", "m_bev"))
    assert isinstance(full, FusedTerrainModel) and full.channels == CHANNELS
    assert full.history is None
    assert isinstance(s, SingleScanBev) and s.history == 0 and s.channels == BEV_CHANNELS
    assert isinstance(m, MultiScanBev) and m.history == 2
    with pytest.raises(ValueError, match="unknown terrain model"):
        make_terrain_model("dem", **SMALL)


def test_keep_radius_must_hold_the_map():
    with pytest.raises(ValueError, match="keep_radius"):
        FusedTerrainModel(n_cells=200, keep_radius=20.0)


def test_heights_are_relative_to_the_vehicle_ground():
    pts = cell_points(lambda x, y: np.full_like(x, 250.0), half=6.0, per_cell=4, jitter=False)
    for kind in ("full", "s_bev"):
        model = make_terrain_model(kind, **SMALL)
        model.update(pts, plane_pose(0.0, 0.0, 251.4))
        fm = model.feature_map(np.array([0.0, 0.0, 249.7]))
        np.testing.assert_allclose(fm.channel("mu_obs"), 0.3, atol=1e-5)
        assert fm.z_ground == 249.7


def test_ground_point_from_the_lidar_pose():
    t_bl = np.eye(4)
    t_bl[:3, 3] = (0.2, 0.0, 1.4)  # LiDAR 1.4 m up and 0.2 m ahead of the body origin
    pose = plane_pose(10.0, 5.0, 101.4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # yaw 90°
    np.testing.assert_allclose(ground_point(pose, t_bl), [10.0, 4.8, 100.0])


def test_s_bev_statistics_of_one_scan():
    pts = np.array([[0.05, 0.05, 1.0], [0.15, 0.1, 2.0], [0.1, 0.1, 4.0], [1.05, 0.05, 7.0]])
    model = SingleScanBev(cell_size=0.2, n_cells=20, max_range=100.0)
    model.update(pts, plane_pose(0, 0, 0))
    fm = model.feature_map(np.zeros(3))
    i, j, _ = fm.grid.cell_of(pts[:1, :2])
    cell = fm.features[:, i[0], j[0]]
    got = dict(zip(BEV_CHANNELS, cell, strict=True))
    assert got["mu_obs"] == pytest.approx(7 / 3) and got["var_obs"] == pytest.approx(14 / 9)
    assert (got["z_min"], got["z_max"], got["dz"]) == (1.0, 4.0, 3.0)
    assert got["log_count"] == pytest.approx(np.log(4.0)) and got["observed"] == 1
    assert fm.channel("observed").sum() == 2
    model.update(pts[3:], plane_pose(0, 0, 0))  # S-BEV forgets the previous scan
    assert model.feature_map(np.zeros(3)).channel("observed").sum() == 1


def test_m_bev_uses_the_last_scans_only():
    rng = np.random.default_rng(0)
    scans = [
        np.column_stack([rng.uniform(-3, 3, (500, 2)), rng.normal(k, 0.1, 500)]) for k in range(5)
    ]
    m = MultiScanBev(cell_size=0.2, n_cells=40, scans=3, max_range=100.0)
    s = SingleScanBev(cell_size=0.2, n_cells=40, max_range=100.0)
    for scan in scans:
        m.update(scan, plane_pose(0, 0, 1))
    s.update(np.concatenate(scans[2:]), plane_pose(0, 0, 1))
    np.testing.assert_array_equal(
        m.feature_map(np.zeros(3)).features, s.feature_map(np.zeros(3)).features
    )


def test_a_later_scan_does_not_change_an_earlier_map():
    first = cell_points(lambda x, y: 0.1 * x, half=6.0, per_cell=4)
    later = cell_points(lambda x, y: 0.1 * x + 0.5, half=6.0, per_cell=4, seed=1)
    model = make_terrain_model("full", **SMALL)
    model.update(first, plane_pose(0, 0, 1.4))
    before = model.feature_map(np.zeros(3)).features.copy()
    fresh = make_terrain_model("full", **SMALL)
    fresh.update(first, plane_pose(0, 0, 1.4))
    np.testing.assert_array_equal(fresh.feature_map(np.zeros(3)).features, before)
    model.update(later, plane_pose(0, 0, 1.4))  # the model moves on; F_t was fixed at t
    assert not np.array_equal(model.feature_map(np.zeros(3)).features, before)


def test_store_round_trip(tmp_path: Path):
    pts = cell_points(lambda x, y: np.sin(x), half=6.0, per_cell=4)
    model = make_terrain_model("full", **SMALL)
    model.update(pts, plane_pose(0.3, -0.2, 1.4))
    fm = model.feature_map(np.array([0.3, -0.2, 0.0]))
    pose = plane_pose(0.3, -0.2, 1.4)
    path = save_feature_map(tmp_path / "F_000007.npz", fm, "full", 7, pose)
    back = load_feature_map(path)
    np.testing.assert_array_equal(back.features, fm.features)
    assert back.channels == fm.channels and back.grid == fm.grid
    assert back.frame == 7 and back.kind == "full" and back.z_ground == 0.0
    np.testing.assert_array_equal(back.pose, pose)
    with np.load(path) as z:  # a file with float16 features reads back as float32
        arrays = {key: z[key] for key in z.files}
    np.savez(tmp_path / "h.npz", **{**arrays, "features": fm.features.astype(np.float16)})
    half = load_feature_map(tmp_path / "h.npz")
    assert half.features.dtype == np.float32
    np.testing.assert_allclose(half.features, fm.features, rtol=2e-3, atol=1e-4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["F_000007.npz", "h.npz"]  # no temp left


def test_store_deflates_only_when_asked(tmp_path: Path):
    import zipfile

    pts = cell_points(lambda x, y: np.sin(x), half=6.0, per_cell=4)
    model = make_terrain_model("full", **SMALL)
    model.update(pts, plane_pose(0.0, 0.0, 1.4))
    fm = model.feature_map(np.zeros(3))
    plain = save_feature_map(tmp_path / "F_000001.npz", fm, "full", 1, np.eye(4))
    packed = save_feature_map(tmp_path / "F_000002.npz", fm, "full", 2, np.eye(4), compress=True)
    for path, method in ((plain, zipfile.ZIP_STORED), (packed, zipfile.ZIP_DEFLATED)):
        with zipfile.ZipFile(path) as zf:
            assert {i.compress_type for i in zf.infolist()} == {method}
        np.testing.assert_array_equal(load_feature_map(path).features, fm.features)
    assert packed.stat().st_size < plain.stat().st_size


def test_store_rejects_other_files(tmp_path: Path):
    bad = tmp_path / "x.npz"
    np.savez(bad, a=np.zeros(3))
    with pytest.raises(InputError, match="not a terracld feature map"):
        load_feature_map(bad)
    with pytest.raises(InputError, match="not found"):
        load_feature_map(tmp_path / "none.npz")


def test_observed_channel_is_the_mask():
    pts = cell_points(lambda x, y: np.zeros_like(x), half=2.0, per_cell=1)  # a 4 m patch
    model = make_terrain_model("full", **SMALL)
    model.update(pts, plane_pose(0, 0, 1.4))
    f = model.feature_map(np.zeros(3)).features
    assert set(np.unique(f[Channel.OBSERVED])) == {0.0, 1.0}
    assert f[Channel.OBSERVED].sum() == 400  # 20 x 20 cells of 0.2 m
    assert np.isfinite(f).all()


def test_incremental_bgk_gives_the_maps_of_a_full_recompute():
    """BGK only where the scans changed the map: F_t equal, bit for bit, to computing it all."""
    from mapping_synth import ring_scan

    kw = {"kernel": BgkKernel(cell_size=0.2), "n_cells": 60, "keep_radius": 30.0, "max_range": 15.0}
    fast = FusedTerrainModel(**kw)  # incremental by default
    full = FusedTerrainModel(**kw, incremental=False)
    rng = np.random.default_rng(0)
    # a drive with a turn, a scan fused without a map, a jump far away (no shared cells)
    path = [(0.7 * k, 0.1 * k * k, 0.05 * k) for k in range(7)] + [
        (80.0, 5.0, 0.0),
        (80.6, 5.0, 0.0),
    ]
    shared = []
    for k, (x, y, yaw) in enumerate(path):
        pose = plane_pose(x, y, 1.4)
        pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        pts = ring_scan(np.zeros(3), ground_z=-1.4, rings=16, azimuths=256, max_range=15.0, seed=k)
        pts[:, 2] += rng.normal(0, 0.03, len(pts))  # rough ground
        pts = pts[rng.random(len(pts)) < 0.7]  # a different subset of cells each scan
        for model in (fast, full):
            model.update_sensor(pts, pose)
        if k == 3:
            continue  # fused only: the next map sees two scans' changes
        ground = pose[:3, 3] - np.array([0.0, 0.0, 1.4])
        a, b = fast.feature_map(ground), full.feature_map(ground)
        np.testing.assert_array_equal(a.features, b.features)
        shared.append(fast.recomputed)
    assert shared[0] == 1.0 and full.recomputed == 1.0
    assert min(shared) < 0.9  # the cache did serve: some cells were not recomputed
    assert shared[-2] == 1.0  # after the jump nothing is shared
    fast.reset()
    fast.update_sensor(pts, pose)
    full2 = FusedTerrainModel(**kw, incremental=False)
    full2.update_sensor(pts, pose)
    np.testing.assert_array_equal(
        fast.feature_map(ground).features, full2.feature_map(ground).features
    )


def test_a_rehearsal_leaves_the_model_as_it_is():
    model = make_terrain_model("full", **SMALL)
    model.update(cell_points(lambda x, y: 0.1 * x, half=6.0, per_cell=4), plane_pose(0, 0, 1.4))
    before = model.feature_map(np.zeros(3)).features.copy()
    feed = TerrainFeed(model, np.eye(4))
    rehearsal = feed.rehearse()
    assert rehearsal.features[Channel.OBSERVED].sum() > 100  # the synthetic ground was mapped
    np.testing.assert_array_equal(model.feature_map(np.zeros(3)).features, before)


REHEARSED = """
import json, numba, numpy as np
from terracld.mapping import bgk_kernels, features, fusion, terrain
from terracld.mapping.feed import TerrainFeed
from terracld.mapping.models import make_terrain_model

def compiled():
    return {f"{m.__name__}.{name}": [str(s) for s in k.signatures]
            for m in (bgk_kernels, features, fusion, terrain)
            for name, k in vars(m).items() if isinstance(k, numba.core.registry.CPUDispatcher)}

feed = TerrainFeed(make_terrain_model("full", **json.loads(SMALL)), np.eye(4))
feed.rehearse()
after_rehearsal = compiled()
rng = np.random.default_rng(0)
r, a = rng.uniform(2, 20, 20000), rng.uniform(0, 2 * np.pi, 20000)
scan = np.c_[r * np.cos(a), r * np.sin(a), rng.normal(-1.5, 0.05, 20000), r * 0].astype(np.float32)
pose = np.eye(4)
pose[:2, 3] = 3.0, 1.0
feed.fuse(type("Frame", (), {"points": scan, "pose": pose})())
feed.feature_map(pose)
print(json.dumps([after_rehearsal, compiled()]))
"""


def test_a_rehearsal_compiles_every_kernel_a_drives_first_scan_calls():
    import json
    import subprocess
    import sys

    code = f"SMALL = {json.dumps(json.dumps(SMALL))}\n{REHEARSED}"  # a fresh interpreter
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    after_rehearsal, after_scan = json.loads(out.stdout.strip().splitlines()[-1])
    assert sum(map(len, after_rehearsal.values())) >= 5
    assert after_scan == after_rehearsal
