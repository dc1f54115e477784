"""Per-stage latency of a stream: median, 95th and 99th percentile and maximum, the achieved
rate against the LiDAR's, and whether the stream keeps up (:meth:`LatencyLog.keeps_up`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from terracld.stream.predictor import STAGES

SLOWEST = 5  # frames listed in the summary, slowest first


@dataclass
class LatencyLog:
    """Milliseconds per stage and frame, and the wall time of the whole loop."""

    rate: float  # Hz, the LiDAR rate to keep up with
    stages: tuple[str, ...] = STAGES
    ms: dict[str, list[float]] = field(default_factory=dict)  # stage -> ms of each frame
    indices: list[int] = field(default_factory=list)  # each frame's index (-1 where not given)
    frames: int = 0  # frames predicted
    wall_s: float = 0.0  # s, first read to last write
    paced: bool = False  # frames paced at their stamps: keeping up is every frame in time

    def add(self, timings: dict[str, float], index: int = -1) -> None:
        for stage in self.stages:
            self.ms.setdefault(stage, []).append(float(timings.get(stage, 0.0)))
        self.indices.append(index)
        self.frames += 1

    def slowest(self, n: int = SLOWEST) -> list[dict]:
        """The ``n`` slowest frames, slowest first: the frame's index, its position among the
        frames streamed and its ms per stage and in total."""
        totals = self.totals() if self.frames else np.zeros(0)
        return [
            {
                "frame": self.indices[i],
                "position": int(i),
                "total_ms": float(totals[i]),
                "stages_ms": {s: self.ms[s][i] for s in self.stages if s in self.ms},
            }
            for i in np.argsort(-totals, kind="stable")[:n]
        ]

    def totals(self) -> np.ndarray:
        """``(frames,)`` ms of every frame, all stages together."""
        return np.sum([self.ms.get(s, [0.0] * self.frames) for s in self.stages], axis=0)

    @property
    def achieved_hz(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else float("nan")

    def keeps_up(self) -> bool:
        """Whether the stream keeps up with the LiDAR: 95 % of the frames take at most a period
        (p95 of the total ≤ 1 / ``rate``) and, unless paced at the stamps (where the data sets
        the rate), the achieved rate is at least ``rate``."""
        if not self.frames:
            return False
        p95 = float(np.percentile(self.totals(), 95))
        in_time = p95 <= 1e3 / self.rate
        return bool(in_time and (self.paced or self.achieved_hz >= self.rate))

    def summary(self) -> dict:
        """Median, p95, p99 and maximum (ms) per stage and in total, the achieved rate and the
        verdict (:meth:`keeps_up`)."""
        rows = {}
        for stage in (*self.stages, "total"):
            ms = self.totals() if stage == "total" else np.asarray(self.ms.get(stage, []))
            rows[stage] = {
                "median_ms": float(np.median(ms)) if ms.size else float("nan"),
                "p95_ms": float(np.percentile(ms, 95)) if ms.size else float("nan"),
                "p99_ms": float(np.percentile(ms, 99)) if ms.size else float("nan"),
                "max_ms": float(np.max(ms)) if ms.size else float("nan"),
            }
        period_ms = 1e3 / self.rate
        totals = self.totals() if self.frames else np.zeros(0)
        return {
            "frames": self.frames,
            "wall_s": self.wall_s,
            "stages": rows,
            "lidar_rate_hz": self.rate,
            "lidar_period_ms": period_ms,
            "achieved_hz": self.achieved_hz,
            "keeps_up": self.keeps_up(),
            "frames_over_period": int((totals > period_ms).sum()),
            "slowest": self.slowest(),
        }
