"""``benchmark.md``: every world's methods, their classes' levels and ours against the rule."""

from __future__ import annotations

from typing import Any

from terracld.data.ontology import LEVEL_NAMES
from terracld.experiment.markdown import number
from terracld.experiment.methods import display_name
from terracld.experiment.report import (
    ATTRIBUTION_HEAD,
    BASELINES,
    UPPER_BOUNDS,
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
    parts += ["", *against_rule(table), *against_bound(table), *details]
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


def bound_gap(methods: dict[str, Any]) -> dict[str, Any] | None:
    """Ours against the tightest supervised upper bound that ran, on the validation route:
    the mIoU of ours, of the class table alone, of the oracle of our partition and of the
    bound, and the gap ``bound - ours`` split into the partition's share ``bound - oracle``,
    the class table's ``oracle - table`` and the per-cell stages' ``table - ours``."""
    ours = (methods.get("cld") or {}).get("validation") or {}
    bounds = {
        b: methods[b]["validation"]["miou"]
        for b in UPPER_BOUNDS
        if (methods.get(b) or {}).get("validation")
    }
    if not ours or not bounds:
        return None
    bound_name = max(bounds, key=bounds.__getitem__)
    bound = bounds[bound_name]
    mine, oracle = ours["miou"], ours["oracle"]["oracle_miou"]
    table = (ours.get("attribution") or {}).get("table", {}).get("miou", mine)
    return {
        "ours": mine,
        "table": table,
        "oracle": oracle,
        "bounds": bounds,
        "bound": bound_name,
        "partition": bound - oracle,
        "class_table": oracle - table,
        "stages": table - mine,
    }


def against_bound(table: dict[str, Any]) -> list[str]:
    """Lines of ours and the oracle of our partition as shares of the supervised upper bound,
    world by world and in total, on the validation route, and where the gap lies."""
    gaps = {w: bound_gap(r["methods"]) for w, r in table["worlds"].items()}
    gaps = {w: g for w, g in gaps.items() if g is not None}
    if not gaps:
        return []
    lines = [
        "Ours against the supervised upper bound (validation route, mIoU; the bound is the "
        f"higher of {' and '.join(f'`{b}`' for b in UPPER_BOUNDS)}; the oracle and the "
        "bounds use ground truth). The gap "
        "bound − ours splits into the partition (bound − oracle), the class → level table "
        "(oracle − table alone) and the per-cell stages (table alone − ours):",
        "",
        "| world | ours | table alone | oracle | bounds (GT: trees / net) | ours / bound "
        "| oracle / bound | partition | table | stages |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for world, g in gaps.items():
        bound = g["bounds"][g["bound"]]
        lines.append(
            f"| {world} | {number(g['ours'])} | {number(g['table'])} | {number(g['oracle'])} "
            f"| {' / '.join(number(g['bounds'].get(b)) for b in UPPER_BOUNDS)} "
            f"| {g['ours'] / bound:.3f} | {g['oracle'] / bound:.3f} "
            f"| {_signed(g['partition'])} | {_signed(g['class_table'])} | {_signed(g['stages'])} |"
        )
    if len(gaps) > 1:
        total = {k: sum(g[k] for g in gaps.values()) for k in ("ours", "table", "oracle")}
        bound = sum(g["bounds"][g["bound"]] for g in gaps.values())
        parts = {
            k: sum(g[k] for g in gaps.values()) for k in ("partition", "class_table", "stages")
        }
        lines.append(
            f"| **sum** | {total['ours']:.4f} | {total['table']:.4f} | {total['oracle']:.4f} "
            f"| {bound:.4f} | {total['ours'] / bound:.3f} | {total['oracle'] / bound:.3f} "
            f"| {_signed(parts['partition'])} | {_signed(parts['class_table'])} "
            f"| {_signed(parts['stages'])} |"
        )
    return [*lines, ""]


def _signed(x: float) -> str:
    """``x`` with its sign to four digits, ``+0.0000`` for what rounds to zero."""
    return f"{round(x, 4) + 0.0:+.4f}"
