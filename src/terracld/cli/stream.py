"""``terracld stream``: predict frame by frame as on the vehicle, export maps, report latency."""

from __future__ import annotations

import json
import signal
import threading
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from terracld.cli.common import (
    FramesOption,
    OutOption,
    PriorOption,
    SeqOption,
    Shared,
    require_model_file,
    shared_options,
)


def model_classes(model: Path) -> int:
    """K, the number of classes of ``model`` (``model.pt``)."""
    from terracld.learning.model_file import load_model

    return load_model(model)[1].k


@shared_options(levels=True)
def stream(
    data: Annotated[
        Path, typer.Argument(help="Dataset root, sequence folder, ROS 1/2 bag or MCAP file.")
    ],
    model: PriorOption = None,
    out: OutOption = Path("stream"),
    seq: SeqOption = None,
    frames: FramesOption = "all",
    png_every: Annotated[
        int, typer.Option("--png-every", help="PNG + map_server YAML of every N-th map (0: none).")
    ] = 10,
    global_map: Annotated[
        bool, typer.Option("--global-map", help="Also write the accumulated world-frame map.")
    ] = False,
    bag: Annotated[
        Path | None,
        typer.Option("--bag", help="Also write a ROS 2 bag (MCAP storage) folder BAG."),
    ] = None,
    foxglove: Annotated[
        bool, typer.Option("--foxglove", help="Serve the drive live to Foxglove on 127.0.0.1.")
    ] = False,
    port: Annotated[
        int, typer.Option("--port", help="--foxglove's port (0: any free one, printed).")
    ] = 8765,
    foxglove_wait: Annotated[
        float,
        typer.Option("--foxglove-wait", help="Wait up to S s for a Foxglove client first."),
    ] = 0.0,
    foxglove_mcap: Annotated[
        Path | None,
        typer.Option("--foxglove-mcap", help="Also write the Foxglove channels to this MCAP."),
    ] = None,
    realtime: Annotated[
        bool,
        typer.Option(
            "--realtime",
            help="Pace the frames at the data's own stamps (a bag's, KITTI's times.txt; else "
            "stream.rate), for replay into live tools.",
        ),
    ] = False,
    replace: Annotated[
        bool,
        typer.Option("--replace", help="Overwrite an existing --bag folder or --foxglove-mcap."),
    ] = False,
    learn: Annotated[
        bool,
        typer.Option(
            "--learn",
            help="Learn while driving: a learner process trains on the drive so far and the "
            "loop swaps in its snapshots (learn.*; docs/stream.md). With --realtime for replays.",
        ),
    ] = False,
    shared: Shared = Shared(),
) -> None:
    """Write OUT/P_NNNNNN.npz per frame, png/, latency.json; print per-stage latency.

    Export format (world frame, resolution, origin; loading in Python and ROS), the ROS 2 bag's
    topics and the Foxglove channels: docs/stream.md. Cells are classified by the student of
    `terracld distill` when student.pt lies beside model.pt (stream.predictor), else by the
    LW-Transformer at stream.dense_stride (patch.dense_stride when null).
    """
    from terracld.cli.common import setup_logging
    from terracld.config import write_resolved_config
    from terracld.stream.mosaic import LevelMosaic
    from terracld.stream.predictor import make_stream
    from terracld.stream.session import StreamOutputs

    setup_logging()
    check_options(png_every, port, foxglove_wait, model, learn)
    cfg = stream_config(shared, model)
    extra = ExtraOutputs(bag, foxglove, port, foxglove_wait, foxglove_mcap)
    check_targets(out, extra, replace)
    drive = open_drive(cfg, data, seq, frames, learn, model, shared.levels_file)
    sequence = drive.sequence
    if not learn:
        predictor = make_stream(cfg, model, has_poses=sequence.poses is not None)
    if sequence.poses is not None:
        sequence.require_poses(drive.chosen)  # a scan beyond the poses' span: refused up front
    out.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, out)
    if learn:
        predictor = outputs_learning(cfg, model, sequence, out)
    mosaic = LevelMosaic(cfg.grid.cell_size) if global_map else None
    where = StreamOutputs(out, cfg.stream.map_frame, png_every, mosaic)
    with sigterm_interrupts(learn):
        log = stream_drive(cfg, drive, predictor, where, extra, realtime, shared.quiet)
    report(log, predictor.description, out, extra, learn)


def check_options(
    png_every: int, port: int, foxglove_wait: float, model: Path | None, learn: bool
) -> None:
    """One line for an option out of its range, or for neither --model nor --learn."""
    from terracld.errors import ConfigError

    if png_every < 0:
        raise typer.BadParameter("must be >= 0", param_hint="--png-every")
    if not 0 <= port <= 65535:
        raise typer.BadParameter("must lie in [0, 65535]", param_hint="--port")
    if foxglove_wait < 0:
        raise typer.BadParameter("must be >= 0", param_hint="--foxglove-wait")
    if model is None and not learn:
        raise ConfigError("--model: required (or --learn, which learns while driving)")


def stream_config(shared: Shared, model: Path | None):
    """The resolved configuration, with the settings ``model`` fixes (its run's config.yaml)."""
    from terracld.learning.model_settings import with_model_settings

    cfg = shared.resolve()
    if model is not None:
        require_model_file(model)
    if model is not None:
        cfg = with_model_settings(cfg, model)
    return cfg


@dataclass(frozen=True)
class ExtraOutputs:
    """The outputs beside the export: a ROS 2 bag, Foxglove live and its MCAP file."""

    bag: Path | None
    foxglove: bool
    port: int  # --foxglove's, 0: any free one
    wait_s: float  # for a Foxglove client before the first frame
    mcap: Path | None


def check_targets(out: Path, extra: ExtraOutputs, replace: bool) -> None:
    """One line for an output path that cannot be written, before anything is."""
    from terracld.cli.common import require_folder
    from terracld.errors import InputError

    require_folder(out)
    if extra.bag is not None:
        from terracld.stream.rosbag_out import check_bag_target

        check_bag_target(extra.bag, replace)
    mcap = extra.mcap
    if mcap is not None and mcap.is_dir():
        raise InputError(mcap, "is a folder; --foxglove-mcap takes a file name")
    if mcap is not None and mcap.exists() and not replace:
        raise InputError(mcap, "exists; --replace overwrites it")


@dataclass(frozen=True)
class Drive:
    """The sequence streamed and its chosen frames, in the drive's order."""

    sequence: Any  # a terracld.data SequenceReader
    chosen: list[int]


def open_drive(
    cfg, data: Path, seq: str | None, frames: str, learn: bool, model: Path | None, levels_file
) -> Drive:
    """The sequence and its chosen frames (with --learn, each with its pose); the levels file
    checked against the model's K; torch's threads set."""
    from terracld.data.selection import parse_selection
    from terracld.learning.inputs import open_sequence

    if cfg.stream.threads:
        import torch

        torch.set_num_threads(cfg.stream.threads)
    sequence = open_sequence(cfg, data, seq)
    if levels_file is not None:
        from terracld.levels.file import read_levels_file

        read_levels_file(levels_file, model_classes(model) if model else cfg.learning.k)
    chosen = parse_selection(frames, sequence.indices)
    if learn:
        sequence.require_poses(chosen)  # the labels come from the drive's own poses
    return Drive(sequence, chosen)


def stream_drive(
    cfg, drive: Drive, predictor, where, extra: ExtraOutputs, realtime: bool, quiet: bool
):
    """``run_stream`` with the extra outputs open and a live progress line; the map stream is
    finished however the drive ends."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from terracld.stream.session import run_stream

    with (
        ExitStack() as outputs,
        Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[status]}"),
            console=Console(stderr=True),
            disable=quiet,
        ) as progress,
    ):
        sinks = open_sinks(outputs, cfg, extra)
        chosen = drive.chosen
        task = progress.add_task(f"streaming {drive.sequence.name}", total=len(chosen), status="")

        def advance(result, log) -> None:
            total = sum(result.timings.values())
            status = f"{log.achieved_hz:5.1f} Hz · frame {result.frame} · {total:4.0f} ms"
            progress.update(task, advance=1, status=status)

        try:
            return run_stream(
                drive.sequence, predictor, chosen, where, cfg.stream.rate, sinks, realtime, advance
            )
        finally:
            progress.stop()
            predictor.finish()


@contextmanager
def sigterm_interrupts(active: bool) -> Iterator[None]:
    """While ``active``, SIGTERM ends the drive as Ctrl-C does (KeyboardInterrupt in the main
    thread), so that the map stream is finished: with --learn, the learner's final round."""
    if not active or threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def report(log, description: str, out: Path, extra: ExtraOutputs, learn: bool) -> None:
    """The latency table and what was written."""
    from rich.console import Console

    Console().print(latency_table(log.summary(), description))
    Console().print(f"wrote {log.frames} maps to {out} (latency.json, docs/stream.md)")
    for path in (extra.bag, extra.mcap):
        if path is not None:
            Console().print(f"wrote {path}")
    if learn:
        from terracld.stream.learner import LEARN_DIR, SNAPSHOTS_FILE

        listing = out / LEARN_DIR / SNAPSHOTS_FILE
        count = len(json.loads(listing.read_text())) if listing.is_file() else 0
        Console().print(f"the learner published {count} snapshots: {listing}")


def outputs_learning(cfg, model: Path | None, sequence, out: Path):
    """The learning stream of ``--learn`` and its learner's process (started)."""
    from terracld.errors import ConfigError
    from terracld.learning.predictor import Predictor
    from terracld.mapping.feed import terrain_kwargs
    from terracld.mapping.models import make_terrain_model
    from terracld.stream.learner import loop_stride
    from terracld.stream.link import LearnerLink
    from terracld.stream.live import LearningStream
    from terracld.stream.predictor import student_for
    from terracld.stream.sinks import frame_stamps_ns

    stride = cfg.learn.dense_stride
    if stride is not None and not 1 <= stride <= cfg.patch.m:
        raise ConfigError(f"learn.dense_stride must lie in [1, M={cfg.patch.m}], got {stride}")
    prior, prior_student = None, None
    if model is not None:
        prior = Predictor.load(model, cfg, loop_stride(cfg))
        prior_student = student_for(cfg, model, prior.record)
    terrain = make_terrain_model(cfg.terrain.kind, **terrain_kwargs(cfg))
    if prior is not None:
        prior.check_channels(terrain.channels, model)
    stamps = {i: t * 1e-9 for i, t in frame_stamps_ns(sequence, cfg.stream.rate).items()}
    link = LearnerLink(cfg, out, model)
    echo = lambda line: typer.echo(line, err=True)  # noqa: E731
    return LearningStream(terrain, cfg, link, out, stamps, prior, prior_student, on_event=echo)


def open_sinks(outputs: ExitStack, cfg, extra: ExtraOutputs) -> list:
    """The stream's extra outputs, entered on ``outputs``; prints the Foxglove server's URL."""
    sinks = []
    frames = {"map_frame": cfg.stream.map_frame}
    t_body_lidar = cfg.vehicle.body_to_lidar()
    if extra.bag is not None:
        from terracld.stream.rosbag_out import BagSink

        bag_frames = {**frames, "odom_frame": cfg.stream.odom_frame}
        sinks.append(outputs.enter_context(BagSink(extra.bag, t_body_lidar, bag_frames)))
    if extra.foxglove or extra.mcap is not None:
        from terracld.stream.foxglove_out import FoxgloveMessages, FoxgloveSink

        v = cfg.vehicle
        box = (v.length, v.width, float(v.lidar_xyz[2]))  # up to the LiDAR
        messages = FoxgloveMessages(t_body_lidar, box, **frames)
        port = extra.port if extra.foxglove else None
        sink = outputs.enter_context(FoxgloveSink(messages, port, extra.mcap))
        sinks.append(sink)
        if extra.foxglove:
            typer.echo(f"foxglove: ws://127.0.0.1:{sink.port} (open it in Foxglove)", err=True)
            wait_s = extra.wait_s
            if wait_s > 0 and not sink.wait_for_client(wait_s):
                typer.echo(f"foxglove: no client after {wait_s:g} s, streaming anyway", err=True)
    return sinks


def latency_table(summary: dict, predictor: str):
    """A rich table: median, p95, p99 and max ms per stage, the achieved rate and the verdict."""
    from rich.table import Table

    period = summary["lidar_period_ms"]
    verdict = (
        "keeps up"
        if summary["keeps_up"]
        else "does NOT keep up"
        + (
            "; a coarser learn.dense_stride, or a quieter computer"
            if predictor.startswith("learning")
            else "; `terracld distill` writes a student beside model.pt that does"
            if "student" not in predictor
            else "; fewer frames (--frames) or a quieter computer"
        )
    )
    table = Table(
        title=f"stream latency, {summary['frames']} frames, {predictor}",
        caption=(
            f"achieved {summary['achieved_hz']:.1f} Hz against the LiDAR's "
            f"{summary['lidar_rate_hz']:g} Hz: {verdict} "
            f"({summary['frames_over_period']} frames over {period:.0f} ms)"
        ),
    )
    table.add_column("stage")
    table.add_column("median ms", justify="right")
    table.add_column("p95 ms", justify="right")
    table.add_column("p99 ms", justify="right")
    table.add_column("max ms", justify="right")
    table.add_column("median / period", justify="right")
    for stage, row in summary["stages"].items():
        table.add_row(
            stage,
            f"{row['median_ms']:.1f}",
            f"{row['p95_ms']:.1f}",
            f"{row.get('p99_ms', float('nan')):.1f}",
            f"{row.get('max_ms', float('nan')):.1f}",
            f"{row['median_ms'] / period:.2f}",
        )
    return table
