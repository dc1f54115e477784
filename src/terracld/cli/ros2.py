"""``terracld ros2``: the stream's loop as a live ROS 2 node (docs/ros.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, get_args

import typer

from terracld.cli.common import OutOption, PriorOption, Shared, require_model_file, shared_options


@dataclass(frozen=True)
class LiveDrive:
    """A drive as ``outputs_learning`` reads a sequence: no scan is known before it arrives
    (the node writes each scan's stamp into the learning stream's ``stamps_s``)."""

    indices: list[int] = field(default_factory=list)
    stamps: None = None


@shared_options(reader=False, levels=True)
def ros2(
    model: PriorOption = None,
    out: OutOption = Path("ros2"),
    learn: Annotated[
        bool,
        typer.Option(
            "--learn",
            help="Learn while driving: a learner process trains on the drive so far and the "
            "node swaps in its snapshots (learn.*; docs/stream.md).",
        ),
    ] = False,
    odometry: Annotated[
        str | None,
        typer.Option(
            "--odometry",
            metavar="recorded|kiss-icp",
            help="Where the scans' poses come from: recorded (the odometry topic, "
            "/odom) or kiss-icp (each scan registered by KISS-ICP, odometry.*; no "
            "odometry topic). Sets odometry.poses.",
        ),
    ] = None,
    remap: Annotated[
        list[str] | None,
        typer.Option(
            "--remap",
            help="A ROS remapping rule FROM:=TO (repeatable), as `--ros-args -r` takes it, e.g. "
            "/points:=/ouster/points.",
        ),
    ] = None,
    shared: Shared = Shared(),
) -> None:
    """Subscribe to the scans and the odometry (or KISS-ICP), publish levels and terrain per scan.

    Topics /points and /odom in, /terracld/levels and /terracld/terrain out (--remap renames
    them), QoS and frames: docs/ros.md. Writes OUT/config.yaml and OUT/latency.json (per-stage and
    end-to-end latency, counters); with --learn OUT/learn/. Ctrl-C or SIGTERM ends it.
    """
    from rich.console import Console

    from terracld.cli.common import require_folder, setup_logging
    from terracld.config import OdometryConfig, write_resolved_config
    from terracld.errors import ConfigError
    from terracld.ros2.node import ODOM_TOPIC, POINTS_TOPIC
    from terracld.ros2.run import check_remaps, require_ros, run_node

    setup_logging()
    if model is None and not learn:
        raise ConfigError("--model: required (or --learn, which learns while driving)")
    sources = get_args(OdometryConfig.model_fields["poses"].annotation)
    if odometry is not None and odometry not in sources:
        raise ConfigError(f"--odometry: {odometry!r} is not one of {', '.join(sources)}")
    cfg = shared.resolve(*([f"odometry.poses={odometry}"] if odometry else []))
    if model is not None:
        require_model_file(model)
    require_folder(out)
    require_ros()
    check_remaps(remap or ())
    from terracld.cli.stream import latency_table, model_classes, outputs_learning
    from terracld.learning.model_settings import with_model_settings
    from terracld.stream.predictor import make_stream

    if model is not None:
        cfg = with_model_settings(cfg, model)
    if shared.levels_file is not None:
        from terracld.levels.file import read_levels_file

        read_levels_file(shared.levels_file, model_classes(model) if model else cfg.learning.k)
    if cfg.stream.threads:
        import torch

        torch.set_num_threads(cfg.stream.threads)
    stamps: dict[int, float] | None = None
    if not learn:
        stream = make_stream(cfg, model)
    out.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, out)
    if learn:
        stream = outputs_learning(cfg, model, LiveDrive(), out)
        stamps = stream.stamps_s
    try:
        summary = run_node(cfg, stream, out, shared.quiet, stamps, remaps=remap or ())
    finally:
        if learn:
            stream.finish()  # the learner's last snapshot
    counts = summary["counts"]
    if summary["frames"]:
        Console().print(latency_table(summary, stream.description))
    else:
        renamed = dict(rule.split(":=", 1) for rule in remap or ())
        poses = (
            f"{counts['no_pose']} refused by KISS-ICP"
            if cfg.odometry.poses == "kiss-icp"
            else f"{counts['odometry']} odometry messages on {renamed.get(ODOM_TOPIC, ODOM_TOPIC)}"
        )
        Console().print(
            f"no map published: {counts['received']} scans received on "
            f"{renamed.get(POINTS_TOPIC, POINTS_TOPIC)}, " + poses
        )
    Console().print(f"wrote {out / 'latency.json'}")
