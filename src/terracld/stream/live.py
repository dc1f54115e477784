"""The loop's side of ``terracld stream --learn``: the learner's process, and a stream predictor
whose model is swapped for the learner's newest snapshot between two frames.

Until the first snapshot the maps are the rule-based baseline's: fitted on the first labelled
key frames once the learner has written ``learn/rule.json``, before that the platform's own
limits (a cell is traversable where its slope and step lie within ``vehicle.max_slope`` and
``vehicle.max_step``, else non-traversable). With ``--model PRIOR`` the prior (and its student)
classifies until the first snapshot, and the learner starts from its weights. A snapshot with a
student classifies every cell with it; without one, the teacher tiles. Every map says which of
these made it (``source`` in ``P_NNNNNN.npz``; ``latency.json``'s ``swaps``).

A snapshot is read and its predictor built on a worker thread of its own at a lower priority
(:class:`SnapshotLoader`), beside the loop, which classifies with the model it has until the
snapshot is ready and swaps it in between two frames. A snapshot that cannot be read is skipped
with one warning line naming its file; one without a student does not replace a map with one
(passed over, one line). A learner that dies, or that publishes no snapshot for
:func:`stall_after_s` of drive, is reported once, and the loop goes on with the model it has.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from terracld.data.ontology import NO_CLASS, Level
from terracld.learning.predictor import Predictor
from terracld.mapping.cost import cost_terms, valid_cells
from terracld.mapping.feed import TerrainFeed
from terracld.mapping.terrain import TerrainModel
from terracld.stream.learner import LEARN_DIR, RULE_FILE, SNAPSHOTS_FILE, loop_stride
from terracld.stream.link import LearnerLink
from terracld.stream.messages import DrivenPose, KeyMap, LoopMessage
from terracld.stream.predictor import Classifier, StreamResult, timed_fuse
from terracld.stream.snapshots import LoadedSnapshot, SnapshotLoader

if TYPE_CHECKING:
    from terracld.config import TerraConfig

log = logging.getLogger("terracld.learn")

STALL_PERIODS = 3.0  # snapshot periods without a snapshot before the learner is reported stalled
STALL_MIN_S = 10.0  # s, at least: the learner's start (a fresh interpreter importing torch)
KEY_EVERY_S = 1.0  # s of drive between key frames offered: a few metres at driving speed


def stall_after_s(snapshot_every_s: float) -> float:
    """Seconds of drive (and of the loop's wall clock) without a snapshot after which a learner
    still alive is reported stalled: ``STALL_PERIODS`` snapshot periods, at least
    ``STALL_MIN_S``."""
    return max(STALL_PERIODS * snapshot_every_s, STALL_MIN_S)


def platform_levels(features: np.ndarray, channels: tuple[str, ...], vehicle: Any) -> np.ndarray:
    """``(n, n)`` levels from the platform's limits alone: traversable where the slope and the
    step are within them, else non-traversable; unknown without an elevation."""
    slope, step, _ = cost_terms(features, channels)
    level = np.full(slope.shape, Level.NON_TRAVERSABLE, np.uint8)
    level[(slope <= vehicle.max_slope) & (step <= vehicle.max_step)] = Level.TRAVERSABLE
    level[~valid_cells(features, channels)] = Level.UNKNOWN
    return level


class LearningStream:
    """A :class:`~terracld.stream.predictor.MapStream` that feeds the learner and classifies
    with its newest snapshot (the rule-based baseline before the first)."""

    def __init__(
        self,
        terrain: TerrainModel,
        cfg: TerraConfig,
        link: LearnerLink,
        out_dir: Path,
        stamps_s: dict[int, float],  # frame number -> scan time (s)
        prior: Predictor | None = None,
        prior_student: Classifier | None = None,  # the prior's, in its teacher's place
        on_event: Callable[[str], None] = print,
        clock: Callable[[], float] = time.perf_counter,  # s, the loop's wall clock
    ) -> None:
        self.cfg = cfg
        self.vehicle = cfg.vehicle
        self.link = link
        self.dir = out_dir / LEARN_DIR
        self.stamps_s = stamps_s
        self.on_event = on_event
        self.position = 0  # frames fused so far
        self.next_key_s: float | None = None
        self.key_every_s = KEY_EVERY_S
        self.snapshot = -1  # the snapshot in use; -1: none yet
        self.tried = -1  # the newest snapshot whose load was started
        self.rule = None
        self.seen_mtime = 0
        self.listed: dict[str, Any] | None = None  # the newest entry of snapshots.json
        self.loader = SnapshotLoader(cfg, self.stride)
        self.swaps: list[dict[str, Any]] = []
        self.skipped: list[dict[str, Any]] = []  # snapshots that could not be read
        self.passed_over: list[dict[str, Any]] = []  # snapshots without a student, not used
        self.warned_listing = 0  # mtime of the unreadable snapshots.json warned about
        self.clock = clock
        self.start = clock()
        self.last_published: dict[str, Any] | None = None  # when the loop saw the newest
        self.stall_after_s = stall_after_s(cfg.learn.snapshot_every_s)
        self.stalls: list[dict[str, Any]] = []  # gaps without a snapshot, as reported
        self.stalled = False  # a stall is reported and no snapshot has come since
        self.source = "prior model" if prior is not None else "rule (platform limits)"
        self.predictor = prior
        self.student = prior_student if prior is not None else None
        self.levels = [] if prior is None else prior.levels
        self.t_body_lidar = cfg.vehicle.body_to_lidar()
        self.feed = TerrainFeed(terrain, self.t_body_lidar)
        self._key_due = False
        self.told_death = False  # the learner's death has been reported
        self.poses: list[DrivenPose] = []  # fused, not sent yet
        self.first_stamp: float | None = None
        self.drive_s = 0.0

    @property
    def description(self) -> str:
        return f"learning while driving, students (else the teacher at dense stride {self.stride})"

    @property
    def stride(self) -> int:
        """The tiling stride of the loop's teacher without a student (:func:`loop_stride`)."""
        return loop_stride(self.cfg)

    # -- the learner's side ----------------------------------------------------------------------

    @property
    def terrain(self) -> TerrainModel:
        """The terrain model the scans are fused into."""
        return self.feed.model

    def fuse(self, frame: Any) -> tuple[np.ndarray, float]:
        """Fuse ``frame``'s scan; its pose is queued for the learner, a key frame marked due
        each ``KEY_EVERY_S`` s of drive."""
        pose, ms = timed_fuse(self.feed, frame)
        stamp = self.stamps_s.get(frame.index, frame.index / self.cfg.stream.rate)
        self.poses.append(DrivenPose(self.position, stamp, pose))
        self.first_stamp = stamp if self.first_stamp is None else self.first_stamp
        self.drive_s = stamp - self.first_stamp
        self._key_due = self.next_key_s is None or stamp >= self.next_key_s
        if self._key_due:
            self.next_key_s = stamp + self.key_every_s
        self.position += 1
        return pose, ms

    def poll(self) -> None:
        """Between two frames: report a dead or stalled learner, swap in a snapshot loaded
        beside the loop, start loading the newest published one, take up the rule."""
        if not self.link.alive() and not self.told_death:
            self.told_death = True
            self.on_event(f"learner: {self.link.death}; streaming on with {self.source}")
        loaded = self.loader.take()
        if loaded is not None:
            self._loaded(loaded)
        self._read_listing()
        listed = self.listed
        if listed is not None and listed["snapshot"] > self.tried and not self.loader.busy:
            self.tried = listed["snapshot"]
            self.loader.submit(listed, self.dir / str(listed["file"]))
        self._check_stall()
        if self.predictor is None and self.rule is None and (self.dir / RULE_FILE).is_file():
            from terracld.baselines.rule import RuleModel

            body = json.loads((self.dir / RULE_FILE).read_text())
            self.rule = RuleModel(tuple(body["scales"]), body["t_traversable"], body["t_risky"])
            self._swapped(f"rule (fitted on {body['key_frames']} driven key frames)", body)

    def wait_for_snapshot(self, timeout: float | None = None) -> None:
        """Block until the snapshot being loaded is ready to swap in at the next frame."""
        self.loader.wait(timeout)

    def _read_listing(self) -> None:
        """``self.listed``: the newest entry of ``snapshots.json``, read when the file changed;
        a newer entry is a sign of the learner's life."""
        listing = self.dir / SNAPSHOTS_FILE
        try:
            mtime = listing.stat().st_mtime_ns
        except FileNotFoundError:
            return
        if mtime == self.seen_mtime:
            return
        try:
            entries = json.loads(listing.read_text())
            newest = entries[-1]
            number = int(newest["snapshot"])
        except (OSError, ValueError, TypeError, KeyError, IndexError) as exc:
            if self.warned_listing != mtime:
                self.warned_listing = mtime
                reason = " ".join(str(exc).split())
                log.warning(
                    "learner: %s cannot be read (%s); read again when it changes", listing, reason
                )
            return
        self.seen_mtime = mtime
        if self.listed is None or number > self.listed["snapshot"]:
            self.listed = newest
            self._published(newest)

    def _published(self, entry: dict[str, Any]) -> None:
        """The learner has listed the snapshot of ``entry``: it ends a stall."""
        self.last_published = {
            "snapshot": entry["snapshot"],
            "published_drive_s": entry.get("drive_s"),
            "drive_s": round(self.drive_s, 3),
            "wall_s": round(self.clock() - self.start, 3),
            "frame_position": self.position,
        }
        if self.stalled:
            self.stalled = False
            self.stalls[-1]["ended_drive_s"] = round(self.drive_s, 3)
            self.on_event(
                f"learner: frame {self.position}: snapshot {entry['snapshot']} published, the "
                "stall is over"
            )

    def _check_stall(self) -> None:
        """Report once a live learner with no snapshot for ``stall_after_s`` s of drive and of
        the loop's wall clock (since its last snapshot, or the drive's start)."""
        if self.stalled or self.told_death or not self.link.alive():
            return
        last = self.last_published
        since_drive = self.drive_s - (0.0 if last is None else last["drive_s"])
        since_wall = self.clock() - self.start - (0.0 if last is None else last["wall_s"])
        if min(since_drive, since_wall) < self.stall_after_s:
            return
        self.stalled = True
        self.stalls.append(
            {
                "frame_position": self.position,
                "drive_s": round(self.drive_s, 3),
                "since_drive_s": round(since_drive, 3),
                "last_snapshot": None if last is None else last["snapshot"],
                "ended_drive_s": None,
            }
        )
        what = "none yet" if last is None else f"the last: snapshot {last['snapshot']}"
        self.on_event(
            f"learner: no snapshot for {since_drive:.0f} s while the drive went on ({what}; "
            f"the learner is alive); streaming on with {self.source}"
        )

    def _loaded(self, loaded: LoadedSnapshot) -> None:
        """Swap in a snapshot loaded beside the loop; one that cannot be read is skipped with
        one warning line."""
        entry = loaded.entry
        if loaded.predictor is None:
            self.skipped.append(
                {
                    "snapshot": entry["snapshot"],
                    "file": loaded.path.name,
                    "frame_position": self.position,
                    "reason": loaded.error,
                }
            )
            log.warning(
                "learner: skipped snapshot %s, %s cannot be read (%s); streaming on with %s",
                entry["snapshot"],
                loaded.path,
                loaded.error,
                self.source,
            )
            return
        if loaded.student is None and self.student is not None:
            self._passed_over(entry)
            return
        self.predictor = loaded.predictor
        self.student = loaded.student
        self.levels = self.predictor.levels
        self.snapshot = entry["snapshot"]
        self._swapped(f"snapshot {self.snapshot}", entry, loaded.load_ms)

    def _passed_over(self, entry: dict[str, Any]) -> None:
        """A snapshot without a student does not replace a map with one (``docs/stream.md``)."""
        why = (entry.get("student_record") or {}).get("reason", "none was kept")
        self.passed_over.append(
            {"snapshot": entry["snapshot"], "frame_position": self.position, "reason": why}
        )
        self.on_event(
            f"learner: frame {self.position}: snapshot {entry['snapshot']} has no student "
            f"({why}); streaming on with {self.source}, which maps every cell"
        )

    def _swapped(self, source: str, entry: dict[str, Any], load_ms: float | None = None) -> None:
        self.source = source
        swap = {
            "frame_position": self.position,
            "drive_s": round(self.drive_s, 3),
            "source": source,
            "wall_s": round(self.clock() - self.start, 3),
            "published_drive_s": entry.get("drive_s"),
        }
        if load_ms is not None:
            swap["load_ms"] = round(load_ms, 1)  # beside the loop
        self.swaps.append(swap)
        self.on_event(f"learner: frame {self.position}: now {source}")

    # -- the loop --------------------------------------------------------------------------------

    def step(self, frame: Any) -> StreamResult:
        tic = time.perf_counter()
        self.poll()
        poll_ms = (time.perf_counter() - tic) * 1e3
        pose, fuse_ms = self.fuse(frame)
        tic = time.perf_counter()
        fmap = self.feed.feature_map(pose)
        features = fmap.features.astype(np.float32, copy=False)
        features_ms = (time.perf_counter() - tic) * 1e3
        if self._key_due:
            f16 = features.astype(np.float16)
            key = KeyMap(self.position - 1, frame.index, f16, tuple(fmap.channels), fmap.grid)
            self.link.send(LoopMessage(self.poses, key))
            self.poses = []
        tic = time.perf_counter()
        cls, level, conf = self.classify(features, tuple(fmap.channels))
        predict_ms = (time.perf_counter() - tic) * 1e3
        timings = {"fuse": fuse_ms, "features": features_ms, "predict": predict_ms + poll_ms}
        return StreamResult(
            frame.index, fmap.grid, cls, level, conf, pose, timings, fmap, self.source
        )

    def classify(
        self, features: np.ndarray, channels: tuple[str, ...]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``features: (C, n, n)`` float32 of F_t -> class, level and confidence, each (n, n):
        the snapshot's (or prior's) classes, else no class and the rule's levels."""
        if self.predictor is not None:
            known = valid_cells(features, channels)
            classify = self.predictor.classes if self.student is None else self.student
            cls, conf = classify(features, known)
            return cls, self.predictor.level_map(cls, features), conf
        n = features.shape[-1]
        if self.rule is not None:
            level = self.rule.predict(features, channels)
        else:
            level = platform_levels(features, channels, self.vehicle)
        return np.full((n, n), NO_CLASS, np.uint8), level, np.zeros((n, n), np.float32)

    def warm_up(self) -> None:
        """Every stage once on the feed's rehearsal (``TerrainFeed.rehearse``), state kept."""
        fmap = self.feed.rehearse()
        self.classify(fmap.features.astype(np.float32, copy=False), tuple(fmap.channels))

    def finish(self) -> None:
        """The drive has ended: the learner gets the last poses and runs its final round (one
        line when it was cut short); the snapshot loader stops."""
        self.loader.close()
        self.link.stop(self.poses)
        self.poses = []
        final = self.final_round()
        if final is None:
            self.on_event(f"learner: wrote no model into {self.dir}")
            return
        if final.get("cut"):
            done, steps = final["steps"]
            self.on_event(
                f"learner: the final round was cut at learn.final_round_s = {final['limit_s']:g} "
                f"s ({done} of {steps} steps in {final['trained_s']:.1f} s)"
            )
        self.on_event(f"learner: wrote {', '.join(final['files'])} into {self.dir}")

    def final_round(self) -> dict[str, Any] | None:
        """The learner's record of its final round (``snapshots.json``), None without one."""
        try:
            entries = json.loads((self.dir / SNAPSHOTS_FILE).read_text())
            return entries[-1].get("final_round")
        except (OSError, ValueError, IndexError, AttributeError):
            return None

    def summary(self) -> dict[str, Any]:
        """What ``latency.json`` records of the learner: the swaps, the messages dropped, the
        loop's memory, whether the learner is alive (and why not), its last snapshot as the
        loop saw it, the snapshots skipped (unreadable) and passed over (no student), the
        stalls reported."""
        from terracld.stream.learner import rss_mb

        return {
            "loop_rss_mb": round(rss_mb(), 1),
            "swaps": self.swaps,
            "dropped_messages": self.link.dropped,
            "learner_alive": self.link.alive(),
            "learner_death": self.link.death,
            "last_snapshot": self.last_published,
            "snapshot_in_use": None if self.snapshot < 0 else self.snapshot,
            "skipped_snapshots": self.skipped,
            "passed_over_snapshots": self.passed_over,
            "stall_after_s": self.stall_after_s,
            "stalls": self.stalls,
        }
