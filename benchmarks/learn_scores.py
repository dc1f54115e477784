"""The models and scores of ``benchmarks/learn_while_driving.py``: the offline run with a model
after each number of epochs a snapshot trained, every model scored on the route it chooses
nothing on (per-level IoU, PA, mIoU and the oracle mIoU of its classes), and the summary over
seeds."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from terracld.config import TerraConfig
    from terracld.learning.inputs import FrameInputs
    from terracld.learning.predictor import Predictor

TRAIN_SEQ, SCORED_SEQ = "00000", "00001"
LETTERS = {0: "T", 1: "R", 2: "N"}  # Level codes; any other: "?"


def spread(values: Sequence[float]) -> dict[str, float]:
    """``n``, ``mean``, ``std`` (population), ``min`` and ``max`` of the finite ``values``;
    NaN statistics when none is finite."""
    v = np.asarray([x for x in values if math.isfinite(x)], np.float64)
    if not v.size:
        return {"n": 0, "mean": math.nan, "std": math.nan, "min": math.nan, "max": math.nan}
    return {
        "n": int(v.size),
        "mean": float(v.mean()),
        "std": float(v.std()),
        "min": float(v.min()),
        "max": float(v.max()),
    }


def spread_text(s: dict[str, float]) -> str:
    """``mean [min–max] ±std (n)``; ``–`` without a value."""
    if not s["n"]:
        return "–"
    return f"{s['mean']:.3f} [{s['min']:.3f}–{s['max']:.3f}] ±{s['std']:.3f} (n={s['n']})"


def ratio(a: float, b: float) -> float:
    """``a / b``; NaN where ``b`` is 0 or either is not finite."""
    return a / b if math.isfinite(a) and math.isfinite(b) and b != 0 else math.nan


def at_mark(drive_s: Sequence[float], mark: float, seconds: float) -> int | None:
    """Index of the first snapshot taken at ``mark`` s of drive or later (one second early
    counts); for a mark at or past the drive's end (``seconds``) the last; None when none is."""
    if not drive_s:
        return None
    if mark >= seconds:
        return len(drive_s) - 1
    return next((i for i, t in enumerate(drive_s) if t >= mark - 1.0), None)


def table_letters(levels: Sequence[int]) -> str:
    """A class → level table as one letter a class: T traversable, R risky, N non-traversable."""
    return "".join(LETTERS.get(int(v), "?") for v in levels)


def offline_inputs(cfg: TerraConfig, data: Path, out: Path) -> FrameInputs:
    """F_t and G_p of ``terracld train``'s key frames of the training drive (``learning.key_frames``
    spread along it), their maps built into ``out/maps`` once."""
    from terracld.io import is_incomplete
    from terracld.learning.inputs import frame_inputs, open_sequence, spread_key_frames

    sequence = open_sequence(cfg, data, TRAIN_SEQ)
    keys = spread_key_frames(sorted(sequence.indices), cfg.learning.key_frames)
    maps = out / "maps"
    built = maps.is_dir() and not is_incomplete(maps)
    return frame_inputs(cfg, sequence, keys, maps if built else None, maps)


def train_offline(
    cfg: TerraConfig, inputs: FrameInputs, out: Path, rounds: Sequence[int]
) -> dict[int, Path]:
    """``terracld train``'s run on ``inputs`` in ``out`` (``model.pt``, no student) and, for each
    of ``rounds`` below ``learning.epochs``, the model of its learner after that many epochs of
    the same schedule (``out/epoch_NNN.pt``: the ``checkpoint.pt`` the trainer writes each epoch,
    its prototypes and level policy fitted as at the end); kept files are not trained again.
    ``{rounds: model file}``, rounds past ``learning.epochs`` counted as ``learning.epochs``."""
    import torch

    from terracld.learning.build import make_learner
    from terracld.learning.checkpoint import load_checkpoint
    from terracld.learning.model_file import load_model, save_model
    from terracld.learning.training import finish_model, run_training

    epochs = cfg.learning.epochs
    rounds = sorted({min(r, epochs) for r in rounds})
    paths = {r: out / (f"epoch_{r:03d}.pt" if r < epochs else "model.pt") for r in rounds}
    if all(p.is_file() for p in paths.values()):
        return paths
    wanted = {r for r in rounds if r < epochs}
    states: dict[int, dict[str, Any]] = {}

    def keep(epoch: int, step: int, steps: int, stats: dict[str, float]) -> None:
        if step == 1 and epoch in wanted and epoch not in states:  # checkpoint.pt: `epoch` done
            state = load_checkpoint(out / "checkpoint.pt")
            if state["epoch"] != epoch:
                raise RuntimeError(f"checkpoint.pt holds epoch {state['epoch']}, not {epoch}")
            states[epoch] = {"learner": state["learner"], "log": state["log"]}

    run_training(cfg, inputs, out, torch.device("cpu"), progress=keep)
    args = load_model(out / "model.pt")[1].learner_args
    for epoch, state in states.items():
        core = make_learner(**args)
        core.load_state_dict(state["learner"])
        record, _, _ = finish_model(core.eval(), inputs, cfg, args, list(state["log"]))
        save_model(paths[epoch], core, record, prediction_only=True)
    return paths


@dataclass(frozen=True)
class Scored:
    """A model as it is scored: its predictor, the student that classifies in its place (None:
    the predictor's tiled teacher), and which of the two in words."""

    predictor: Predictor
    student: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None
    by: str


def teacher(path: Path, cfg: TerraConfig) -> Scored:
    """The model file at ``path`` as ``terracld predict`` applies it (``patch.dense_stride``)."""
    from terracld.learning.predictor import Predictor

    p = Predictor.load(path, cfg)
    return Scored(p, None, f"teacher /{p.stride}")


def as_the_loop(entry: dict[str, Any], folder: Path, cfg: TerraConfig) -> Scored:
    """The snapshot of ``entry`` as the loop of ``stream --learn`` classifies with it: its
    student where it has one, else its teacher tiled at the loop's stride."""
    from terracld.stream.learner import loop_stride
    from terracld.stream.snapshots import load_snapshot, snapshot_student

    p = load_snapshot(folder / entry["file"], cfg, loop_stride(cfg))
    student = snapshot_student(entry, folder, p, cfg)
    return Scored(p, student, "student" if student is not None else f"teacher /{p.stride}")


def end_of_drive(folder: Path, cfg: TerraConfig) -> Scored:
    """The drive's ``model.pt`` in ``folder`` (``OUT/learn``) as ``terracld stream --model``
    classifies with it: the student beside it, else its teacher tiled at the loop's stride."""
    from terracld.learning.predictor import Predictor
    from terracld.learning.student_model import STUDENT_DTYPE
    from terracld.stream.learner import loop_stride
    from terracld.stream.predictor import checked_student

    p = Predictor.load(folder / "model.pt", cfg, loop_stride(cfg))
    path = folder / "student.pt"
    student = checked_student(path, p.record, STUDENT_DTYPE) if path.is_file() else None
    return Scored(p, student, "student" if student is not None else f"teacher /{p.stride}")


def score(
    cfg: TerraConfig, data: Path, test_step: int, rule: Any, models: dict[str, Scored]
) -> dict[str, dict[str, Any]]:
    """Scores of ``rule`` and each of ``models`` on every ``test_step``-th frame of the scored
    route: the
    metrics of ``Scores`` and, for a model, ``oracle_miou`` / ``oracle_pa`` (each class to the
    level most of its scored cells have, ``evaluation/oracle.py``), its class → level table
    ``levels`` and ``by``."""
    from terracld.data.factory import open_from_config
    from terracld.evaluation.metrics import ConfusionMatrix
    from terracld.evaluation.oracle import class_level_counts, mapped_confusion, oracle_levels
    from terracld.experiment.inputs import iter_frame_inputs
    from terracld.mapping.cost import valid_cells

    dataset = open_from_config(data, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    frames = sorted(dataset.sequence(SCORED_SEQ).indices)[::test_step]
    confusion = {name: ConfusionMatrix() for name in ["rule", *models]}
    counts = {name: np.zeros((m.predictor.k + 1, 3), np.int64) for name, m in models.items()}
    for frame in iter_frame_inputs(cfg, dataset, SCORED_SEQ, frames, with_positive=False):
        known = valid_cells(frame.features, frame.channels)
        confusion["rule"].update(frame.levels, rule.predict(frame.features, frame.channels))
        for name, m in models.items():
            cls, _ = (m.student or m.predictor.classes)(frame.features, known)
            confusion[name].update(frame.levels, m.predictor.level_map(cls, frame.features))
            counts[name] += class_level_counts(cls, frame.levels, m.predictor.k)
    out: dict[str, dict[str, Any]] = {}
    for name, matrix in confusion.items():
        out[name] = matrix.scores().as_dict() | {"frames": len(frames)}
        if name in models:
            levels = models[name].predictor.levels
            oracle = mapped_confusion(counts[name], oracle_levels(counts[name], levels)).scores()
            out[name] |= {
                "oracle_miou": oracle.miou,
                "oracle_pa": oracle.pa,
                "levels": table_letters(levels),
                "by": models[name].by,
            }
    return out
