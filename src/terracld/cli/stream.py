"""``terracld stream``: predict frame by frame as on the vehicle, export maps, report latency."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import ConfigOption, QuietOption, ReaderOption, SetOption


def stream(
    data: Annotated[
        Path, typer.Argument(help="Dataset root, sequence folder, ROS 1/2 bag or MCAP file.")
    ],
    model: Annotated[Path, typer.Option("--model", "-m", help="model.pt of a training run.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("stream"),
    seq: Annotated[str | None, typer.Option("--seq", "-s", help="Sequence.")] = None,
    frames: Annotated[
        str, typer.Option("--frames", "-f", help="Frames: all, 0-49, 0:2000:40, 1,5,9.")
    ] = "all",
    png_every: Annotated[
        int, typer.Option("--png-every", help="PNG + map_server YAML of every N-th map (0: none).")
    ] = 10,
    global_map: Annotated[
        bool, typer.Option("--global-map", help="Also write the accumulated world-frame map.")
    ] = False,
    reader: ReaderOption = None,
    config: ConfigOption = None,
    set_: SetOption = None,
    quiet: QuietOption = False,
) -> None:
    """Write OUT/P_NNNNNN.npz per frame, png/, latency.json; print per-stage latency.

    Export format (world frame, resolution, origin; loading in Python and ROS): docs/stream.md.
    Dense stride: stream.dense_stride (patch.dense_stride when null).
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from terracld.cli.common import resolve_config, setup_logging
    from terracld.config import write_resolved_config
    from terracld.data.selection import parse_selection
    from terracld.errors import InputError
    from terracld.learning.inputs import open_sequence
    from terracld.stream.mosaic import LevelMosaic
    from terracld.stream.runner import make_stream
    from terracld.stream.session import run_stream

    setup_logging()
    if png_every < 0:
        raise typer.BadParameter("must be >= 0", param_hint="--png-every")
    cfg = resolve_config(config, set_, reader)
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    if cfg.stream.threads:
        import torch

        torch.set_num_threads(cfg.stream.threads)
    sequence = open_sequence(cfg, data, seq)
    predictor = make_stream(cfg, model, has_poses=sequence.poses is not None)
    chosen = parse_selection(frames, sequence.indices)
    out.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, out)
    mosaic = LevelMosaic(cfg.grid.cell_size, cfg.stream.global_radius) if global_map else None
    stride = predictor.predict_config.patch.dense_stride
    err = Console(stderr=True)
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        console=err,
        disable=quiet,
    ) as progress:
        task = progress.add_task(f"streaming {sequence.name}", total=len(chosen), status="")

        def advance(result, log) -> None:
            total = sum(result.timings.values())
            status = f"{log.achieved_hz:5.1f} Hz · frame {result.frame} · {total:4.0f} ms"
            progress.update(task, advance=1, status=status)

        log = run_stream(
            sequence,
            predictor,
            chosen,
            out,
            cfg.stream.rate,
            cfg.stream.frame_id,
            png_every,
            mosaic,
            on_frame=advance,
        )
    Console().print(latency_table(log.summary(), stride))
    Console().print(f"wrote {log.frames} maps to {out} (latency.json, docs/stream.md)")


def latency_table(summary: dict, stride: int):
    """A rich table: median and p95 ms per stage, the achieved rate and the verdict."""
    from rich.table import Table

    period = summary["lidar_period_ms"]
    verdict = "keeps up" if summary["keeps_up"] else "does NOT keep up"
    table = Table(
        title=f"stream latency, {summary['frames']} frames, dense stride {stride}",
        caption=(
            f"achieved {summary['achieved_hz']:.1f} Hz against the LiDAR's "
            f"{summary['lidar_rate_hz']:g} Hz: {verdict} "
            f"({summary['frames_over_period']} frames over {period:.0f} ms)"
        ),
    )
    table.add_column("stage")
    table.add_column("median ms", justify="right")
    table.add_column("p95 ms", justify="right")
    table.add_column("median / period", justify="right")
    for stage, row in summary["stages"].items():
        table.add_row(
            stage,
            f"{row['median_ms']:.1f}",
            f"{row['p95_ms']:.1f}",
            f"{row['median_ms'] / period:.2f}",
        )
    return table
