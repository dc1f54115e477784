"""The learner's snapshots, loaded for the loop of ``terracld stream --learn``: read and built
on a worker thread of its own at a lower priority, so the loop's frames never wait on a load; a
snapshot that cannot be read is reported, not fatal."""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from terracld.errors import InputError
from terracld.learning.predictor import Predictor
from terracld.learning.student_model import STUDENT_DTYPE
from terracld.stream.predictor import Classifier, checked_student
from terracld.threads import lower_priority

if TYPE_CHECKING:
    from terracld.config import TerraConfig

# What loading a snapshot that cannot be used raises: a torn, foreign or vanished file
# (InputError, OSError), tensors that do not fit the learner (RuntimeError), a record that
# does not parse (ValueError, KeyError, TypeError)
UNREADABLE_SNAPSHOT = (InputError, OSError, RuntimeError, ValueError, KeyError, TypeError)


def load_snapshot(path: Path, cfg: TerraConfig, stride: int) -> Predictor:
    """The predictor of the snapshot at ``path``, tiling at ``stride``."""
    from terracld.learning.model_file import load_model

    core, record = load_model(path)
    return Predictor(core, record, cfg, stride)


def snapshot_student(
    entry: dict[str, Any], folder: Path, predictor: Predictor, cfg: TerraConfig
) -> Classifier | None:
    """The student listed in ``entry``, None without one or with ``stream.predictor: teacher``."""
    name = entry.get("student")
    if name is None or cfg.stream.predictor == "teacher":
        return None
    return checked_student(folder / str(name), predictor.record, STUDENT_DTYPE)


@dataclass(frozen=True)
class LoadedSnapshot:
    """A snapshot's load, finished: its listing entry, and its predictor (and student) or why
    there is none."""

    entry: dict[str, Any]  # its entry in snapshots.json
    path: Path
    predictor: Predictor | None
    error: str | None  # one line: why it cannot be read
    load_ms: float  # the load's wall time, beside the loop
    student: Classifier | None = None  # classifies every cell in the teacher's place


class SnapshotLoader:
    """Loads one snapshot at a time (``load_model`` and the :class:`Predictor`) on a worker
    thread of its own, at a lower priority (:func:`~terracld.threads.lower_priority`), so the
    loop's frames never wait on a load."""

    def __init__(self, cfg: TerraConfig, stride: int) -> None:
        self.cfg, self.stride = cfg, stride
        self.pool = ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="terracld-snapshot", initializer=lower_priority
        )
        self.pending: Future[LoadedSnapshot] | None = None

    @property
    def busy(self) -> bool:
        """Whether a load is in flight or finished and not yet taken."""
        return self.pending is not None

    def submit(self, entry: dict[str, Any], path: Path) -> None:
        """Start loading the snapshot of ``entry`` at ``path``; one at a time."""
        if self.pending is not None:
            raise RuntimeError("a snapshot is loading already")
        self.pending = self.pool.submit(self._load, entry, path)

    def _load(self, entry: dict[str, Any], path: Path) -> LoadedSnapshot:
        tic = time.perf_counter()
        student = None
        try:
            predictor, error = load_snapshot(path, self.cfg, self.stride), None
            student = snapshot_student(entry, path.parent, predictor, self.cfg)
        except UNREADABLE_SNAPSHOT as exc:
            reason = exc.problem if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
            predictor, error = None, " ".join(str(reason).split())
        ms = (time.perf_counter() - tic) * 1e3
        return LoadedSnapshot(entry, path, predictor, error, ms, student)

    def take(self) -> LoadedSnapshot | None:
        """The finished load, once; None while it runs or when none was started."""
        if self.pending is None or not self.pending.done():
            return None
        done, self.pending = self.pending, None
        return done.result()

    def wait(self, timeout: float | None = None) -> None:
        """Block until the load in flight has finished (at most ``timeout`` s)."""
        if self.pending is not None:
            try:
                self.pending.exception(timeout)
            except FutureTimeout:  # still loading: swapped in at a later frame
                pass

    def close(self) -> None:
        """Let the load in flight finish; no more loads."""
        self.pool.shutdown(wait=True, cancel_futures=True)
