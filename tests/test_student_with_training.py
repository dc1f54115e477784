"""The student written at the end of ``terracld train``: where it learns, where its epoch is
chosen, and a student no better than one class left unwritten.

The teacher's answers are replaced by a rule the student can express (class 1 where the
first channel is above its median), so the tests look at the plumbing, not at a tiny model.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from conftest import tiny_settings
from terracld.cli.main import app
from terracld.experiment import distill as distill_mod

pytestmark = pytest.mark.usefixtures("tiny_schedule")

TINY = [*tiny_settings(key_frames=8), "labels.past_frames=3", "labels.future_frames=3"]
SEEN: list[np.ndarray] = []


def rule_teacher(core, model, features, cfg, stride):
    """``(n, n, K)`` one-hot: class 1 where channel 0 is above its median, else class 0."""
    assert stride == 1  # the student learns the teacher at full resolution
    SEEN.append(np.asarray(features))
    x = torch.as_tensor(np.asarray(features))[0]
    cls = (x > x.median()).long()
    return torch.nn.functional.one_hot(cls, model.k).float()


def one_class_teacher(core, model, features, cfg, stride):
    n = features.shape[-1]
    return torch.nn.functional.one_hot(torch.zeros(n, n, dtype=torch.long), model.k).float()


def train(tmp_path: Path, *extra: str) -> tuple[Path, str]:
    from test_learning_cli import write_sequence

    if not (tmp_path / "data" / "00000").exists():
        write_sequence(tmp_path / "data", frames=10)
    run = tmp_path / "run"
    sets = [a for s in TINY for a in ("--set", s)]
    args = ["train", str(tmp_path / "data"), "--seq", "00000", "--out", str(run), "--epochs", "1"]
    res = CliRunner().invoke(app, [*args, *sets, *extra])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return run, res.output


def test_train_writes_a_student_chosen_on_held_out_key_frames(tmp_path, monkeypatch):
    monkeypatch.setattr(distill_mod, "teacher_probabilities", rule_teacher)
    SEEN.clear()
    run, output = train(tmp_path)
    assert (run / "student.pt").is_file() and (run / "model.pt").is_file()
    record = json.loads((run / "distill.json").read_text())
    assert record["val_seq"] == "held-out key frames of the training drive"
    # 8 key frames: the 4th and 8th validate, the other 6 teach; none does both
    assert (record["train_frames"], record["val_frames"]) == (6, 2)
    taught, validated = SEEN[:6], SEEN[6:]
    assert not any(np.array_equal(a, b) for a in taught for b in validated)
    assert record["val_class_agreement"] > record["val_majority_share"]
    assert "agrees with the teacher on" in output and "student.pt" in output


def test_train_chooses_the_students_epoch_on_a_validation_drive(tmp_path, monkeypatch):
    from test_learning_cli import write_sequence

    monkeypatch.setattr(distill_mod, "teacher_probabilities", rule_teacher)
    write_sequence(tmp_path / "data", frames=10)
    shutil.copytree(tmp_path / "data" / "00000", tmp_path / "data" / "00001")
    run, _ = train(tmp_path, "--val-seq", "00001", "--set", "distill.val_frames=0:10:3")
    record = json.loads((run / "distill.json").read_text())
    assert record["val_seq"] == "validation drive 00001"
    assert (record["train_frames"], record["val_frames"]) == (8, 4)


def test_no_student_writes_none(tmp_path, monkeypatch):
    monkeypatch.setattr(distill_mod, "teacher_probabilities", rule_teacher)
    run, output = train(tmp_path, "--no-student")
    assert (run / "model.pt").is_file()
    assert not (run / "student.pt").exists() and not (run / "distill.json").exists()
    assert "agrees with the teacher" not in output and "no student written" not in output


def test_a_student_no_better_than_one_class_is_not_written(tmp_path, monkeypatch):
    monkeypatch.setattr(distill_mod, "teacher_probabilities", one_class_teacher)
    run, output = train(tmp_path)
    assert (run / "model.pt").is_file() and not (run / "student.pt").exists()
    text = " ".join(output.split())
    assert "no student written" in text and "most common class everywhere" in text
    assert "terracld distill DATA --model" in text and "distils longer" in text  # the remedy


def test_an_experiment_chooses_the_students_epoch_on_its_validation_drive(
    tiny_world_3: Path, tmp_path: Path, monkeypatch
):
    from terracld.config import load_config
    from terracld.experiment.pipeline import run_experiment_command
    from terracld.experiment.split import Split
    from test_experiment import TINY as EXPERIMENT_TINY

    monkeypatch.setattr(distill_mod, "teacher_probabilities", rule_teacher)
    monkeypatch.setattr(distill_mod, "STUDENT_EPOCHS", 40)  # the tiny maps give few steps
    config = load_config(overrides=[*EXPERIMENT_TINY, "learning.epochs=1"])
    metrics = run_experiment_command(
        config, tiny_world_3,
        Split.of("00000", "00002", "00001", val_frames="0:16:4", test_frames="0:16:8"),
        ["cld"], tmp_path, tsne=False,
    )  # fmt: skip
    student = metrics["cld"]["student"]
    assert student["written"], student
    assert student["val_seq"] == "validation drive 00001"
    assert student["val_frames"] == 4  # the experiment's validation frames
    assert (tmp_path / "runs" / "cld" / "student.pt").is_file()
    saved = json.loads((tmp_path / "metrics.json").read_text())["student"]
    assert saved["val_class_agreement"] == student["val_class_agreement"]
