"""A saved model's level policy under the settings ``predict``, ``stream`` and ``classes`` run
with (learning/model_policy.py): fitted again from the cells beside the model where a policy
setting is set otherwise, the model's own where nothing differs or the cells are missing."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from terracld.config import TerraConfig, load_config
from terracld.data.ontology import Level
from terracld.learning.model_file import ModelRecord
from terracld.learning.model_policy import changed_settings, policy_for
from terracld.levels.evidence import CellTable
from terracld.levels.fit import fit_policy

T, R, N = Level.TRAVERSABLE, Level.RISKY, Level.NON_TRAVERSABLE


def key_cells() -> CellTable:
    """Class 0 flat ground; class 1 0.6 m tall cells of ρ 0.14: rigid (non-traversable) at the
    default rigid line 0.16, compliant (risky) at 0.12."""
    n = 300
    cls = np.repeat(np.array([0, 1], np.uint8), n)
    dz = np.concatenate([np.full(n, 0.02), np.full(n, 0.6)]).astype(np.float32)
    f32 = np.float32
    return CellTable(
        cls=cls,
        observed=np.ones(2 * n, bool),
        dz=dz,
        penetration=np.full(2 * n, 0.14, f32),
        slope=np.full(2 * n, 0.05, f32),
        cost=np.full(2 * n, np.nan, f32),
        driven=cls == 0,
        truth=np.full(2 * n, 255, np.uint8),
    )


def saved_model(tmp_path: Path, with_cells: bool = True) -> tuple[ModelRecord, Path]:
    cfg = TerraConfig()
    key = key_cells()
    driven = key.select(key.driven)
    fit = fit_policy(key, driven, 2, cfg.vehicle, cfg.levels, None)
    if with_cells:
        key.save(tmp_path / "key_cells.npz")
        driven.save(tmp_path / "driven_cells.npz")
    record = ModelRecord(
        learner_args={},
        channels=("dz",),
        patch=4,
        window=3,
        tau=0.07,
        class_from="prototypes",
        key_frames=(0,),
        log=(),
        levels=tuple(fit.policy.levels),
        class_statistics=fit.statistics(),
        level_policy=fit.policy,
    )
    return record, tmp_path / "model.pt"


def test_a_policy_setting_given_at_prediction_refits_the_class_table(tmp_path: Path, caplog):
    record, path = saved_model(tmp_path)
    assert list(record.levels) == [T, N]
    cfg = load_config(None, ["levels.rigid_penetration=0.12"])
    with caplog.at_level(logging.WARNING, logger="terracld.learning"):
        out = policy_for(record, cfg, path)
    assert list(out.levels) == [T, R] and out.level_policy.levels == [T, R]
    assert out.level_policy.lines.rigid == 0.12
    assert out.level_policy.settings["levels.rigid_penetration"] == 0.12
    assert "fitted again" in caplog.text


def test_defaults_and_the_models_own_values_keep_its_policy(tmp_path: Path):
    record, path = saved_model(tmp_path)
    assert policy_for(record, TerraConfig(), path) is record
    same = load_config(None, ["levels.rigid_penetration=0.16", "levels.stages=[]"])
    assert policy_for(record, same, path) is record  # stages are applied, not fitted
    assert changed_settings(record.level_policy.settings, same) == {}


def test_without_the_cells_beside_it_the_models_policy_applies_with_a_warning(
    tmp_path: Path, caplog
):
    record, path = saved_model(tmp_path, with_cells=False)
    cfg = load_config(None, ["vehicle.max_brush_height=0.5"])
    with caplog.at_level(logging.WARNING, logger="terracld.learning"):
        assert policy_for(record, cfg, path) is record
    assert "vehicle.max_brush_height=0.5" in caplog.text and "key_cells.npz" in caplog.text


def test_predict_with_a_policy_setting_refits_the_trained_models_table(
    tiny_world_3, quick_model_3, tmp_path
):
    """``terracld train`` then ``terracld predict --set levels.rigid_penetration=…``: the maps
    carry the class table fitted with that setting from the cells saved beside the model (every
    class rigid, so none is risky), and without ``--set`` the model's own."""
    import subprocess

    from terracld.experiment.benchmark import QUICK

    sets = [a for s in [*QUICK.overrides, "distill.with_training=false"] for a in ("--set", s)]
    config = ["--config", str(tiny_world_3 / "world_config.yaml")]

    def terracld(*args: object) -> subprocess.CompletedProcess:
        from conftest import run_terracld

        return run_terracld(*args, *config, *sets)

    model = quick_model_3

    def table(*extra: str) -> tuple[list[int], str]:
        out = tmp_path / f"pred{len(extra)}"
        args = ["predict", tiny_world_3, "--seq", "00002", "--frames", "0:16:8"]
        res = terracld(*args, "--model", model, "--out", out, "--no-png", "-q", *extra)
        assert res.returncode == 0, res.stderr
        with np.load(out / "P_000000.npz") as p:
            return p["levels"].tolist(), res.stderr

    own, quiet = table()
    assert "fitted again" not in quiet
    everything_rigid = ["--set", "levels.rigid_penetration=10.0"]
    refitted, told = table(*everything_rigid)
    assert "fitted again" in told and "levels.rigid_penetration=10.0" in told
    assert R not in refitted and len(refitted) == len(own)
