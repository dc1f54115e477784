"""The level policy's settings, chosen leave-one-world-out, and what each part of it carries.

Reads a ``terracld benchmark`` folder run with ``cld`` and ``rule`` (each world's
``cld/runs/cld/{key_cells,driven_cells}.npz`` and ``cld/cells_{validation,test}.npz``) and
relevels the recorded cells for every candidate setting of ``levels`` (``levels/choose.py``),
without predicting again. Prints:

1. the leave-one-world-out table: for each world, the candidate of the best summed validation
   mIoU over the other worlds, its validation mIoU on the world left out, beside the oracle of
   the world's partition and the rule-based baseline;
2. for each setting, the sum over the left-out worlds of what moving it from the default
   gains (a choice is kept only where that sum gains);
3. attribution, per world on the validation and the test route: the class table alone, with
   each per-cell stage, both, the rule-based baseline and the oracle of our partition.

    .venv/bin/python benchmarks/level_policy.py BENCH_DIR [--real REAL_BENCH_DIR] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from terracld.config import TerraConfig
from terracld.learning.model_file import load_model
from terracld.levels.choose import (
    ATTRIBUTION,
    RecordedModel,
    confusion_of,
    fit_recorded,
    leave_one_world_out,
    relevel,
)
from terracld.levels.evidence import CellTable

DEFAULT = TerraConfig().levels
# Summed validation mIoU within this of the best counts as equal (the figures' last digit
# over a handful of worlds); among equals the candidate nearest the defaults is taken.
TOLERANCE = 1e-3
GRID = {
    "driven_quantile": (0.9, 0.95, 0.99),
    "stages": (  # among equals the earlier: risky_fallback changes fewer cells than risky_cells
        ("beyond_drive",),
        (),
        ("beyond_drive", "risky_fallback"),
        ("risky_fallback",),
        ("beyond_drive", "risky_cells"),
        ("risky_cells",),
    ),
    "beyond_drive_factor": (2.0, 3.0),
    "rigid_penetration": (0.12, 0.08, 0.16),
    "vote": ("plurality", "median"),
    "steep_compliant": (False, True),
}


def _text(value) -> str:
    return "+".join(value) or "none" if isinstance(value, tuple) else str(value)


def candidates() -> dict[str, dict]:
    """Name -> settings; the defaults first; the factor only where beyond_drive is on."""
    out = {}
    for values in itertools.product(*GRID.values()):
        s = dict(zip(GRID, values, strict=True))
        if "beyond_drive" not in s["stages"] and s["beyond_drive_factor"] != 2.0:
            continue
        name = ",".join(
            f"{k}={'+'.join(v) or 'none' if k == 'stages' else v}" for k, v in s.items()
        )
        out[name] = s
    default = {k: (tuple(v) if k == "stages" else v) for k, v in DEFAULT.model_dump().items()}
    moved = {n: sum(default[k] != v for k, v in s.items()) for n, s in out.items()}
    return {n: out[n] for n in sorted(out, key=lambda n: moved[n])}  # the default first


def run_config(path: Path) -> TerraConfig:
    """A run's configuration, with the defaults' levels section (the candidates set it) and
    without the settings this version no longer has."""
    import yaml

    data = yaml.safe_load(path.read_text())
    data.pop("levels", None)
    return TerraConfig.model_validate(_known(data, TerraConfig))


def _known(values: dict, model: type) -> dict:
    """``values`` without the keys ``model`` (a pydantic model) has no field for, at every depth."""
    out = {}
    for key, value in values.items():
        field = model.model_fields.get(key)
        if field is None:
            continue
        section = field.annotation
        nested = isinstance(section, type) and hasattr(section, "model_fields")
        out[key] = _known(value, section) if nested and isinstance(value, dict) else value
    return out


def world_record(folder: Path, run: Path | None = None) -> tuple[RecordedModel, dict, dict, dict]:
    """A world's recorded model, its cld and rule metrics and its scored cells: ``folder`` a
    benchmark world's (``WORLD/{cld,rule}``) or, with ``run`` (the trained run's folder), a real
    benchmark's ``experiment/``."""
    run = run or folder / "cld" / "runs" / "cld"
    cfg = run_config(run / "config.yaml")
    model = RecordedModel(
        CellTable.load(run / "key_cells.npz"),
        CellTable.load(run / "driven_cells.npz"),
        cfg.learning.k,
        cfg.vehicle,
        load_model(run / "model.pt")[1].drive_limit,  # the fitted limit, before any stage
    )
    cld = json.loads((folder / "cld" / "metrics.json").read_text())
    rule = json.loads((folder / "rule" / "metrics.json").read_text())
    cells = {r: CellTable.load(folder / "cld" / f"cells_{r}.npz") for r in ("validation", "test")}
    return model, cld, rule, cells


def score(model, cells, unpredicted, settings) -> dict:
    levels = DEFAULT.model_copy(update={**settings, "stages": list(settings["stages"])})
    fit = fit_recorded(model, levels)
    s = confusion_of(cells, relevel(cells, fit, levels), unpredicted).scores()
    return {
        "miou": s.miou,
        "pa": s.pa,
        "risky": s.risky,
        "non_traversable": s.non_traversable,
        "levels": fit.policy.levels,
    }


def targets(ours: float, oracle: float, rule: float, risky: float, share: float) -> str:
    """Which of the targets a left-out world meets: within 0.03 of the oracle, 0.05 above the
    rule, risky IoU ≥ 0.25 where ≥ 3 % of the cells are risky."""
    marks = [
        f"oracle {'met' if ours >= oracle - 0.03 else 'not met'}",
        f"rule {'met' if ours >= rule + 0.05 else 'not met'}",
    ]
    if share >= 0.03:
        marks.append(f"risky {'met' if risky >= 0.25 else 'not met'}")
    return ", ".join(marks)


def unpredicted_of(metrics: dict) -> list[int]:
    return [int(row[3]) for row in metrics["confusion"]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument(
        "--real",
        type=Path,
        help="a `terracld benchmark --real` folder: its validation sequences join as world "
        "'real' (its test sequences are scored only)",
    )
    args = ap.parse_args()
    worlds = sorted(p.parent.parent.name for p in args.bench.glob("*/cld/cells_validation.npz"))
    if not worlds:
        raise SystemExit(f"{args.bench}: no world with recorded cells (cld/cells_validation.npz)")
    cands = candidates()
    records = {w: world_record(args.bench / w) for w in worlds}
    if args.real is not None:
        real = args.real / "experiment"
        records["real"] = world_record(real, real / "runs" / "cld")
        worlds.append("real")
    val = {}
    for w, (model, cld, _, cells) in records.items():
        un = unpredicted_of(cld["validation"])
        val[w] = {n: score(model, cells["validation"], un, s) for n, s in cands.items()}
    figures = {w: {n: r["miou"] for n, r in val[w].items()} for w in worlds}
    chosen = leave_one_world_out(figures, TOLERANCE)
    default = next(iter(cands))
    print(f"default: {default}\n")
    print(
        "| world | chosen on the other worlds | ours (left out) | default | as run | oracle | rule "
        "| − oracle | − rule | risky IoU | GT risky share | targets |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    table = {}
    for w in worlds:
        _, cld, rule, cells = records[w]
        name, miou = chosen[w]
        oracle = cld["validation"]["oracle"]["oracle_miou"]
        r = rule["validation"]["miou"]
        rows = np.asarray(cld["validation"]["confusion"]).sum(axis=1)
        risky_share = float(rows[1] / max(rows.sum(), 1))
        res = val[w][name]
        table[w] = {
            "chosen": name,
            "ours": miou,
            "default": val[w][default]["miou"],
            "oracle": oracle,
            "rule": r,
            "risky_iou": res["risky"],
            "risky_share": risky_share,
            "before": cld["validation"]["miou"],
        }
        diff = [
            k.split("=")[1]
            for k, d in zip(name.split(","), default.split(","), strict=True)
            if k != d
        ]
        print(
            f"| {w} | {'default' if not diff else ', '.join(diff)} | {miou:.4f} | "
            f"{val[w][default]['miou']:.4f} | {cld['validation']['miou']:.4f} | {oracle:.4f} | "
            f"{r:.4f} | {miou - oracle:+.4f} | "
            f"{miou - r:+.4f} | {res['risky']:.3f} | {risky_share:.3f} | "
            f"{targets(miou, oracle, r, res['risky'], risky_share)} |"
        )
    tot = {
        k: sum(t[k] for t in table.values())
        for k in ("ours", "default", "before", "oracle", "rule")
    }
    print(
        f"| sum | | {tot['ours']:.4f} | {tot['default']:.4f} | {tot['before']:.4f} | "
        f"{tot['oracle']:.4f} | "
        f"{tot['rule']:.4f} | {tot['ours'] - tot['oracle']:+.4f} | "
        f"{tot['ours'] - tot['rule']:+.4f} | | |"
    )
    print(
        "\nEach setting moved alone from the default: validation mIoU gained, summed over the "
        "worlds (each world scored as left out; a setting is not fitted per world)"
    )
    base = dict(cands[default])
    for key, values in GRID.items():
        for v in values:
            s = {**base, key: v}
            name = next((n for n, c in cands.items() if c == s), None)
            if name is None or s == base:
                continue
            gain = sum(val[w][name]["miou"] - val[w][default]["miou"] for w in worlds)
            worst = min(val[w][name]["miou"] - val[w][default]["miou"] for w in worlds)
            print(f"  {key}={v}: {gain:+.4f} summed, worst world {worst:+.4f}")
    totals = np.array([sum(figures[w][n] for w in worlds) for n in cands])
    best_all = list(cands)[int(np.flatnonzero(totals >= totals.max() - TOLERANCE)[0])]
    print(f"\nBest on all {len(worlds)} validation routes: {best_all}")
    print("\nTest routes (scored only), the defaults:")
    print("| world | ours PA / mIoU | IoU risky / non-trav. | rule PA / mIoU | ours − rule |")
    print("|---|---|---|---|---|")
    tests = {}
    for w in worlds:
        model, cld, rule, cells = records[w]
        t = score(model, cells["test"], unpredicted_of(cld), cands[default])
        tests[w] = {**t, "rule_miou": rule["miou"]}
        print(
            f"| {w} | {t['pa']:.4f} / {t['miou']:.4f} | {t['risky']:.3f} / "
            f"{t['non_traversable']:.3f} | {rule['pa']:.4f} / {rule['miou']:.4f} | "
            f"{t['miou'] - rule['miou']:+.4f} |"
        )
    print("\nAttribution (mIoU; default settings but the stages):")
    print(
        "| world | route | table alone | + beyond_drive | + risky_cells | + risky_fallback "
        "| + beyond_drive + risky_fallback | rule | oracle |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    attribution = {}
    for w in worlds:
        model, cld, rule, cells = records[w]
        for route in ("validation", "test"):
            m = cld["validation"] if route == "validation" else cld
            un = unpredicted_of(m)
            row = [
                score(model, cells[route], un, {**base, "stages": st})["miou"]
                for st in ATTRIBUTION.values()
            ]
            r = (rule["validation"] if route == "validation" else rule)["miou"]
            o = m["oracle"]["oracle_miou"]
            attribution[f"{w}/{route}"] = [*row, r, o]
            print(f"| {w} | {route} | " + " | ".join(f"{x:.4f}" for x in (*row, r, o)) + " |")
    if args.json:
        out = {"lowo": table, "attribution": attribution, "test": tests, "best_all": best_all}
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
