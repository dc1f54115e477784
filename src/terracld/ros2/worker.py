"""The worker: the latest scan, its pose, the stream's step, the publication. Stages as
``terracld stream``'s: ``read`` (decode, the pose: a wait for odometry or a registration), ``fuse``,
``features``, ``predict``, ``write`` (build and publish); end to end: stamp to publication.

Two threads: the reader decodes each scan and waits for its pose while the stepper steps and
publishes the scan before, so that a registration (KISS-ICP, in a process of its own) overlaps
the previous scan's step. Each hands over through a :class:`LatestSlot`: the latest wins."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from terracld.ros2.cloud import CloudError, decode_cloud
from terracld.ros2.poses import NoPose, stamp_ns
from terracld.ros2.slot import LatestSlot
from terracld.ros2.stats import NodeStats, Throttle
from terracld.stream.predictor import MapStream, StreamResult

log = logging.getLogger("terracld.ros2")

TAKE_WAIT_S = 0.2  # s, the worker looks at the slot's state at least this often
STAMPS_KEPT = 8  # scan stamps kept for the stream (a learning stream reads the latest)


class MapPublisher(Protocol):
    def publish(self, result: StreamResult, stamp_ns: int) -> None: ...


class ScanPoses(Protocol):
    """``lidar_pose``: (4, 4) T_WL of a scan, NoPose (saying why) without; ``name`` its source;
    ``close`` at the node's end."""

    name: str

    def lidar_pose(self, stamp_ns: int, points: np.ndarray) -> np.ndarray: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class LiveScan:
    """A scan as ``TerrainFeed.fuse`` and the stream read it."""

    index: int  # scans stepped before this one (-1 until it is stepped)
    points: np.ndarray  # (N, 4) float32: x, y, z (m, LiDAR frame), intensity
    pose: np.ndarray  # (4, 4) T_WL, LiDAR -> world
    stamp_ns: int  # the PointCloud2's header stamp


@dataclass(frozen=True)
class WorkerSettings:
    topic: str = "/points"


@dataclass(frozen=True)
class ReadScan:
    scan: LiveScan
    read_ms: float  # decoding and the pose


class ScanWorker:
    """Processes the latest scan of ``slot``, one at a time, until the slot is closed: read
    ahead (:meth:`read`) on one thread, stepped (:meth:`step`) on another."""

    def __init__(
        self,
        stream: MapStream,
        slot: LatestSlot[Any],
        poses: ScanPoses,
        publisher: MapPublisher,
        stats: NodeStats,
        settings: WorkerSettings,
        now_ns: Callable[[], int],  # the node's clock, ns
        warnings: Throttle | None = None,
        stamps_s: dict[int, float] | None = None,  # scan index -> stamp (s), for the stream
    ) -> None:
        self.stream = stream
        self.slot = slot
        self.poses = poses
        self.publisher = publisher
        self.stats = stats
        self.settings = settings
        self.now_ns = now_ns
        self.warnings = warnings or Throttle(0.0)
        self.stamps_s = {} if stamps_s is None else stamps_s
        self.index = 0  # the next scan's index
        self.error: Exception | None = None  # what ended a thread early
        self.ready: LatestSlot[ReadScan] = LatestSlot()  # read, not yet stepped
        self.reader = threading.Thread(target=self.read_ahead, name="terracld-ros2-reader")
        self.thread = threading.Thread(target=self.run, name="terracld-ros2-worker")
        self.reader.daemon = self.thread.daemon = True

    def start(self) -> None:
        self.reader.start()
        self.thread.start()

    def join(self, timeout_s: float | None = None) -> None:
        end = None if timeout_s is None else time.monotonic() + timeout_s
        for thread in (self.reader, self.thread):
            thread.join(None if end is None else max(0.0, end - time.monotonic()))

    def read_ahead(self) -> None:
        """Read each scan of the slot until it is closed, then let the stepper finish the last
        one read; an exception ends it, kept in ``error``."""
        try:
            while self.error is None:
                msg = self.slot.take(TAKE_WAIT_S)
                if msg is None:
                    if self.slot.closed:
                        return
                    continue
                read = self.read(msg)
                if read is not None and self.ready.put(read):
                    self.stats.count("dropped")
        except Exception as error:  # the main thread raises it
            self.error = error
        finally:
            self.ready.close(drop_waiting=False)

    def run(self) -> None:
        """Step each scan read until the reader ends; an exception ends it, kept in ``error``."""
        try:
            while self.error is None:
                read = self.ready.take(TAKE_WAIT_S)
                if read is None:
                    if self.ready.closed:
                        return
                    continue
                self.step(read)
        except Exception as error:  # the main thread raises it
            self.error = error
            self.slot.close()

    def scan_of(self, msg: Any) -> LiveScan | None:
        """The scan of a PointCloud2 with its LiDAR pose; None (counted, warned) without."""
        s = self.settings
        t_ns = stamp_ns(msg.header.stamp)
        try:
            cloud = decode_cloud(msg)
            if not len(cloud.points):
                raise CloudError(f"holds no finite point among its {cloud.n_raw}")
        except CloudError as error:
            self.stats.count("bad_cloud")
            self.warnings.warn("bad_cloud", f"{s.topic}: PointCloud2 skipped: {error}")
            return None
        try:
            pose = self.poses.lidar_pose(t_ns, cloud.points)
        except NoPose as error:
            self.stats.count("no_pose")
            self.warnings.warn(
                "no_pose", f"{s.topic}: scan at {t_ns * 1e-9:.3f} s skipped: {error}"
            )
            return None
        return LiveScan(-1, cloud.points, pose, t_ns)

    def read(self, msg: Any) -> ReadScan | None:
        """The scan of a PointCloud2 with its pose and the time they took; None when skipped."""
        tic = time.perf_counter()
        scan = self.scan_of(msg)
        return None if scan is None else ReadScan(scan, (time.perf_counter() - tic) * 1e3)

    def process(self, msg: Any) -> StreamResult | None:
        """One PointCloud2 to its published maps, on the caller's thread; None when skipped."""
        read = self.read(msg)
        return None if read is None else self.step(read)

    def step(self, read: ReadScan) -> StreamResult:
        """A scan read to its published maps."""
        scan, read_ms = replace(read.scan, index=self.index), read.read_ms
        self.stamps_s[scan.index] = scan.stamp_ns * 1e-9
        self.stamps_s.pop(scan.index - STAMPS_KEPT, None)
        self.index += 1
        result = self.stream.step(scan)
        tic = time.perf_counter()
        self.publisher.publish(result, scan.stamp_ns)
        result.timings.update(read=read_ms, write=(time.perf_counter() - tic) * 1e3)
        self.stats.add_map(result.timings, (self.now_ns() - scan.stamp_ns) * 1e-6)
        return result
