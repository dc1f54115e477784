"""``terracld benchmark --quick`` on a tiny world: the table, the oracle beside, resuming."""

from __future__ import annotations

import json
from pathlib import Path

from terracld.experiment.benchmark import QUICK, finished_run, run_key, world_run, world_settings


def test_quick_benchmark_writes_the_table_and_resumes(tmp_path: Path, capsys):
    from test_faults import cli

    out = tmp_path / "bench"
    args = ["benchmark", "--quick", "--worlds", "hills", "--out", out, "-q"]
    code, _, err = cli(capsys, *args, "--methods", "rule,cld")
    assert code == 0, err
    table = json.loads((out / "benchmark.json").read_text())
    assert list(table["worlds"]) == ["hills"]
    for method in ("rule", "cld"):
        m = table["worlds"]["hills"]["methods"][method]
        assert m["sequences"] == {"training": "00000", "validation": "00001", "test": "00002"}
        assert 0 <= m["miou"] <= 1 and 0 <= m["validation"]["miou"] <= 1
        assert m["oracle"]["uses_ground_truth"] is True
        assert (out / "hills" / method / "report.md").is_file()
    # The hills' own table scores dirt as traversable.
    saved = (out / "hills" / "cld" / "config.yaml").read_text()
    assert "- dirt" in saved
    text = (out / "benchmark.md").read_text()
    assert "| hills | Ours (CLD) |" in text and "oracle mIoU (uses GT)" in text
    assert "per learned class" in text
    # Run again: the world and both finished runs are reused, the table is written again.
    (out / "benchmark.md").unlink()
    code, printed, err = cli(capsys, *args, "--methods", "cld,rule")
    assert code == 0, err
    assert printed.count("reusing the finished run") == 2
    assert "hills: reused" in printed
    table = json.loads((out / "benchmark.json").read_text())
    assert list(table["worlds"]["hills"]["methods"]) == ["cld", "rule"]
    assert (out / "benchmark.md").is_file()
    # Another setting is another run.
    config = world_settings("hills", QUICK, None)
    data = out / "hills" / "data"
    assert finished_run(
        out / "hills" / "rule", run_key(config, data, world_run("hills", QUICK), "rule")
    )
    other = world_settings("hills", QUICK.__class__(**{**QUICK.__dict__, "overrides": ()}), None)
    assert (
        finished_run(
            out / "hills" / "rule", run_key(other, data, world_run("hills", QUICK), "rule")
        )
        is None
    )


def test_benchmark_rejects_unknown_worlds_and_methods(tmp_path: Path, capsys):
    from test_faults import cli

    for bad in (["--worlds", "desert"], ["--worlds", "checks,moon"], ["--methods", "magic"]):
        code, _, err = cli(capsys, "benchmark", "--quick", "--out", tmp_path / "b", *bad)
        assert code == 2 and "terracld: error:" in err and "Traceback" not in err


def test_check_worlds_carry_their_simulation_vehicle_and_table(tmp_path: Path):
    import yaml

    from terracld.experiment.benchmark import BenchmarkSettings, world_names, world_run
    from terracld.sim.config import load_sim_config
    from terracld.sim.worlds import check_worlds

    checks = tuple(check_worlds())
    assert world_names("checks") == checks and len(checks) == 8
    assert world_names("all") == ("meadow", "gobi", "hills", *checks)
    assert world_names("check8, meadow,check8") == ("check8", "meadow")
    settings = BenchmarkSettings()
    run = world_run("check8", settings)
    # The simulation is what `terracld simulate --world meadow --seed 47 --frames 300 --config
    # FILE` gives with the entry's sections in FILE: a user can re-make it by hand.
    entry = check_worlds()["check8"]
    path = tmp_path / "check8.yaml"
    path.write_text(yaml.safe_dump(entry.sim))
    by_hand = load_sim_config(path, seed=47, frames=300, world={"style": "meadow"})
    assert run.sim == by_hand.model_copy(update={"sequences": 3})
    assert (run.sim.lidar.beams, run.sim.lidar.columns, run.sim.vehicle.length) == (40, 2048, 2.4)
    assert (run.val_frames, run.test_frames) == ("0:300:15", "0:300:6")
    config = world_settings("check8", settings, None)
    assert config.vehicle.length == 2.4 and config.vehicle.max_slope == 0.40
    assert "mud" in config.ground_truth.traversable and "bush" in config.ground_truth.risky
    # --seed moves a check world off its own seed; the three worlds keep their settings.
    assert world_run("check8", BenchmarkSettings(seed=2)).sim.seed == 49
    meadow = world_run("meadow", settings)
    assert (meadow.sim.seed, meadow.sim.frames, meadow.sim.lidar.columns) == (0, 300, 1024)
    assert (meadow.val_frames, meadow.test_frames) == ("0:100000:15", "0:100000:3")
    assert world_settings("meadow", settings, None).vehicle.length == 1.52


def test_quick_benchmark_on_a_check_world(tmp_path: Path, capsys):
    from test_faults import cli

    out = tmp_path / "bench"
    args = ["benchmark", "--quick", "--worlds", "check8", "--methods", "rule", "--out", out]
    code, _, err = cli(capsys, *args, "-q")
    assert code == 0, err
    table = json.loads((out / "benchmark.json").read_text())
    sim = table["worlds"]["check8"]["simulation"]
    assert (sim["seed"], sim["beams"], sim["frames"]) == (47, 40, 16)
    saved = (out / "check8" / "rule" / "config.yaml").read_text()
    assert "- mud" in saved and "length: 2.4" in saved
    text = (out / "benchmark.md").read_text()
    assert "check8**: meadow style, seed 47" in text
    # The machine is on record: trained methods give other digits on another CPU.
    assert table["machine"]["cores"] >= 1 and table["machine"]["torch"].startswith("2.")
    assert f"torch {table['machine']['torch']}" in text


def test_benchmark_table_sets_ours_against_the_rule():
    from terracld.experiment.benchmark_report import against_rule

    def method(test: float, val: float) -> dict:
        return {"miou": test, "validation": {"miou": val}}

    table = {
        "worlds": {
            "a": {"methods": {"cld": method(0.5, 0.6), "rule": method(0.4, 0.7)}},
            "b": {"methods": {"cld": method(0.3, 0.3), "rule": method(0.1, 0.2)}},
            "c": {"methods": {"rule": method(0.1, 0.2)}},
        }
    }
    text = "\n".join(against_rule(table))
    assert "| a | -0.1000 | +0.1000 |" in text and "| b | +0.1000 | +0.2000 |" in text
    assert "| c |" not in text
    assert "(1 of 2 above on validation) | +0.0000 | +0.3000 |" in text
    assert against_rule({"worlds": {"c": table["worlds"]["c"]}}) == []


def test_benchmark_table_says_which_levels_the_classes_give():
    """The table's class column: levels the K → level table gave the learned classes, and
    the share of cells a per-cell rule set (where every class is traversable, those rules
    alone give the map's other levels)."""
    from terracld.experiment.benchmark_report import class_levels_summary

    oracle = {
        "levels_given": ["traversable"] * 10 + ["non_traversable", "risky"],
        "share_set_per_cell": 0.0434,
    }
    assert class_levels_summary(oracle) == "10 / 1 / 1 (4.3 %)"
    assert class_levels_summary({"levels_given": ["traversable"] * 3}) == "3 / 0 / 0"


def test_benchmark_table_sets_ours_against_the_tighter_supervised_bound():
    """Ours and the oracle as shares of the higher bound, and the gap split three ways."""
    from terracld.experiment.benchmark_report import against_bound

    def ours(val: float, table: float, oracle: float) -> dict:
        return {
            "validation": {
                "miou": val,
                "oracle": {"oracle_miou": oracle},
                "attribution": {"table": {"miou": table}},
            }
        }

    def bound(val: float) -> dict:
        return {"validation": {"miou": val}}

    table = {
        "worlds": {
            "a": {"methods": {"cld": ours(0.4, 0.5, 0.6), "supervised": bound(0.8)}},
            "b": {
                "methods": {
                    "cld": ours(0.45, 0.4, 0.3),
                    "supervised": bound(0.3),
                    "supervised_net": bound(0.5),
                }
            },
            "c": {"methods": {"cld": ours(0.4, 0.4, 0.4)}},
        }
    }
    text = "\n".join(against_bound(table))
    assert "| a | 0.4000 | 0.5000 | 0.6000 | 0.8000 / – | 0.500 | 0.750 " in text
    assert "| +0.2000 | +0.1000 | +0.1000 |" in text  # partition, table, stages of a
    assert "| b | 0.4500 | 0.4000 | 0.3000 | 0.3000 / 0.5000 | 0.900 | 0.600 " in text
    assert "| c |" not in text  # no bound ran there
    assert (
        "| **sum** | 0.8500 | 0.9000 | 0.9000 | 1.3000 | 0.654 | 0.692 "
        "| +0.4000 | +0.0000 | +0.0500 |" in text
    )
    assert against_bound({"worlds": {"c": table["worlds"]["c"]}}) == []
