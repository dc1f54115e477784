"""The student of a ``stream --learn`` snapshot: its teacher distilled into a per-cell student
(``learning/distill.py``) on the reservoir's key frames, within a time budget.

The teacher answers at full resolution (dense stride 1) on up to :data:`MAPS` key frames spread
over the reservoir, while half the budget lasts (one at least); from four maps on every
:data:`HELD_OUT_EVERY`-th chooses the epoch and is not learnt from (with fewer, all do both).
The student starts from the previous snapshot's when their shapes agree and trains up to
:data:`EPOCHS` epochs, as many as the budget holds (one at least). The drive's last snapshot,
the model the drive leaves, is distilled as ``terracld train`` distils its student
(:data:`FINAL`: its key frames and epochs), in the time the final round leaves. A student is
kept when its levels agree with the full-resolution teacher's on the validation maps at least
as well as the loop's tiled teacher's do; else the snapshot has none and the loop tiles.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from terracld.experiment.distill import STUDENT_EPOCHS, STUDENT_KEY_FRAMES, teacher_set
from terracld.learning.distill import (
    DistillSet,
    DistillSettings,
    agreement,
    channel_scale,
    train_student,
)
from terracld.learning.inputs import spread_key_frames
from terracld.learning.model_file import ModelRecord
from terracld.learning.predictor import frame_probabilities, levels_of
from terracld.learning.student_model import STUDENT_DTYPE, resolve_dtype
from terracld.model.student import CellStudent, StudentConfig

if TYPE_CHECKING:
    from terracld.config import TerraConfig

MAPS = 12  # key frames the teacher answers on, at most
HELD_OUT_EVERY = 4  # from four maps on, every 4th validates
EPOCHS = 8  # at most; a warm start needs few
BATCH = 2  # maps a step
SHARE = 0.3  # of learn.snapshot_every_s: each snapshot's student's time


@dataclass(frozen=True)
class StudentBudget:
    """How much a snapshot's student learns from: key frames answered, epochs, at most."""

    maps: int = MAPS
    epochs: int = EPOCHS


FINAL = StudentBudget(STUDENT_KEY_FRAMES, STUDENT_EPOCHS)  # the drive's last: as a trained run's


@dataclass(frozen=True)
class SnapshotStudent:
    """A snapshot's student, or None, and its record (``student.pt``'s metadata, or why none)."""

    student: CellStudent | None
    record: dict[str, Any]


def answered_maps(
    maps: Sequence[np.ndarray],
    channels: tuple[str, ...],
    until: float,
    clock: Callable[[], float],
    most: int = MAPS,
) -> Iterator[tuple[np.ndarray, tuple[str, ...]]]:
    """Up to ``most`` of ``maps`` spread, while ``clock() < until`` (one at least)."""
    for n, i in enumerate(spread_key_frames(range(len(maps)), most)):
        if n and clock() >= until:
            return
        yield maps[i], channels


def tiled_agreement(
    core: torch.nn.Module, model: ModelRecord, val: DistillSet, cfg: TerraConfig, stride: int
) -> float:
    """Share of ``val``'s known cells whose level the teacher tiled at ``stride`` gives as at
    full resolution."""
    tiled = torch.stack(
        [frame_probabilities(core, model, x, cfg, stride).argmax(-1) for x in val.features]
    )  # (N, n, n)
    levels = levels_of(model, cfg)
    return agreement(tiled, val.teacher_classes(), val.known, levels)[1]


def distil_snapshot(
    core: torch.nn.Module,
    model: ModelRecord,
    maps: Sequence[np.ndarray],  # (C, n, n) float32 F_t of the reservoir's key frames
    channels: tuple[str, ...],
    cfg: TerraConfig,
    budget_s: float,
    tiled_stride: int,  # the loop's tiling without a student
    previous: CellStudent | None = None,
    clock: Callable[[], float] = time.perf_counter,
    most: StudentBudget = StudentBudget(),
) -> SnapshotStudent:
    """The student of the teacher ``core`` (module docstring)."""
    start = clock()
    deadline = start + budget_s
    core.eval()
    answered = answered_maps(maps, channels, start + budget_s / 2, clock, most.maps)
    data = teacher_set(cfg, answered, most.maps, core, model)  # the clock read between two maps
    few = len(data) < HELD_OUT_EVERY  # every map learns and validates
    held = np.arange(len(data)) % HELD_OUT_EVERY == HELD_OUT_EVERY - 1
    held, fit = (held | few, ~held | few)
    train, val = (DistillSet(data.features[m], data.target[m], data.known[m]) for m in (fit, held))
    teacher_s = clock() - start
    scfg = StudentConfig(in_channels=len(channels), classes=model.k)
    student = CellStudent(scfg)
    warm = previous is not None and previous.cfg == scfg
    if warm:
        student.load_state_dict(previous.state_dict())
    else:
        scale = channel_scale(list(train.features.numpy()), list(train.known.numpy()))
        student.scale.copy_(torch.as_tensor(scale, dtype=torch.float32))
    settings = DistillSettings(
        epochs=most.epochs,
        batch=BATCH,
        seed=cfg.learning.seed,
        dtype=resolve_dtype(STUDENT_DTYPE),
    )
    levels = levels_of(model, cfg)
    state, rows = train_student(student, train, val, settings, levels, deadline=deadline)
    student.load_state_dict(state)
    student.eval()
    best = max(rows, key=lambda r: (r["val_level_agreement"], r["val_class_agreement"]))
    tiled = tiled_agreement(core, model, val, cfg, tiled_stride)
    record = {
        "channels": list(channels),
        "levels": [int(v) for v in levels],
        "settings": asdict(settings) | {"dtype": str(settings.dtype).removeprefix("torch.")},
        "train_frames": len(train),
        "val_frames": len(val),
        "warm_start": warm,
        "epochs": len(rows),
        "best_epoch": best["epoch"],
        "val_class_agreement": best["val_class_agreement"],
        "val_level_agreement": best["val_level_agreement"],
        "tiled_level_agreement": tiled,
        "tiled_stride": tiled_stride,
        "teacher_s": teacher_s,
        "fit_s": clock() - start - teacher_s,
        "log": rows,
    }
    if best["val_level_agreement"] < tiled:
        reason = (
            f"agrees with the teacher on {best['val_level_agreement']:.3f} of the levels, the "
            f"teacher tiled at stride {tiled_stride} on {tiled:.3f}"
        )
        return SnapshotStudent(None, record | {"reason": reason})
    return SnapshotStudent(student, record)
