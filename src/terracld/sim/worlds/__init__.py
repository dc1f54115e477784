"""How each simulated world is scored: its ground-truth class table as configuration.

``WORLD.yaml`` is a fragment of the terracld configuration (the ``ground_truth`` section) that
``terracld demo`` and ``terracld benchmark`` apply under the user's ``--config`` / ``--set``, and
that ``terracld simulate`` copies beside the data as ``OUT/world_config.yaml`` for
``terracld experiment --config``.
"""

from __future__ import annotations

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
