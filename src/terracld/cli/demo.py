"""``terracld demo``: the README's main job, end to end on what exists."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import QuietOption


def default_real_data() -> Path | None:
    """The bundled real RELLIS-3D frames: $TERRACLD_REAL_DATA, else ../shared/data beside a
    checkout of this repository."""
    import os

    env = os.environ.get("TERRACLD_REAL_DATA")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent.parent / "shared" / "data" / "rellis3d-examples"
        if (parent / "pyproject.toml").exists() and candidate.is_dir():
            return candidate
    return None


def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("runs/demo"),
    real_data: Annotated[
        Path | None,
        typer.Option(help="RELLIS-3D frames to summarise (default: the bundled examples)."),
    ] = None,
    quiet: QuietOption = False,
) -> None:
    """Run the pipeline end to end on the built-in data and write the results to OUT."""
    from rich.console import Console

    from terracld.cli.common import setup_logging
    from terracld.cli.info import render_summary
    from terracld.config import load_config, write_resolved_config
    from terracld.data import open_dataset
    from terracld.data.summary import summarise_sequence
    from terracld.errors import InputError

    setup_logging()
    console = Console()
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    write_resolved_config(load_config(), out)
    source = real_data or default_real_data()
    if source is None:
        console.print("[yellow]no real RELLIS-3D frames found (set TERRACLD_REAL_DATA); skipped")
    else:
        console.rule(f"real RELLIS-3D frames: {source}")
        dataset = open_dataset(source, reader="rellis3d")
        for name in dataset.sequences():
            summary = summarise_sequence(dataset, name, progress=not quiet)
            render_summary(console, summary, per_frame=len(summary.frames) <= 10)
    console.print(f"demo outputs in {out}")
