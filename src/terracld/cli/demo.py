"""``terracld demo``: the README's main job, end to end on the built-in synthetic world.

1. Simulate a world (meadow by default) with a training, a validation and a test route
   (reused when ``OUT/data`` already holds the same simulation).
2. Run the experiment for our method and the two baselines, scored with the world's
   ground-truth class table (``sim/worlds/WORLD.yaml``): terrain models, labels from the
   training drive, training, choices and scores on the validation route (every 15th frame),
   prediction on the test route, ground truth, PA / mIoU.
3. Write ``OUT/experiment/report.md`` and ``report.html`` (tables, maps, t-SNE, config) and
   summarise the bundled real RELLIS-3D frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import OutOption, Shared, shared_options
from terracld.cli.experiment import AblationOption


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


def simulate_once(
    out: Path,
    world: str,
    seed: int,
    frames: int,
    columns: int,
    quiet: bool,
    sequences: int = 3,
) -> Path:
    """Simulate into ``out`` unless it already holds exactly this simulation."""
    from terracld.sim.config import load_sim_config
    from terracld.sim.simulate import simulate_once as simulate

    sim = load_sim_config(
        seed=seed,
        frames=frames,
        sequences=sequences,
        world={"style": world},
        lidar={"columns": columns},
    )
    path, reused = simulate(sim, out, progress=not quiet)
    if reused:
        typer.echo(f"reusing the simulated {world} world in {out}")
    return path


@shared_options(reader=False)
def demo(
    out: OutOption = Path("runs/demo"),
    world: Annotated[str, typer.Option(help="Simulated world: meadow, gobi or hills.")] = "meadow",
    seed: Annotated[int, typer.Option(help="Seed of the world, routes and scans.")] = 0,
    frames: Annotated[int, typer.Option(help="Scans a route (10 Hz).")] = 300,
    columns: Annotated[int, typer.Option(help="LiDAR columns (1024 or 2048).")] = 1024,
    test_frames: Annotated[
        str, typer.Option("--test-frames", help="Test frames (route 00002) scored.")
    ] = "0:100000:3",
    val_frames: Annotated[
        str,
        typer.Option("--val-frames", help="Validation frames (route 00001): choices, scores."),
    ] = "0:100000:15",
    methods: Annotated[
        str, typer.Option("--methods", help="Comma-separated methods.")
    ] = "cld,rule,ordae",
    real_data: Annotated[
        Path | None,
        typer.Option(help="RELLIS-3D frames to summarise (default: the bundled examples)."),
    ] = None,
    ablation: AblationOption = None,
    shared: Shared = Shared(),
) -> None:
    """Simulate a world with training, validation and test routes, run our method and both
    baselines on it, write the report."""
    import time

    from rich.console import Console

    from terracld.cli.common import require_folder, setup_logging
    from terracld.cli.experiment import rich_progress
    from terracld.cli.info import render_summary
    from terracld.config import load_config
    from terracld.data import open_dataset
    from terracld.data.summary import summarise_sequence
    from terracld.errors import ConfigError, InputError
    from terracld.experiment.ablation import read_ablation
    from terracld.experiment.pipeline import run_experiment_command
    from terracld.sim.worlds import world_config

    setup_logging()
    console = Console()
    require_folder(out)
    if world not in ("meadow", "gobi", "hills"):
        raise ConfigError(f"--world {world!r}: expected meadow, gobi or hills")
    base = world_config(world)  # the world's GT table
    cfg = load_config(shared.config, shared.set_ or [], base=base)
    if ablation is not None:
        read_ablation(ablation)  # a wrong folder fails now, not after the simulation
    if real_data is not None and not real_data.is_dir():
        raise InputError(real_data, "--real-data: folder not found")
    start = time.perf_counter()
    console.rule(
        f"1. simulating a {world} world: training, validation and test routes of {frames} scans"
    )
    data = simulate_once(out / "data", world, seed, frames, columns, shared.quiet)
    console.rule("2. experiment: " + methods)
    names = [m.strip() for m in methods.split(",") if m.strip()]
    metrics = run_experiment_command(
        cfg,
        data,
        "00000",
        "00002",
        names,
        out / "experiment",
        val_seq="00001",
        val_frames=val_frames,
        test_frames=test_frames,
        progress=rich_progress(shared.quiet),
        title=f"terracld demo: simulated {world} world",
        ablation=ablation,
    )
    for name, m in metrics.items():
        console.print(
            f"{name:>10}: PA {m['pa']:.4f}  mIoU {m['miou']:.4f}  "
            f"coverage {m['coverage']:.3f}  ({m['frames']} test frames; validation mIoU "
            f"{m['validation']['miou']:.4f})"
        )
    source = real_data or default_real_data()
    if source is None or not source.is_dir():  # the demo needs no real data to run
        console.print(
            f"3. skipped: no real RELLIS-3D frames at {source or '../shared/data'} "
            "(--real-data DIR or $TERRACLD_REAL_DATA)"
        )
    else:
        console.rule(f"3. the real RELLIS-3D frames in {source}")
        dataset = open_dataset(source, reader="rellis3d")
        for name in dataset.sequences():
            summary = summarise_sequence(dataset, name, progress=not shared.quiet)
            render_summary(console, summary, per_frame=len(summary.frames) <= 10)
    console.print(
        f"report: {out / 'experiment' / 'report.html'} (and report.md)  "
        f"({time.perf_counter() - start:.0f} s)"
    )
