"""A model.pt from before a training-only buffer existed still loads; a foreign one says why."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from terracld.config import load_config
from terracld.errors import InputError
from terracld.learning.build import learner_args, make_learner
from terracld.learning.checkpoint import load_model, save_model


def small_model(tmp_path: Path, drop: tuple[str, ...] = (), extra: str | None = None) -> Path:
    cfg = load_config(None, ["model.dim=8", "model.heads=2", "model.depth=1", "learning.queue=16"])
    args = learner_args(cfg, 8)
    core = make_learner(**args)
    with torch.no_grad():
        core.prototypes.mul_(-1.0)  # something to find again after loading
    state = {k: v for k, v in core.state_dict().items() if k not in drop}
    if extra:
        state[extra] = torch.zeros(1)
    path = tmp_path / "run" / "model.pt"
    path.parent.mkdir(parents=True)
    meta = {"learner_args": args}
    save_model(path, core, meta)
    blob = torch.load(path, weights_only=False)
    blob["state_dict"] = state
    torch.save(blob, path)
    return path


def test_a_model_written_before_the_training_only_buffers_loads(tmp_path: Path) -> None:
    path = small_model(tmp_path, drop=("idle_steps", "class_prior"))
    core, _ = load_model(path)
    saved = torch.load(path, weights_only=False)["state_dict"]
    assert torch.equal(core.prototypes, saved["prototypes"])
    assert torch.allclose(core.class_prior, torch.full((core.k,), 1.0 / core.k))


def test_a_model_missing_its_weights_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="missing prototypes"):
        load_model(small_model(tmp_path, drop=("prototypes",)))
    with pytest.raises(InputError, match="unknown surplus"):
        load_model(small_model(tmp_path / "b", extra="surplus"))
