"""``terracld stream``: the same maps as ``terracld predict``, an export that round-trips."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from typer.testing import CliRunner

from conftest import STREAM_TINY, run_terracld
from terracld.cli.main import app
from terracld.config import load_config
from terracld.data.ontology import Level
from terracld.mapping.grid import LocalGrid
from terracld.mapping.terrain import ground_point
from terracld.stream.export import (
    cost_image,
    export_arrays,
    level_colours,
    load_export,
    north_up,
    write_export,
)
from terracld.stream.mosaic import LevelMosaic

TINY = STREAM_TINY
SETS = [a for s in TINY for a in ("--set", s)]
FRAMES = "2:16:3"  # 2, 5, 8, 11, 14


def invoke(*args: str) -> str:
    res = CliRunner().invoke(app, [*args, "-q", *SETS])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return res.output


@pytest.fixture(scope="module")
def world(tiny_world: Path) -> Path:
    """A 16-scan meadow route scanned at 2 Hz, so that the vehicle moves about 1 m a scan."""
    return tiny_world


@pytest.fixture(scope="module")
def model(stream_model: Path) -> Path:
    return stream_model


@pytest.fixture(scope="module")
def batch(world: Path, model: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("batch")
    invoke(
        "predict", str(world), "--seq", "00000", "--frames", FRAMES, "--model", str(model),
        "--out", str(out), "--no-png", "--set", "patch.dense_stride=5",
    )  # fmt: skip
    return out


def stream(world: Path, model: Path, out: Path, *extra: str) -> str:
    return invoke(
        "stream", str(world), "--seq", "00000", "--frames", FRAMES, "--model", str(model),
        "--out", str(out), "--set", "stream.dense_stride=5", *extra,
    )  # fmt: skip


def test_streaming_gives_the_batch_maps(world: Path, model: Path, batch: Path, tmp_path: Path):
    output = stream(world, model, tmp_path, "--set", "stream.cells=observed", "--png-every", "2")
    assert "median ms" in output and "p95 ms" in output and "Hz" in output
    for frame in (2, 5, 8, 11, 14):
        with np.load(batch / f"P_{frame:06d}.npz") as b:
            s = load_export(tmp_path / f"P_{frame:06d}.npz").arrays
            np.testing.assert_array_equal(s["class"], b["class"])
            np.testing.assert_array_equal(s["level"], b["level"])
            np.testing.assert_allclose(s["confidence"], b["confidence"], rtol=1e-6, atol=1e-7)
            assert (float(s["x0"]), float(s["y0"])) == (float(b["x0"]), float(b["y0"]))
            assert (s["class"] != 255).any()
    summary = json.loads((tmp_path / "latency.json").read_text())
    assert summary["frames"] == 5 and summary["lidar_rate_hz"] == 10.0
    assert set(summary["stages"]) == {"read", "fuse", "features", "predict", "write", "total"}
    assert sorted(f["frame"] for f in summary["slowest"]) == [2, 5, 8, 11, 14]
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == [
        f"map_{f:06d}{ext}" for f in (2, 8, 14) for ext in (".png", ".yaml", "_cost.png")
    ]


def test_before_the_first_frame_the_stream_is_warmed_up_and_the_heap_frozen():
    import gc

    from terracld.stream.session import ready_for_the_deadline

    class Stream:
        warmed = 0

        def warm_up(self) -> None:
            self.warmed += 1

    gc.unfreeze()
    before = gc.get_freeze_count()
    stream = Stream()
    try:
        ready_for_the_deadline(stream)  # type: ignore[arg-type]
        assert stream.warmed == 1
        assert gc.get_freeze_count() > before + 1000  # the imports' objects, out of the GC
    finally:
        gc.unfreeze()


def test_latency_gives_p99_and_max_and_keeps_up_only_with_p95_within_the_period():
    from terracld.stream.latency import LatencyLog

    log = LatencyLog(10.0)
    for ms in [40.0] * 90 + [112.0] * 10:  # p95 1.12 periods, the median 0.4
        log.add({"predict": ms})
    log.wall_s = 5.0  # 20 Hz: twice the LiDAR's rate
    summary = log.summary()
    total = summary["stages"]["total"]
    assert total["p95_ms"] == pytest.approx(112.0) and total["max_ms"] == 112.0
    assert total["p99_ms"] == pytest.approx(112.0) and total["median_ms"] == 40.0
    assert summary["stages"]["read"]["max_ms"] == 0.0
    assert not summary["keeps_up"] and summary["frames_over_period"] == 10
    slowest = summary["slowest"]
    assert [f["position"] for f in slowest] == [90, 91, 92, 93, 94]
    assert slowest[0]["total_ms"] == 112.0 and slowest[0]["stages_ms"]["predict"] == 112.0
    log.paced = True  # paced at the stamps: the same rule
    assert not log.summary()["keeps_up"]
    fast = LatencyLog(10.0)
    for ms in [40.0] * 96 + [150.0] * 4:
        fast.add({"predict": ms})
    fast.wall_s = 12.5  # 8 Hz: behind the LiDAR although p95 is within the period
    assert not fast.keeps_up()
    fast.wall_s = 5.0
    assert fast.keeps_up() and fast.summary()["stages"]["total"]["max_ms"] == 150.0
    fast.paced, fast.wall_s = True, 12.5  # paced: the data sets the rate
    assert fast.keeps_up()
    assert not LatencyLog(10.0).keeps_up()  # no frame streamed


def test_elevation_cells_add_to_the_observed_ones(world: Path, model: Path, batch: Path, tmp_path):
    stream(world, model, tmp_path)  # stream.cells=elevation, the default
    with np.load(batch / "P_000014.npz") as b:
        s = load_export(tmp_path / "P_000014.npz").arrays
        observed = b["class"] != 255
        np.testing.assert_array_equal(s["class"][observed], b["class"][observed])
        assert (s["class"] != 255).sum() > observed.sum()  # BGK fills holes


def test_the_export_is_georeferenced(world: Path, model: Path, tmp_path: Path):
    stream(world, model, tmp_path, "--frames", "0-15", "--png-every", "1", "--global-map")
    cfg = load_config(overrides=TINY)
    m = load_export(tmp_path / "P_000009.npz")
    assert m.resolution == 0.2 and m.frame_id == cfg.stream.map_frame == "map"
    assert m.level.shape == (100, 100)
    grid = LocalGrid(m.x0, m.y0, m.resolution, int(m.arrays["n"]))
    for got, want in zip(m.centres(), grid.centres(), strict=True):
        np.testing.assert_allclose(got, want)
    ground = ground_point(m.arrays["pose"], cfg.vehicle.body_to_lidar())
    i, j, inside = grid.cell_of(ground[None, :2])
    assert inside[0] and (i[0], j[0]) == (50, 50)  # the vehicle is at the centre cell
    # map_server's picture: row 0 is the largest y, column 0 the smallest x; origin = corner
    side = yaml.safe_load((tmp_path / "png" / "map_000009.yaml").read_text())
    assert side["origin"] == [m.x0, m.y0, 0.0] and side["resolution"] == m.resolution
    assert side["image"] == "map_000009_cost.png" and side["mode"] == "scale"
    cost = np.asarray(Image.open(tmp_path / "png" / side["image"]))  # (ny, nx, 2)
    np.testing.assert_array_equal(cost, north_up(cost_image(m.level)))
    assert (cost[-1, 0, 1] == 0) == (m.level[0, 0] == Level.UNKNOWN)
    rgb = np.asarray(Image.open(tmp_path / "png" / "map_000009.png"))  # map at 2 px a cell
    ny = m.level.shape[1]
    np.testing.assert_array_equal(rgb[2 * ny - 1, 0], level_colours(m.level[0, 0]))
    assert rgb.shape[1] > 2 * m.level.shape[0]  # the legend panel on the right
    # the global map holds the latest known level of every cell of the last map
    g = load_export(tmp_path / "global_map.npz")
    last = load_export(tmp_path / "P_000015.npz")
    known = last.level != Level.UNKNOWN
    gi = np.round((last.x0 - g.x0) / g.resolution).astype(int)
    gj = np.round((last.y0 - g.y0) / g.resolution).astype(int)
    window = g.level[gi : gi + 100, gj : gj + 100]
    np.testing.assert_array_equal(window[known], last.level[known])
    assert (tmp_path / "global_map.yaml").is_file() and (tmp_path / "global_map.png").is_file()
    assert g.frame_id == "map"


def test_an_export_reads_back_the_frame_it_names(tmp_path: Path):
    """A map written under another frame name (``world``) reads back with that name."""
    level = np.zeros((4, 4), np.uint8)
    grid = LocalGrid(1.0, 2.0, 0.5, 4)
    arrays = export_arrays(
        level, level, level.astype(np.float32), grid, 3, [0], np.eye(4), 0.0, "world"
    )
    write_export(tmp_path / "P_000003.npz", arrays)
    m = load_export(tmp_path / "P_000003.npz")
    assert m.frame_id == "world" and (m.x0, m.y0, m.resolution) == (1.0, 2.0, 0.5)


def test_the_mosaic_forgets_far_tiles():
    mosaic = LevelMosaic(cell_size=1.0, radius=100.0, tile=8)
    level = np.zeros((10, 10), np.uint8)
    mosaic.add(level, LocalGrid(0.0, 0.0, 1.0, 10))
    mosaic.add(level + 2, LocalGrid(1000.0, 0.0, 1.0, 10))
    mosaic.evict(1000.0, 0.0)
    out, x0, y0 = mosaic.mosaic()
    assert (x0, y0) == (1000.0, 0.0) and out.shape == (16, 16)
    assert (out[:10, :10] == 2).all() and (out[10:] == Level.UNKNOWN).all()


def test_a_bag_streams_like_its_rellis_twin(model: Path, tmp_path: Path):
    from terracld.config import VehicleConfig
    from test_data_rosbag import write_bag, write_rellis_twin

    bag = write_bag(tmp_path / "drive", "ros2-mcap")
    rellis = write_rellis_twin(tmp_path / "rellis", VehicleConfig())
    for src, out in ((bag, tmp_path / "a"), (rellis, tmp_path / "b")):
        invoke("stream", str(src), "--model", str(model), "--out", str(out), "--png-every", "0")
    for frame in range(4):
        a, b = (load_export(d / f"P_{frame:06d}.npz") for d in (tmp_path / "a", tmp_path / "b"))
        np.testing.assert_array_equal(a.level, b.level)
        assert np.isfinite(a.arrays["stamp"]) and np.isnan(b.arrays["stamp"])


def test_a_bad_model_path_is_one_line(world: Path, tmp_path: Path):
    res = run_terracld(
        "stream", str(world), "--model",
        str(tmp_path / "nope.pt"), "--out", str(tmp_path / "o"),
    )  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "model file not found" in res.stderr
    res = run_terracld("stream", world, "--model", tmp_path, "--out", tmp_path / "o")
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0
    assert "a folder without model.pt" in res.stderr


@pytest.fixture(scope="module")
def student(world: Path, model: Path, tmp_path_factory) -> Path:
    """A student of the tiny model, distilled on route 00000, its epoch chosen on 00001."""
    out = tmp_path_factory.mktemp("student")
    invoke(
        "distill", str(world), "--model", str(model), "--seq", "00000", "--val-seq", "00001",
        "--frames", "0:16:3", "--val-frames", "0:16:5", "--epochs", "30", "--out", str(out),
    )  # fmt: skip
    return out / "student.pt"


def test_a_student_no_better_than_one_class_everywhere_is_refused(
    world: Path, model: Path, tmp_path: Path
):
    res = run_terracld(
        "distill", str(world), "--model", str(model),
        "--seq", "00000", "--val-seq", "00001", "--frames", "0:16:3", "--val-frames", "0:16:5",
        "--epochs", "1", "--out", str(tmp_path), "-q",
    )  # fmt: skip
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0, res.stderr
    assert "not written" in res.stderr and "most common class" in res.stderr
    assert not (tmp_path / "student.pt").exists()


def test_distill_writes_a_student_and_its_record(student: Path):
    record = json.loads((student.parent / "distill.json").read_text())
    assert record["train_frames"] == [0, 3, 6, 9, 12, 15] and record["val_frames"] == [0, 5, 10, 15]
    assert 0 <= record["best_epoch"] < 30 and 0 <= record["val_level_agreement"] <= 1
    assert record["val_class_agreement"] > record["val_majority_share"]
    assert (student.parent / "distill_log.csv").read_text().count("\n") == 31  # header + 30 epochs
    assert not (student.parent / "config.yaml").exists()  # a model folder keeps its own


def test_the_streamed_student_gives_the_batch_student_maps(
    world: Path, model: Path, student: Path, tmp_path: Path
):
    """Stream == build-maps + the student on every F_t, cell for cell (the fast path's maps)."""
    from terracld.baselines.rule import valid_cells
    from terracld.learning.student_model import StudentPredictor, load_student, resolve_dtype
    from terracld.mapping.store import load_feature_map

    output = stream(world, model, tmp_path / "s", "--set", f"stream.student={student}")
    assert "student" in output
    maps = tmp_path / "maps"
    invoke("build-maps", str(world), "--seq", "00000", "--frames", FRAMES, "--out", str(maps))
    predictor = StudentPredictor(load_student(student)[0], resolve_dtype("auto"))
    for frame in (2, 5, 8, 11, 14):
        fmap = load_feature_map(maps / f"F_{frame:06d}.npz")
        cls, conf = predictor(fmap.features, valid_cells(fmap.features, fmap.channels))
        s = load_export(tmp_path / "s" / f"P_{frame:06d}.npz").arrays
        np.testing.assert_array_equal(s["class"], cls)
        np.testing.assert_allclose(s["confidence"], conf, rtol=1e-6, atol=1e-7)
        assert (cls != 255).any()


def test_the_teacher_stays_available_beside_a_student(
    world: Path, model: Path, student: Path, batch: Path, tmp_path: Path
):
    sets = ["--set", f"stream.student={student}", "--set", "stream.cells=observed"]
    output = stream(world, model, tmp_path, *sets, "--set", "stream.predictor=teacher")
    assert "teacher, dense stride 5" in output
    with np.load(batch / "P_000014.npz") as b:
        np.testing.assert_array_equal(load_export(tmp_path / "P_000014.npz").level, b["level"])


def test_asking_for_a_missing_student_is_one_line(world: Path, model: Path, tmp_path: Path):
    res = run_terracld(
        "stream", str(world), "--model", str(model),
        "--out", str(tmp_path / "o"), "--set", "stream.predictor=student", "-q",
    )  # fmt: skip
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "student file not found" in res.stderr


def ros1_map_server(pixel: tuple[int, int], free: float, occupied: float) -> int:
    """ROS 1 map_server's image_loader, scale mode, grey + alpha: thresholds first, alpha
    only between them."""
    grey, alpha = pixel
    occ = (255 - grey) / 255.0
    if occ > occupied:
        return 100
    if occ < free:
        return 0
    if alpha < 255:
        return -1
    return int(1 + 98 * (occ - free) / (occupied - free))


def nav2_map_server(pixel: tuple[int, int], free: float, occupied: float) -> int:
    """Nav2's map_io, scale mode: a pixel not opaque is unknown, then the thresholds."""
    grey, alpha = pixel
    if alpha != 255:
        return -1
    occ = 1.0 - grey / 255.0
    if occ > occupied:
        return 100
    if occ < free:
        return 0
    return int(np.rint((occ - free) / (occupied - free) * 100.0))


@pytest.mark.parametrize(
    ("loader", "risky"), [(ros1_map_server, 61), (nav2_map_server, 62)], ids=["ros1", "nav2"]
)
def test_both_map_loaders_read_unknown_cells_as_unknown(loader, risky: int):
    from terracld.stream.export import FREE_THRESH, OCCUPIED_THRESH

    level = np.array([[Level.TRAVERSABLE, Level.RISKY, Level.NON_TRAVERSABLE, Level.UNKNOWN]])
    pixels = cost_image(level)[0]
    got = [loader(tuple(int(v) for v in p), FREE_THRESH, OCCUPIED_THRESH) for p in pixels]
    assert got == [0, risky, 100, -1]


def test_kitti_times_stamp_the_frames(tmp_path: Path):
    from terracld.data.base import open_dataset
    from terracld.errors import InputError
    from terracld.stream.sinks import frame_stamps_ns

    seq = tmp_path / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    for i in range(3):
        np.ones((10, 4), np.float32).tofile(seq / "velodyne" / f"{i:06d}.bin")
    (seq / "times.txt").write_text("0.000000e+00\n1.037359e-01\n2.073381e-01\n")
    sequence = open_dataset(tmp_path).sequence("00")
    assert frame_stamps_ns(sequence, 10.0) == {0: 0, 1: 103735900, 2: 207338100}
    (seq / "times.txt").write_text("0.0\n0.2\n0.1\n")
    with pytest.raises(InputError, match="not finite and non-decreasing"):
        open_dataset(tmp_path).sequence("00")


def test_realtime_streams_no_faster_than_the_data(world: Path, model: Path, tmp_path: Path):
    from terracld.data.selection import parse_selection

    chosen = parse_selection(FRAMES, list(range(100)))
    span = (chosen[-1] - chosen[0]) / 10.0  # the world's frames are stamped at 10 Hz
    stream(world, model, tmp_path / "paced", "--png-every", "0", "--realtime")
    wall = json.loads((tmp_path / "paced" / "latency.json").read_text())["wall_s"]
    assert wall >= span  # paced at the stamps; how fast it runs unpaced is the machine's
