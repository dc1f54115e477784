"""A model.pt round-trips its record; one of version 1 (no ``version`` key), without a
training-only buffer, or with the buffers and options of an older learner at the values this
one builds, still loads; a foreign, incomplete or newer one says why in one line."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from terracld.config import load_config
from terracld.errors import InputError
from terracld.learning.build import learner_args, make_learner
from terracld.learning.model_file import (
    MODEL_FORMAT,
    RECORD_VERSION,
    ModelRecord,
    load_model,
    save_model,
)
from terracld.levels.drive import DriveLimit
from terracld.levels.fit import LevelPolicy
from terracld.levels.policy import Lines

CHANNELS = ("mu_obs", "var_obs", "mu", "var", "dz", "normal_angle", "concavity", "observed")


def record_of(args: dict[str, object], k: int) -> ModelRecord:
    """A record as training writes it, with a level policy and a drive limit."""
    limit = DriveLimit((0.2, 0.1, 0.05), 0.99, 1.5)
    lines = Lines.of(0.3, 0.5, 0.4, 0.05, 0.02, 0.1)
    levels = tuple(i % 3 for i in range(k))
    return ModelRecord(
        learner_args=args,
        channels=CHANNELS,
        patch=4,
        window=3,
        tau=0.07,
        class_from="prototypes",
        key_frames=(0, 5, 10),
        log=({"epoch": 0, "loss": 1.25},),
        levels=levels,
        class_statistics={"cells": [1] * k},
        level_policy=LevelPolicy(lines, list(levels), limit),
        drive_limit=limit,
    )


def small_model(
    tmp_path: Path,
    drop: tuple[str, ...] = (),
    extra: str | None = None,
    old_args: dict[str, object] | None = None,
) -> Path:
    """A model.pt without the state entries ``drop``, with a zero entry ``extra``, and with the
    ``learner_args`` sections updated (or plain values set) by ``old_args``."""
    cfg = load_config(None, ["model.dim=8", "model.heads=2", "model.depth=1", "learning.queue=16"])
    args = learner_args(cfg, len(CHANNELS), CHANNELS)
    core = make_learner(**args)
    with torch.no_grad():
        core.prototypes.mul_(-1.0)  # something to find again after loading
    state = {k: v for k, v in core.state_dict().items() if k not in drop}
    if extra:
        state[extra] = torch.zeros(1)
    path = tmp_path / "run" / "model.pt"
    path.parent.mkdir(parents=True)
    for section, values in (old_args or {}).items():
        args[section] = {**args[section], **values} if isinstance(values, dict) else values
    save_model(path, core, record_of(args, core.k))
    blob = torch.load(path, weights_only=False)
    blob["state_dict"] = state
    torch.save(blob, path)
    return path


def test_a_model_written_before_the_training_only_buffers_loads(tmp_path: Path) -> None:
    path = small_model(tmp_path, drop=("class_prior",))
    core, _ = load_model(path)
    saved = torch.load(path, weights_only=False)["state_dict"]
    assert torch.equal(core.prototypes, saved["prototypes"])
    assert torch.allclose(core.class_prior, torch.full((core.k,), 1.0 / core.k))


def test_a_model_missing_its_weights_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="missing prototypes"):
        load_model(small_model(tmp_path, drop=("prototypes",)))
    with pytest.raises(InputError, match="unknown surplus"):
        load_model(small_model(tmp_path / "b", extra="surplus"))


def test_a_model_of_an_older_learner_loads_where_its_removed_options_were_off(
    tmp_path: Path,
) -> None:
    old = {
        "encoder_args": {"relative_position_bias": False, "mlp_ratio": 4.0, "cnn_width": 64},
        "token_input": {"log_scales": {}, "relative_heights": True},
        "classifier_hidden": 64,
    }
    path = small_model(tmp_path, old_args=old)
    blob = torch.load(path, weights_only=False)
    blob["state_dict"]["idle_steps"] = torch.zeros(3, dtype=torch.long)
    blob["state_dict"]["token_centres"] = torch.zeros(3, 5)
    blob["state_dict"]["token_weights"] = torch.ones(5)
    torch.save(blob, path)
    core, _ = load_model(path)
    assert torch.equal(core.prototypes, blob["state_dict"]["prototypes"])
    assert "idle_steps" not in core.state_dict()


@pytest.mark.parametrize(
    ("old", "setting"),
    [
        ({"encoder_args": {"relative_position_bias": True}}, "model.relative_position_bias"),
        ({"token_input": {"log_scales": {"var": 1e-4}}}, "model.log_scales"),
        ({"token_input": {"relative_heights": False}}, "model.relative_heights"),
    ],
)
def test_a_model_trained_with_a_removed_option_is_refused_in_one_line(
    tmp_path: Path, old: dict[str, dict[str, object]], setting: str
) -> None:
    with pytest.raises(InputError, match=setting.replace(".", r"\.")) as err:
        load_model(small_model(tmp_path, old_args=old))
    assert "model.pt" in str(err.value) and "\n" not in str(err.value)


def test_a_model_round_trips_its_record(tmp_path: Path) -> None:
    path = small_model(tmp_path)
    core, record = load_model(path)
    assert record == record_of(record.learner_args, core.k)
    assert record.version == RECORD_VERSION
    assert torch.load(path, weights_only=False)["version"] == RECORD_VERSION


def test_a_model_of_version_1_loads_into_the_record(tmp_path: Path) -> None:
    """Version 1: the record's keys beside ``format`` and ``state_dict``, no ``version``."""
    path = small_model(tmp_path)
    written = torch.load(path, weights_only=False)
    _, record = load_model(path)
    old = {
        "learner_args": record.learner_args,
        "channels": list(CHANNELS),
        "patch": 4,
        "window": 3,
        "tau": 0.07,
        "class_from": "prototypes",
        "key_frames": [0, 5, 10],
        "log": [{"epoch": 0, "loss": 1.25}],
        "levels": list(record.levels),
        "class_statistics": record.class_statistics,
        "level_policy": record.level_policy.as_dict(),
        "drive_limit": record.drive_limit.as_dict(),
    }
    torch.save({"format": MODEL_FORMAT, "state_dict": written["state_dict"], **old}, path)
    core, loaded = load_model(path)
    assert loaded.version == 1
    assert loaded == ModelRecord(**(vars(record) | {"version": 1}))
    assert torch.equal(core.prototypes, written["state_dict"]["prototypes"])
    for key in ("class_statistics", "level_policy", "drive_limit"):
        del old[key]  # a version-1 file from before the level policy
    torch.save({"format": MODEL_FORMAT, "state_dict": written["state_dict"], **old}, path)
    _, loaded = load_model(path)
    assert (loaded.class_statistics, loaded.level_policy, loaded.drive_limit) == (None,) * 3
    assert loaded.levels == record.levels


def rewritten(path: Path, **changes: object) -> Path:
    """``path`` with the top-level keys ``changes`` set (None: removed)."""
    blob = torch.load(path, weights_only=False)
    for key, value in changes.items():
        if value is None:
            del blob[key]
        else:
            blob[key] = value
    torch.save(blob, path)
    return path


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"levels": None}, "no levels"),
        ({"levels": None, "channels": None, "version": None}, "no channels, levels"),
        ({"version": RECORD_VERSION + 1}, f"version {RECORD_VERSION + 1}"),
        ({"format": "terracld-checkpoint-1"}, f"not a {MODEL_FORMAT} file"),
        ({"state_dict": None}, "no state_dict"),
    ],
)
def test_an_incomplete_newer_or_foreign_model_is_refused_in_one_line(
    tmp_path: Path, changes: dict[str, object], needle: str
) -> None:
    path = rewritten(small_model(tmp_path), **changes)
    with pytest.raises(InputError, match=needle) as err:
        load_model(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
