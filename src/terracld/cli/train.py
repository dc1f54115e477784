"""``terracld train``: the LW-Transformer and label disambiguation on key frames of a sequence."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import (
    DataArgument,
    EpochsOption,
    Shared,
    StudentOption,
    shared_options,
    student_overrides,
)


@shared_options()
def train(
    data: DataArgument,
    seq: Annotated[
        str | None,
        typer.Option(
            "--seq",
            "-s",
            help="Training sequences: 00, 00-05 or 00,03 (default: the dataset's first).",
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="Run folder.")] = Path("run"),
    frames: Annotated[
        str | None,
        typer.Option(
            "--frames",
            "-f",
            help="Key frames of each sequence (0-49, 0:2000:40, 1,5,9); default "
            "learning.key_frames spread along all of them.",
        ),
    ] = None,
    maps: Annotated[
        Path | None,
        typer.Option(
            "--maps",
            help="A build-maps folder of the training sequence (one sequence); default: built "
            "into OUT/maps (OUT/maps/SEQ for each of several).",
        ),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue OUT/checkpoint.pt of a stopped run.")
    ] = False,
    epochs: EpochsOption = None,
    val_seq: Annotated[
        str | None,
        typer.Option(
            "--val-seq",
            help="Validation drive that chooses the student's epoch (distill.val_frames); "
            "default: every 4th key frame, held out.",
        ),
    ] = None,
    student: StudentOption = True,
    allow_few_positives: Annotated[
        bool,
        typer.Option(
            "--allow-few-positives",
            help="Warn instead of stopping when the key frames hold fewer observed "
            "wheel-track cells than learning.min_positives.",
        ),
    ] = False,
    shared: Shared = Shared(),
) -> None:
    """Train; writes OUT/config.yaml, log.csv, checkpoint.pt (each epoch), model.pt and the
    student (student.pt, distill.json) that terracld stream uses at LiDAR rate.

    Under ``torchrun --nproc_per_node=N`` it trains with DistributedDataParallel.
    """
    from rich.console import Console

    from terracld.cli.common import setup_logging
    from terracld.cli.experiment import epochs_override
    from terracld.data.selection import parse_selection
    from terracld.errors import InputError
    from terracld.experiment.split import FrameKey, parse_sequences, role_name, spread_over
    from terracld.learning import distributed as dist
    from terracld.learning.inputs import FrameInputs, frame_inputs, open_sequence
    from terracld.learning.training import resolve_device, run_training

    setup_logging()
    cfg = shared.resolve(*epochs_override(epochs), *student_overrides(student))
    if resume and not (out / "checkpoint.pt").is_file():
        raise InputError(
            out / "checkpoint.pt", "not found: nothing to resume (train without --resume)"
        )
    device = resolve_device(cfg.learning.device)
    if device.type == "cuda" and device.index is None:
        import os

        device = __import__("torch").device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    dist.init_from_env(device)
    console = Console(stderr=True, quiet=shared.quiet or dist.rank() != 0)
    try:
        names = parse_sequences(seq) if seq else (open_sequence(cfg, data, None).name,)
        sequences = [open_sequence(cfg, data, name) for name in names]
        for sequence in sequences:
            sequence.require_poses()
        if val_seq is not None and val_seq in names:
            raise typer.BadParameter(
                "must differ from the training sequences", param_hint="--val-seq"
            )
        if maps is not None and len(names) > 1:
            raise typer.BadParameter(
                "holds the maps of one sequence; with several --seq they are built into "
                "OUT/maps/SEQ",
                param_hint="--maps",
            )
        validation = open_sequence(cfg, data, val_seq) if val_seq is not None else None
        if frames is None:
            every = [FrameKey(s.name, i) for s in sequences for i in sorted(s.indices)]
            keys = spread_over(every, cfg.learning.key_frames)
        else:
            keys = [
                FrameKey(s.name, i) for s in sequences for i in parse_selection(frames, s.indices)
            ]
        console.print(
            f"key frames of {role_name(names)}: {len(keys)} "
            f"({keys[0].sequence}:{keys[0].index} … {keys[-1].sequence}:{keys[-1].index})"
        )
        build_dir = out / "maps"
        built = maps is None and dist.rank() != 0  # rank 0 builds the maps first
        if built:
            dist.barrier()
        with console.status("feature maps and labels of the key frames"):
            parts = []
            for sequence in sequences:
                chosen = [k.index for k in keys if k.sequence == sequence.name]
                if not chosen:
                    continue
                folder = build_dir if len(sequences) == 1 else build_dir / sequence.name
                parts.append(frame_inputs(cfg, sequence, chosen, folder if built else maps, folder))
            inputs = FrameInputs.concat(parts)
        if maps is None:
            dist.barrier()
        progress, bar = _progress(console, cfg.learning.epochs)
        with bar:
            core, record = run_training(
                cfg,
                inputs,
                out,
                device,
                resume=resume,
                progress=progress,
                allow_few_positives=allow_few_positives,
            )
        last = record.log[-1]
        console.print(
            f"trained {len(record.log)} epochs: loss {last['loss']:.4f}, "
            f"{last['windows_per_s']:.1f} windows/s; levels per class {list(record.levels)}; "
            f"model {out / 'model.pt'}"
        )
        if cfg.distill.with_training and dist.rank() == 0:
            _student(cfg, core, record, inputs, validation, out, console)
    finally:
        dist.shutdown()


def _student(cfg, core, record, inputs, validation, out: Path, console) -> None:
    """The student beside ``model.pt``, its epoch chosen on ``validation`` (a sequence) or on
    held-out key frames."""
    from terracld.data.selection import parse_selection
    from terracld.experiment.distill import drive_maps, student_line, student_with_training

    val_maps, val_name = [], ""
    if validation is not None:
        chosen = parse_selection(cfg.distill.val_frames, validation.indices)
        with console.status(f"feature maps of {validation.name}"):
            val_maps = list(drive_maps(cfg, validation, chosen))
        val_name = f"validation drive {validation.name}"
    key_maps = [(x, tuple(inputs.channels)) for x in inputs.features]
    with console.status("distilling the student (terracld distill for a longer one)"):
        done = student_with_training(cfg, core, record, key_maps, val_maps, val_name, out)
    console.print(student_line(done | {"path": out / "student.pt"}))
    if not done.get("written"):
        console.print("terracld stream at full resolution keeps up with a student (docs/stream.md)")


def _progress(console, epochs: int):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("epoch {task.fields[epoch]}/{task.fields[epochs]}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[losses]}"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    )
    task = bar.add_task("train", total=None, epoch=0, epochs=epochs, losses="")

    def update(epoch: int, step: int, steps: int, stats: dict[str, float]) -> None:
        losses = "  ".join(f"{k} {v:.4f}" for k, v in stats.items())
        bar.update(task, completed=step, total=steps, epoch=epoch + 1, losses=losses)

    return update, bar
