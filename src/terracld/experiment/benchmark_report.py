"""``benchmark.md``: every world's methods, their classes' levels and ours against the rule."""

from __future__ import annotations

from typing import Any

from terracld.data.ontology import LEVEL_NAMES
from terracld.experiment.markdown import number
from terracld.experiment.methods import display_name
from terracld.experiment.report import (
    ATTRIBUTION_HEAD,
    BASELINES,
    attribution_rows,
    class_table,
    method_order,
)


def benchmark_markdown(table: dict[str, Any]) -> str:
    """The benchmark's combined table (``terracld benchmark``): every world and method on its
    test route, validation mIoU and the oracle diagnostic beside, our per-class tables."""
    settings = table["settings"]
    parts = [
        "# terracld benchmark: the simulated worlds",
        "",
        "- **routes**: training 00000, validation 00001 (choices and val. mIoU), test 00002 "
        "(scored only); each world's simulation below",
        f"- **overrides**: {', '.join(settings['overrides']) or 'none'} "
        "(each world's ground-truth table from `src/terracld/sim/worlds/WORLD.yaml`; a check "
        "world's simulation, vehicle and table from `src/terracld/sim/worlds/checks.yaml`)",
    ]
    for world, row in table["worlds"].items():
        sim = row.get("simulation")
        if sim:
            parts.append(
                f"- **{world}**: {sim['style']} style, seed {sim['seed']}, 3 routes × "
                f"{sim['frames']} scans, {sim['beams']} × {sim['columns']} LiDAR; validation "
                f"frames `{sim['val_frames']}`, test frames `{sim['test_frames']}`"
            )
    if "machine" in table:
        m = table["machine"]
        parts.append(
            f"- **machine**: {m['cpu']}, {m['cores']} cores; torch {m['torch']} "
            f"({m['torch_cpu_capability']}, {m['torch_threads']} threads): trained methods give "
            "other digits on another CPU"
        )
    if "seconds" in table:
        parts.append(f"- **wall time**: {table['seconds']:.0f} s (reused runs count as 0)")
    parts += [
        "",
        "Scores of the test route. *Oracle mIoU uses ground truth*: each class of the "
        "method's partition mapped to the level most of its cells have in the test route's "
        "ground truth; a diagnostic, never a result.",
        "",
        "*Classes T / R / N*: how many learned classes the K → level table calls traversable, "
        "risky and non-traversable, and the share of the test cells whose level a per-cell "
        "stage (`levels.stages`) set instead; where every class is traversable the map's "
        "other levels come from those stages alone.",
        "",
        "| world | method | PA | mIoU | IoU trav. | IoU risky | IoU non-trav. | val. mIoU "
        "| oracle mIoU (uses GT) | classes T / R / N (set per cell) | run (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    details = []
    for world, row in table["worlds"].items():
        for name in method_order(row["methods"]):
            m = row["methods"][name]
            iou = m["iou"]
            parts.append(
                f"| {world} | {display_name(name)} | {number(m['pa'])} | {number(m['miou'])} "
                f"| {number(iou['traversable'])} | {number(iou['risky'])} "
                f"| {number(iou['non_traversable'])} | {number(m['validation']['miou'])} "
                f"| {number(m['oracle']['oracle_miou'])} "
                f"| {'–' if name in BASELINES else class_levels_summary(m['oracle'])} "
                f"| {m.get('run_seconds', 0):.0f} |"
            )
            if name not in BASELINES:
                details += [
                    f"### {world}: {display_name(name)}, per learned class "
                    "(test route; oracle level uses ground truth)",
                    "",
                    class_table(m["oracle"]),
                    "",
                ]
    attribution = [
        row for world, r in table["worlds"].items() for row in attribution_rows(world, r["methods"])
    ]
    if attribution:
        parts += ["", "## Attribution", "", *ATTRIBUTION_HEAD, *attribution]
    parts += ["", *against_rule(table), *details]
    return "\n".join(parts)


def class_levels_summary(oracle: dict[str, Any]) -> str:
    """``"12 / 0 / 0 (4.3 %)"``: the learned classes the K → level table gives each level, and
    the share of the scored cells a per-cell rule set (no ground truth in either)."""
    given = oracle.get("levels_given") or []
    counts = [sum(g == level for g in given) for level in LEVEL_NAMES.values()]
    share = oracle.get("share_set_per_cell")
    tail = "" if share is None else f" ({100 * share:.1f} %)"
    return " / ".join(str(c) for c in counts) + tail


def against_rule(table: dict[str, Any]) -> list[str]:
    """Lines of the benchmark's comparison of ours with the rule-based baseline, world by
    world: mIoU differences on the validation route (where choices are made) and the test one."""
    rows = []
    for world, row in table["worlds"].items():
        methods = row["methods"]
        if "cld" in methods and "rule" in methods:
            ours, rule = methods["cld"], methods["rule"]
            rows.append(
                (
                    world,
                    ours["validation"]["miou"] - rule["validation"]["miou"],
                    ours["miou"] - rule["miou"],
                )
            )
    if not rows:
        return []
    lines = [
        "Ours against the rule-based baseline (mIoU, ours − rule):",
        "",
        "| world | validation route | test route |",
        "|---|---|---|",
        *(f"| {w} | {v:+.4f} | {t:+.4f} |" for w, v, t in rows),
    ]
    if len(rows) > 1:
        above = sum(v > 0 for _, v, _ in rows)
        lines.append(
            f"| **sum** ({above} of {len(rows)} above on validation) "
            f"| {sum(v for _, v, _ in rows):+.4f} | {sum(t for _, _, t in rows):+.4f} |"
        )
    return [*lines, ""]
