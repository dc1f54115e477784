"""The report a person reads first: Markdown with the tables, the maps, the t-SNE and the config.

Tables are laid out like the paper's Table II (methods) and Table I (ablations), with the
paper's RELLIS-3D figures in columns beside ours.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from terracld.experiment.paper import (
    ENCODER_NAMES,
    INPUT_NAMES,
    LOSS_NAMES,
    METHOD_NAMES,
    TABLE_I,
    TABLE_II,
)


def _f(value: float | None) -> str:
    return (
        "–" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4f}"
    )


def methods_table(metrics: dict[str, dict[str, Any]]) -> str:
    """Table II: PA and mIoU of each method, its per-level IoU and coverage, the paper's."""
    lines = [
        "| method | PA | mIoU | IoU trav. | IoU risky | IoU non-trav. | coverage "
        "| paper PA | paper mIoU |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    order = [m for m in ("rule", "ordae", "cld", "supervised") if m in metrics]
    order += [m for m in metrics if m not in order]
    for name in order:
        m = metrics[name]
        paper = TABLE_II.get(name, (None, None))
        iou = m["iou"]
        lines.append(
            f"| {METHOD_NAMES.get(name, name)} | {_f(m['pa'])} | {_f(m['miou'])} "
            f"| {_f(iou['traversable'])} | {_f(iou['risky'])} | {_f(iou['non_traversable'])} "
            f"| {_f(m['coverage'])} | {_f(paper[0])} | {_f(paper[1])} |"
        )
    return "\n".join(lines)


def ablation_table(table: dict[str, dict[str, dict[str, Any]]], default: dict[str, str]) -> str:
    """Table I: input, encoder and loss variants with PA and mIoU, the paper's beside."""
    lines = [
        "| input | encoder | loss | PA | mIoU | paper PA | paper mIoU |",
        "|---|---|---|---|---|---|---|",
    ]
    rows: list[tuple[str, str, str, dict[str, Any]]] = []
    for name, m in table.get("input", {}).items():
        if name != default["input"]:
            rows.append((name, default["encoder"], default["loss"], m))
    for name, m in table.get("encoder", {}).items():
        if name != default["encoder"]:
            rows.append((default["input"], name, default["loss"], m))
    for name, m in table.get("loss", {}).items():
        if name != default["loss"]:
            rows.append((default["input"], default["encoder"], name, m))
    for group in ("input", "encoder", "loss"):
        if default.get(group) in table.get(group, {}):
            m = table[group][default[group]]
            rows.append((default["input"], default["encoder"], default["loss"], m))
            break
    for inp, enc, loss, m in rows:
        paper = TABLE_I.get((inp, enc, loss), (None, None))
        lines.append(
            f"| {INPUT_NAMES.get(inp, inp)} | {ENCODER_NAMES.get(enc, enc)} "
            f"| {LOSS_NAMES.get(loss, loss)} | {_f(m['pa'])} | {_f(m['miou'])} "
            f"| {_f(paper[0])} | {_f(paper[1])} |"
        )
    return "\n".join(lines)


def k_table(table: dict[str, dict[str, Any]]) -> str:
    lines = ["| K | PA | mIoU |", "|---|---|---|"]
    for name, m in sorted(table.items(), key=lambda kv: int(kv[0][1:])):
        lines.append(f"| {name[1:]} | {_f(m['pa'])} | {_f(m['miou'])} |")
    return "\n".join(lines)


def render_k_plot(path: Path, table: dict[str, dict[str, Any]]) -> None:
    """PA and mIoU against K, like the paper's Fig. 5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from terracld.io import atomic_write_with

    items = sorted(table.items(), key=lambda kv: int(kv[0][1:]))
    ks = [int(name[1:]) for name, _ in items]
    fig, ax = plt.subplots(figsize=(4.5, 3.2), dpi=110)
    ax.plot(ks, [m["pa"] for _, m in items], "o-", label="PA")
    ax.plot(ks, [m["miou"] for _, m in items], "s-", label="mIoU")
    ax.set_xlabel("number of prototypes K")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


def write_report(
    path: Path,
    title: str,
    meta: dict[str, Any],
    metrics: dict[str, dict[str, Any]],
    figures: list[str],
    config_yaml: str,
    ablation: dict[str, dict[str, dict[str, Any]]] | None = None,
    ablation_default: dict[str, str] | None = None,
    extra_images: dict[str, str] | None = None,
) -> None:
    """Write the Markdown report and ``report.html``; image paths relative to its folder."""
    from terracld.experiment.html import write_html_report
    from terracld.io import atomic_write_text

    parts = [f"# {title}", ""]
    for key, value in meta.items():
        parts.append(f"- **{key}**: {value}")
    parts += [
        "",
        "## Methods (like the paper's Table II)",
        "",
        "Ours and the baselines learn from the training drive alone; the supervised upper bound "
        "is trained on the training sequence's ground truth and shows what the features allow. "
        "The paper's columns are its RELLIS-3D figures, for the ordering, not the values.",
        "",
        methods_table(metrics),
        "",
    ]
    if ablation:
        default = ablation_default or {}
        if any(g in ablation for g in ("input", "encoder", "loss")):
            parts += [
                "## Ablations (like the paper's Table I)",
                "",
                ablation_table(ablation, default),
                "",
            ]
        if "k" in ablation:
            parts += [
                "## Number of prototypes K (like the paper's Fig. 5)",
                "",
                k_table(ablation["k"]),
                "",
                "![K](k_plot.png)",
                "",
            ]
    for caption, image in (extra_images or {}).items():
        parts += [f"## {caption}", "", f"![{caption}]({image})", ""]
    if figures:
        parts += ["## Maps (like the paper's Fig. 9)", ""]
        parts += [f"![maps]({f})" for f in figures]
        parts.append("")
    parts += ["## Configuration", "", "```yaml", config_yaml.rstrip(), "```", ""]
    atomic_write_text(path, "\n".join(parts))
    write_html_report(path)  # report.html beside it, self-contained
