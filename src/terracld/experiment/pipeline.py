"""An experiment from the command line's point of view: run, write, picture, report."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from terracld.config import TerraConfig, config_to_yaml
from terracld.experiment.protocol import Progress, no_progress, run_experiment, write_experiment

log = logging.getLogger("terracld.experiment")


def tsne_figure(
    result: Any, config: TerraConfig, data: Path, test_seq: str, out: Path, samples: int = 3000
) -> str | None:
    """The t-SNE of our method's embeddings on the figure frames; its path relative to ``out``."""
    from terracld.data.factory import open_from_config
    from terracld.experiment.tsne import (
        cell_majority_class,
        embedding_map,
        render_tsne,
        tsne_points,
    )

    cld = result.fitted.get("cld")
    if cld is None or not result.figure_inputs:
        return None
    dataset = open_from_config(
        data, config.data, config.ground_truth, config.vehicle.body_to_lidar()
    )
    seq = dataset.sequence(test_seq)
    void = tuple(dataset.ontology.id_of(n) for n in dataset.levels.ignored)
    zs, classes = [], []
    for index, frame in result.figure_inputs.items():
        scan = seq.frame(index)
        cls = cell_majority_class(scan.points_world()[:, :2], scan.labels, frame.grid, void)
        z = embedding_map(cld.core, cld.record, frame.features, config.patch.m)  # (n, n, D)
        known = (cls >= 0) & (frame.features[-1] > 0.5)
        zs.append(z[known])
        classes.append(cls[known])
    z_all, c_all = np.concatenate(zs), np.concatenate(classes)
    rng = np.random.default_rng(config.learning.seed)
    if len(z_all) > samples:
        pick = rng.choice(len(z_all), samples, replace=False)
        z_all, c_all = z_all[pick], c_all[pick]
    if len(z_all) < 10:
        return None
    prototypes = cld.core.prototypes.detach().cpu().numpy()
    xy, proto_xy = tsne_points(z_all, prototypes, seed=config.learning.seed)
    names = dataset.ontology.names
    render_tsne(
        out / "tsne.png",
        xy,
        c_all,
        names,
        proto_xy,
        f"t-SNE of patch embeddings, test sequence {test_seq}",
    )
    return "tsne.png"


def run_experiment_command(
    config: TerraConfig,
    data: Path,
    train_seq: str,
    test_seq: str,
    methods: list[str],
    out: Path,
    train_frames: str | None = None,
    test_frames: str | None = None,
    progress: Progress = no_progress,
    tsne: bool = True,
    title: str | None = None,
    ablation: Path | None = None,
    val_seq: str | None = None,
    val_frames: str | None = None,
) -> dict[str, dict[str, Any]]:
    """Run, write ``metrics.json`` / maps / ``results.json``, the t-SNE and ``report.md``;
    ``ablation``: a ``terracld ablation`` folder whose tables the report shows (read first)."""
    from terracld.experiment.ablation import default_variants, read_ablation
    from terracld.experiment.report import render_k_plot, write_report

    table = read_ablation(ablation) if ablation is not None else None

    result = run_experiment(
        config,
        data,
        train_seq,
        test_seq,
        methods,
        train_frames,
        test_frames,
        progress=progress,
        work_dir=out / "runs",
        val_seq=val_seq,
        val_frames=val_frames,
    )
    meta = {
        "data": str(data),
        "training sequence": f"{train_seq} ({len(result.train_frames)} key frames)",
    }
    if val_seq is not None:
        meta["validation sequence"] = (
            f"{val_seq} ({len(result.val_frames)} frames; what the methods choose is chosen here)"
        )
    meta["test sequence"] = f"{test_seq} ({len(result.test_frames)} frames; scored only)"
    meta["methods"] = ", ".join(methods)
    metrics = write_experiment(result, config, out, meta)
    images = {}
    if tsne:
        path = tsne_figure(result, config, data, test_seq, out)
        if path:
            images["t-SNE of the embeddings (like the paper's Fig. 6c)"] = path
    figures = [f"maps/maps_{i:06d}.png" for i in sorted(result.figure_frames)]
    if table is not None:
        meta["ablations"] = str(ablation)
        if "k" in table:
            render_k_plot(out / "k_plot.png", table["k"])
    write_report(
        out / "report.md",
        title or f"terracld experiment: {data.name}",
        meta,
        metrics,
        figures,
        config_to_yaml(config),
        ablation=table,
        ablation_default=default_variants(config),
        extra_images=images,
    )
    return metrics
