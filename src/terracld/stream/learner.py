"""The learner of ``terracld stream --learn``: the model learns the terrain while the vehicle
drives, in a process of its own beside the stream's loop.

The loop sends, in drive order, every fused frame's pose and stamp and every key frame's F_t
(one each ``live.KEY_EVERY_S`` s of drive; the poses travel with the next key frame). The
learner

1. labels a key frame at drive position i (G_p: the footprints of the poses i − past … i +
   future, ``labels.*``) from the poses reached: at once (the track behind the vehicle), and
   again once the pose of i + future has arrived or the vehicle has left the key frame's map;
   no label holds a pose the vehicle has not reached (:class:`Labeller`);
2. keeps at most ``learn.reservoir`` labelled key frames, a uniform sample of all so far
   (:class:`Reservoir`, Vitter's algorithm R; a relabelled one takes its own place;
   ``stream/reservoir.py`` with the labeller);
3. trains the LW-Transformer and the prototypes on them without end, one pass over the
   reservoir a round, at the epoch of the schedule that the drive's time has reached
   (``learning.epochs`` spread over ``learn.horizon_s`` s of drive, then the last epoch's);
4. publishes, each ``learn.snapshot_every_s`` s of drive: ``OUT/learn/snapshot_NNN.pt`` (the
   model, its prototypes refitted and its level policy fitted on the reservoir, as
   ``terracld train`` writes ``model.pt`` less the state prediction never reads: the key
   encoder and the embedding queue; the newest ``SNAPSHOTS_KEPT`` stay on disk) and
   ``OUT/learn/snapshots.json`` (every snapshot's drive time, frames seen, key frames, class
   table, the learner's memory); before its first, ``OUT/learn/rule.json``:
   the rule-based baseline fitted on the first labelled key frames. Every file is written
   atomically, so a killed learner leaves whole files;
5. distils each snapshot's student (``stream/snapshot_student.py``) and, when the drive ends,
   trains a final round in ``learn.final_round_s`` and leaves a training run's folder
   (:meth:`OnlineLearner.finish`, ``stream/learned_model.py``).

The learner runs at a lower priority on one thread, and dies with the loop.
"""

from __future__ import annotations

import copy
import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from terracld.io import atomic_write_text
from terracld.stream.messages import LoopMessage
from terracld.stream.reservoir import Labeller, Reservoir

if TYPE_CHECKING:
    from terracld.config import TerraConfig

log = logging.getLogger("terracld.learn")

LEARN_DIR = "learn"
SNAPSHOTS_FILE = "snapshots.json"
RULE_FILE = "rule.json"
ERROR_FILE = "error.txt"  # why the learner stopped, when it failed
SNAPSHOTS_KEPT = 20  # files on disk, the newest (12 MB); snapshots.json lists every one


def rss_mb() -> float:
    """This process's resident memory (MB); NaN where /proc is absent."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except OSError:
        return float("nan")
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def loop_stride(cfg: TerraConfig) -> int:
    """The tiling stride of the loop's teacher without a student: ``learn.dense_stride``, else
    ``patch.m`` (one tiling a map: the loop's deadline leaves no room for more)."""
    return cfg.learn.dense_stride or cfg.patch.m


class RoundCut(Exception):
    """Raised between two steps of a round that stops early."""


class OnlineLearner:
    """Labelling, reservoir, training rounds and snapshots, driven by :meth:`handle` and
    :meth:`work`; the process of :func:`learner_main` runs one."""

    def __init__(
        self,
        cfg: TerraConfig,
        out_dir: Path,
        prior: Path | None = None,
        stopping: Callable[[], bool] = lambda: False,  # the drive has ended: a round stops
    ) -> None:
        self.run_cfg = cfg
        self.cfg = cfg.model_copy(deep=True)
        self.cfg.learning.workers = 0  # one thread: no loader processes
        self.dir = out_dir / LEARN_DIR
        self.dir.mkdir(parents=True, exist_ok=True)
        self.labeller = Labeller(cfg)
        self.reservoir = Reservoir(cfg.learn.reservoir, cfg.learning.seed)
        self.prior = prior
        self.first_stamp: float | None = None
        self.drive_s = 0.0
        self.frames_seen = 0
        self.channels: tuple[str, ...] = ()
        self.core: torch.nn.Module | None = None
        self.args: dict[str, Any] = {}
        self.trainer: Any = None
        self.slots: list[int] = []  # uid of the key frame each store row was made for
        self.changed = False
        self.rounds = 0
        self.log_rows: list[dict[str, float]] = []
        self.snapshots: list[dict[str, Any]] = []
        self.rule_written = False
        self.stopped = False
        self.stopping = stopping
        self.start = time.perf_counter()
        self.start_epoch = 0  # the prior's
        self.prior_log: tuple[dict[str, Any], ...] = ()
        self.student: Any = None  # the last snapshot's student, the next one's start
        self.publish_s: float | None = None  # the last snapshot's publication took
        self.cut: Callable[[], bool] = stopping
        self.steps = (0, 0)  # of the last round: done, in all

    # -- what the loop sends ---------------------------------------------------------------------

    def handle(self, message: LoopMessage) -> None:
        """Take the poses, then the key frame, of one message from the loop."""
        for driven in message.poses:
            self.labeller.add_pose(driven.position, driven.pose)
            self.first_stamp = driven.stamp if self.first_stamp is None else self.first_stamp
            self.drive_s = driven.stamp - self.first_stamp
            self.frames_seen = driven.position + 1
        key = message.key
        if key is not None:
            self.channels = tuple(key.channels)
            features = key.features.astype(np.float32)
            item = self.labeller.add_key(key.position, key.frame, features, key.grid)
            if self.reservoir.offer(item) is not None:
                self.changed = True
        if message.stop:
            self.stopped = True
        for item in self.labeller.ready(final=self.stopped):
            if self.reservoir.relabel(item) is not None:
                self.changed = True

    # -- training --------------------------------------------------------------------------------

    @property
    def epoch(self) -> int:
        """The schedule's epoch at the drive's time, counted on from the prior's."""
        epochs = self.cfg.learning.epochs
        reached = self.start_epoch + int(epochs * self.drive_s / self.cfg.learn.horizon_s)
        return min(reached, max(epochs - 1, self.start_epoch))

    def inputs(self) -> Any:
        from terracld.learning.inputs import FrameInputs

        items = self.reservoir.items
        return FrameInputs(
            frames=[k.frame for k in items],
            features=[k.features for k in items],
            positives=[k.positive for k in items],
            channels=self.channels,
            grids=[k.grid for k in items],
        )

    def _build(self) -> None:
        """The learner (from the prior's weights when given) and its trainer."""
        from terracld.learning.build import learner_args, make_learner, make_store
        from terracld.learning.trainer import Trainer, TrainingHooks
        from terracld.learning.training import fit_token_scale

        inputs = self.inputs()
        torch.manual_seed(self.cfg.learning.seed)
        if self.prior is not None:
            from terracld.stream.learned_model import load_prior
            from terracld.stream.predictor import student_path

            prior = load_prior(self.prior, student_path(self.cfg, self.prior))
            self.core, self.args = prior.core, dict(prior.record.learner_args)
            self.start_epoch, self.prior_log = prior.epoch, prior.record.log
            self.student = prior.student
        else:
            self.args = learner_args(self.cfg, inputs.features[0].shape[0], inputs.channels)
            self.core = make_learner(**self.args)
            fit_token_scale(self.core, inputs.features, self.cfg.patch.m)
        store = make_store(np.stack(inputs.positives), self.cfg.learning.k)
        self.trainer = Trainer(
            self.core, store, [], self.cfg.learning, self.cfg.patch.m, torch.device("cpu"),
            hooks=TrainingHooks(progress=self._after_step),
        )  # fmt: skip

    def _after_step(self, epoch: int, step: int, steps: int, stats: dict[str, float]) -> None:
        self.steps = (step, steps)
        if self.cut():
            raise RoundCut

    def _refresh(self) -> None:
        """The trainer's windows and pseudo-label rows for the reservoir as it is; the rows of
        key frames still held keep their labels."""
        from terracld.labels.dataset import make_window_dataset
        from terracld.learning.build import make_store

        inputs = self.inputs()
        store = make_store(np.stack(inputs.positives), self.cfg.learning.k)
        old = self.trainer.store
        for row, item in enumerate(self.reservoir.items):
            if row < len(self.slots) and self.slots[row] == item.uid:
                store.labels[row] = old.labels[row]
                store.started[row] = old.started[row]
        self.trainer.store = store
        self.trainer.dataset = make_window_dataset(
            inputs.features, inputs.positives, inputs.channels, self.cfg
        )
        self.slots = [item.uid for item in self.reservoir.items]
        self.changed = False

    def train_round(self, until: float | None = None) -> bool:
        """One pass over the reservoir at the schedule's epoch; False when cut between two
        steps: at ``until`` (``time.perf_counter()`` s), else once the drive has ended."""
        if self.core is None:
            self._build()
        if self.changed:
            self._refresh()
        self.steps = (0, self.trainer.steps_per_epoch)
        if until is not None and time.perf_counter() >= until:
            return False
        self.cut = self.stopping if until is None else lambda: time.perf_counter() >= until
        try:
            row = self.trainer.run_epoch(self.epoch)
        except RoundCut:
            return False
        self.rounds += 1
        self.log_rows.append(row | {"drive_s": self.drive_s, "round": self.rounds})
        return True

    # -- publication -----------------------------------------------------------------------------

    def publish_rule(self) -> None:
        from terracld.baselines.rule import fit_rule

        inputs = self.inputs()
        b = self.cfg.baselines
        try:
            rule = fit_rule(
                inputs.features, inputs.positives, inputs.channels,
                risky_factor=b.rule_risky_factor,
            )  # fmt: skip
        except ValueError:  # no driven cell with an elevation yet: tried again next round
            return
        body = {
            "scales": list(rule.scales),
            "t_traversable": rule.t_traversable,
            "t_risky": rule.t_risky,
            "key_frames": len(inputs.frames),
            "drive_s": self.drive_s,
        }
        atomic_write_text(self.dir / RULE_FILE, json.dumps(body, indent=2))
        self.rule_written = True

    def publish_snapshot(
        self, deadline: float | None = None, final: dict[str, Any] | None = None
    ) -> dict[str, Any]:
        """``snapshot_NNN.pt`` of the learner as it is and its student, listed in
        ``snapshots.json``: a model file of what prediction reads
        (``save_model(prediction_only=True)``: no key encoder, no embedding queue). The student
        has until ``deadline`` (``time.perf_counter()`` s), else ``SHARE`` of a snapshot period.
        With ``final`` (the last round's record, listed with it) the model folder follows."""
        from terracld.learning.model_file import save_model
        from terracld.learning.training import finish_model
        from terracld.stream import learned_model
        from terracld.stream.snapshot_student import SHARE

        tic = time.perf_counter()
        core = copy.deepcopy(self.core)
        core.eval()
        inputs = self.inputs()
        log_rows = [*self.prior_log, *self.log_rows] if final else self.log_rows[-50:]
        record, key, driven = finish_model(core, inputs, self.cfg, self.args, log_rows)
        number = len(self.snapshots)
        path = self.dir / f"snapshot_{number:03d}.pt"
        save_model(path, core, record, prediction_only=True)  # no key encoder, no queue
        now = time.perf_counter()
        budget = SHARE * self.cfg.learn.snapshot_every_s if deadline is None else deadline - now
        student = self.distil(core, record, max(budget, 0.0), final is not None)
        entry = {
            "snapshot": number,
            "file": path.name,
            "student": learned_model.save_snapshot_student(self.dir, number, student),
            "drive_s": round(self.drive_s, 3),
            "wall_s": round(time.perf_counter() - self.start, 3),
            "frames_seen": self.frames_seen,
            "key_frames_offered": self.reservoir.offered,
            "key_frames_held": len(self.reservoir.items),
            "rounds": self.rounds,
            "epoch": self.epoch,
            "levels": [int(v) for v in record.levels],
            "rss_mb": round(rss_mb(), 1),
            "student_record": {k: v for k, v in student.record.items() if k != "log"},
        }
        if final is not None:
            folder = learned_model.write_model_folder(
                self.dir, core, record, (key, driven), student, self.run_cfg
            )
            entry["final_round"] = final | {"files": [p.name for p in folder]}
        self.snapshots.append(entry)
        atomic_write_text(self.dir / SNAPSHOTS_FILE, json.dumps(self.snapshots, indent=2))
        for old in self.snapshots[:-SNAPSHOTS_KEPT]:  # listed, its files removed
            for name in ("file", "student"):
                if old.get(name) is not None:
                    (self.dir / old[name]).unlink(missing_ok=True)
                    old[name] = None
        self.publish_s = time.perf_counter() - tic
        return entry

    def distil(self, core: torch.nn.Module, record: Any, budget_s: float, last: bool) -> Any:
        """The snapshot's :class:`~terracld.stream.snapshot_student.SnapshotStudent`, from
        the last one's student (none with ``stream.predictor: teacher``); the drive's ``last``
        as a trained run's (``snapshot_student.FINAL``)."""
        from terracld.stream.snapshot_student import (
            FINAL,
            SnapshotStudent,
            StudentBudget,
            distil_snapshot,
        )

        if self.cfg.stream.predictor == "teacher":
            return SnapshotStudent(None, {"reason": "stream.predictor is teacher"})
        inputs = self.inputs()
        result = distil_snapshot(
            core, record, inputs.features, inputs.channels, self.cfg, budget_s,
            loop_stride(self.cfg), self.student, most=FINAL if last else StudentBudget(),
        )  # fmt: skip
        self.student = result.student or self.student
        return result

    def finish(self, limit_s: float) -> dict[str, Any] | None:
        """The drive's end, in about ``limit_s`` s: one more round on every key frame held,
        cut where the time the last snapshot took to publish is left; then the last snapshot
        (its student in the time left, one epoch at least) and the model folder. Its entry;
        None when the reservoir never held enough driven cells to learn from."""
        if not self.ready():
            return None
        if not self.rule_written:
            self.publish_rule()
        tic = time.perf_counter()
        deadline = tic + limit_s
        reserve = limit_s / 2 if self.publish_s is None else min(self.publish_s, limit_s)
        whole = self.train_round(until=deadline - reserve)
        final = {
            "limit_s": limit_s,
            "trained_s": round(time.perf_counter() - tic, 3),
            "cut": not whole,
            "steps": list(self.steps),
        }
        return self.publish_snapshot(deadline, final)

    def due(self) -> bool:
        """Whether the drive has passed the next snapshot's time with a round trained since."""
        every = self.cfg.learn.snapshot_every_s
        trained = self.rounds > (self.snapshots[-1]["rounds"] if self.snapshots else 0)
        return trained and self.drive_s >= every * (len(self.snapshots) + 1)

    def ready(self) -> bool:
        """Whether the reservoir holds enough observed driven cells to learn class 0 from
        (``learning.min_positives``, as ``terracld train`` asks)."""
        from terracld.learning.preflight import count_positives

        if not self.reservoir.items:
            return False
        if not self.changed and self.core is not None:
            return True
        inputs = self.inputs()
        count = count_positives(inputs.features, inputs.positives)
        return count.valid_positive >= self.cfg.learning.min_positives

    def work(self) -> bool:
        """One step of work: the rule, a round, a snapshot; False when there is nothing to do
        (no key frame with enough driven cells yet)."""
        if not self.ready():
            return False
        if not self.rule_written:
            self.publish_rule()
        if self.due():
            self.publish_snapshot()
            return True
        self.train_round()
        return True
