"""The learner's process of ``terracld stream --learn``, from the inside: a lower priority,
one thread, death with its parent, Ctrl-C left to the loop; messages in, rounds and snapshots
out, until the drive has ended, then the final round (``OnlineLearner.finish``)."""

from __future__ import annotations

import queue
import signal
from pathlib import Path
from typing import Any

import torch

from terracld.io import atomic_write_text, release_in_child
from terracld.stream.learner import ERROR_FILE, OnlineLearner
from terracld.threads import lower_priority


def learner_main(
    cfg_json: str, out_dir: str, inbox: Any, prior: str | None, stopping: Any = None
) -> None:
    """The learner process: lower priority, one thread, dies with its parent; Ctrl-C is the
    loop's to handle, which then ends the drive (``stopping``: an Event it sets then)."""
    from terracld.config import TerraConfig

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    release_in_child()
    lower_priority()
    torch.set_num_threads(1)
    cfg = TerraConfig.model_validate_json(cfg_json)
    ended = (lambda: False) if stopping is None else stopping.is_set
    learner = OnlineLearner(cfg, Path(out_dir), None if prior is None else Path(prior), ended)
    try:
        serve(learner, inbox)
    except BaseException as exc:  # the loop reports it; the reason stays beside the snapshots
        atomic_write_text(learner.dir / ERROR_FILE, f"{type(exc).__name__}: {exc}\n")
        raise


def serve(learner: OnlineLearner, inbox: Any) -> None:
    """Messages in, rounds and snapshots out, until the drive has ended."""
    while True:
        busy = learner.reservoir.items and not learner.stopped
        try:
            message = inbox.get(timeout=0.0 if busy else 0.2)
            learner.handle(message)
            while True:  # everything waiting, before the next round
                learner.handle(inbox.get_nowait())
        except queue.Empty:
            pass
        if learner.stopped:  # the last snapshot: trained on every key frame of the drive
            learner.finish(learner.cfg.learn.final_round_s)
            return
        learner.work()
