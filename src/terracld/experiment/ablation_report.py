"""The ablation tables laid out like the paper's Table I, and the K plot of its Fig. 5."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from terracld.experiment.markdown import number
from terracld.experiment.paper import ENCODER_NAMES, INPUT_NAMES, LOSS_NAMES, TABLE_I


def ablation_table(table: dict[str, dict[str, dict[str, Any]]], default: dict[str, str]) -> str:
    """Table I: input, encoder and loss variants with PA and mIoU, the paper's beside."""
    with_val = any("validation" in m for g in table.values() for m in g.values())
    lines = [
        "| input | encoder | loss | PA | mIoU |"
        + (" val. mIoU |" if with_val else "")
        + " paper PA | paper mIoU |",
        "|---|---|---|---|---|" + ("---|" if with_val else "") + "---|---|",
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
        val = f" {number((m.get('validation') or {}).get('miou'))} |" if with_val else ""
        lines.append(
            f"| {INPUT_NAMES.get(inp, inp)} | {ENCODER_NAMES.get(enc, enc)} "
            f"| {LOSS_NAMES.get(loss, loss)} | {number(m['pa'])} | {number(m['miou'])} |{val}"
            f" {number(paper[0])} | {number(paper[1])} |"
        )
    return "\n".join(lines)


def k_table(table: dict[str, dict[str, Any]]) -> str:
    with_val = any("validation" in m for m in table.values())
    lines = [
        "| K | PA | mIoU |" + (" val. mIoU |" if with_val else ""),
        "|---|---|---|" + ("---|" if with_val else ""),
    ]
    for name, m in sorted(table.items(), key=lambda kv: int(kv[0][1:])):
        val = f" {number((m.get('validation') or {}).get('miou'))} |" if with_val else ""
        lines.append(f"| {name[1:]} | {number(m['pa'])} | {number(m['miou'])} |{val}")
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
