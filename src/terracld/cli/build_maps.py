"""``terracld build-maps``: feature maps F_t of a sequence's frames (paper III-A)."""

from __future__ import annotations

from typing import Annotated

import typer

from terracld.cli.common import DataArgument, OutOption, Shared, shared_options


@shared_options()
def build_maps(
    data: DataArgument,
    seq: Annotated[str, typer.Option("--seq", "-s", help="Sequence to model.")],
    out: OutOption,
    frames: Annotated[
        str, typer.Option("--frames", "-f", help="Frames to write: all, 0-49, 0:2000:40, 1,5,9.")
    ] = "all",
    kind: Annotated[
        str | None,
        typer.Option("--kind", "-k", help="Terrain model: full, s_bev or m_bev (terrain.kind)."),
    ] = None,
    png: Annotated[
        bool,
        typer.Option(
            "--png/--no-png",
            help="A PNG of the channels of every map too (matplotlib, ~2 s a map: off by default).",
        ),
    ] = False,
    compress: Annotated[
        bool | None,
        typer.Option(
            "--compress/--no-compress",
            help="Deflate the maps (terrain.compress_maps): 22 % smaller, 15-30 ms more a map.",
        ),
    ] = None,
    shared: Shared = Shared(),
) -> None:
    """Write F_t of the chosen frames: OUT/F_NNNNNN.npz (png/: --png), config.yaml, summary.json.

    F_t uses the scans up to t only. Read a map back with terracld.mapping.store.load_feature_map.
    """
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from terracld.cli.common import open_data, require_folder, setup_logging
    from terracld.data import parse_selection
    from terracld.errors import InputError
    from terracld.mapping.build import build_maps as run

    setup_logging()
    overrides = []
    if kind is not None:
        overrides.append(f"terrain.kind={kind}")
    if compress is not None:
        overrides.append(f"terrain.compress_maps={str(compress).lower()}")
    cfg = shared.resolve(*overrides)
    require_folder(out)
    if data.is_dir() and out.resolve().is_relative_to(data.resolve()):
        raise InputError(out, f"lies inside the dataset {data}; write the maps outside it")
    dataset = open_data(data, cfg)
    sequence = dataset.sequence(seq)
    chosen = parse_selection(frames, sequence.indices)
    console = Console(stderr=True)
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[written]} maps"),
        TimeRemainingColumn(),
        console=console,
        disable=shared.quiet,
    ) as progress:
        task = progress.add_task(f"{cfg.terrain.kind} {seq}", total=None, written=0)

        def start(n_feed: int) -> None:
            progress.update(task, total=n_feed)

        def advance(_frame: int, written: bool) -> None:
            n = progress.tasks[task].fields["written"] + int(written)
            progress.update(task, advance=1, written=n)

        summary = run(cfg, sequence, chosen, out, png=png, on_start=start, on_frame=advance)
    per = summary.total_s / max(len(summary.frames_written), 1)
    console.print(
        f"wrote {len(summary.frames_written)} {cfg.terrain.kind} maps to {out} "
        f"({summary.frames_fed} frames fed, {per * 1e3:.0f} ms a map written)"
    )
