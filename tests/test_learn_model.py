"""What ``terracld stream --learn`` leaves: snapshots whose students map every cell, a final
round bounded by ``learn.final_round_s``, a model folder that the other commands read as a
training run's (also after SIGTERM), and a learner that resumes the prior's schedule."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from terracld.cli.main import app
from terracld.config import load_config
from terracld.learning.model_file import load_model
from terracld.learning.schedule import lr_at
from terracld.learning.student_model import load_student
from terracld.stream.learned_model import last_epoch
from terracld.stream.learner import LEARN_DIR, SNAPSHOTS_FILE, OnlineLearner
from terracld.stream.messages import LoopMessage
from terracld.stream.snapshot_student import FINAL, MAPS, StudentBudget, answered_maps
from test_learn import LEARN, FakeLink, drive, learning_stream, stream_frames

# four epochs over 2 s of drive: the 7.5 s drive ends at the schedule's last epoch, 3
SCHEDULE = [*LEARN, "learning.epochs=4", "learn.horizon_s=2.0"]
SETS = [a for s in [*SCHEDULE, "stream.rate=2.0"] for a in ("--set", s)]
FOLDER = ("config.yaml", "model.pt", "student.pt", "key_cells.npz", "driven_cells.npz")


def same_as_neighbour(values: np.ndarray, known: np.ndarray) -> float:
    """Share of the pairs of known cells side by side along j whose values are equal."""
    pairs = known[:, 1:] & known[:, :-1]
    return float((values[:, 1:] == values[:, :-1])[pairs].mean())


class StoppingLink(FakeLink):
    def stop(self, poses: list) -> None:
        self.sent.append(LoopMessage(poses, stop=True))


@pytest.fixture(scope="module")
def learned(tiny_world_3, tmp_path_factory):
    """An OnlineLearner fed route 00000 in-process, then its final round (its only one)."""
    out = tmp_path_factory.mktemp("learned_model")
    cfg = load_config(overrides=SCHEDULE)
    learner = OnlineLearner(cfg, out)
    for _ in drive(learner, cfg, tiny_world_3, key_every=2):
        pass
    learner.handle(LoopMessage([], stop=True))
    entry = learner.finish(cfg.learn.final_round_s)
    return cfg, out, learner, entry


def test_a_snapshot_student_maps_every_cell_where_the_teacher_tiles(
    learned, tiny_world_3, tmp_path
):
    cfg, source, _, entry = learned
    assert entry["student"] is not None and not entry["final_round"]["cut"]
    (tmp_path / LEARN_DIR).mkdir()
    for name in (entry["file"], entry["student"]):
        shutil.copy(source / LEARN_DIR / name, tmp_path / LEARN_DIR / name)
    (tmp_path / LEARN_DIR / SNAPSHOTS_FILE).write_text(json.dumps([entry]))
    stream, _ = learning_stream(cfg, tmp_path, FakeLink())
    frames = stream_frames(cfg, tiny_world_3)
    stream.step(frames[0])
    stream.wait_for_snapshot(60.0)
    student_map = stream.step(frames[1])
    assert student_map.source == f"snapshot {entry['snapshot']}" and stream.student is not None
    stream.student = None  # the same snapshot's teacher, tiled as without a student
    tiled = stream.step(frames[2])
    stream.loader.close()
    known = tiled.cls != 255
    assert known.sum() > 1000
    assert same_as_neighbour(tiled.confidence, known) > 0.85  # 11 × 11 blocks
    known = student_map.cls != 255
    assert same_as_neighbour(student_map.confidence, known) < 0.2  # 0.2 m cells


def test_a_snapshot_without_a_student_does_not_replace_one_with_a_student(
    learned, tiny_world_3, tmp_path
):
    cfg, source, _, entry = learned
    (tmp_path / LEARN_DIR).mkdir()
    for name in (entry["file"], entry["student"]):
        shutil.copy(source / LEARN_DIR / name, tmp_path / LEARN_DIR / name)
    listing = tmp_path / LEARN_DIR / SNAPSHOTS_FILE
    listing.write_text(json.dumps([entry]))
    stream, events = learning_stream(cfg, tmp_path, FakeLink())
    frames = stream_frames(cfg, tiny_world_3)
    stream.step(frames[0])
    stream.wait_for_snapshot(60.0)
    assert stream.step(frames[1]).source == f"snapshot {entry['snapshot']}"
    bare = entry | {
        "snapshot": entry["snapshot"] + 1,
        "student": None,
        "student_record": {"reason": "agrees with the teacher on 0.5 of the levels"},
    }
    time.sleep(0.01)  # a newer listing, by its time stamp
    listing.write_text(json.dumps([entry, bare]))
    stream.step(frames[2])  # the bare snapshot is loaded beside the loop
    stream.wait_for_snapshot(60.0)
    kept = stream.step(frames[3])
    stream.loader.close()
    assert kept.source == f"snapshot {entry['snapshot']}" and stream.student is not None
    assert same_as_neighbour(kept.confidence, kept.cls != 255) < 0.2  # still 0.2 m cells
    passed = stream.summary()["passed_over_snapshots"]
    assert [p["snapshot"] for p in passed] == [bare["snapshot"]]
    assert len([e for e in events if "has no student (agrees with" in e]) == 1


def test_the_final_round_writes_the_model_folder(learned):
    _, out, learner, entry = learned
    folder = out / LEARN_DIR
    assert sorted(entry["final_round"]["files"]) == sorted(FOLDER)
    _, record = load_model(folder / "model.pt")
    assert any(k.startswith("encoder_k.") for k in torch.load(folder / "model.pt")["state_dict"])
    student, meta = load_student(folder / "student.pt")
    assert meta["channels"] == list(record.channels) and student.cfg.classes == record.k
    assert list(record.levels) == entry["levels"]
    assert last_epoch(record) == 3 == learner.epoch  # the schedule's last epoch
    assert entry["student_record"]["settings"]["epochs"] == FINAL.epochs  # as a trained run's


def test_the_drives_last_student_may_learn_from_as_many_maps_as_a_trained_runs():
    maps = [np.zeros((2, 4, 4), np.float32)] * 40

    def answered(most: StudentBudget) -> int:
        return len(list(answered_maps(maps, ("a", "b"), np.inf, time.perf_counter, most.maps)))

    assert answered(StudentBudget()) == MAPS < answered(FINAL) == FINAL.maps


def test_a_cut_final_round_still_writes_the_model_and_says_so(learned, tmp_path):
    cfg, source, _, _ = learned
    learner = OnlineLearner(cfg, tmp_path, prior=source / LEARN_DIR / "model.pt")
    learner.reservoir, learner.channels = learned[2].reservoir, learned[2].channels
    learner.changed = True
    learner.publish_s = 5.0  # the last publication took longer than the final round's time
    entry = learner.finish(0.5)
    final = entry["final_round"]
    assert final["cut"] and final["steps"][0] == 0 and final["limit_s"] == 0.5
    assert {"model.pt", "config.yaml"} <= set(final["files"])
    load_model(tmp_path / LEARN_DIR / "model.pt")
    stream, events = learning_stream(cfg, tmp_path, StoppingLink())
    stream.finish()
    cut = [e for e in events if "final round was cut" in e]
    assert len(cut) == 1 and "learn.final_round_s = 0.5 s" in cut[0] and "0 of " in cut[0]
    assert any(e.startswith("learner: wrote ") and "model.pt" in e for e in events)


def test_a_resumed_learner_goes_on_at_the_prior_epoch(learned, tiny_world_3, tmp_path):
    source = learned[1]
    prior = source / LEARN_DIR / "model.pt"
    prior_core, prior_record = load_model(prior)
    assert last_epoch(prior_record) == 3
    resumed_cfg = load_config(overrides=[*SCHEDULE, "learning.warmup_epochs=2"])
    fresh = OnlineLearner(resumed_cfg, tmp_path / "fresh")
    resumed = OnlineLearner(resumed_cfg, tmp_path / "resumed", prior=prior)
    for learner in (fresh, resumed):
        for _ in drive(learner, resumed_cfg, tiny_world_3, key_every=2):
            if learner.ready():
                break
        learner._build()
        drive_s, learner.drive_s = learner.drive_s, 0.0
        assert learner.epoch == (3 if learner is resumed else 0)  # at the drive's start
        learner.drive_s = drive_s
    assert torch.equal(resumed.core.prototypes, prior_core.prototypes)  # not seeded again
    assert bool(resumed.core.prototypes_seeded)
    assert resumed.train_round()
    first = resumed.log_rows[0]
    assert first["epoch"] == 3 and first["lr"] == pytest.approx(lr_at(3, resumed_cfg.learning.lr))
    assert not resumed.trainer.step_params(3).warmup and fresh.trainer.step_params(0).warmup


@pytest.fixture(scope="module")
def streamed(tiny_world_3, tmp_path_factory) -> Path:
    """``terracld stream --learn`` over route 00000, as fast as it computes."""
    out = tmp_path_factory.mktemp("streamed") / "out"
    args = ["stream", str(tiny_world_3), "--seq", "00000", "--learn", "--out", str(out)]
    res = CliRunner().invoke(app, [*args, "--png-every", "0", "-q", *SETS])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert "learner: wrote " in res.output
    return out


def invoke(*args: str | Path) -> str:
    res = CliRunner().invoke(app, [*map(str, args)])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return res.output


def test_predict_and_classes_read_the_learn_folder(streamed, tiny_world_3, tmp_path):
    model = streamed / LEARN_DIR / "model.pt"
    assert all((streamed / LEARN_DIR / name).is_file() for name in FOLDER)
    _, record = load_model(model)
    invoke("predict", tiny_world_3, "--model", model, "--seq", "00001", "--frames", "0:16:8",
           "--out", tmp_path / "pred", "--no-png", "-q")  # fmt: skip
    with np.load(tmp_path / "pred" / "P_000008.npz") as z:
        assert list(z["levels"]) == list(record.levels) and (z["class"] != 255).any()
    invoke("classes", model.parent, "--data", tiny_world_3, "--seq", "00001", "--frames", "0:16:8",
           "--out", tmp_path / "classes", "-q")  # fmt: skip
    assert (tmp_path / "classes" / "levels.yaml").is_file()


def test_stream_with_the_learn_folder_uses_its_student(streamed, tiny_world_3, tmp_path):
    printed = invoke("stream", tiny_world_3, "--model", streamed / LEARN_DIR, "--seq", "00001",
                     "--frames", "0:4", "--out", tmp_path / "s", "--png-every", "0")  # fmt: skip
    assert "student" in printed
    with np.load(tmp_path / "s" / "P_000003.npz") as z:
        assert same_as_neighbour(z["confidence"], z["class"] != 255) < 0.2


def test_sigterm_ends_the_drive_and_leaves_the_model(streamed, tiny_world_3, tmp_path):
    """A resumed drive at 1 Hz, ended by SIGTERM after eight frames."""
    out = tmp_path / "out"
    prior = streamed / LEARN_DIR / "model.pt"
    sets = [*SETS, "--set", "stream.rate=1.0"]
    args = [sys.executable, "-m", "terracld", "stream", str(tiny_world_3), "--seq", "00000",
            "--learn", "--model", str(prior), "--realtime", "--out", str(out), "-q",
            *sets]  # fmt: skip
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        tic = time.perf_counter()
        while not (out / "P_000008.npz").is_file():
            if proc.poll() is not None or time.perf_counter() - tic > 60:
                proc.kill()
                pytest.fail(f"no ninth frame: {proc.communicate()[1]}")
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr  # as Ctrl-C
    assert not (out / "P_000015.npz").exists()  # the drive was cut short
    assert json.loads((out / "latency.json").read_text())["frames"] >= 9
    with np.load(out / "P_000001.npz") as z:  # the prior's student, before the first snapshot
        assert str(z["source"]) == "prior model"
        assert same_as_neighbour(z["confidence"], z["class"] != 255) < 0.2
    assert all((out / LEARN_DIR / name).is_file() for name in FOLDER), stderr
    _, record = load_model(out / LEARN_DIR / "model.pt")
    _, prior_record = load_model(prior)
    assert list(record.log[: len(prior_record.log)]) == list(prior_record.log)
    new = [row["epoch"] for row in record.log[len(prior_record.log) :]]
    assert new and min(new) >= last_epoch(prior_record) == 3
