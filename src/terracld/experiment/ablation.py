"""The paper's ablations as one run: input, encoder, loss (Table I) and K (Fig. 5).

Every variant is the default configuration with one change, run by
:func:`terracld.experiment.protocol.run_experiment`; the default is run once for all groups.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from terracld.config import TerraConfig, config_to_yaml, load_config
from terracld.io import atomic_write_text, require_complete

# group -> [(variant name, overrides)]; the default variant has no override.
GROUPS: dict[str, list[tuple[str, list[str]]]] = {
    "input": [("s_bev", ["terrain.kind=s_bev"]), ("m_bev", ["terrain.kind=m_bev"]), ("full", [])],
    "encoder": [
        ("resnet18", ["model.encoder=resnet18"]),
        ("alexnet", ["model.encoder=alexnet"]),
        ("lw_transformer", []),
    ],
    "loss": [("cont", ["learning.loss=cont"]), ("cls", ["learning.loss=cls"]), ("sum", [])],
    # K = 2 … 8 (the paper's Fig. 5) and 12, the default (docs/learning.md)
    "k": [(f"k{k}", [f"learning.k={k}"]) for k in (*range(2, 9), 12)],
}


def variant_config(base: TerraConfig, overrides: list[str]) -> TerraConfig:
    """``base`` with ``overrides`` applied (validated like the command line's --set)."""
    return load_config(base=base.model_dump(mode="json"), overrides=overrides)


def default_key(config: TerraConfig) -> tuple[str, str, str, int]:
    return (config.terrain.kind, config.model.encoder, config.learning.loss, config.learning.k)


def default_variants(config: TerraConfig) -> dict[str, str]:
    """The input, encoder and loss of ``config``: the row every ablation group shares."""
    return {
        "input": config.terrain.kind,
        "encoder": config.model.encoder,
        "loss": config.learning.loss,
    }


def read_ablation(folder: Path) -> dict[str, dict[str, dict[str, Any]]]:
    """The ``{group: {variant: metrics}}`` table a ``terracld ablation --out FOLDER`` wrote."""
    from terracld.errors import InputError

    path = folder / "ablation.json"
    require_complete(folder, "ablation run")
    if not path.is_file():
        raise InputError(path, "not found: run `terracld ablation --out` on that folder first")
    try:
        table = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not a JSON file ({exc})") from None
    if not isinstance(table, dict) or not set(table) <= set(GROUPS):
        raise InputError(path, f"not an ablation table (groups {', '.join(GROUPS)})")
    for group, variants in table.items():
        for name, m in variants.items() if isinstance(variants, dict) else [(group, None)]:
            figures = [m.get(k) for k in ("pa", "miou")] if isinstance(m, dict) else [None]
            if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in figures):
                raise InputError(path, f"{group}/{name}: no PA and mIoU figures")
            if group == "k" and not (name[:1] == "k" and name[1:].isdigit()):
                raise InputError(path, f"k/{name}: a K variant is named kN, N its K (k2 … k8, k12)")
    return table


def finished(
    folder: Path, config: TerraConfig, require: tuple[str, ...] = ()
) -> dict[str, Any] | None:
    """The metrics of a variant already run in ``folder`` with this very configuration (and
    holding the ``require`` entries, e.g. ``validation``)."""
    metrics, saved = folder / "metrics.json", folder / "config.yaml"
    if metrics.exists() and saved.exists() and saved.read_text() == config_to_yaml(config):
        m = json.loads(metrics.read_text())
        if all(key in m for key in require):
            return m
    return None


def run_ablations(
    base: TerraConfig,
    groups: list[str],
    run_variant: Callable[[TerraConfig, Path], dict[str, Any]],
    out_dir: Path,
    require: tuple[str, ...] = (),
) -> dict[str, dict[str, dict[str, Any]]]:
    """Run each variant of ``groups`` once (``run_variant(config, folder) -> metrics``), except
    those equal to one already run or whose folder holds a run with the same configuration.
    Returns ``{group: {variant: metrics}}`` and writes it to ``OUT/ablation.json``."""
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        from terracld.errors import TerraError

        raise TerraError(f"unknown ablation group {unknown[0]!r} (input, encoder, loss, k)")
    done: dict[tuple[str, str, str, int], dict[str, Any]] = {}
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for group in groups:
        table[group] = {}
        for name, overrides in GROUPS[group]:
            config = variant_config(base, overrides)
            key = default_key(config)
            if key not in done:
                folder = out_dir / "runs" / "_".join(str(k) for k in key)
                done[key] = finished(folder, config, require) or run_variant(config, folder)
            table[group][name] = done[key]
            atomic_write_text(out_dir / "ablation.json", json.dumps(table, indent=2) + "\n")
    return table
