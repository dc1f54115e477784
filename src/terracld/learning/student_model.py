"""The student's file (``student.pt``) and its per-frame prediction.

``student.pt`` holds the weights of a :class:`~terracld.model.student.CellStudent`, its
configuration, the F_t channels, the teacher's K → level table, and the distillation's record.
By default it lies beside the teacher's ``model.pt``.

Prediction runs in bfloat16 where the CPU has native bfloat16 matrix units (AVX-512 BF16 /
AMX), else in float32; ``dtype`` chooses. Class = argmax of the logits, confidence = the
softmax maximum; cells outside ``known`` are unknown (class 255, confidence 0).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from terracld.errors import InputError
from terracld.io import atomic_torch_save, read_torch_file
from terracld.learning.predict import classes_and_confidence
from terracld.model.student import CellStudent, StudentConfig

STUDENT_FORMAT = "terracld-student-1"
STUDENT_FILE = "student.pt"


def save_student(path: str | Path, student: CellStudent, meta: dict[str, Any]) -> None:
    atomic_torch_save(
        path,
        {
            "format": STUDENT_FORMAT,
            "config": student.cfg.as_dict(),
            "state_dict": student.state_dict(),
            **meta,
        },
    )


def load_student(path: str | Path) -> tuple[CellStudent, dict[str, Any]]:
    """The student of a ``student.pt`` (CPU, eval mode) and its metadata."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "student file not found (terracld distill writes one)")
    blob = read_torch_file(path, STUDENT_FORMAT, "student file")
    cfg = dict(blob.pop("config"))
    cfg["dilations"] = tuple(cfg["dilations"])
    student = CellStudent(StudentConfig(**cfg))
    student.load_state_dict(blob.pop("state_dict"))
    return student.eval(), blob


def native_bfloat16() -> bool:
    """Whether oneDNN runs bfloat16 natively on this CPU (AVX-512 BF16 or AMX)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


STUDENT_DTYPE = "auto"  # the CPU decides: bfloat16 where native (4× float32 there), else float32


def resolve_dtype(name: str) -> torch.dtype:
    """``auto`` (bfloat16 where native, else float32), ``bfloat16`` or ``float32``."""
    if name == "auto":
        return torch.bfloat16 if native_bfloat16() else torch.float32
    return {"bfloat16": torch.bfloat16, "float32": torch.float32}[name]


class StudentPredictor:
    """``(features, known) -> (class, confidence)`` of one F_t with a student, in ``dtype``."""

    def __init__(self, student: CellStudent, dtype: torch.dtype = torch.float32) -> None:
        self.dtype = dtype
        # channels-last is oneDNN's native layout: no reorder before every convolution
        self.student = student.eval().to(memory_format=torch.channels_last)

    @torch.inference_mode()
    def probabilities(self, features: np.ndarray) -> torch.Tensor:
        """``(n, n, K)`` float32 class probabilities of ``features: (C, n, n)``."""
        x = torch.from_numpy(np.ascontiguousarray(features, np.float32))[None]  # (1, C, n, n)
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.autocast("cpu", self.dtype, enabled=self.dtype != torch.float32):
            logits = self.student(x)[0]  # (K, n, n)
        return torch.softmax(logits.float(), dim=0).permute(1, 2, 0)  # (n, n, K)

    def __call__(self, features: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(n, n)`` uint8 classes (255 outside ``known``) and float32 confidence."""
        return classes_and_confidence(self.probabilities(features), torch.from_numpy(known))
