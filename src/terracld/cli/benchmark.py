"""``terracld benchmark``: every method on every simulated world, one table."""

from __future__ import annotations

from pathlib import Path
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
    real: Annotated[
        Path | None,
        typer.Option(
            "--real",
            help="Real labelled drives (SemanticKITTI layout) instead of the simulated worlds: "
            "one experiment over --train-seq, --val-seq, --test-seq; platform "
            "configs/kitti.yaml unless --config names another.",
        ),
    ] = None,
    train_seq: Annotated[
        str, typer.Option("--train-seq", help="With --real: training sequences.")
    ] = "00-05",
    val_seq: Annotated[
        str, typer.Option("--val-seq", help="With --real: validation sequences.")
    ] = "06-07",
    test_seq: Annotated[
        str, typer.Option("--test-seq", help="With --real: test sequences.")
    ] = "08-10",
    sim_model: Annotated[
        Path | None,
        typer.Option(
            "--sim-model",
            help="With --real: a model trained elsewhere (terracld demo's "
            "DIR/experiment/runs/cld/model.pt), applied unchanged to the test scans.",
        ),
    ] = None,
    shared: Shared = Shared(),
) -> None:
    """Simulate meadow, gobi and hills (training, validation and test routes), run ours, the
    rule-based and ORDAE-style baselines and the supervised upper bound on each world's test
    route with the oracle diagnostic; write OUT/benchmark.md and OUT/benchmark.json.

    Each world's data go to OUT/WORLD/data, each run to OUT/WORLD/METHOD (its own report.md);
    a finished run with the same settings is reused, so an interrupted benchmark resumes.
    --worlds checks runs the worlds of sim/worlds/checks.yaml instead: other terrain, sensors
    and vehicles, each with its own seed, routes, frames, vehicle and class table.

    --real DATA runs the same methods on real labelled drives instead (docs/real-data.md):
    OUT/experiment (its report.html with the maps and the oracle table), OUT/real_benchmark.md
    and OUT/real_benchmark.json.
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
    if real is not None:
        real_benchmark(
            real, out, methods, train_seq, val_seq, test_seq, val_frames, test_frames,
            sim_model, shared,
        )  # fmt: skip
        return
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


def real_benchmark(
    data: Path,
    out: Path,
    methods: str,
    train_seq: str,
    val_seq: str,
    test_seq: str,
    val_frames: str | None,
    test_frames: str | None,
    sim_model: Path | None,
    shared: Shared,
) -> None:
    """``benchmark --real``: the experiment on real drives and its table (one line a row)."""
    from terracld.cli.demo import checkout_root
    from terracld.cli.experiment import rich_progress
    from terracld.config import load_config
    from terracld.errors import ConfigError, InputError
    from terracld.experiment.methods import METHOD_NAMES
    from terracld.experiment.real_benchmark import row_name, run_real_benchmark
    from terracld.experiment.split import Split

    if not data.is_dir():
        raise InputError(data, "--real: folder not found")
    if sim_model is not None and not sim_model.is_file():
        raise InputError(sim_model, "--sim-model: model file not found")
    chosen = [m.strip() for m in methods.split(",") if m.strip()]
    bad = [n for n in chosen if n not in METHOD_NAMES]
    if bad or not chosen:
        raise ConfigError(
            f"--methods: unknown method {bad[:1]!r}; known: {', '.join(METHOD_NAMES)}"
        )
    config = shared.config
    if config is None:
        root = checkout_root()
        config = None if root is None else root / "configs" / "kitti.yaml"
        if config is None or not config.is_file():
            raise ConfigError("--real: name the platform with --config (e.g. configs/kitti.yaml)")
        typer.echo(f"platform: {config}")
    cfg = load_config(config, ["distill.with_training=false", *(shared.set_ or [])])
    split = Split.of(train_seq, test_seq, val_seq, None, val_frames or "all", test_frames or "all")
    bench = run_real_benchmark(
        cfg, data, split, chosen, out, sim_model, rich_progress(shared.quiet), typer.echo
    )
    for name, r in bench.rows.items():
        typer.echo(
            f"{row_name(name):>52}: PA {r['pa']:.4f}  mIoU {r['miou']:.4f}  "
            f"risky IoU {r['iou']['risky']:.4f}  coverage {r['coverage']:.3f}"
        )
    for key, value in bench.ratios().items():
        typer.echo(f"{key}: {value:.4f}")
    typer.echo(f"table: {out / 'real_benchmark.md'}; report: {out / 'experiment' / 'report.html'}")
