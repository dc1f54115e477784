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
from terracld.io import atomic_torch_save, require_complete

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
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # a torn or foreign file: say so in one line
        raise InputError(path, f"not a readable checkpoint ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise InputError(path, f"not a {FORMAT} file")
    return state


MODEL_FORMAT = "terracld-model-1"


def save_model(path: str | Path, core: torch.nn.Module, meta: dict[str, Any]) -> None:
    """The trained model: the learner's state and what prediction needs (``meta``)."""
    atomic_torch_save(path, {"format": MODEL_FORMAT, "state_dict": core.state_dict(), **meta})


def load_model(path: str | Path) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The learner of a ``model.pt`` (on the CPU, eval mode) and its metadata."""
    from terracld.learning.build import make_learner

    path = Path(path)
    if not path.exists():
        raise InputError(path, "model file not found")
    require_complete(path.parent, "training run")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # a torn or foreign file: say so in one line
        raise InputError(path, f"not a readable model file ({exc})") from None
    if not isinstance(blob, dict) or blob.get("format") != MODEL_FORMAT:
        raise InputError(path, f"not a {MODEL_FORMAT} file (a checkpoint.pt is not a model.pt)")
    core = make_learner(**current_learner_args(path, blob["learner_args"]))
    missing, unexpected = core.load_state_dict(blob.pop("state_dict"), strict=False)
    # training-only buffers added since a model was written keep their initial values
    lost = [k for k in missing if k not in TRAINING_ONLY_BUFFERS]
    if lost or unexpected:
        what = ", ".join([*(f"missing {k}" for k in lost), *(f"unknown {k}" for k in unexpected)])
        raise InputError(path, f"does not fit this version's learner ({what})")
    return core.eval(), blob


# Buffers of the learner that prediction never reads; a model.pt without them still loads.
TRAINING_ONLY_BUFFERS = ("class_prior",)

# ``make_learner`` options that older model files may name: (section, key, the one value this
# version builds, the configuration setting it came from).
REMOVED_LEARNER_OPTIONS = (
    ("encoder_args", "relative_position_bias", False, "model.relative_position_bias"),
    ("token_input", "log_scales", {}, "model.log_scales"),
)


def current_learner_args(path: Path, args: dict[str, Any]) -> dict[str, Any]:
    """``learner_args`` of a model file without the options of :data:`REMOVED_LEARNER_OPTIONS`
    where they hold the value this version builds; a model trained with another is refused."""
    args = dict(args)
    for section, key, built, setting in REMOVED_LEARNER_OPTIONS:
        part = args.get(section)
        if not isinstance(part, dict) or key not in part:
            continue
        if part[key] != built:
            raise InputError(
                path, f"trained with {setting} = {part[key]!r}, which this version does not have"
            )
        args[section] = {k: v for k, v in part.items() if k != key}
    return args
