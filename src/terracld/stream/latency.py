"""Per-stage latency of a stream: median and 95th percentile, achieved rate against the LiDAR's."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from terracld.stream.predictor import STAGES


@dataclass
class LatencyLog:
    """Milliseconds per stage and frame, and the wall time of the whole loop."""

    rate: float  # Hz, the LiDAR rate to keep up with
    stages: tuple[str, ...] = STAGES
    ms: dict[str, list[float]] = field(default_factory=dict)  # stage -> ms of each frame
    frames: int = 0  # frames predicted
    wall_s: float = 0.0  # s, first read to last write
    paced: bool = False  # frames paced at their stamps: keeping up is every frame in time

    def add(self, timings: dict[str, float]) -> None:
        for stage in self.stages:
            self.ms.setdefault(stage, []).append(float(timings.get(stage, 0.0)))
        self.frames += 1

    def totals(self) -> np.ndarray:
        """``(frames,)`` ms of every frame, all stages together."""
        return np.sum([self.ms.get(s, [0.0] * self.frames) for s in self.stages], axis=0)

    @property
    def achieved_hz(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else float("nan")

    def summary(self) -> dict:
        """Median and p95 (ms) per stage and in total, the achieved rate and the verdict."""
        rows = {}
        for stage in (*self.stages, "total"):
            ms = self.totals() if stage == "total" else np.asarray(self.ms.get(stage, []))
            rows[stage] = {
                "median_ms": float(np.median(ms)) if ms.size else float("nan"),
                "p95_ms": float(np.percentile(ms, 95)) if ms.size else float("nan"),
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
            "keeps_up": bool(
                self.achieved_hz >= self.rate
                or (self.paced and self.frames and np.percentile(totals, 95) <= period_ms)
            ),
            "frames_over_period": int((totals > period_ms).sum()),
        }
