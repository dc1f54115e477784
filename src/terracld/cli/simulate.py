"""``terracld simulate``: a synthetic off-road world and LiDAR drive in the RELLIS-3D layout."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def simulate(
    out: Annotated[Path, typer.Option("--out", help="Output folder (RELLIS-3D layout).")],
    world: Annotated[
        str | None, typer.Option("--world", help="World style: meadow, gobi or hills.")
    ] = None,
    seed: Annotated[
        int | None, typer.Option("--seed", help="Seed of world, routes, scans.")
    ] = None,
    frames: Annotated[int | None, typer.Option("--frames", help="Scans per sequence.")] = None,
    sequences: Annotated[
        int | None,
        typer.Option(
            "--sequences",
            help="Routes, each on its own ground: 00000 trains, 00001 validates, the rest test"
            " (default 3; with 2, 00001 tests).",
        ),
    ] = None,
    columns: Annotated[
        int | None, typer.Option("--columns", help="LiDAR columns (1024 or 2048).")
    ] = None,
    pose_noise: Annotated[
        bool | None,
        typer.Option("--pose-noise/--no-pose-noise", help="Noise and drift in poses.txt."),
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="YAML simulator config (SimConfig).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Simulate a world, drive routes through it and write LiDAR scans as RELLIS-3D.

    Options given here override the --config file. Writes OUT/00000 (training route),
    OUT/00001 (validation), OUT/00002 (test), OUT/truth/, OUT/world.png, OUT/scan.png,
    OUT/sim_config.yaml and OUT/world_config.yaml (the world's ground-truth class table, for
    `terracld experiment --config`).
    """
    from terracld.errors import ConfigError, InputError
    from terracld.sim.config import load_sim_config
    from terracld.sim.simulate import simulate_dataset

    if world is not None and world not in ("meadow", "gobi", "hills"):
        raise ConfigError(f"--world {world!r}: expected meadow, gobi or hills")
    for name, value in (("--frames", frames), ("--sequences", sequences), ("--columns", columns)):
        if value is not None and value < 1:
            raise ConfigError(f"{name} must be >= 1, got {value}")
    if out.exists() and not out.is_dir():
        raise InputError(out, "is a file; the simulator writes a folder here")
    overrides: dict[str, object] = {}
    if seed is not None:
        overrides["seed"] = seed
    if frames is not None:
        overrides["frames"] = frames
    if sequences is not None:
        overrides["sequences"] = sequences
    if world is not None:
        overrides["world"] = {"style": world}
    if columns is not None:
        overrides["lidar"] = {"columns": columns}
    if pose_noise is not None:
        overrides["pose_noise"] = {"enabled": pose_noise}
    sim_config = load_sim_config(config, **overrides)
    path = simulate_dataset(sim_config, out, progress=not quiet)
    typer.echo(f"wrote {sim_config.sequences} sequence(s) of {sim_config.frames} scans to {path}")
