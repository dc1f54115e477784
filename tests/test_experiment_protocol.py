"""The validation protocol: the test route only scored, choices made on validation, recorded."""

from __future__ import annotations

import json
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from terracld.config import load_config
from terracld.experiment import methods
from terracld.experiment import protocol as runner
from terracld.experiment.pipeline import run_experiment_command
from terracld.experiment.protocol import run_experiment
from terracld.experiment.split import Split
from test_experiment import TINY


class Tainted(np.ndarray):
    """F_t of a test-route frame: survives slicing, so a fit that sees one can tell."""


def _arrays(value, depth: int = 0):
    """Every ndarray in ``value`` (lists, tuples, dicts, objects with ``features``)."""
    if depth > 4:
        return
    if isinstance(value, np.ndarray):
        yield value
    elif isinstance(value, list | tuple):
        for v in value:
            yield from _arrays(v, depth + 1)
    elif isinstance(value, dict):
        for v in value.values():
            yield from _arrays(v, depth + 1)
    elif hasattr(value, "features"):
        yield from _arrays(value.features, depth + 1)


@pytest.fixture
def taint_test_route(monkeypatch):
    """Mark the test route's (00002) F_t and record every fit that runs, with what it saw."""
    real = runner.iter_frame_inputs

    def marked(config, dataset, seq_name, chosen, **kwargs):
        for frame in real(config, dataset, seq_name, chosen, **kwargs):
            if seq_name == "00002":
                frame = replace(frame, features=frame.features.view(Tainted))
            yield frame

    monkeypatch.setattr(runner, "iter_frame_inputs", marked)
    calls: list[tuple[str, bool, set[str]]] = []

    def spy(module: str, name: str) -> None:
        import importlib

        mod = importlib.import_module(module)
        original = getattr(mod, name)

        def wrapper(*args, **kwargs):
            seen = list(_arrays([args, kwargs]))
            frames = [a for a in (*args, *kwargs.values()) if isinstance(a, list)]
            seqs = {getattr(f, "sequence", "") for lst in frames for f in lst} - {""}
            calls.append((name, any(isinstance(a, Tainted) for a in seen), seqs))
            return original(*args, **kwargs)

        monkeypatch.setattr(mod, name, wrapper)

    for module, name in (
        ("terracld.baselines.rule", "fit_rule"),
        ("terracld.baselines.ordae", "fit_ordae"),
        ("terracld.baselines.supervised", "fit_supervised"),
        ("terracld.baselines.supervised_net", "fit_supervised_net"),
        ("terracld.learning.training", "run_training"),
        ("terracld.learning.training", "key_cells"),  # the cells the K -> level policy reads
    ):
        spy(module, name)
    for cls in ("RuleMethod", "OrdaeMethod", "SupervisedMethod", "SupervisedNetMethod"):
        spy_select = getattr(__import__("terracld.experiment.methods", fromlist=[cls]), cls)
        original = spy_select.select

        def select(self, frames, _original=original, _name=cls):
            seen = {f.sequence for f in frames}
            calls.append(
                (f"{_name}.select", any(isinstance(f.features, Tainted) for f in frames), seen)
            )
            return _original(self, frames)

        monkeypatch.setattr(spy_select, "select", select)
    scored: list[bool] = []
    from terracld.baselines.rule import RuleModel

    predict = RuleModel.predict
    monkeypatch.setattr(
        RuleModel,
        "predict",
        lambda self, f, c: scored.append(isinstance(f, Tainted)) or predict(self, f, c),
    )
    return calls, scored


def test_a_test_routes_frames_never_reach_a_fit(
    tiny_world_3: Path, tmp_path: Path, taint_test_route, monkeypatch
):
    calls, scored = taint_test_route
    from terracld.baselines import supervised

    # few training cells keep the trees quick (the spy of the fixture stays underneath)
    monkeypatch.setattr(
        supervised, "fit_supervised", partial(supervised.fit_supervised, max_cells=2000)
    )
    config = load_config(overrides=TINY)
    result = run_experiment(
        config,
        tiny_world_3,
        Split.of("00000", "00002", "00001", val_frames="0:16:8", test_frames="0:16:8"),
        ["rule", "ordae", "supervised", "supervised_net", "cld"],
        work_dir=tmp_path / "runs",
    )
    names = {c[0] for c in calls}
    assert {
        "fit_rule",
        "fit_ordae",
        "fit_supervised",
        "fit_supervised_net",
        "run_training",
        "key_cells",
    } <= names
    assert {
        "RuleMethod.select",
        "OrdaeMethod.select",
        "SupervisedMethod.select",
        "SupervisedNetMethod.select",
    } <= names
    for name, tainted, seqs in calls:
        assert not tainted, f"{name} saw a frame of the test route"
        assert "00002" not in seqs, name
    assert {s for n, _, s in calls if n.endswith("select") for s in s} == {"00001"}
    assert any(scored) and not all(scored)  # the test route was predicted, validation too
    assert result.sequences == {"training": "00000", "validation": "00001", "test": "00002"}
    assert result.val_frames == [("00001", 0), ("00001", 8)]
    # The oracle diagnostic reads our per-cell classes: K classes, the model's own levels.
    oracle = result.methods["cld"].metrics(result.test_frames)["oracle"]
    assert len(oracle["classes"]) == config.learning.k
    cld = result.fitted["cld"]
    given = [c["level_given"] for c in oracle["classes"] if c["share"] > 0]
    from terracld.data.ontology import LEVEL_NAMES, Level

    assert set(given) <= {LEVEL_NAMES[Level(v)] for v in cld.levels}
    assert oracle["oracle_pa"] >= result.methods["cld"].confusion.scores().pa - 1e-9  # majority
    assert len(result.methods["rule"].metrics([])["oracle"]["classes"]) == 3  # its levels


def test_validation_choices_are_made_there_and_recorded(
    tiny_world_3: Path, tmp_path: Path, monkeypatch
):
    monkeypatch.setattr(methods, "RISKY_FACTOR_CHOICES", (1.0, 10.0))
    config = load_config(overrides=[*TINY, "baselines.rule_risky_factor=3.0"])
    metrics = run_experiment_command(
        config,
        tiny_world_3,
        Split.of("00000", "00002", "00001", val_frames="0:16:4", test_frames="0:16:8"),
        ["rule", "ordae"],
        tmp_path,
        tsne=False,
    )
    rule = json.loads((tmp_path / "rule" / "metrics.json").read_text())
    assert rule == json.loads(json.dumps(metrics["rule"]))
    assert rule["sequences"] == {"training": "00000", "validation": "00001", "test": "00002"}
    assert rule["validation"]["frames"] == 4 and 0 <= rule["validation"]["miou"] <= 1
    choice = rule["chosen_on_validation"]["baselines.rule_risky_factor"]
    tried = [c["value"] for c in choice["candidates"]]
    assert tried == [3.0, 1.0, 10.0]  # the configured value first
    best = max(c["validation_miou"] for c in choice["candidates"])
    first_best = next(c["value"] for c in choice["candidates"] if c["validation_miou"] == best)
    assert choice["value"] == first_best
    ordae = metrics["ordae"]["chosen_on_validation"]["baselines.ordae_grey"]
    assert ordae["candidates"][0]["value"] == [0.3, 0.7]
    report = (tmp_path / "report.md").read_text()
    assert "## Chosen on the validation route" in report
    assert "`baselines.rule_risky_factor`" in report and "val. mIoU" in report
    assert "00001 (4 frames" in report


def test_the_chosen_value_is_the_one_used_on_the_test_route(
    tiny_world_3: Path, tmp_path: Path, monkeypatch
):
    """With a single candidate the choice is that candidate, and test scores are that model's."""

    def rule_run(choices: tuple[float, ...], *overrides: str):
        monkeypatch.setattr(methods, "RISKY_FACTOR_CHOICES", choices)
        config = load_config(overrides=[*TINY, *overrides])
        return run_experiment(
            config,
            tiny_world_3,
            Split.of("00000", "00002", "00001", val_frames="0:16:8", test_frames="0:16:8"),
            ["rule"],
        )

    runs = {}
    for factor in (1.0, 10.0):
        result = rule_run((), f"baselines.rule_risky_factor={factor}")
        runs[factor] = result.methods["rule"].confusion.counts
    result = rule_run((10.0,), "baselines.rule_risky_factor=1.0")
    chosen = result.chosen["rule"]["baselines.rule_risky_factor"]["value"]
    np.testing.assert_array_equal(result.methods["rule"].confusion.counts, runs[chosen])


def test_sequences_must_differ(tiny_world_3: Path):
    from terracld.errors import TerraError

    with pytest.raises(TerraError, match="in the validation and the test sequences"):
        Split.of("00000", "00002", "00002")
    with pytest.raises(TerraError, match="lacks"):
        run_experiment(
            load_config(overrides=TINY), tiny_world_3, Split.of("00000", "00007"), ["rule"]
        )
