"""The I/O around :class:`~terracld.stream.predictor.MapStream`: frames in, export files out.

``run_stream`` reads the frames of a sequence one at a time, in order, steps the predictor on
each chosen frame (the frames between chosen ones are fused only, as ``build-maps`` does),
writes ``OUT/P_NNNNNN.npz`` for every chosen frame and the map-server PNGs of every
``png_every``-th, keeps the global mosaic with ``global_map``, and times every stage.
"""

from __future__ import annotations

import gc
import json
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from terracld.io import atomic_write_text
from terracld.mapping.feed import frames_to_feed
from terracld.stream.export import export_arrays, export_filename, write_export, write_map_images
from terracld.stream.latency import LatencyLog
from terracld.stream.mosaic import LevelMosaic
from terracld.stream.predictor import MapStream, StreamResult
from terracld.stream.sinks import StreamSink, frame_stamps_ns


def scan_stamps(sequence: Any) -> dict[int, float]:
    """Frame number -> timestamp (s) of a recording's scans; empty for a folder layout."""
    stamps = getattr(sequence, "stamps", None)
    if stamps is None:
        return {}
    return {i: float(t) * 1e-9 for i, t in zip(sequence.indices, stamps, strict=True)}


def run_stream(
    sequence: Any,  # a terracld.data SequenceReader
    predictor: MapStream,
    chosen: list[int],
    outputs: StreamOutputs,  # its stamps are the sequence's scan times
    rate: float,  # Hz, the LiDAR rate to compare with
    sinks: Sequence[StreamSink] = (),  # more outputs: a ROS 2 bag, Foxglove (``sinks.py``)
    realtime: bool = False,  # pace the chosen frames at their stamps (else at once)
    on_frame: Callable[[StreamResult, LatencyLog], None] | None = None,
) -> LatencyLog:
    """Stream ``chosen`` frames of ``sequence`` into ``outputs``; the latency of each stage
    (:func:`ready_for_the_deadline` before the first frame). An interrupted
    stream (Ctrl-C, SIGTERM) still writes the global map and ``latency.json`` of the frames
    it mapped."""
    has_poses = sequence.poses is not None
    feed = frames_to_feed(list(sequence.indices), chosen, predictor.feed.model.history, has_poses)
    wanted = set(chosen)
    outputs = replace(outputs, stamps=scan_stamps(sequence))
    stamps_ns = frame_stamps_ns(sequence, rate) if sinks or realtime else {}
    log = LatencyLog(rate, paced=realtime)
    ready_for_the_deadline(predictor)
    start = time.perf_counter()
    run = None
    try:
        with FileWriter() as writer:
            run = StreamRun(predictor, outputs, sinks, writer, log, stamps_ns, realtime, on_frame)
            run.loop(iter(sequence.frames(feed)), wanted, start)
    finally:
        log.wall_s = time.perf_counter() - start
        write_summaries(predictor, outputs, log, None if run is None else run.last)
    return log


def ready_for_the_deadline(stream: MapStream) -> None:
    """Before a drive's first scan: every stage run once (``MapStream.warm_up``), then the
    objects made so far frozen out of Python's garbage collector, whose full collections would
    walk them all in the middle of a frame (70-260 ms here, growing with the heap)."""
    stream.warm_up()
    gc.collect()
    gc.freeze()


def write_summaries(
    predictor: MapStream, outputs: StreamOutputs, log: LatencyLog, last: StreamResult | None
) -> None:
    """The global map (where kept) and ``latency.json`` of the frames streamed so far."""
    out_dir, mosaic = outputs.out_dir, outputs.mosaic
    if mosaic is not None:
        body = None if last is None else last.pose @ np.linalg.inv(predictor.t_body_lidar)
        write_global_map(out_dir, mosaic, predictor.levels, outputs.frame_id, body)
    summary = log.summary()
    learn = predictor.summary()  # a learning stream's swaps
    if learn is not None:
        summary["learn"] = learn
    atomic_write_text(out_dir / "latency.json", json.dumps(summary, indent=2))


class FileWriter:
    """Writes the maps' files on a thread of their own, at most ``depth`` behind the loop
    (compression releases the GIL: it runs beside the next frame's work). A failed write is
    raised at the next submission or at the end."""

    def __init__(self, depth: int = 8) -> None:
        self.depth = depth
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="terracld-write")
        self.pending: deque[Future] = deque()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        while self.pending and (len(self.pending) >= self.depth or self.pending[0].done()):
            self.pending.popleft().result()
        self.pending.append(self.pool.submit(fn, *args))

    def __enter__(self) -> FileWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            while self.pending:
                self.pending.popleft().result()
        finally:
            self.pool.shutdown(wait=True)


@dataclass
class StreamOutputs:
    """Where and how a stream writes its maps."""

    out_dir: Path
    frame_id: str  # the world frame of the poses (``stream.map_frame``)
    png_every: int = 0  # PNGs of every png_every-th chosen frame; 0: none
    mosaic: LevelMosaic | None = None  # the global map, when kept
    stamps: dict[int, float] = field(default_factory=dict)  # frame -> scan time (s)


@dataclass
class StreamRun:
    """One stream: the predictor steps each chosen frame, the outputs and sinks take its map,
    the writer writes the files beside the loop, the log times every stage."""

    predictor: MapStream
    outputs: StreamOutputs
    sinks: Sequence[StreamSink]
    writer: FileWriter
    log: LatencyLog
    stamps_ns: dict[int, int]  # frame -> stamp (ns), for the sinks and the pacing
    realtime: bool = False  # pace the chosen frames at their stamps (else at once)
    on_frame: Callable[[StreamResult, LatencyLog], None] | None = None
    last: StreamResult | None = None  # the latest map

    def loop(self, frames: Iterator[Any], wanted: set[int], start: float) -> None:
        """Read, fuse and (for each chosen frame) predict and write, in order."""
        paced: tuple[float, int] | None = None  # (wall s, stamp ns) of the first chosen frame
        while True:
            tic = time.perf_counter()
            frame = next(frames, None)
            read_ms = (time.perf_counter() - tic) * 1e3
            if frame is None:
                break
            if frame.index not in wanted:
                self.predictor.fuse(frame)
                continue
            if self.realtime:
                stamp = self.stamps_ns[frame.index]
                if paced is None:
                    paced = (time.perf_counter(), stamp)
                wait = paced[0] + (stamp - paced[1]) * 1e-9 - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            result = self.last = self.predictor.step(frame)
            tic = time.perf_counter()
            self.write(result)
            for sink in self.sinks:
                sink.add(result, frame.points, self.stamps_ns[frame.index])
            result.timings.update(read=read_ms, write=(time.perf_counter() - tic) * 1e3)
            self.log.add(result.timings, frame.index)
            self.log.wall_s = time.perf_counter() - start
            if self.on_frame is not None:
                self.on_frame(result, self.log)

    def write(self, result: StreamResult) -> None:
        """The map's export, its PNGs (every ``png_every``-th map) and the mosaic."""
        out = self.outputs
        grid = result.grid
        arrays = export_arrays(
            result.cls,
            result.level,
            result.confidence,
            grid,
            result.frame,
            self.predictor.levels,
            result.pose,
            out.stamps.get(result.frame, float("nan")),
            out.frame_id,
        )
        if result.source:
            arrays["source"] = np.asarray(result.source)
        self.writer.submit(write_export, out.out_dir / export_filename(result.frame), arrays)
        if out.png_every and self.log.frames % out.png_every == 0:
            stem = f"map_{result.frame:06d}"
            body = result.pose @ np.linalg.inv(self.predictor.t_body_lidar)  # T^WB
            self.writer.submit(
                write_map_images,
                out.out_dir / "png", stem, result.level, grid.cell_size, grid.x0, grid.y0, body,
            )  # fmt: skip
        if out.mosaic is not None:
            out.mosaic.add(result.level, grid)
            centre = grid.x0 + grid.n * grid.cell_size / 2, grid.y0 + grid.n * grid.cell_size / 2
            out.mosaic.evict(*centre)


def write_global_map(
    out_dir: Path,
    mosaic: LevelMosaic,
    levels: list[int],
    frame_id: str,
    vehicle_pose: np.ndarray | None = None,  # (4, 4) T^WB at the last map, for the picture
) -> None:
    """``global_map.npz`` (``level``, ``x0``, ``y0``, ``resolution``, ``frame_id``) and images."""
    level, x0, y0 = mosaic.mosaic()  # (nx, ny)
    arrays = {
        "version": np.int64(1),
        "level": level,
        "x0": np.float64(x0),
        "y0": np.float64(y0),
        "resolution": np.float64(mosaic.cell_size),
        "frame_id": np.asarray(frame_id),
        "levels": np.asarray(levels, np.uint8),
    }
    write_export(out_dir / "global_map.npz", arrays)
    if level.size:
        write_map_images(out_dir, "global_map", level, mosaic.cell_size, x0, y0, vehicle_pose)
