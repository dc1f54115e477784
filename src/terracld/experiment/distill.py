"""``terracld distill``: a per-cell student of a trained LW-Transformer, chosen and scored.

1. F_t of frames of the **training** drive (``--frames``) and of a **validation** drive
   (``--val-frames``), from fresh terrain models as the vehicle saw them; the teacher's class
   probabilities of every cell at dense stride 1 (full resolution) on each.
2. The student (:class:`~terracld.model.student.CellStudent`) is fitted to the teacher's
   answers on the training frames (``learning/distill.py``); the epoch whose levels agree best
   with the teacher's on the validation frames is kept. No label is read in 1–2.
3. With a **test** drive: the teacher at the given dense strides and the student (in the
   stream's dtype) are scored on the test frames as ``terracld experiment`` scores ``cld``.
   The test drive chooses nothing.

Writes ``OUT/student.pt``, ``OUT/distill_log.csv`` (one row an epoch) and ``OUT/distill.json``
(settings, frames, validation agreement, the test table).
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from terracld.config import TerraConfig
from terracld.data.ontology import NO_CLASS
from terracld.errors import TerraError
from terracld.evaluation.metrics import ConfusionMatrix
from terracld.experiment.inputs import iter_feature_maps, iter_frame_inputs
from terracld.experiment.progress import Progress, no_progress
from terracld.io import atomic_write_text
from terracld.learning.distill import (
    DistillSet,
    DistillSettings,
    channel_scale,
    majority_share,
    train_student,
)
from terracld.learning.model_file import ModelRecord
from terracld.learning.student_model import (
    STUDENT_FILE,
    StudentPredictor,
    resolve_dtype,
    save_student,
)
from terracld.mapping.cost import valid_cells
from terracld.model.student import CellStudent, StudentConfig


def teacher_probabilities(
    core: torch.nn.Module,
    model: ModelRecord,
    features: np.ndarray,
    cfg: TerraConfig,
    stride: int,
) -> torch.Tensor:
    """``(n, n, K)`` the teacher's class probabilities of ``features: (C, n, n)``."""
    from terracld.learning.predictor import frame_probabilities

    x = torch.from_numpy(np.ascontiguousarray(features))
    return frame_probabilities(core, model, x, cfg, stride)


def teacher_set(
    cfg: TerraConfig,
    maps: Iterable[tuple[np.ndarray, tuple[str, ...]]],
    count: int,
    core: torch.nn.Module,
    model: ModelRecord,
    progress: Progress = no_progress,
    description: str = "",
) -> DistillSet:
    """The ``count`` maps ``(F_t (C, n, n), channels)`` of ``maps`` and the teacher's
    full-resolution answers on them."""
    feats, targets, known = [], [], []
    for features, channels in progress(maps, count, description):
        x = features.astype(np.float32)  # (C, n, n)
        probs = teacher_probabilities(core, model, x, cfg, stride=1)  # (n, n, K)
        feats.append(torch.from_numpy(x))
        targets.append(probs.permute(2, 0, 1).to(torch.float16))  # (K, n, n)
        known.append(torch.from_numpy(valid_cells(x, tuple(channels))))
    return DistillSet(torch.stack(feats), torch.stack(targets), torch.stack(known))


def drive_maps(
    cfg: TerraConfig, sequence: Any, frames: list[int]
) -> Iterator[tuple[np.ndarray, tuple[str, ...]]]:
    """F_t of ``frames`` of ``sequence``, from a fresh terrain model as the vehicle saw them."""
    for _, fmap in iter_feature_maps(cfg, sequence, frames):
        yield fmap.features, tuple(fmap.channels)


class Route(NamedTuple):
    """One sequence and the frames of it that a step reads."""

    seq: str
    frames: list[int]


@dataclass(frozen=True)
class DistillRun:
    """What ``terracld distill`` distils: the teacher, the drives and where it writes."""

    teacher: Path  # model.pt
    train: Route  # the teacher's answers the student learns
    val: Route  # those that choose its epoch
    out_dir: Path
    settings: DistillSettings


@dataclass(frozen=True)
class StudentData:
    """The teacher's answers a student learns from and is chosen on, and where they came from
    (``sources``, kept in the student's record)."""

    train: DistillSet
    val: DistillSet
    sources: dict[str, Any]


def run_distill(
    cfg: TerraConfig,
    dataset: Any,  # a terracld.data DatasetReader
    run: DistillRun,
    progress: Progress = no_progress,
    on_epoch: Any = None,
) -> tuple[CellStudent, dict[str, Any]]:
    """Distil the teacher of ``run``; writes ``OUT/student.pt`` and the epoch log."""
    from terracld.learning.model_file import load_model

    torch.manual_seed(run.settings.seed)
    core, model = load_model(run.teacher)
    tic = time.perf_counter()
    sets = []
    for route in (run.train, run.val):
        maps = drive_maps(cfg, dataset.sequence(route.seq), route.frames)
        label = f"teacher on {route.seq}"
        sets.append(teacher_set(cfg, maps, len(route.frames), core, model, progress, label))
    sources = {
        "teacher": str(run.teacher),
        "train_seq": run.train.seq,
        "val_seq": run.val.seq,
        "train_frames": run.train.frames,
        "val_frames": run.val.frames,
        "teacher_s": time.perf_counter() - tic,
    }
    data = StudentData(sets[0], sets[1], sources)
    return fit_student(cfg, model, data, run.out_dir, run.settings, on_epoch)


def fit_student(
    cfg: TerraConfig,
    model: ModelRecord,
    data: StudentData,
    out_dir: Path,
    settings: DistillSettings,
    on_epoch: Any = None,
    remedy: str = "",
) -> tuple[CellStudent, dict[str, Any]]:
    """Fit a student to the teacher's answers on ``data.train``, keep the epoch that agrees
    best on ``data.val`` and write ``OUT/student.pt`` and ``distill_log.csv``; ``data.sources``
    (where the maps came from) goes into the record.

    Raises :class:`TerraError`, writing nothing, when the kept student agrees with the teacher
    on no more of ``val``'s classes than answering its most common class everywhere."""
    from terracld.learning.predictor import levels_of

    train, val, sources = data.train, data.val, data.sources
    torch.manual_seed(settings.seed)
    levels = levels_of(model, cfg)
    scfg = StudentConfig(in_channels=train.features.shape[1], classes=model.k)
    student = CellStudent(scfg)
    scale = channel_scale(list(train.features.numpy()), list(train.known.numpy()))
    student.scale.copy_(torch.as_tensor(scale, dtype=torch.float32))
    tic = time.perf_counter()
    state, rows = train_student(student, train, val, settings, levels, on_epoch)
    student.load_state_dict(state)
    student.eval()
    best = max(rows, key=lambda r: (r["val_level_agreement"], r["val_class_agreement"]))
    floor = majority_share(val.target, val.known)
    val_seq = sources.get("val_seq", "the validation maps")
    if best["val_class_agreement"] <= floor:
        raise TerraError(
            f"{out_dir / STUDENT_FILE}: not written: the student agrees with the teacher on "
            f"{best['val_class_agreement']:.3f} of the classes of {val_seq}, no more than "
            f"answering its most common class everywhere ({floor:.3f}); "
            + (remedy or f"distill longer (--epochs, now {settings.epochs}) or on more frames")
        )
    record = {
        **sources,
        "channels": list(model.channels),
        "levels": [int(v) for v in levels],
        "settings": asdict(settings) | {"dtype": str(settings.dtype).removeprefix("torch.")},
        "best_epoch": best["epoch"],
        "val_class_agreement": best["val_class_agreement"],
        "val_level_agreement": best["val_level_agreement"],
        "val_majority_share": floor,
        "fit_s": time.perf_counter() - tic,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    save_student(out_dir / STUDENT_FILE, student, record | {"log": rows})
    atomic_write_text(out_dir / "distill_log.csv", _csv(rows))
    return student, record


def score_on_test(
    cfg: TerraConfig,
    dataset: Any,
    test: Route,
    model_path: Path,
    student: CellStudent,
    strides: list[int],
    dtype: str = "auto",
    progress: Progress = no_progress,
) -> dict[str, dict[str, Any]]:
    """PA / mIoU of the teacher at each dense stride of ``strides`` and of the student."""
    from terracld.learning.predictor import Predictor

    predictor = Predictor.load(model_path, cfg)
    core, model = predictor.core, predictor.record
    fast = StudentPredictor(student, resolve_dtype(dtype))
    strides = sorted(set(strides))
    student_name = "student_" + str(fast.dtype).removeprefix("torch.")
    names = [f"teacher_stride{s}" for s in strides] + [student_name]
    confusion = {name: ConfusionMatrix() for name in names}
    ms: dict[str, list[float]] = {name: [] for name in names}
    frames = iter_frame_inputs(cfg, dataset, test.seq, test.frames, with_positive=False)
    for frame in progress(frames, len(test.frames), f"scoring on {test.seq}"):
        known = valid_cells(frame.features, frame.channels)
        for name in names:
            tic = time.perf_counter()
            if name.startswith("teacher"):
                stride = int(name.removeprefix("teacher_stride"))
                probs = teacher_probabilities(core, model, frame.features, cfg, stride)
                cls = np.where(known, probs.argmax(-1).numpy(), NO_CLASS).astype(np.uint8)
            else:
                cls, _ = fast(frame.features, known)
            ms[name].append((time.perf_counter() - tic) * 1e3)
            level = predictor.level_map(cls, frame.features)
            confusion[name].update(frame.levels, level)
    return {
        name: confusion[name].scores().as_dict()
        | {"frames": len(test.frames), "predict_ms_median": float(np.median(ms[name]))}
        for name in names
    }


def write_record(out_dir: Path, record: dict[str, Any]) -> None:
    atomic_write_text(out_dir / "distill.json", json.dumps(record, indent=2))


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["epoch"])
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


STUDENT_KEY_FRAMES = 24  # key frames the student learns from at the end of training
STUDENT_EPOCHS = 12  # of that student: with the teacher's answers, about 1.5 min on 2 cores
STUDENT_BATCH = 2  # maps a step: twice the steps of distill's 4 in the same time
STUDENT_VAL_MAPS = 10  # validation maps that choose its epoch and give its agreement
HELD_OUT_EVERY = 4  # without a validation drive, every 4th key frame validates


def student_with_training(
    cfg: TerraConfig,
    core: torch.nn.Module,
    model: ModelRecord,
    key_maps: list[tuple[np.ndarray, tuple[str, ...]]],
    val_maps: list[tuple[np.ndarray, tuple[str, ...]]],
    val_name: str,
    out_dir: Path,
    progress: Progress = no_progress,
) -> dict[str, Any]:
    """Distil the freshly trained teacher into ``OUT/student.pt`` beside its ``model.pt``.

    The student learns from :data:`STUDENT_KEY_FRAMES` of the key frames' maps; its epoch is
    chosen on :data:`STUDENT_VAL_MAPS` of ``val_maps`` (the validation drive), or, when there
    are none, on every :data:`HELD_OUT_EVERY`-th key frame, which it then does not learn from.
    Returns the record with ``written``; a student no better than the teacher's most common
    class is not written (``written: False`` and the ``reason``), the model stays usable."""
    from terracld.learning.inputs import spread_key_frames
    from terracld.learning.student_model import STUDENT_DTYPE, resolve_dtype

    if not val_maps:
        val_name = "held-out key frames of the training drive"
        val_maps = key_maps[HELD_OUT_EVERY - 1 :: HELD_OUT_EVERY]
        key_maps = [m for i, m in enumerate(key_maps) if i % HELD_OUT_EVERY != HELD_OUT_EVERY - 1]
    if not key_maps or not val_maps:
        return {"written": False, "reason": "too few key frames to distil a student"}
    train_maps = [key_maps[i] for i in spread_key_frames(range(len(key_maps)), STUDENT_KEY_FRAMES)]
    val_maps = [val_maps[i] for i in spread_key_frames(range(len(val_maps)), STUDENT_VAL_MAPS)]
    tic = time.perf_counter()
    train = teacher_set(cfg, train_maps, len(train_maps), core, model, progress, "student: teacher")
    val = teacher_set(cfg, val_maps, len(val_maps), core, model, progress, "student: validation")
    sources = {
        "teacher": str(out_dir / "model.pt"),
        "train_seq": "key frames of the training drive",
        "val_seq": val_name,
        "train_frames": len(train_maps),
        "val_frames": len(val_maps),
        "teacher_s": time.perf_counter() - tic,
    }
    settings = DistillSettings(
        epochs=STUDENT_EPOCHS,
        batch=STUDENT_BATCH,
        seed=cfg.learning.seed,
        dtype=resolve_dtype(STUDENT_DTYPE),
    )
    core.eval()
    try:
        remedy = f"terracld distill DATA --model {out_dir / 'model.pt'} --seq S --val-seq V"
        data = StudentData(train, val, sources)
        _, record = fit_student(
            cfg, model, data, out_dir, settings, remedy=remedy + " distils longer"
        )
    except TerraError as exc:
        return {"written": False, "reason": str(exc)}
    write_record(out_dir, record | {"config": cfg.model_dump(mode="json")})
    return record | {"written": True}


def student_line(record: dict[str, Any]) -> str:
    """One console line on the student written (or not) after training."""
    if not record.get("written"):
        return f"no student written: {record.get('reason', 'distillation turned off')}"
    return (
        f"student {record.get('path', 'student.pt')}: agrees with the teacher on "
        f"{record['val_class_agreement']:.4f} of the classes and "
        f"{record['val_level_agreement']:.4f} of the levels of the {record['val_seq']} "
        f"(most common class everywhere: {record['val_majority_share']:.4f}); "
        "terracld stream uses it"
    )
