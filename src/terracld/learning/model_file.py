"""The trained model (``model.pt``): the learner's weights and the :class:`ModelRecord` that
prediction reads beside them.

A ``model.pt`` is a ``torch.save`` dict of format :data:`MODEL_FORMAT`: ``state_dict`` (the
learner's) and the record's fields as top-level keys, ``version`` among them
(:data:`RECORD_VERSION`). Version 1 is that layout without the ``version`` key; both load into
the record. Required in every version: :data:`REQUIRED_KEYS`; ``class_statistics``,
``level_policy`` and ``drive_limit`` may be absent (None). A file of another format, of a newer
version or without a required key is refused with one line naming it. ``state_dict`` may lack
the training-only state (:func:`prediction_only_omits`): a prediction-only file, as
``terracld stream --learn`` publishes its snapshots, loads with that state at its initial values.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from terracld.errors import InputError
from terracld.io import atomic_torch_save, read_torch_file, require_complete
from terracld.levels.drive import DriveLimit
from terracld.levels.fit import LevelPolicy

MODEL_FORMAT = "terracld-model-1"
RECORD_VERSION = 2

REQUIRED_KEYS = (
    "learner_args",
    "channels",
    "patch",
    "window",
    "tau",
    "class_from",
    "key_frames",
    "log",
    "levels",
)


# Training-log fields of wall-clock time: in log.csv, not in model.pt, so that one training on
# the same inputs writes the same model file byte for byte.
WALL_CLOCK = ("seconds", "windows_per_s")


@dataclass(frozen=True)
class ModelRecord:
    """What a trained learner was trained on and what prediction with it needs."""

    learner_args: dict[str, Any]  # make_learner's keyword arguments, as trained
    channels: tuple[str, ...]  # F_t's channels, in order
    patch: int  # M, cells per patch side
    window: int  # W, patches per window side
    tau: float  # the temperature of the prototype scores
    class_from: str  # "prototypes" or "classifier"
    key_frames: tuple[int, ...]  # the training frames
    log: tuple[dict[str, Any], ...]  # one row per epoch (log.csv)
    levels: tuple[int, ...]  # the level of each of the K classes
    class_statistics: dict[str, Any] | None = None  # PolicyFit.statistics()
    level_policy: LevelPolicy | None = None
    drive_limit: DriveLimit | None = None
    version: int = RECORD_VERSION  # of the file it was read from; files are written in this one

    @property
    def k(self) -> int:
        return len(self.levels)

    def as_dict(self) -> dict[str, Any]:
        """The record as ``model.pt``'s top-level keys (lists, numbers, dicts) of
        :data:`RECORD_VERSION`."""
        return {
            "version": RECORD_VERSION,
            "learner_args": self.learner_args,
            "channels": list(self.channels),
            "patch": self.patch,
            "window": self.window,
            "tau": self.tau,
            "class_from": self.class_from,
            "key_frames": list(self.key_frames),
            "log": [{k: v for k, v in row.items() if k not in WALL_CLOCK} for row in self.log],
            "levels": list(self.levels),
            "class_statistics": self.class_statistics,
            "level_policy": None if self.level_policy is None else self.level_policy.as_dict(),
            "drive_limit": None if self.drive_limit is None else self.drive_limit.as_dict(),
        }

    @classmethod
    def from_dict(cls, path: str | Path, blob: dict[str, Any]) -> ModelRecord:
        """The record of a ``model.pt`` dict (``state_dict`` and ``format`` are ignored);
        :class:`InputError` naming ``path`` for a newer version or a missing key."""
        version = blob.get("version", 1)
        if not isinstance(version, int) or not 1 <= version <= RECORD_VERSION:
            raise InputError(
                path, f"model record version {version!r}; this version reads 1 to {RECORD_VERSION}"
            )
        missing = [key for key in REQUIRED_KEYS if key not in blob]
        if missing:
            raise InputError(path, f"not a complete model file (no {', '.join(missing)})")
        policy, limit = blob.get("level_policy"), blob.get("drive_limit")
        return cls(
            learner_args=dict(blob["learner_args"]),
            channels=tuple(blob["channels"]),
            patch=blob["patch"],
            window=blob["window"],
            tau=blob["tau"],
            class_from=blob["class_from"],
            key_frames=tuple(blob["key_frames"]),
            log=tuple(blob["log"]),
            levels=tuple(int(v) for v in blob["levels"]),
            class_statistics=_statistics(blob.get("class_statistics")),
            level_policy=None if policy is None else LevelPolicy.from_dict(policy),
            drive_limit=None if limit is None else DriveLimit.from_dict(limit),
            version=version,
        )


def _statistics(stats: dict[str, Any] | None) -> dict[str, Any] | None:
    """``class_statistics`` with the per-class median δz under ``median_dz`` (files written
    before it had that name keep it under ``height``)."""
    if not stats or "height" not in stats:
        return stats
    return {("median_dz" if k == "height" else k): v for k, v in stats.items()}


def save_model(
    path: str | Path, core: torch.nn.Module, record: ModelRecord, prediction_only: bool = False
) -> None:
    """The trained model: the learner's state and its record, atomically. With
    ``prediction_only`` the state leaves out what prediction never reads, the key encoder and
    the embedding queue (:func:`prediction_only_omits`; most of the file), as a snapshot."""
    state = core.state_dict()
    if prediction_only:
        state = {k: v for k, v in state.items() if not prediction_only_omits(k)}
    blob = {"format": MODEL_FORMAT, "state_dict": state, **record.as_dict()}
    atomic_torch_save(path, blob)


def load_model(path: str | Path) -> tuple[torch.nn.Module, ModelRecord]:
    """The learner of a ``model.pt`` (on the CPU, eval mode) and its record."""
    from terracld.learning.build import make_learner

    path = Path(path)
    if not path.exists():
        raise InputError(path, "model file not found")
    if path.is_dir():
        raise InputError(path, "a folder without model.pt (a training run's folder holds one)")
    require_complete(path.parent, "training run")
    hint = " (a checkpoint.pt is not a model.pt)"
    blob = read_torch_file(path, MODEL_FORMAT, "model file", hint)
    if "state_dict" not in blob:
        raise InputError(path, "not a complete model file (no state_dict)")
    record = ModelRecord.from_dict(path, blob)
    core = make_learner(**current_learner_args(path, record.learner_args))
    missing, unexpected = core.load_state_dict(blob["state_dict"], strict=False)
    # training-only state absent from the file keeps its initial values (an empty queue); a
    # file without the key encoder gets the query encoder's weights, as a learner starts
    keys = [k for k in core.state_dict() if k.startswith(KEY_ENCODER)]
    without_key_encoder = bool(keys) and set(keys) <= set(missing)
    lost = [
        k
        for k in missing
        if k not in TRAINING_ONLY_BUFFERS and not (without_key_encoder and k in keys)
    ]
    if lost or unexpected:
        what = ", ".join([*(f"missing {k}" for k in lost), *(f"unknown {k}" for k in unexpected)])
        raise InputError(path, f"does not fit this version's learner ({what})")
    if without_key_encoder:
        core.encoder_k.load_state_dict(core.encoder_q.state_dict())
    return core.eval(), record


# Buffers of the learner that prediction never reads; a model.pt without them still loads.
TRAINING_ONLY_BUFFERS = ("class_prior", "queue", "queue_labels", "queue_ptr")
# The momentum key encoder's state: trained, never read by prediction; a model.pt without all
# of it still loads (its key encoder a copy of the query encoder).
KEY_ENCODER = "encoder_k."
# What a prediction-only file leaves out beside the key encoder: the embedding queue, most of a
# model.pt (``class_prior``, K numbers, stays: a learner started from the file keeps its shares).
QUEUE_BUFFERS = ("queue", "queue_labels", "queue_ptr")


def prediction_only_omits(name: str) -> bool:
    """Whether a prediction-only file leaves out the learner's state entry ``name``: the key
    encoder and the embedding queue, which prediction never reads."""
    return name in QUEUE_BUFFERS or name.startswith(KEY_ENCODER)


# ``make_learner`` options that older model files may name: (section, key, the one value this
# version builds, the configuration setting it came from).
REMOVED_LEARNER_OPTIONS = (
    ("encoder_args", "relative_position_bias", False, "model.relative_position_bias"),
    ("token_input", "log_scales", {}, "model.log_scales"),
    ("token_input", "relative_heights", True, "model.relative_heights"),
)


def current_learner_args(path: Path, args: dict[str, Any]) -> dict[str, Any]:
    """``learner_args`` of a model file without the options of :data:`REMOVED_LEARNER_OPTIONS`
    where they hold the value this version builds; a model trained with another is refused."""
    args = dict(args)
    for section, key, built, setting in REMOVED_LEARNER_OPTIONS:
        part = args.get(section)
        if not isinstance(part, dict) or key not in part:
            continue
        if part[key] != built:
            raise InputError(
                path, f"trained with {setting} = {part[key]!r}, which this version does not have"
            )
        args[section] = {k: v for k, v in part.items() if k != key}
    return args
