"""``terracld demo``: the README's main job, end to end on the built-in synthetic world.

1. Simulate a world (meadow by default) with a training, a validation and a test route
   (reused when ``OUT/data`` already holds the same simulation).
2. Run the experiment for our method and the two baselines, scored with the world's
   ground-truth class table (``sim/worlds/WORLD.yaml``): terrain models, labels from the
   training drive, training, choices and scores on the validation route (every 15th frame),
   prediction on the test route, ground truth, PA / mIoU.
3. Write ``OUT/experiment/report.md`` and ``report.html`` (tables, maps, t-SNE, config) and
   summarise the bundled real RELLIS-3D frames.
4. Apply our method's model to the real labelled SemanticKITTI scans beside the checkout (a
   sim-to-real check, not a benchmark), score them and add their section to the report.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from terracld.cli.common import (
    OutOption,
    Shared,
    StudentOption,
    shared_options,
    student_overrides,
)
from terracld.cli.experiment import AblationOption, echo_student

if TYPE_CHECKING:
    from rich.console import Console

    from terracld.config import TerraConfig
    from terracld.evaluation.metrics import Scores
    from terracld.experiment.protocol import Progress


def checkout_root() -> Path | None:
    """The checkout of this repository that this file lies in (its ``pyproject.toml``)."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "pyproject.toml").exists():
            return parent
    return None


def beside_checkout(env_var: str, folder: str) -> Path | None:
    """``$env_var``, else ``../shared/data/folder`` beside the checkout where it exists."""
    import os

    env = os.environ.get(env_var)
    if env:
        return Path(env)
    for parent in Path(__file__).resolve().parents:
        candidate = parent.parent / "shared" / "data" / folder
        if (parent / "pyproject.toml").exists() and candidate.is_dir():
            return candidate
    return None


def default_real_data() -> Path | None:
    """The bundled real RELLIS-3D frames: $TERRACLD_REAL_DATA, else ../shared/data beside a
    checkout of this repository."""
    return beside_checkout("TERRACLD_REAL_DATA", "rellis3d-examples")


def default_real_kitti() -> Path | None:
    """The real labelled SemanticKITTI scans: $TERRACLD_REAL_KITTI, else
    ../shared/data/semantickitti-01-labelled beside a checkout of this repository."""
    return beside_checkout("TERRACLD_REAL_KITTI", "semantickitti-01-labelled")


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
    real_kitti: Annotated[
        Path | None,
        typer.Option(
            help="Labelled SemanticKITTI scans for the sim-to-real check (default: "
            "../shared/data/semantickitti-01-labelled, or $TERRACLD_REAL_KITTI)."
        ),
    ] = None,
    ablation: AblationOption = None,
    student: StudentOption = True,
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
    from terracld.experiment.split import Split
    from terracld.sim.worlds import world_config

    setup_logging()
    console = Console()
    require_folder(out)
    if world not in ("meadow", "gobi", "hills"):
        raise ConfigError(f"--world {world!r}: expected meadow, gobi or hills")
    base = world_config(world)  # the world's GT table
    cfg = load_config(shared.config, [*(shared.set_ or []), *student_overrides(student)], base=base)
    if ablation is not None:
        read_ablation(ablation)  # a wrong folder fails now, not after the simulation
    if real_data is not None and not real_data.is_dir():
        raise InputError(real_data, "--real-data: folder not found")
    if real_kitti is not None and not real_kitti.is_dir():
        raise InputError(real_kitti, "--real-kitti: folder not found")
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
        Split.of("00000", "00002", "00001", val_frames=val_frames, test_frames=test_frames),
        names,
        out / "experiment",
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
    echo_student(metrics, out / "experiment")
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
    real_kitti_step(
        console,
        out / "experiment",
        cfg,
        names,
        real_kitti or default_real_kitti(),
        f"the simulated {world} world's training route 00000",
        rich_progress(shared.quiet),
    )
    console.print(
        f"report: {out / 'experiment' / 'report.html'} (and report.md)  "
        f"({time.perf_counter() - start:.0f} s)"
    )


def real_kitti_step(
    console: Console,
    experiment: Path,
    cfg: TerraConfig,
    methods: list[str],
    source: Path | None,
    trained_on: str,
    progress: Progress,
) -> None:
    """Step 4: our method's model on the real labelled scans at ``source``, scored on the
    console and added to ``experiment/report.md`` (and ``.html``); skipped with one line where
    the scans, the model or the KITTI platform preset are missing, or the check cannot run."""
    from terracld.config import load_config
    from terracld.errors import TerraError
    from terracld.experiment.real_check import real_check_section, run_real_check
    from terracld.experiment.report import add_section

    if source is None or not source.is_dir():  # the demo needs no real data to run
        console.print(
            "4. skipped: no labelled SemanticKITTI scans at "
            f"{source or '../shared/data/semantickitti-01-labelled'} "
            "(--real-kitti DIR or $TERRACLD_REAL_KITTI)"
        )
        return
    if "cld" not in methods:
        console.print("4. skipped: cld is not among --methods (the check applies its model)")
        return
    root = checkout_root()
    preset = None if root is None else root / "configs" / "kitti.yaml"
    if preset is None or not preset.is_file():
        console.print("4. skipped: no configs/kitti.yaml (the KITTI car) in this checkout")
        return
    console.rule(f"4. sim-to-real check (not a benchmark): the real labelled scans in {source}")
    # the recording's platform; how our method predicts and levels is the experiment's
    ours = cfg.model_dump(mode="json")
    platform = load_config(preset, base={s: ours[s] for s in ("patch", "levels")})
    try:
        check = run_real_check(
            experiment / "runs" / "cld" / "model.pt",
            source,
            experiment,
            platform,
            progress=progress,
        )
    except TerraError as exc:
        console.print(f"4. skipped: {exc}", markup=False)
        return
    for f in check.frames:
        console.print(f"  real scan {f.index:06d}: {_scores(f.scores)}")
    console.print(
        f"  all {len(check.frames)} real scans of {check.sequence}: {_scores(check.total)}  "
        f"(picture: {experiment / check.picture})"
    )
    add_section(
        experiment / "report.md",
        real_check_section(check, trained_on, "the KITTI car, configs/kitti.yaml"),
    )


def _scores(s: Scores) -> str:
    return f"PA {s.pa:.4f}  mIoU {s.miou:.4f}  coverage {s.coverage:.3f}"
