"""``terracld stream --bag / --foxglove / --foxglove-mcap``: every message matches the run's files.

A ROS 2 bag read back with rosbags; a real WebSocket client (subprotocol ``foxglove.sdk.v1``)
receiving the drive live; the Foxglove MCAP read back with the ``mcap`` library.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import test_stream
from terracld.config import load_config
from terracld.data import open_dataset
from terracld.data.ontology import Level
from terracld.stream.export import load_export
from terracld.stream.rosbag_out import from_grid_map_layer, typestore
from test_stream import FRAMES, SETS, TINY, invoke

# the same module-scoped fixtures as test_stream's: its tiny world and a one-epoch model
world, model = test_stream.world, test_stream.model

CHOSEN = (2, 5, 8, 11, 14)
RATE = 10.0  # stream.rate: a folder's frames are stamped frame / rate


@pytest.fixture(scope="module")
def run(world: Path, model: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stream")
    invoke(
        "stream", str(world), "--seq", "00000", "--frames", FRAMES, "--model", str(model),
        "--out", str(out), "--set", "stream.dense_stride=5", "--png-every", "0",
        "--bag", str(out / "drive"),
    )  # fmt: skip
    invoke(
        "build-maps", str(world), "--seq", "00000", "--frames", FRAMES,
        "--out", str(out / "maps"),
    )  # fmt: skip
    return out


def read_bag(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Topic -> [(bag timestamp ns, message)], in the bag's order."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=typestore()) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw, conn.msgtype)))
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types == {
        "/terracld/levels": "nav_msgs/msg/OccupancyGrid",
        "/terracld/grid_map": "grid_map_msgs/msg/GridMap",
        "/terracld/points": "sensor_msgs/msg/PointCloud2",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/tf_static": "tf2_msgs/msg/TFMessage",
    }
    return out


def ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def frame_of(stamp_ns: int) -> int:
    frame = round(stamp_ns * 1e-9 * RATE)
    assert stamp_ns == round(frame * 1e9 / RATE)
    return frame


def test_the_bag_is_mcap_and_complete(run: Path):
    bag = run / "drive"
    assert (bag / "metadata.yaml").is_file() and (bag / "drive.mcap").is_file()
    assert not (run / ".drive.partial").exists()
    messages = read_bag(bag)
    static = messages.pop("/tf_static")
    assert [frame_of(t) for t, _ in static] == [CHOSEN[0]]  # once, at the first frame
    for topic, rows in messages.items():
        assert [frame_of(t) for t, _ in rows] == list(CHOSEN), topic  # one a frame, in order


def humble_reads(info: dict) -> None:
    """The checks of ROS 2 Humble's rosbag2_storage (metadata_io.cpp) on ``metadata.yaml``:
    every field read as its C++ type; for version >= 4 ``offered_qos_profiles`` as a string
    (a sequence there is yaml-cpp's "bad conversion")."""
    assert isinstance(info["version"], int) and info["version"] <= 5
    assert isinstance(info["storage_identifier"], str)
    assert isinstance(info["duration"]["nanoseconds"], int)
    assert isinstance(info["starting_time"]["nanoseconds_since_epoch"], int)
    assert isinstance(info["message_count"], int)
    for entry in info["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        for key in ("name", "type", "serialization_format", "offered_qos_profiles"):
            assert isinstance(topic[key], str), (topic["name"], key)
        assert isinstance(entry["message_count"], int)
    assert isinstance(info["compression_format"], str)
    assert isinstance(info["compression_mode"], str)
    assert all(isinstance(p, str) for p in info["relative_file_paths"])
    for f in info["files"]:
        assert isinstance(f["path"], str) and isinstance(f["message_count"], int)


def jazzy_reads(info: dict) -> list[dict]:
    """Jazzy's rules: below version 9 the QoS profiles are a YAML string of a list; the
    profiles of every topic, parsed."""
    import yaml

    assert info["version"] < 9
    profiles = []
    for entry in info["topics_with_message_count"]:
        parsed = yaml.safe_load(entry["topic_metadata"]["offered_qos_profiles"])
        assert isinstance(parsed, list) and parsed, entry["topic_metadata"]["name"]
        profiles.append({"topic": entry["topic_metadata"]["name"], **parsed[0]})
    return profiles


def test_the_bag_metadata_opens_in_humble_and_jazzy_with_latched_maps(run: Path):
    import yaml

    info = yaml.safe_load((run / "drive" / "metadata.yaml").read_text())
    info = info["rosbag2_bagfile_information"]
    humble_reads(info)
    qos = {p["topic"]: p for p in jazzy_reads(info)}
    for topic in ("/terracld/levels", "/terracld/grid_map", "/tf_static"):
        assert qos[topic]["durability"] == 1 and qos[topic]["reliability"] == 1, topic  # TL, R
    assert qos["/terracld/points"]["reliability"] == 2  # best effort, as sensor data


def test_levels_are_the_exported_maps(run: Path):
    for stamp, msg in read_bag(run / "drive")["/terracld/levels"]:
        frame = frame_of(stamp)
        m = load_export(run / f"P_{frame:06d}.npz")
        assert ns(msg.header) == stamp and msg.header.frame_id == "map"
        n = int(m.arrays["n"])
        assert (msg.info.width, msg.info.height) == (n, n)
        assert msg.info.resolution == pytest.approx(m.resolution)
        assert msg.info.origin.position.x == pytest.approx(m.x0)
        assert msg.info.origin.position.y == pytest.approx(m.y0)
        occ = msg.data.reshape(n, n)  # rows along y: occ[j, i]
        want = np.full((n, n), -1, np.int8)
        want[m.level == Level.TRAVERSABLE] = 0
        want[m.level == Level.RISKY] = 50
        want[m.level == Level.NON_TRAVERSABLE] = 100
        np.testing.assert_array_equal(occ.T, want)
        assert (occ >= 0).any()


def grid_map_cells(msg) -> tuple[np.ndarray, np.ndarray]:
    """Our (i, j) of each entry of a layer's data, by grid_map's own convention."""
    n = msg.data[0].layout.dim[1].size
    assert [d.label for d in msg.data[0].layout.dim] == ["column_index", "row_index"]
    k = np.arange(n * n)
    row, col = k % n, k // n  # column-major storage
    r = msg.info.resolution
    x = msg.info.pose.position.x + msg.info.length_x / 2 - (row + 0.5) * r  # rows run along -x
    y = msg.info.pose.position.y + msg.info.length_y / 2 - (col + 0.5) * r  # columns along -y
    return x, y


def test_grid_map_layers_are_the_maps_and_f_t(run: Path):
    from terracld.mapping.features import CHANNELS

    for stamp, msg in read_bag(run / "drive")["/terracld/grid_map"]:
        frame = frame_of(stamp)
        m = load_export(run / f"P_{frame:06d}.npz")
        with np.load(run / "maps" / f"F_{frame:06d}.npz") as f:
            features, z_ground = f["features"], float(f["z_ground"])
        assert ns(msg.header) == stamp and msg.header.frame_id == "map"
        assert list(msg.layers) == ["level", "class", "confidence", *CHANNELS]
        assert msg.info.pose.position.z == pytest.approx(z_ground)
        x, y = grid_map_cells(msg)
        i = np.floor((x - m.x0) / m.resolution).astype(int)
        j = np.floor((y - m.y0) / m.resolution).astype(int)
        known = m.level != Level.UNKNOWN
        want = {
            "level": np.where(known, m.level, np.nan),
            "class": np.where(m.arrays["class"] != 255, m.arrays["class"], np.nan),
            "confidence": np.where(known, m.arrays["confidence"], np.nan),
        }
        want.update(zip(CHANNELS, features, strict=True))
        for name, layer in zip(msg.layers, msg.data, strict=True):
            np.testing.assert_array_equal(layer.data, want[name][i, j].astype(np.float32), name)
            n = int(m.arrays["n"])
            np.testing.assert_array_equal(from_grid_map_layer(layer.data, n), want[name])


def test_points_and_tf_are_the_scans_and_poses(run: Path, world: Path):
    from scipy.spatial.transform import Rotation

    cfg = load_config(overrides=TINY)
    t_bl = cfg.vehicle.body_to_lidar()
    sequence = open_dataset(world).sequence("00000")
    messages = read_bag(run / "drive")
    ((_, static),) = messages["/tf_static"]
    (mount,) = static.transforms
    assert (mount.header.frame_id, mount.child_frame_id) == ("base_link", "lidar")
    for (stamp, cloud), (tf_stamp, tf) in zip(
        messages["/terracld/points"], messages["/tf"], strict=True
    ):
        frame = frame_of(stamp)
        assert tf_stamp == stamp and ns(cloud.header) == stamp
        assert cloud.header.frame_id == "lidar" and cloud.point_step == 16
        assert [f.name for f in cloud.fields] == ["x", "y", "z", "intensity"]
        points = cloud.data.view("<f4").reshape(cloud.width, 4)
        np.testing.assert_array_equal(points, sequence.frame(frame).points[:, :4])
        pose = load_export(run / f"P_{frame:06d}.npz").arrays["pose"]
        got = {}
        for t in [*tf.transforms, mount]:
            assert ns(t.header) == stamp or t is mount
            matrix = np.eye(4)
            q = t.transform.rotation
            matrix[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
            v = t.transform.translation
            matrix[:3, 3] = v.x, v.y, v.z
            got[(t.header.frame_id, t.child_frame_id)] = matrix
        assert set(got) == {("map", "base_link"), ("base_link", "lidar")}
        np.testing.assert_allclose(got[("base_link", "lidar")], t_bl, atol=1e-12)
        chain = got[("map", "base_link")] @ got[("base_link", "lidar")]
        np.testing.assert_allclose(chain, pose, atol=1e-9)  # map -> lidar is the LiDAR's pose


def test_a_bag_path_that_is_a_file_is_refused(world: Path, model: Path, tmp_path: Path):
    from typer.testing import CliRunner

    from terracld.cli.main import app
    from terracld.errors import InputError

    target = tmp_path / "taken"
    target.write_text("x")
    res = CliRunner().invoke(
        app,
        ["stream", str(world), "--seq", "00000", "--frames", "2", "--model", str(model),
         "--out", str(tmp_path / "o"), "--bag", str(target), "-q"],
    )  # fmt: skip
    assert isinstance(res.exception, InputError)  # main() prints it as one line, exit 2
    assert str(res.exception) == f"{target}: exists and is not a ROS 2 bag folder; give a new path"
    assert target.read_text() == "x" and not (tmp_path / "o").exists()


@pytest.mark.parametrize("target", ["bag", "mcap"])
def test_an_existing_bag_or_mcap_is_kept_unless_replace(
    world: Path, model: Path, tmp_path: Path, target: str
):
    from typer.testing import CliRunner

    from terracld.cli.main import app
    from terracld.errors import InputError

    if target == "bag":
        path = tmp_path / "drive"
        path.mkdir()
        (path / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
        option, before = "--bag", (path / "metadata.yaml").read_text()
    else:
        path = tmp_path / "drive.mcap"
        path.write_bytes(b"\x89MCAP0\r\n a ROS 2 bag's own recording")
        option, before = "--foxglove-mcap", None
    base = ["stream", str(world), "--seq", "00000", "--frames", "2", "--model", str(model),
            option, str(path), "-q", *SETS]  # fmt: skip
    res = CliRunner().invoke(app, [*base, "--out", str(tmp_path / "o")])
    assert isinstance(res.exception, InputError), res.output
    assert str(res.exception).startswith(f"{path}: ") and "--replace" in str(res.exception)
    assert not (tmp_path / "o").exists()
    if target == "bag":
        assert (path / "metadata.yaml").read_text() == before
    else:
        assert path.read_bytes().endswith(b"own recording")
    res = CliRunner().invoke(app, [*base, "--out", str(tmp_path / "o2"), "--replace"])
    assert res.exit_code == 0, res.output
    if target == "bag":
        assert (path / "metadata.yaml").read_text() != before
    else:
        assert not path.read_bytes().endswith(b"own recording")


FOXGLOVE_TOPICS = {
    "/terracld/levels": "foxglove.Grid",
    "/terracld/points": "foxglove.PointCloud",
    "/tf": "foxglove.FrameTransform",
    "/terracld/vehicle": "foxglove.SceneUpdate",
}


def message_class(schema_name: str, schema: bytes):
    """The protobuf class of an advertised schema (a serialised FileDescriptorSet)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(schema)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


async def client(
    url: str, want_grids: int, timeout: float, leave: bool = False
) -> tuple[list[dict], list]:
    """Connect as Foxglove does, subscribe to every channel; advertised channels and messages.
    With ``leave``: unsubscribe and close after ``want_grids`` grids, as a closed tab does."""
    import websockets

    channels: dict[int, dict] = {}
    received: list[tuple[int, int, bytes]] = []  # (channel id, log time ns, payload)
    deadline = time.monotonic() + timeout
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        subscribed = False
        try:
            while time.monotonic() < deadline:
                frame = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg["op"] == "advertise":
                        channels.update({c["id"]: c for c in msg["channels"]})
                    advertised = {c["topic"] for c in channels.values()}
                    if not subscribed and advertised >= set(FOXGLOVE_TOPICS):
                        subs = [{"id": cid, "channelId": cid} for cid in channels]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        subscribed = True
                    continue
                assert frame[0] == 0x01  # MessageData: op, subscription, log time, payload
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                received.append((sub, log_time, frame[13:]))
                grids = [r for r in received if channels[r[0]]["topic"] == "/terracld/levels"]
                if len(grids) >= want_grids:
                    if leave:
                        ids = list(channels)
                        await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": ids}))
                    break
        except websockets.ConnectionClosed:
            pass  # the stream ended
    return list(channels.values()), received


def start_stream(world: Path, model: Path, out: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "terracld", "stream", str(world), "--seq", "00000",
         "--frames", FRAMES, "--model", str(model), "--out", str(out), "--png-every", "0",
         "--set", "stream.dense_stride=5", "--foxglove", "--port", "0",
         "--foxglove-wait", "60", "--foxglove-mcap", str(out / "drive.mcap"), "-q", *SETS],
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    for line in proc.stderr:
        if line.startswith("foxglove: ws://"):
            return proc, line.split()[1]
    proc.wait(timeout=30)
    pytest.fail(f"no server line; exit {proc.returncode}: {proc.stdout.read()}")


def test_a_client_that_leaves_makes_no_error_line(world: Path, model: Path, tmp_path: Path):
    proc, url = start_stream(world, model, tmp_path)
    try:
        _, received = asyncio.run(client(url, want_grids=1, timeout=120, leave=True))
    finally:
        code = proc.wait(timeout=120)
    rest = proc.stderr.read()
    assert code == 0, rest
    assert received and "error" not in rest.lower(), rest


def decode_grid(grid, n: int) -> dict[str, np.ndarray]:
    """A Grid's float32 fields as ``(n, n)`` maps indexed [i, j] (i along x)."""
    assert grid.column_count == n and grid.cell_stride == 12 and grid.row_stride == 12 * n
    cells = np.frombuffer(grid.data, "<f4").reshape(n, n, 3)  # (rows along y, columns, fields)
    return {f.name: cells[:, :, f.offset // 4].T for f in grid.fields}


def check_grid(grid, log_time: int, out: Path) -> None:
    frame = frame_of(log_time)
    assert grid.timestamp.seconds * 10**9 + grid.timestamp.nanos == log_time
    m = load_export(out / f"P_{frame:06d}.npz")
    n = int(m.arrays["n"])
    assert grid.frame_id == "map" and grid.cell_size.x == pytest.approx(m.resolution)
    assert (grid.pose.position.x, grid.pose.position.y) == pytest.approx((m.x0, m.y0))
    fields = decode_grid(grid, n)
    known = m.level != Level.UNKNOWN
    np.testing.assert_array_equal(fields["level"][known], m.level[known])
    assert np.isnan(fields["level"][~known]).all()
    np.testing.assert_array_equal(fields["confidence"][known], m.arrays["confidence"][known])
    assert known.any()


def test_a_websocket_client_receives_the_map(world: Path, model: Path, tmp_path: Path):
    proc, url = start_stream(world, model, tmp_path)
    try:
        channels, received = asyncio.run(client(url, want_grids=5, timeout=120))
    finally:
        assert proc.wait(timeout=120) == 0, proc.stderr.read()
    assert {c["topic"]: c["schemaName"] for c in channels} == FOXGLOVE_TOPICS
    assert all(c["encoding"] == "protobuf" for c in channels)
    by_id = {c["id"]: c for c in channels}
    grids = [(t, p) for sub, t, p in received if by_id[sub]["topic"] == "/terracld/levels"]
    assert grids, "no grid message arrived"
    grid_channel = next(c for c in channels if c["topic"] == "/terracld/levels")
    schema = base64.b64decode(grid_channel["schema"])
    grid_class = message_class("foxglove.Grid", schema)
    for log_time, payload in grids:
        check_grid(grid_class.FromString(payload), log_time, tmp_path)
    # the MCAP file holds the same channels, every frame
    from mcap.reader import make_reader

    with open(tmp_path / "drive.mcap", "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        assert topics == set(FOXGLOVE_TOPICS)
        in_file = [
            (message.log_time, grid_class.FromString(message.data))
            for _, channel, message in reader.iter_messages(topics=["/terracld/levels"])
        ]
    assert [frame_of(t) for t, _ in in_file] == [2, 5, 8, 11, 14]
    for log_time, grid in in_file:
        check_grid(grid, log_time, tmp_path)


def test_a_taken_port_is_one_line(world: Path, model: Path, tmp_path: Path):
    import socket

    from typer.testing import CliRunner

    from terracld.cli.main import app
    from terracld.errors import TerraError

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        res = CliRunner().invoke(
            app,
            ["stream", str(world), "--seq", "00000", "--frames", "2", "--model", str(model),
             "--out", str(tmp_path / "o"), "--foxglove", "--port", str(port),
             "--foxglove-mcap", str(tmp_path / "f.mcap"), "-q", *SETS],
        )  # fmt: skip
    assert isinstance(res.exception, TerraError)
    assert str(res.exception).startswith(f"--port {port}: ") and "\n" not in str(res.exception)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]  # no MCAP left, half or whole


def test_an_odom_frame_sits_between_map_and_the_vehicle():
    from terracld.stream.rosbag_out import RosMessages

    t_bl = np.eye(4)
    t_bl[2, 3] = 1.4
    lidar = np.eye(4)
    lidar[:3, 3] = [5.0, -2.0, 1.4]
    plain = RosMessages(typestore(), t_bl).tf(lidar, 10**9).transforms
    assert [(t.header.frame_id, t.child_frame_id) for t in plain] == [("map", "base_link")]
    chain = RosMessages(typestore(), t_bl, odom_frame="odom").tf(lidar, 10**9).transforms
    pairs = [(t.header.frame_id, t.child_frame_id) for t in chain]
    assert pairs == [("map", "odom"), ("odom", "base_link")]
    assert chain[0].transform.translation.x == 0.0 and chain[0].transform.rotation.w == 1.0
    assert chain[1].transform.translation.x == plain[0].transform.translation.x == 5.0
