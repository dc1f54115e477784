"""``terracld convert``: write a recording (ROS bag, MCAP, any readable layout) as RELLIS-3D."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import ConfigOption, QuietOption, ReaderOption, SetOption


def convert(
    data: Annotated[Path, typer.Argument(help="A ROS 1 bag, ROS 2 bag folder, MCAP file, ...")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output dataset root.")],
    seq: Annotated[
        list[str] | None, typer.Option("--seq", "-s", help="Sequence(s); default all.")
    ] = None,
    frames: Annotated[str, typer.Option("--frames", "-f", help="Frames: all, 0-49, ...")] = "all",
    reader: ReaderOption = None,
    config: ConfigOption = None,
    set_: SetOption = None,
    quiet: QuietOption = False,
) -> None:
    """Write each sequence as OUT/NNNNN/ in the RELLIS-3D layout (scans, labels, poses.txt)."""
    from rich.progress import track

    from terracld.cli.common import resolve_config, setup_logging
    from terracld.config import write_resolved_config
    from terracld.data.convert import convert_sequence
    from terracld.data.factory import open_from_config
    from terracld.errors import InputError
    from terracld.io import own_output

    setup_logging()
    cfg = resolve_config(config, set_, reader)
    dataset = open_from_config(data, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    for k, name in enumerate(seq or dataset.sequences()):
        target = out / f"{k:05d}"
        if (target / "os1_cloud_node_kitti_bin").exists():
            raise InputError(target, "already holds scans; choose another --out")

        def bar(it, name=name):
            return it if quiet else track(it, description=f"converting {name}", transient=True)

        with own_output(target, "convert"):  # INCOMPLETE until its poses are written
            n = convert_sequence(dataset.sequence(name), target, frames, bar)
        typer.echo(f"{name}: {n} frames -> {target}")
    write_resolved_config(cfg, out)
