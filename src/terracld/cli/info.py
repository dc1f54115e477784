"""``terracld info``: what a dataset holds."""

from __future__ import annotations

from typing import Annotated

import typer

from terracld.cli.common import DataArgument, Shared, shared_options


@shared_options()
def info(
    data: DataArgument,
    seq: Annotated[
        list[str] | None, typer.Option("--seq", "-s", help="Sequence(s) to describe; default all.")
    ] = None,
    frames: Annotated[
        str, typer.Option("--frames", "-f", help="Frames to read: all, 0-49, 0:2000:40, 1,5,9.")
    ] = "all",
    per_frame: Annotated[
        bool | None,
        typer.Option(
            "--per-frame/--no-per-frame",
            help="A class histogram per frame (default: when at most 10 frames are read).",
        ),
    ] = None,
    shared: Shared = Shared(),
) -> None:
    """Sequences, frame counts, points a frame, label histograms, and the route of the poses."""
    from rich.console import Console

    from terracld.cli.common import open_data, setup_logging
    from terracld.data.summary import summarise_sequence

    setup_logging()
    cfg = shared.resolve()
    dataset = open_data(data, cfg)
    console = Console()
    names = seq or dataset.sequences()
    for name in names:
        summary = summarise_sequence(dataset, name, frames, progress=not shared.quiet)
        show = per_frame if per_frame is not None else len(summary.frames) <= 10
        render_summary(console, summary, per_frame=show)


def render_summary(console, summary, per_frame: bool) -> None:
    """Print one sequence's summary as rich tables."""
    from rich.table import Table

    frames = summary.frames
    head = Table(title=f"sequence {summary.name}  ({summary.path})", show_header=False)
    head.add_row("frames", str(summary.n_frames))
    head.add_row("frames read", str(len(frames)))
    if frames:
        raw = [f.n_raw for f in frames]
        valid = [f.n_valid for f in frames]
        pad = sum(f.n_padding for f in frames) / max(sum(raw), 1)
        head.add_row("points a frame (rows)", _span(raw))
        head.add_row("valid points a frame", _span(valid))
        head.add_row("padding (no return)", f"{100 * pad:.1f} %")
        nonfinite = sum(f.n_nonfinite for f in frames)
        if nonfinite:
            head.add_row("NaN / inf points dropped", str(nonfinite))
    head.add_row("labels", "yes" if summary.has_labels else "no")
    if summary.has_poses:
        head.add_row("poses", f"yes, route {summary.route_length:.1f} m")
        if summary.path_after:
            head.add_row(
                "poses past the last scan",
                f"{summary.path_after}, {summary.route_after:.1f} m on (the vehicle's later "
                "path; they label the cells they cross: labels.after_last_scan)",
            )
    else:
        head.add_row("poses", "no poses.txt")
    console.print(head)
    if not summary.has_labels or not frames:
        return
    total = summary.total_histogram()
    table = Table(title=f"class histogram (points), sequence {summary.name}")
    table.add_column("class")
    columns = [f for f in frames] if per_frame else []
    for f in columns:
        table.add_column(f"{f.index:06d}", justify="right")
    table.add_column("total", justify="right")
    table.add_column("share", justify="right")
    grand = max(sum(total.values()), 1)
    for name, n in total.items():
        cells = [str((f.histogram or {}).get(name, 0)) for f in columns]
        table.add_row(name, *cells, str(n), f"{100 * n / grand:.1f} %")
    console.print(table)


def _span(values: list[int]) -> str:
    lo, hi = min(values), max(values)
    mean = sum(values) / len(values)
    return str(lo) if lo == hi else f"{mean:.0f} (min {lo}, max {hi})"
