"""``build-maps``: the feature maps F_t of chosen frames of a sequence, written to a folder.

The runner owns the I/O: it streams the frames a model needs, in order, feeds them to the
terrain model as the vehicle would have seen them, and writes F_t of the chosen frames (format
in :mod:`terracld.mapping.store`), a PNG of each with ``png``, ``config.yaml`` (the resolved
configuration) and ``summary.json`` (frames, channels, timings).

Frames fed to the model: every frame of the sequence up to the last chosen one for ``full``
(it fuses the whole drive); the ``m_bev_scans − 1`` frames before each chosen frame for
``m_bev``; the chosen frames alone for ``s_bev``. In a sequence without poses each frame is
modelled alone from its own scan, with the identity as its pose.
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from terracld.config import TerraConfig, write_resolved_config
from terracld.io import atomic_write_text
from terracld.mapping.feed import TerrainFeed, frame_pose, frames_to_feed
from terracld.mapping.store import list_feature_maps, map_filename, save_feature_map
from terracld.picture import yaw_of

log = logging.getLogger("terracld.mapping")


@dataclass
class BuildSummary:
    kind: str
    sequence: str
    channels: list[str]
    frames_written: list[int] = field(default_factory=list)
    frames_fed: int = 0
    update_ms: list[float] = field(default_factory=list)  # model.update, per frame fed
    map_ms: list[float] = field(default_factory=list)  # model.feature_map, per frame written
    total_s: float = 0.0  # s, the whole loop: reading, modelling, writing

    def to_json(self) -> str:
        d = asdict(self)
        for key in ("update_ms", "map_ms"):
            ms = np.asarray(d[key])
            d[key] = {"median": float(np.median(ms)), "max": float(ms.max())} if ms.size else None
        d["seconds_per_frame_written"] = self.total_s / max(len(self.frames_written), 1)
        return json.dumps(d, indent=2)


def build_maps(
    config: TerraConfig,
    sequence: Any,  # a terracld.data SequenceReader
    chosen: list[int],
    out_dir: Path,
    png: bool = False,
    on_start: Callable[[int], None] | None = None,  # (frames to feed) before the first
    on_frame: Callable[[int, bool], None] | None = None,  # (frame, written) after each frame fed
) -> BuildSummary:
    """Feed the frames F_t of ``chosen`` needs to a fresh model; write F_t for each chosen t."""
    kind = config.terrain.kind
    has_poses = sequence.poses is not None
    terrain = TerrainFeed.of(config, has_poses)
    feed = frames_to_feed(list(sequence.indices), chosen, terrain.history, has_poses)
    if has_poses:
        sequence.require_poses(feed)  # before anything is written
    t_body_lidar = config.vehicle.body_to_lidar()
    compress = config.terrain.compress_maps
    wanted = set(chosen)
    out_dir.mkdir(parents=True, exist_ok=True)
    remove_earlier_maps(out_dir)
    write_resolved_config(config, out_dir)
    summary = BuildSummary(kind, sequence.name, list(terrain.channels))
    if on_start is not None:
        on_start(len(feed))
    start = time.perf_counter()
    # Writing overlaps the next frame's modelling; at most two maps wait; an error stops the run.
    pending: deque[Future] = deque()
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="build-maps-writer") as writer:
        for frame in sequence.frames(feed):
            tic = time.perf_counter()
            pose = terrain.fuse(frame)
            summary.update_ms.append((time.perf_counter() - tic) * 1e3)
            summary.frames_fed += 1
            written = frame.index in wanted
            if written:
                tic = time.perf_counter()
                fmap = terrain.feature_map(pose)
                summary.map_ms.append((time.perf_counter() - tic) * 1e3)
                heading = yaw_of(pose @ np.linalg.inv(t_body_lidar))
                job = (out_dir, fmap, kind, frame, compress, png, sequence.name, heading)
                pending.append(writer.submit(_write, *job))
                summary.frames_written.append(frame.index)
                while len(pending) > 2:
                    pending.popleft().result()
            if on_frame is not None:
                on_frame(frame.index, written)
        while pending:
            pending.popleft().result()
    summary.total_s = time.perf_counter() - start
    atomic_write_text(out_dir / "summary.json", summary.to_json())
    return summary


def remove_earlier_maps(out_dir: Path) -> None:
    """Remove the maps (and their PNGs) an earlier run wrote into ``out_dir``: a folder holds
    the maps of one run, of one grid and one terrain model."""
    earlier = [*list_feature_maps(out_dir), *sorted((out_dir / "png").glob("F_[0-9]*.png"))]
    for path in earlier:
        path.unlink()
    if earlier:
        log.warning("%s: removed %d files of an earlier build-maps run", out_dir, len(earlier))


def _write(
    out_dir: Path,
    fmap,
    kind: str,
    frame: Any,
    compress: bool,  # deflate
    png: bool,
    seq_name: str,
    heading: float,  # rad, the vehicle's world yaw
) -> None:
    save_feature_map(
        out_dir / map_filename(frame.index), fmap, kind, frame.index, frame_pose(frame), compress
    )
    if png:
        from terracld.mapping.feature_pictures import render_feature_map

        title = f"{kind} · sequence {seq_name} · frame {frame.index}"
        path = out_dir / "png" / f"F_{frame.index:06d}.png"
        render_feature_map(path, fmap, title, heading=heading)
