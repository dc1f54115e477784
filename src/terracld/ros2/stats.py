"""The node's counters, per-stage latency (``LatencyLog``) and end-to-end latency (scan stamp
to publication); thread-safe."""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from terracld.stream.latency import LatencyLog

log = logging.getLogger("terracld.ros2")

COUNTS = {
    "received": "scans received",
    "dropped": "scans replaced by a later one before the worker took them",
    "bad_cloud": "scans skipped: a PointCloud2 the node cannot read",
    "no_pose": "scans skipped without a pose: no odometry within ros2.pose_tolerance_s on both "
    "sides, or a scan KISS-ICP refuses",
    "maps": "scans turned into published maps",
    "odometry": "odometry messages received",
    "bad_odometry": "odometry messages skipped: a pose that is not finite",
}


def percentiles(ms: list[float] | np.ndarray) -> dict[str, float]:
    """``{"median_ms", "p95_ms"}`` of ``ms`` (NaN when empty)."""
    values = np.asarray(ms, float)
    if not values.size:
        return {"median_ms": float("nan"), "p95_ms": float("nan")}
    return {"median_ms": float(np.median(values)), "p95_ms": float(np.percentile(values, 95))}


def _ms(value: float) -> str:
    return "-" if np.isnan(value) else f"{value:.0f}"


@dataclass
class NodeStats:
    rate: float  # Hz, stream.rate: the LiDAR rate the maps should keep up with
    poses: str = "/odom"  # where the scans' poses come from: the odometry topic, or KISS-ICP
    latency: LatencyLog = field(init=False)
    end_to_end_ms: list[float] = field(default_factory=list)  # scan stamp -> maps published
    counts: Counter[str] = field(default_factory=Counter)
    first_map_s: float | None = None  # time.monotonic() at the first map
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _shown: tuple[float, int] = (0.0, 0)  # (monotonic s, maps) at the last status line

    def __post_init__(self) -> None:
        self.latency = LatencyLog(self.rate, paced=True)  # live: paced by the sensor

    def count(self, what: str, n: int = 1) -> None:
        if what not in COUNTS:
            raise KeyError(what)
        with self._lock:
            self.counts[what] += n

    def add_map(self, timings: dict[str, float], end_to_end_ms: float) -> None:
        now = time.monotonic()
        with self._lock:
            if self.first_map_s is None:
                self.first_map_s = now
                self._shown = (now, 0)
            self.latency.add(timings)
            self.latency.wall_s = now - self.first_map_s
            self.end_to_end_ms.append(float(end_to_end_ms))
            self.counts["maps"] += 1

    def status_line(self, whole: bool = False) -> str:
        """One line: the map rate, the counters, the median and p95 of the total stage time and
        of the end-to-end latency, over the maps since the previous line (``whole``: all maps,
        at the rate from the first to the last)."""
        now = time.monotonic()
        with self._lock:
            since, maps_before = self._shown
            if whole:
                maps_before = 0
            else:
                self._shown = (now, self.counts["maps"])
            maps = self.counts["maps"]
            new = maps - maps_before
            totals = self.latency.totals()[maps_before:] if new else np.zeros(0)
            e2e = self.end_to_end_ms[maps_before:]
            counts = dict(self.counts)
            whole_hz = self.latency.achieved_hz if maps > 1 else 0.0
        hz = whole_hz if whole else new / (now - since) if new and now > since else 0.0
        total, late = percentiles(totals), percentiles(e2e)
        return (
            f"ros2: {hz:4.1f} Hz · poses from {self.poses} · {counts.get('received', 0)} scans, "
            f"{maps} maps, "
            f"{counts.get('dropped', 0)} dropped, {counts.get('no_pose', 0)} without pose, "
            f"{counts.get('bad_cloud', 0)} unreadable · "
            f"stages {_ms(total['median_ms'])} ms (p95 {_ms(total['p95_ms'])}) · "
            f"end to end {_ms(late['median_ms'])} ms (p95 {_ms(late['p95_ms'])})"
        )

    def summary(self) -> dict:
        """What ``latency.json`` holds: LatencyLog's summary (stages, achieved rate, verdict),
        ``end_to_end`` (median, p95 ms), ``counts`` (every key of :data:`COUNTS`), ``poses``."""
        with self._lock:
            body = self.latency.summary()
            body["end_to_end"] = percentiles(self.end_to_end_ms)
            body["counts"] = {key: int(self.counts[key]) for key in COUNTS}
            body["poses"] = self.poses
        return body


class Throttle:
    """Warning lines, each kind at most once every ``every_s`` s; the next line of a kind
    says how many were held back since the last."""

    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self._last: dict[str, float] = {}  # kind -> monotonic s of its last line
        self._held: Counter[str] = Counter()
        self._lock = threading.Lock()

    def warn(self, kind: str, message: str) -> bool:
        """Log ``message`` as a warning unless a line of ``kind`` was logged less than
        ``every_s`` s ago; whether it was logged."""
        now = time.monotonic()
        with self._lock:
            last = self._last.get(kind)
            if last is not None and now - last < self.every_s:
                self._held[kind] += 1
                return False
            held = self._held.pop(kind, 0)
            self._last[kind] = now
        log.warning(message + (f" ({held} more like it since the last line)" if held else ""))
        return True
