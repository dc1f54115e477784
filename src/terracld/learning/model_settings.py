"""The settings a trained model fixes, taken from its run's ``config.yaml`` at prediction time.

A model is trained on maps of one grid and one terrain model, with one architecture and K;
``predict``, ``stream``, ``classes`` and ``distill`` use those values whatever the command line
says, warn for each value set otherwise (not at its default), and write the values used.
"""

from __future__ import annotations

import logging
from pathlib import Path

import yaml

from terracld.config import TerraConfig, load_config, yaml_problem
from terracld.errors import ConfigError, InputError

log = logging.getLogger("terracld.learning")

# (section, key) the model fixes; a whole section where key is None.
MODEL_SETTINGS: tuple[tuple[str, str | None], ...] = (
    ("grid", None),
    ("model", None),
    ("terrain", "kind"),
    ("patch", "m"),
    ("patch", "w"),
    ("learning", "k"),
)


def run_config(model_path: Path) -> dict | None:
    """The sections of the ``config.yaml`` beside ``model_path``; None when there is none."""
    saved = Path(model_path).parent / "config.yaml"
    if not saved.is_file():
        return None
    try:
        tree = yaml.safe_load(saved.read_text())
    except yaml.YAMLError as exc:
        raise InputError(saved, f"not valid YAML ({yaml_problem(exc)})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(saved, f"cannot read the training run's configuration ({exc})") from None
    if not isinstance(tree, dict):
        raise InputError(saved, "not a configuration of a training run (no sections)")
    return tree


def with_model_settings(cfg: TerraConfig, model_path: Path) -> TerraConfig:
    """``cfg`` with the :data:`MODEL_SETTINGS` of the run that wrote ``model_path`` (its
    ``config.yaml``; ``cfg`` unchanged when the model lies without one)."""
    saved = Path(model_path).parent / "config.yaml"
    tree = run_config(model_path)
    if tree is None:
        return cfg
    ours = cfg.model_dump(mode="json")
    defaults = TerraConfig().model_dump(mode="json")
    changed: list[str] = []
    for section, key in MODEL_SETTINGS:
        theirs = tree.get(section)
        if not isinstance(theirs, dict):
            continue
        keys = [k for k in theirs if k in ours[section]] if key is None else [key]
        for k in keys:
            if k not in theirs or theirs[k] == ours[section][k]:
                continue
            if ours[section][k] != defaults[section][k]:  # given by the user: say it goes
                log.warning(
                    "%s.%s=%s ignored: the model was trained with %s (%s)",
                    section,
                    k,
                    ours[section][k],
                    theirs[k],
                    saved,
                )
            ours[section][k] = theirs[k]
            changed.append(f"{section}.{k}")
    if not changed:
        return cfg
    try:
        return load_config(base=ours)
    except ConfigError as exc:
        raise InputError(saved, f"the model's settings do not fit this run's ({exc})") from None
