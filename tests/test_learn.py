"""Learning while driving (``terracld stream --learn``): labels only from poses reached, a
bounded reservoir, snapshots published and swapped in, and a loop that outlives its learner."""

from __future__ import annotations

import itertools
import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from terracld.cli.main import app
from terracld.config import load_config
from terracld.data.factory import open_from_config
from terracld.experiment.inputs import iter_feature_maps
from terracld.labels.footprint import body_poses, positive_mask
from terracld.stream.learner import LEARN_DIR, RULE_FILE, SNAPSHOTS_FILE, OnlineLearner
from terracld.stream.messages import DrivenPose, KeyMap, LoopMessage
from terracld.stream.reservoir import KeyFrame, Labeller, Reservoir
from test_experiment import TINY

LEARN = [
    *TINY,
    "learn.snapshot_every_s=1.0",
    "learn.reservoir=6",
    "labels.past_frames=3",
    "labels.future_frames=3",
]


def drive(learner: OnlineLearner, cfg, world: Path, key_every: int):
    """Route 00000 sent to ``learner`` as the loop sends it (2 Hz), a key frame every
    ``key_every`` frames; yields after each frame."""
    dataset = open_from_config(world, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    seq = dataset.sequence("00000")
    for position, (t, fmap) in enumerate(iter_feature_maps(cfg, seq, list(seq.indices))):
        key = KeyMap(position, t, fmap.features, tuple(fmap.channels), fmap.grid)
        pose = DrivenPose(position, position * 0.5, seq.poses[t])
        learner.handle(LoopMessage([pose], key if position % key_every == 0 else None))
        yield position


def test_a_key_frame_is_labelled_at_once_and_again_when_its_last_pose_is_reached(tiny_world_3):
    cfg = load_config(overrides=[*TINY, "labels.past_frames=2", "labels.future_frames=3"])
    dataset = open_from_config(
        tiny_world_3, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar()
    )
    seq = dataset.sequence("00000")
    poses = seq.poses
    wb = body_poses(poses, cfg.vehicle.body_to_lidar())
    contacts = np.asarray(cfg.vehicle.contact_points())
    labeller = Labeller(cfg)
    fmaps = dict(iter_feature_maps(cfg, seq, [5]))
    grid = fmaps[5].grid
    for position in range(16):
        labeller.add_pose(position, poses[position])
        if position == 5:
            first = labeller.add_key(5, 5, fmaps[5].features, grid)
            # the track behind the vehicle: poses 3 … 5 of the whole drive, none ahead of 5
            behind = positive_mask(wb, 5, grid, contacts, 2, 0)
            assert behind.any()
            np.testing.assert_array_equal(first.positive, behind)
        ready = labeller.ready()
        if 5 <= position < 8:
            assert ready == []  # the key frame waits: pose 5 + 3 not reached yet
        if position == 8:
            (item,) = ready
            assert item.labelled_until == 8 <= labeller.reached and item.complete
            offline = positive_mask(wb, 5, grid, contacts, 2, 3)
            np.testing.assert_array_equal(item.positive, offline)  # as training labels it
            assert not (first.positive & ~item.positive).any()  # the track behind is kept
            assert item.positive.sum() > first.positive.sum()  # and the track ahead added
            assert item.uid != first.uid  # a new pseudo-label row for the new label


def test_the_reservoir_never_holds_a_label_from_a_pose_not_yet_reached(tiny_world_3, tmp_path):
    cfg = load_config(overrides=[*LEARN, "labels.future_frames=4"])
    learner = OnlineLearner(cfg, tmp_path)
    for _ in drive(learner, cfg, tiny_world_3, key_every=1):
        for item in learner.reservoir.items:
            assert item.labelled_until <= learner.labeller.reached
        assert len(learner.labeller.pending) <= 5  # the keys waiting for 4 more poses
    assert len(learner.reservoir.items) == 6  # learn.reservoir, of the 16 offered
    assert learner.reservoir.offered == 16


def test_the_reservoir_is_bounded_and_a_uniform_sample():
    counts = np.zeros(100)
    for seed in range(200):
        reservoir = Reservoir(10, seed)
        for uid in range(100):
            reservoir.offer(KeyFrame(uid, uid, uid, np.zeros(1), np.zeros(1, bool), None, uid))
        assert len(reservoir.items) == 10 and reservoir.offered == 100
        counts[[k.uid for k in reservoir.items]] += 1
    # each of the 100 is kept with probability 1/10: 20 of 200 times, early as late
    assert abs(counts[:50].mean() - 20) < 3 and abs(counts[50:].mean() - 20) < 3


@pytest.fixture(scope="module")
def learned(tiny_world_3, tmp_path_factory):
    """An OnlineLearner fed route 00000 in-process, with its rule and two snapshots."""
    out = tmp_path_factory.mktemp("learned")
    cfg = load_config(overrides=LEARN)
    learner = OnlineLearner(cfg, out)
    for _ in drive(learner, cfg, tiny_world_3, key_every=2):
        learner.work()
    learner.handle(LoopMessage([], stop=True))
    while learner.work() and len(learner.snapshots) < 2:
        pass
    return cfg, out, learner


def test_the_learner_publishes_the_rule_then_snapshots(learned):
    from terracld.learning.model_file import load_model

    cfg, out, _ = learned
    rule = json.loads((out / LEARN_DIR / RULE_FILE).read_text())
    assert rule["key_frames"] >= 1 and rule["t_risky"] > rule["t_traversable"] > 0
    entries = json.loads((out / LEARN_DIR / SNAPSHOTS_FILE).read_text())
    assert [e["snapshot"] for e in entries] == list(range(len(entries))) and len(entries) >= 2
    for a, b in itertools.pairwise(entries):
        assert b["drive_s"] >= a["drive_s"] and b["rounds"] > a["rounds"]
    first = entries[0]
    assert first["drive_s"] >= cfg.learn.snapshot_every_s and first["frames_seen"] >= 3
    assert 1 <= first["key_frames_held"] <= cfg.learn.reservoir
    _, record = load_model(out / LEARN_DIR / first["file"])
    assert list(record.levels) == first["levels"] and len(record.levels) == cfg.learning.k


class FakeLink:
    def __init__(self) -> None:
        self.sent: list[tuple] = []
        self.dropped, self.death = 0, None

    def alive(self) -> bool:
        return self.death is None

    def send(self, message: tuple) -> None:
        self.sent.append(message)


def stream_frames(cfg, world: Path):
    dataset = open_from_config(world, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    return list(dataset.sequence("00001").frames(list(range(16))))


def learning_stream(cfg, out: Path, link, every_s: float = 0.5, clock=time.perf_counter):
    """A LearningStream over frames stamped ``every_s`` apart, its events collected."""
    from terracld.mapping.feed import terrain_kwargs
    from terracld.mapping.models import make_terrain_model
    from terracld.stream.live import LearningStream

    events: list[str] = []
    terrain = make_terrain_model(cfg.terrain.kind, **terrain_kwargs(cfg))
    stamps = {i: i * every_s for i in range(16)}
    stream = LearningStream(terrain, cfg, link, out, stamps, on_event=events.append, clock=clock)
    return stream, events


def publish(source: Path, out: Path, numbers: list[int], mtime_ns: int) -> list[dict]:
    """The learned snapshots ``numbers`` copied into ``out``'s learn folder, listed in its
    snapshots.json (given ``mtime_ns``, so that each listing is seen as changed)."""
    import shutil

    (out / LEARN_DIR).mkdir(exist_ok=True)
    entries = json.loads((source / LEARN_DIR / SNAPSHOTS_FILE).read_text())
    chosen = [entries[n] for n in numbers]
    for entry in chosen:
        for name in (entry["file"], entry.get("student")):
            if name is not None:
                shutil.copy(source / LEARN_DIR / name, out / LEARN_DIR / name)
    listing = out / LEARN_DIR / SNAPSHOTS_FILE
    listing.write_text(json.dumps(chosen))
    os.utime(listing, ns=(mtime_ns, mtime_ns))
    return chosen


def test_the_loop_maps_by_rule_then_swaps_in_each_snapshot_between_frames(
    learned, tiny_world_3, tmp_path
):
    import shutil

    cfg, source, _ = learned
    stream, events = learning_stream(cfg, tmp_path, FakeLink())
    frames = stream_frames(cfg, tiny_world_3)
    first = stream.step(frames[0])
    assert first.source == "rule (platform limits)"
    assert (first.level != 255).any()  # never an empty map
    (tmp_path / LEARN_DIR).mkdir(exist_ok=True)
    shutil.copy(source / LEARN_DIR / RULE_FILE, tmp_path / LEARN_DIR / RULE_FILE)
    assert stream.step(frames[1]).source.startswith("rule (fitted on")
    entries = publish(source, tmp_path, [0], 10**18)
    third = stream.step(frames[2])  # the snapshot loads beside frame 2, which the rule maps
    assert third.source.startswith("rule (fitted on") and stream.loader.busy
    stream.wait_for_snapshot(60.0)
    fourth = stream.step(frames[3])
    assert fourth.source == "snapshot 0" and (fourth.cls != 255).any()
    assert stream.levels == entries[0]["levels"]
    assert [s["source"] for s in stream.swaps][-1] == "snapshot 0"
    assert stream.swaps[-1]["frame_position"] == 3  # swapped before frame 3, not during
    assert stream.swaps[-1]["load_ms"] > 0
    assert any("now snapshot 0" in e for e in events)
    sent = stream.link.sent  # the first frame is a key frame: it goes at once, with its pose
    assert [p.position for p in sent[0].poses] == [0] and sent[0].key.position == 0
    assert not sent[0].stop and sent[0].key.features.dtype == np.float16
    stream.loader.close()


def test_a_snapshot_holds_what_prediction_reads_and_loads_as_a_prior(learned, tmp_path):
    import torch

    from terracld.learning.model_file import load_model, save_model

    cfg, source, learner = learned
    entry = json.loads((source / LEARN_DIR / SNAPSHOTS_FILE).read_text())[0]
    path = source / LEARN_DIR / entry["file"]
    state = torch.load(path, weights_only=False)["state_dict"]
    assert not any(k.startswith("encoder_k.") for k in state)  # the key encoder: training's
    assert not {"queue", "queue_labels", "queue_ptr"} & set(state)  # the embedding queue
    assert {"prototypes", "class_prior", "prototypes_seeded"} <= set(state)
    core, record = load_model(path)
    for name, value in core.state_dict().items():
        if name in state:
            assert torch.equal(value, state[name]), name
    for k, q in zip(core.encoder_k.parameters(), core.encoder_q.parameters(), strict=True):
        assert torch.equal(k, q)  # the key encoder starts as the query encoder, as in training
    assert int(core.queue_ptr) == 0 and bool((core.queue_labels < 0).all())  # an empty queue
    (tmp_path / "full").mkdir()
    save_model(tmp_path / "full" / "model.pt", learner.core, record)
    assert path.stat().st_size < (tmp_path / "full" / "model.pt").stat().st_size
    prior = OnlineLearner(cfg, tmp_path / "prior", prior=path)
    prior.reservoir = learner.reservoir
    prior.channels = learner.channels
    prior._build()  # a learner starts from a snapshot's weights
    assert torch.equal(prior.core.prototypes, state["prototypes"])


def test_an_unreadable_snapshot_is_skipped_with_one_warning(
    learned, tiny_world_3, tmp_path, caplog
):
    import logging

    cfg, source, _ = learned
    stream, _ = learning_stream(cfg, tmp_path, FakeLink())
    frames = stream_frames(cfg, tiny_world_3)
    publish(source, tmp_path, [0], 10**18)
    stream.step(frames[0])
    stream.wait_for_snapshot(60.0)
    assert stream.step(frames[1]).source == "snapshot 0"
    entries = json.loads((tmp_path / LEARN_DIR / SNAPSHOTS_FILE).read_text())
    torn = tmp_path / LEARN_DIR / "snapshot_001.pt"
    torn.write_bytes(b"PK\x03\x04 torn in the middle of its archive")
    listing = tmp_path / LEARN_DIR / SNAPSHOTS_FILE
    listing.write_text(json.dumps([*entries, {**entries[0], "snapshot": 1, "file": torn.name}]))
    os.utime(listing, ns=(2 * 10**18, 2 * 10**18))
    with caplog.at_level(logging.WARNING, logger="terracld.learn"):
        for frame in frames[2:7]:
            result = stream.step(frame)
            stream.wait_for_snapshot(60.0)
            assert result.source == "snapshot 0" and (result.cls != 255).any()
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "snapshot_001.pt" in warnings[0].getMessage()
    assert "\n" not in warnings[0].getMessage()
    skipped = stream.summary()["skipped_snapshots"]
    assert [s["snapshot"] for s in skipped] == [1] and skipped[0]["file"] == torn.name
    assert stream.snapshot == 0 and stream.summary()["snapshot_in_use"] == 0
    stream.loader.close()


def test_a_learner_that_stops_publishing_is_reported_once(learned, tiny_world_3, tmp_path):
    from terracld.stream.live import stall_after_s

    cfg, source, _ = learned
    clock_s = [0.0]
    stream, events = learning_stream(cfg, tmp_path, FakeLink(), 2.0, lambda: clock_s[0])
    after = stall_after_s(cfg.learn.snapshot_every_s)
    assert after == max(3 * cfg.learn.snapshot_every_s, 10.0)
    frames = stream_frames(cfg, tiny_world_3)
    for frame in frames[:9]:  # 2 s of drive and of wall clock a frame: 16 s, no snapshot
        stream.step(frame)
        clock_s[0] += 2.0
    stalls = [e for e in events if "no snapshot for" in e]
    assert len(stalls) == 1 and "none yet" in stalls[0] and "alive" in stalls[0]
    summary = stream.summary()
    assert summary["learner_alive"] and summary["last_snapshot"] is None
    (stall,) = summary["stalls"]
    assert stall["since_drive_s"] >= after and stall["ended_drive_s"] is None
    publish(source, tmp_path, [0], 10**18)
    for frame in frames[9:12]:
        stream.step(frame)
        clock_s[0] += 2.0
    summary = stream.summary()
    assert summary["last_snapshot"]["snapshot"] == 0 and summary["stall_after_s"] == after
    assert summary["stalls"][0]["ended_drive_s"] is not None  # the stall ended
    assert len([e for e in events if "no snapshot for" in e]) == 1
    stream.loader.close()


def test_a_killed_learner_leaves_the_loop_running(tiny_world_3, tmp_path):
    from terracld.stream.link import LearnerLink

    cfg = load_config(overrides=LEARN)
    link = LearnerLink(cfg, tmp_path, None)
    stream, events = learning_stream(cfg, tmp_path, link)
    frames = stream_frames(cfg, tiny_world_3)
    stream.step(frames[0])
    os.kill(link.process.pid, signal.SIGKILL)
    link.process.join(10)
    for frame in frames[1:6]:
        result = stream.step(frame)
        assert (result.level != 255).any()
    deaths = [e for e in events if "ended with exit code" in e]
    assert len(deaths) == 1 and "streaming on with" in deaths[0]
    summary = stream.summary()
    assert summary["learner_death"] is not None and not summary["learner_alive"]
    assert summary["stalls"] == []  # a dead learner is reported dead, not stalled
    stream.finish()


def test_stream_learn_end_to_end(tiny_world_3, tmp_path):
    out = tmp_path / "out"
    sets = [a for s in [*LEARN, "stream.rate=2.0"] for a in ("--set", s)]  # the world's LiDAR
    args = ["stream", str(tiny_world_3), "--seq", "00000", "--learn", "--out", str(out)]
    tic = time.perf_counter()
    res = CliRunner().invoke(app, [*args, "--realtime", "--png-every", "0", "-q", *sets])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert time.perf_counter() - tic >= 7.0  # 16 scans at 2 Hz, at their stamps
    latency = json.loads((out / "latency.json").read_text())
    assert latency["frames"] == 16 and latency["learn"]["learner_death"] is None
    assert latency["learn"]["learner_alive"] and latency["learn"]["stalls"] == []
    assert latency["learn"]["swaps"]  # the rule at least, before any snapshot
    assert {"median_ms", "p95_ms", "p99_ms", "max_ms"} <= set(latency["stages"]["total"])
    entries = json.loads((out / LEARN_DIR / SNAPSHOTS_FILE).read_text())
    assert entries and (out / LEARN_DIR / entries[-1]["file"]).is_file()
    sources = set()
    for path in sorted(out.glob("P_*.npz")):
        with np.load(path) as z:
            sources.add(str(z["source"]))
            assert (z["level"] != 255).any()
    assert "rule (platform limits)" in sources or any(s.startswith("rule") for s in sources)


def test_a_key_frame_is_labelled_once_the_vehicle_has_left_its_map(tiny_world_3):
    """With the default 300 future frames, the label waits only until the track leaves F_t."""
    small = [
        "grid.size=8.0",
        "patch.m=3",
        "patch.w=4",
        "patch.dense_stride=1",
    ]  # 4 m from the centre to the edge
    cfg = load_config(overrides=[*TINY, *small])
    dataset = open_from_config(
        tiny_world_3, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar()
    )
    seq = dataset.sequence("00000")
    labeller = Labeller(cfg)
    fmap = dict(iter_feature_maps(cfg, seq, [2]))[2]
    labelled_at = None
    for position in range(16):
        labeller.add_pose(position, seq.poses[position])
        if position == 2:
            labeller.add_key(2, 2, fmap.features, fmap.grid)
        ready = labeller.ready()
        if ready:
            labelled_at, item = position, ready[0]
            break
    assert labelled_at is not None and labelled_at < 2 + cfg.labels.future_frames
    assert item.labelled_until == labelled_at and item.complete  # the poses reached, no more
    wb = body_poses(seq.poses[: labelled_at + 1], cfg.vehicle.body_to_lidar())
    contacts = np.asarray(cfg.vehicle.contact_points())
    reached = positive_mask(wb, 2, fmap.grid, contacts, cfg.labels.past_frames, 300)
    np.testing.assert_array_equal(item.positive, reached)
    assert item.positive.any()


def test_stream_without_a_model_needs_learn(tiny_world_3, tmp_path):
    from conftest import run_terracld

    res = run_terracld("stream", tiny_world_3, "--out", tmp_path)
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0, res.stderr
    assert "--model" in res.stderr and "--learn" in res.stderr


def test_a_failed_learner_names_its_reason_and_the_loop_goes_on(tiny_world_3, tmp_path):
    from terracld.stream.link import LearnerLink

    cfg = load_config(overrides=LEARN)
    link = LearnerLink(cfg, tmp_path, None)
    link.send(LoopMessage([("not", "a pose")]))  # the learner cannot read it
    link.process.join(60)
    assert not link.alive() and "exit code 1" in link.death and "AttributeError" in link.death
    assert (tmp_path / LEARN_DIR / "error.txt").is_file()
    stream, events = learning_stream(cfg, tmp_path, link)
    result = stream.step(stream_frames(cfg, tiny_world_3)[0])
    assert (result.level != 255).any() and len(events) == 1
    link.stop([], timeout=1.0)
