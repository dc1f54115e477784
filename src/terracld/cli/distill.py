"""``terracld distill``: a fast per-cell student of a trained model, for ``terracld stream``."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import ModelOption, Shared, require_model_file, shared_options

TRAIN_FRAMES = "0:100000:10"  # every 10th frame of the training drive: 1 s apart at 10 Hz


@shared_options()
def distill(
    data: Annotated[Path, typer.Argument(help="Dataset root (RELLIS-3D or SemanticKITTI).")],
    model: ModelOption,
    seq: Annotated[str, typer.Option("--seq", "-s", help="Training drive.")],
    val_seq: Annotated[str, typer.Option("--val-seq", help="Validation drive: chooses the epoch.")],
    test_seq: Annotated[
        str | None,
        typer.Option("--test-seq", help="Labelled drive to score teacher and student on."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Output folder; default the folder of model.pt."),
    ] = None,
    frames: Annotated[
        str, typer.Option("--frames", "-f", help="Training frames the teacher answers on.")
    ] = TRAIN_FRAMES,
    val_frames: Annotated[
        str | None, typer.Option("--val-frames", help="Validation frames (distill.val_frames).")
    ] = None,
    test_frames: Annotated[
        str, typer.Option("--test-frames", help="Test frames scored.")
    ] = "0:100000:3",
    teacher_strides: Annotated[
        str,
        typer.Option("--teacher-strides", help="Dense strides the teacher is scored at, e.g. 1,3."),
    ] = "3",
    epochs: Annotated[
        int | None, typer.Option("--epochs", min=1, help="Training epochs (default 30).")
    ] = None,
    shared: Shared = Shared(),
) -> None:
    """Write OUT/student.pt, distill_log.csv, distill.json (the test table with --test-seq).

    The student answers like the LW-Transformer at full resolution, in one pass over F_t;
    terracld stream uses it when student.pt lies beside model.pt (docs/stream.md).
    """
    from rich.console import Console

    from terracld.cli.common import open_data, require_folder, setup_logging
    from terracld.cli.experiment import rich_progress
    from terracld.data.selection import parse_selection
    from terracld.experiment.distill import (
        DistillRun,
        Route,
        run_distill,
        score_on_test,
        write_record,
    )
    from terracld.learning.distill import DistillSettings
    from terracld.learning.model_settings import with_model_settings

    setup_logging()
    cfg = shared.resolve()
    require_model_file(model)
    cfg = with_model_settings(cfg, model)
    out = out if out is not None else model.parent
    require_folder(out)
    if val_seq == seq or (test_seq is not None and test_seq in (seq, val_seq)):
        raise typer.BadParameter("training, validation and test drives must differ")
    d = cfg.distill
    dataset = open_data(data, cfg)
    train_idx = parse_selection(frames, dataset.sequence(seq).indices)
    val_idx = parse_selection(val_frames or d.val_frames, dataset.sequence(val_seq).indices)
    if cfg.stream.threads:
        import torch

        torch.set_num_threads(cfg.stream.threads)
    from terracld.learning.student_model import STUDENT_DTYPE, resolve_dtype

    dtype = resolve_dtype(STUDENT_DTYPE)  # trained and chosen as it will stream
    settings = DistillSettings(seed=cfg.learning.seed, dtype=dtype)
    if epochs is not None:
        settings = replace(settings, epochs=epochs)
    console = Console(stderr=True)

    def epoch_line(row: dict) -> None:
        if not shared.quiet:
            console.print(
                f"epoch {row['epoch']:3d}  loss {row['loss']:.4f}  validation agreement: "
                f"level {row['val_level_agreement']:.4f}  class {row['val_class_agreement']:.4f}"
            )

    progress = rich_progress(shared.quiet)
    run = DistillRun(model, Route(seq, train_idx), Route(val_seq, val_idx), out, settings)
    student, record = run_distill(cfg, dataset, run, progress, epoch_line)
    if test_seq is not None:
        test_idx = parse_selection(test_frames, dataset.sequence(test_seq).indices)
        record["test_seq"] = test_seq
        strides = [int(v) for v in teacher_strides.split(",") if v.strip()]
        record["test"] = score_on_test(
            cfg, dataset, Route(test_seq, test_idx), model, student, strides,
            STUDENT_DTYPE, progress,
        )  # fmt: skip
    record["config"] = cfg.model_dump(mode="json")  # not config.yaml: that is the run's
    write_record(out, record)
    Console().print(
        f"student: epoch {record['best_epoch']} agrees with the teacher on "
        f"{record['val_class_agreement']:.4f} of the classes and "
        f"{record['val_level_agreement']:.4f} of the levels of {val_seq} (answering the most "
        f"common class everywhere: {record['val_majority_share']:.4f})"
    )
    for name, row in record.get("test", {}).items():
        Console().print(
            f"{name:>22}: PA {row['pa']:.4f}  mIoU {row['miou']:.4f}  "
            f"({row['frames']} frames of {test_seq}, predict {row['predict_ms_median']:.0f} ms)"
        )
    Console().print(f"wrote {out / 'student.pt'}, distill.json, distill_log.csv")
