"""How each simulated world is scored: its ground-truth class table as configuration.

``WORLD.yaml`` is a fragment of the terracld configuration (the ``ground_truth`` section) that
``terracld demo`` and ``terracld benchmark`` apply under the user's ``--config`` / ``--set``, and
that ``terracld simulate`` copies beside the data as ``OUT/world_config.yaml`` for
``terracld experiment --config``. ``checks.yaml`` holds further worlds: simulations on other
terrain, sensors and vehicles that ``terracld benchmark --worlds checks`` runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

FOLDER = Path(__file__).resolve().parent


def world_config_path(style: str) -> Path:
    """The configuration fragment of world ``style`` (``meadow``, ``gobi``, ``hills``)."""
    return FOLDER / f"{style}.yaml"


def world_config(style: str) -> dict[str, Any]:
    """The fragment of ``style`` as a mapping of configuration sections."""
    return dict(yaml.safe_load(world_config_path(style).read_text()) or {})


@dataclass(frozen=True)
class CheckWorld:
    """One world of ``checks.yaml``: a simulation and how it is scored."""

    name: str
    tries: str
    style: str
    seed: int
    frames: int
    val_frames: str
    test_frames: str
    sim: dict[str, Any]  # simulator sections over the style's defaults
    ground_truth: dict[str, Any]  # where its table differs from its style's


def check_worlds() -> dict[str, CheckWorld]:
    """The worlds of ``sim/worlds/checks.yaml``, by name, in the file's order."""
    entries = yaml.safe_load((FOLDER / "checks.yaml").read_text()) or {}
    return {
        name: CheckWorld(
            name=name,
            tries=str(e["tries"]),
            style=str(e["style"]),
            seed=int(e["seed"]),
            frames=int(e["frames"]),
            val_frames=str(e["val_frames"]),
            test_frames=str(e["test_frames"]),
            sim=dict(e.get("sim") or {}),
            ground_truth=dict(e.get("ground_truth") or {}),
        )
        for name, e in entries.items()
    }
