"""``terracld benchmark``: one table over the simulated worlds (meadow, gobi, hills).

For each world: simulate it with a training (00000), a validation (00001) and a test route
(00002), run every method (ours, rule, ORDAE-style, the supervised upper bound) as
``terracld experiment`` does, each method into ``OUT/WORLD/METHOD``. A world's data and a
method's run are reused when their folder holds a finished run of the same settings.
``OUT/benchmark.md`` and ``OUT/benchmark.json`` gather the table.

``--worlds checks`` runs the worlds of ``sim/worlds/checks.yaml`` (other terrain, sensors and
vehicles) the same way, each with its own seed, routes, frames, vehicle and class table.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from terracld.config import TerraConfig, config_to_yaml, load_config
from terracld.io import atomic_write_text

WORLDS = ("meadow", "gobi", "hills")
METHODS = ("cld", "rule", "ordae", "supervised")
TRAIN, VAL, TEST = "00000", "00001", "00002"
# The three worlds' routes and frames; a world of checks.yaml has its own.
FRAMES, COLUMNS, VAL_FRAMES, TEST_FRAMES = 300, 1024, "0:100000:15", "0:100000:3"


@dataclass(frozen=True)
class BenchmarkSettings:
    """What a benchmark run depends on, besides the terracld configuration."""

    worlds: tuple[str, ...] = WORLDS
    methods: tuple[str, ...] = METHODS
    seed: int = 0  # of the three worlds; added to a checks.yaml world's own
    # None: the world's own (the three: FRAMES, COLUMNS, VAL_FRAMES, TEST_FRAMES)
    frames: int | None = None  # scans a route, 10 Hz
    columns: int | None = None
    val_frames: str | None = None
    test_frames: str | None = None
    sim: dict[str, Any] = field(default_factory=dict)  # further SimConfig overrides
    overrides: tuple[str, ...] = ()  # --set of every world, after the world's own table


# --quick: a 60 m world, a 64 × 256 LiDAR at 2 Hz (1 m a scan), 16 scans a route, a tiny model.
QUICK = BenchmarkSettings(
    frames=16,
    columns=256,
    val_frames="0:16:8",
    test_frames="0:16:8",
    sim={
        "world": {"size": 60.0, "cell": 0.25},
        "lidar": {"max_range": 60.0, "rate": 2.0},
        "route": {"waypoint_spacing": 10.0},
    },
    overrides=(
        "learning.epochs=1",
        "learning.key_frames=3",
        "learning.queue=256",
        "learning.batch_size=4",
        "learning.windows_per_frame=2",
        "learning.warmup_epochs=0",
        "model.dim=8",
        "model.depth=1",
        "model.heads=2",
        "patch.dense_stride=5",
    ),
)


def world_names(spec: str) -> tuple[str, ...]:
    """The worlds of ``--worlds``: names, ``checks`` (all of checks.yaml) or ``all``; a
    ValueError naming the first unknown one."""
    from terracld.sim.worlds import check_worlds

    checks = tuple(check_worlds())
    names: list[str] = []
    for name in (n.strip() for n in spec.split(",")):
        if not name:
            continue
        group = {"checks": checks, "all": (*WORLDS, *checks)}.get(name, (name,))
        for world in group:
            if world not in WORLDS and world not in checks:
                known = ", ".join((*WORLDS, *checks, "checks", "all"))
                raise ValueError(f"unknown world {world!r}; known: {known}")
            if world not in names:
                names.append(world)
    if not names:
        raise ValueError("no world given")
    return tuple(names)


@dataclass(frozen=True)
class WorldRun:
    """What one world of a benchmark runs on: its simulation, frames and configuration base."""

    sim: Any  # SimConfig
    val_frames: str
    test_frames: str
    base: dict[str, Any]  # configuration sections under the user's file and --set


def world_run(world: str, settings: BenchmarkSettings) -> WorldRun:
    """The simulation (training, validation and test routes), the scored frames and the
    configuration base (ground-truth table, vehicle) of ``world``."""
    import yaml

    from terracld.sim.config import load_sim_config
    from terracld.sim.simulate import scoring_config_text
    from terracld.sim.worlds import check_worlds, world_config

    check = check_worlds().get(world)
    own = {k: dict(v) for k, v in (check.sim if check else {}).items()}
    for section, values in settings.sim.items():  # --quick's, over the world's own
        own[section] = {**own.get(section, {}), **values}
    own.setdefault("world", {})["style"] = check.style if check else world
    columns = settings.columns or (None if check else COLUMNS)
    if columns is not None:
        own.setdefault("lidar", {})["columns"] = columns
    seed = settings.seed + (check.seed if check else 0)
    frames = settings.frames or (check.frames if check else FRAMES)
    sim = load_sim_config(seed=seed, frames=frames, sequences=3, **own)
    if check is None:
        base = world_config(world)
    else:  # the style's table and the simulated vehicle, as the data's world_config.yaml
        base = dict(yaml.safe_load(scoring_config_text(sim)))
        base["ground_truth"] = {**base.get("ground_truth", {}), **check.ground_truth}
    return WorldRun(
        sim=sim,
        val_frames=settings.val_frames or (check.val_frames if check else VAL_FRAMES),
        test_frames=settings.test_frames or (check.test_frames if check else TEST_FRAMES),
        base=base,
    )


def world_settings(
    world: str, settings: BenchmarkSettings, config_file: Path | None
) -> TerraConfig:
    """The configuration of one world: its ground-truth table (and a checks.yaml vehicle),
    no student after training (the benchmark scores the methods), the user's file, then --set."""
    overrides = ["distill.with_training=false", *settings.overrides]
    return load_config(config_file, overrides, base=world_run(world, settings).base)


def run_key(config: TerraConfig, data: Path, run: WorldRun, method: str) -> str:
    """A digest of everything a method's run depends on (configuration, data, frames)."""
    parts = [
        config_to_yaml(config),
        (data / "sim_config.yaml").read_text(),
        method,
        run.val_frames,
        run.test_frames,
    ]
    return hashlib.sha256("\n--\n".join(parts).encode()).hexdigest()


def finished_run(folder: Path, key: str) -> dict[str, Any] | None:
    """The metrics of a run in ``folder`` finished with the settings of ``key``."""
    stamp, metrics = folder / "benchmark_run.json", folder / "metrics.json"
    if not (stamp.is_file() and metrics.is_file()):
        return None
    try:
        if json.loads(stamp.read_text()).get("key") != key:
            return None
        return json.loads(metrics.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None


Echo = Callable[[str], None]


def run_benchmark(
    out: Path,
    settings: BenchmarkSettings,
    config_file: Path | None = None,
    progress: Any = None,
    quiet: bool = False,
    echo: Echo = print,
) -> dict[str, Any]:
    """Simulate every world, run every method on it, write ``benchmark.{md,json}``."""
    from terracld.experiment.pipeline import run_experiment_command
    from terracld.experiment.protocol import no_progress
    from terracld.experiment.split import Split
    from terracld.sim.simulate import simulate_once

    table: dict[str, Any] = {
        "settings": _settings_dict(settings),
        "machine": machine(),
        "worlds": {},
    }
    runs = {w: world_run(w, settings) for w in settings.worlds}
    configs = {w: world_settings(w, settings, config_file) for w in settings.worlds}  # fail early
    start = time.perf_counter()
    for world in settings.worlds:
        config, run = configs[world], runs[world]
        tic = time.perf_counter()
        data, reused = simulate_once(run.sim, out / world / "data", not quiet)
        echo(f"{world}: {'reused' if reused else 'simulated'} {data}")
        row: dict[str, Any] = {
            "simulation_seconds": time.perf_counter() - tic,
            "simulation": {
                "style": run.sim.world.style,
                "seed": run.sim.seed,
                "frames": run.sim.frames,
                "beams": run.sim.lidar.beams,
                "columns": run.sim.lidar.columns,
                "val_frames": run.val_frames,
                "test_frames": run.test_frames,
            },
            "methods": {},
        }
        for method in settings.methods:
            folder = out / world / method
            key = run_key(config, data, run, method)
            metrics = finished_run(folder, key)
            if metrics is not None:
                echo(f"{world}/{method}: reusing the finished run in {folder}")
            else:
                tic = time.perf_counter()
                metrics = run_experiment_command(
                    config,
                    data,
                    Split.of(TRAIN, TEST, VAL, None, run.val_frames, run.test_frames),
                    [method],
                    folder,
                    progress=progress or no_progress,
                    tsne=False,
                    title=f"terracld benchmark: {world}, {method}",
                )[method]
                seconds = time.perf_counter() - tic
                atomic_write_text(
                    folder / "benchmark_run.json",
                    json.dumps({"key": key, "seconds": seconds}, indent=2) + "\n",
                )
            metrics["run_seconds"] = json.loads((folder / "benchmark_run.json").read_text())[
                "seconds"
            ]
            row["methods"][method] = metrics
            echo(
                f"{world}/{method}: PA {metrics['pa']:.4f}  mIoU {metrics['miou']:.4f}  "
                f"(validation mIoU {metrics['validation']['miou']:.4f}; oracle mIoU "
                f"{metrics['oracle']['oracle_miou']:.4f}, uses ground truth)"
            )
        table["worlds"][world] = row
        _write(out, table)  # after every world: a partial table is still a table
    table["seconds"] = time.perf_counter() - start
    _write(out, table)
    return table


def machine() -> dict[str, Any]:
    """What the trained methods' figures depend on besides the settings: CPU, cores, torch."""
    import os
    import platform

    import torch

    return {
        "cpu": _cpu_name() or platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_threads": torch.get_num_threads(),
    }


def _cpu_name() -> str | None:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), else None."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return None
    names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
    return names[0] if names else None


def _settings_dict(settings: BenchmarkSettings) -> dict[str, Any]:
    return {
        "worlds": list(settings.worlds),
        "methods": list(settings.methods),
        "seed": settings.seed,
        "frames": settings.frames,
        "columns": settings.columns,
        "val_frames": settings.val_frames,
        "test_frames": settings.test_frames,
        "sim": settings.sim,
        "overrides": list(settings.overrides),
    }


def _write(out: Path, table: dict[str, Any]) -> None:
    from terracld.experiment.benchmark_report import benchmark_markdown

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "benchmark.json", json.dumps(table, indent=2) + "\n")
    atomic_write_text(out / "benchmark.md", benchmark_markdown(table))
