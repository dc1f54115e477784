"""Training checkpoints: everything a killed run needs to finish as if it had not stopped.

``checkpoint.pt`` holds the learner's state (query and key encoders, classifier, queues,
prototypes), the pseudo-label store, the optimizer, the RNG states, the next epoch and the log
rows so far. It is written atomically (temporary file, then rename), so a run killed while
saving keeps the previous checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from terracld.errors import InputError
from terracld.io import atomic_torch_save, read_torch_file

FORMAT = "terracld-checkpoint-1"


def rng_states() -> dict[str, Any]:
    states: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict[str, Any]) -> None:
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` (tensors, numbers, lists, dicts) to ``path`` atomically."""
    atomic_torch_save(path, {"format": FORMAT, **state})


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.exists():
        raise InputError(path, "checkpoint not found (nothing to resume)")
    return read_torch_file(path, FORMAT, "checkpoint")
