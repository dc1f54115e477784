"""What ``stream --learn``'s learner starts from and leaves behind, in ``OUT/learn/``.

It starts from a prior (``--model``: a training run's ``model.pt``, or a learn run's) at the
epoch its log ends at, so the schedule goes on from there: no fresh warm-up, no prototype
seeding, the learning rate where it was. Each snapshot's student is ``student_NNN.pt``. At the
end of the drive it leaves the folder of a training run: ``model.pt`` (the learner's whole
state, the key encoder and the queue included), ``student.pt``, ``config.yaml`` and the cells of
its level policy, which ``predict``, ``classes``, ``distill`` and ``stream --model`` read as
they read a training run's. Every file is written atomically (a temporary name, then a rename);
a ``student.pt`` of an earlier run is removed before the model is written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from terracld.config import write_resolved_config
from terracld.learning.model_file import ModelRecord, load_model, save_model
from terracld.learning.student_model import STUDENT_FILE, load_student, save_student
from terracld.levels.evidence import CellTable
from terracld.model.student import CellStudent

if TYPE_CHECKING:
    from terracld.config import TerraConfig
    from terracld.stream.snapshot_student import SnapshotStudent

MODEL_FILE = "model.pt"
CELL_FILES = ("key_cells.npz", "driven_cells.npz")  # what the level policy is fitted on


@dataclass(frozen=True)
class Prior:
    """A model to learn on from: its learner, record, the epoch its log ends at, and the
    student beside it (None without one of its channels)."""

    core: torch.nn.Module
    record: ModelRecord
    epoch: int
    student: CellStudent | None


def last_epoch(record: ModelRecord) -> int:
    """The epoch of the last row of ``record``'s log; 0 without one."""
    epochs = [int(row["epoch"]) for row in record.log if "epoch" in row]
    return epochs[-1] if epochs else 0


def load_prior(path: Path, student_path: Path) -> Prior:
    """The prior of ``model.pt`` at ``path``, with the student at ``student_path`` if there."""
    core, record = load_model(path)
    student = None
    if student_path.is_file():
        student, meta = load_student(student_path)
        if list(meta.get("channels", [])) != list(record.channels):
            student = None
    return Prior(core, record, last_epoch(record), student)


def snapshot_student_name(number: int) -> str:
    return f"student_{number:03d}.pt"


def save_snapshot_student(folder: Path, number: int, result: SnapshotStudent) -> str | None:
    """``student_NNN.pt`` of snapshot ``number`` in ``folder``; its name, None without one."""
    if result.student is None:
        return None
    name = snapshot_student_name(number)
    save_student(folder / name, result.student, result.record)
    return name


def write_model_folder(
    folder: Path,
    core: torch.nn.Module,
    record: ModelRecord,
    cells: tuple[CellTable, CellTable],  # the key frames' and the driven cells
    student: SnapshotStudent,
    cfg: TerraConfig,
) -> list[Path]:
    """The training run's files in ``folder`` (module docstring); the paths written."""
    (folder / STUDENT_FILE).unlink(missing_ok=True)
    written = [write_resolved_config(cfg, folder), folder / MODEL_FILE]
    save_model(folder / MODEL_FILE, core, record)
    for table, name in zip(cells, CELL_FILES, strict=True):
        table.save(folder / name)
        written.append(folder / name)
    if student.student is not None:
        save_student(folder / STUDENT_FILE, student.student, student.record)
        written.append(folder / STUDENT_FILE)
    return written
