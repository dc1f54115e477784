"""``terracld benchmark``: every method on every simulated world, one table."""

from __future__ import annotations

from typing import Annotated

import typer

from terracld.cli.common import OutOption, Shared, shared_options


@shared_options(reader=False)
def benchmark(
    out: OutOption,
    worlds: Annotated[
        str,
        typer.Option(
            "--worlds",
            help="Comma-separated: meadow, gobi, hills; the check worlds bushy, check2 ... "
            "check8 (src/terracld/sim/worlds/checks.yaml); checks (all eight); all (all eleven).",
        ),
    ] = "meadow,gobi,hills",
    methods: Annotated[
        str,
        typer.Option(
            "--methods", help="Comma-separated: cld, rule, ordae, supervised, supervised_net."
        ),
    ] = "cld,rule,ordae,supervised",
    seed: Annotated[
        int,
        typer.Option(help="Seed of the worlds, routes and scans (added to a check world's own)."),
    ] = 0,
    frames: Annotated[
        int | None, typer.Option(help="Scans a route (default 300; a check world its own).")
    ] = None,
    columns: Annotated[
        int | None, typer.Option(help="LiDAR columns (default 1024; a check world its own).")
    ] = None,
    val_frames: Annotated[
        str | None,
        typer.Option(
            "--val-frames", help="Validation frames (default every 15th; a check world its own)."
        ),
    ] = None,
    test_frames: Annotated[
        str | None,
        typer.Option(
            "--test-frames", help="Test frames (default every 3rd; a check world its own)."
        ),
    ] = None,
    quick: Annotated[
        bool,
        typer.Option("--quick", help="Smoke settings: tiny worlds and model, in about a minute."),
    ] = False,
    shared: Shared = Shared(),
) -> None:
    """Simulate meadow, gobi and hills (training, validation and test routes), run ours, the
    rule-based and ORDAE-style baselines and the supervised upper bound on each world's test
    route with the oracle diagnostic; write OUT/benchmark.md and OUT/benchmark.json.

    Each world's data go to OUT/WORLD/data, each run to OUT/WORLD/METHOD (its own report.md);
    a finished run with the same settings is reused, so an interrupted benchmark resumes.
    --worlds checks runs the worlds of sim/worlds/checks.yaml instead: other terrain, sensors
    and vehicles, each with its own seed, routes, frames, vehicle and class table.
    """
    from dataclasses import replace

    from terracld.cli.common import require_folder, setup_logging
    from terracld.cli.experiment import rich_progress
    from terracld.errors import ConfigError
    from terracld.experiment.benchmark import (
        QUICK,
        BenchmarkSettings,
        run_benchmark,
        world_names,
    )
    from terracld.experiment.methods import METHOD_NAMES

    setup_logging()
    require_folder(out)
    try:
        chosen_worlds = world_names(worlds)
    except ValueError as exc:
        raise ConfigError(f"--worlds: {exc}") from None
    chosen_methods = tuple(m.strip() for m in methods.split(",") if m.strip())
    bad = [n for n in chosen_methods if n not in METHOD_NAMES]
    if bad or not chosen_methods:
        raise ConfigError(
            f"--methods: unknown method {bad[:1]!r}; known: {', '.join(METHOD_NAMES)}"
        )
    for name, value in (("--frames", frames), ("--columns", columns)):
        if value is not None and value < 1:
            raise ConfigError(f"{name} must be >= 1, got {value}")
    base = QUICK if quick else BenchmarkSettings()
    given = {
        "frames": frames,
        "columns": columns,
        "val_frames": val_frames,
        "test_frames": test_frames,
    }
    settings = replace(
        base,
        worlds=chosen_worlds,
        methods=chosen_methods,
        seed=seed,
        overrides=(*base.overrides, *(shared.set_ or [])),
        **{k: v for k, v in given.items() if v is not None},
    )
    table = run_benchmark(
        out,
        settings,
        shared.config,
        progress=rich_progress(shared.quiet),
        quiet=shared.quiet,
        echo=typer.echo,
    )
    typer.echo(f"table: {out / 'benchmark.md'}  ({table['seconds']:.0f} s)")
