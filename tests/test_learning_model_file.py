"""A model.pt without a training-only buffer, or with the buffers and options of an older
learner at the values this one builds, still loads; a foreign one says why."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from terracld.config import load_config
from terracld.errors import InputError
from terracld.learning.build import learner_args, make_learner
from terracld.learning.checkpoint import load_model, save_model

CHANNELS = ("mu_obs", "var_obs", "mu", "var", "dz", "normal_angle", "concavity", "observed")


def small_model(
    tmp_path: Path,
    drop: tuple[str, ...] = (),
    extra: str | None = None,
    old_args: dict[str, dict[str, object]] | None = None,
) -> Path:
    """A model.pt without the state entries ``drop``, with a zero entry ``extra``, and with the
    ``learner_args`` sections updated by ``old_args``."""
    cfg = load_config(None, ["model.dim=8", "model.heads=2", "model.depth=1", "learning.queue=16"])
    args = learner_args(cfg, len(CHANNELS), CHANNELS)
    core = make_learner(**args)
    with torch.no_grad():
        core.prototypes.mul_(-1.0)  # something to find again after loading
    state = {k: v for k, v in core.state_dict().items() if k not in drop}
    if extra:
        state[extra] = torch.zeros(1)
    path = tmp_path / "run" / "model.pt"
    path.parent.mkdir(parents=True)
    for section, values in (old_args or {}).items():
        args[section] = {**args[section], **values}
    meta = {"learner_args": args}
    save_model(path, core, meta)
    blob = torch.load(path, weights_only=False)
    blob["state_dict"] = state
    torch.save(blob, path)
    return path


def test_a_model_written_before_the_training_only_buffers_loads(tmp_path: Path) -> None:
    path = small_model(tmp_path, drop=("class_prior",))
    core, _ = load_model(path)
    saved = torch.load(path, weights_only=False)["state_dict"]
    assert torch.equal(core.prototypes, saved["prototypes"])
    assert torch.allclose(core.class_prior, torch.full((core.k,), 1.0 / core.k))


def test_a_model_missing_its_weights_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="missing prototypes"):
        load_model(small_model(tmp_path, drop=("prototypes",)))
    with pytest.raises(InputError, match="unknown surplus"):
        load_model(small_model(tmp_path / "b", extra="surplus"))


def test_a_model_of_an_older_learner_loads_where_its_removed_options_were_off(
    tmp_path: Path,
) -> None:
    old = {"encoder_args": {"relative_position_bias": False}, "token_input": {"log_scales": {}}}
    path = small_model(tmp_path, old_args=old)
    blob = torch.load(path, weights_only=False)
    blob["state_dict"]["idle_steps"] = torch.zeros(3, dtype=torch.long)
    blob["state_dict"]["token_centres"] = torch.zeros(3, 5)
    blob["state_dict"]["token_weights"] = torch.ones(5)
    torch.save(blob, path)
    core, _ = load_model(path)
    assert torch.equal(core.prototypes, blob["state_dict"]["prototypes"])
    assert "idle_steps" not in core.state_dict()


@pytest.mark.parametrize(
    ("old", "setting"),
    [
        ({"encoder_args": {"relative_position_bias": True}}, "model.relative_position_bias"),
        ({"token_input": {"log_scales": {"var": 1e-4}}}, "model.log_scales"),
    ],
)
def test_a_model_trained_with_a_removed_option_is_refused_in_one_line(
    tmp_path: Path, old: dict[str, dict[str, object]], setting: str
) -> None:
    with pytest.raises(InputError, match=setting.replace(".", r"\.")) as err:
        load_model(small_model(tmp_path, old_args=old))
    assert "model.pt" in str(err.value) and "\n" not in str(err.value)
