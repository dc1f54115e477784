"""``terracld convert``: write a recording (ROS bag, MCAP, any readable layout) as RELLIS-3D."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import Shared, shared_options


@shared_options()
def convert(
    data: Annotated[Path, typer.Argument(help="A ROS 1 bag, ROS 2 bag folder, MCAP file, ...")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output dataset root.")],
    seq: Annotated[
        list[str] | None, typer.Option("--seq", "-s", help="Sequence(s); default all.")
    ] = None,
    frames: Annotated[str, typer.Option("--frames", "-f", help="Frames: all, 0-49, ...")] = "all",
    shared: Shared = Shared(),
) -> None:
    """Write each sequence as OUT/NNNNN/ in the RELLIS-3D layout (scans, labels, poses.txt)."""
    from rich.progress import track

    from terracld.cli.common import open_data, require_folder, setup_logging
    from terracld.config import write_resolved_config
    from terracld.data.convert import convert_sequence
    from terracld.errors import InputError
    from terracld.io import own_output

    setup_logging()
    cfg = shared.resolve()
    dataset = open_data(data, cfg)
    require_folder(out)
    for k, name in enumerate(seq or dataset.sequences()):
        target = out / f"{k:05d}"
        if (target / "os1_cloud_node_kitti_bin").exists():
            raise InputError(target, "already holds scans; choose another --out")

        def bar(it, name=name):
            quiet = shared.quiet
            return it if quiet else track(it, description=f"converting {name}", transient=True)

        with own_output(target, "convert"):  # INCOMPLETE until its poses are written
            n = convert_sequence(dataset.sequence(name), target, frames, bar)
        typer.echo(f"{name}: {n} frames -> {target}")
    write_resolved_config(cfg, out)
