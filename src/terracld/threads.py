"""Threads and processes on a CPU shared with other processes.

PyTorch's OpenMP threads spin while they wait for each other; beside a busy process a
spinning thread takes the core the working thread needs. With ``OMP_WAIT_POLICY=PASSIVE``
they sleep instead. The variable is read when OpenMP starts, so it is set before the first
``import torch`` (``terracld.cli`` sets it at import); a value in the environment wins.
Figures: docs/decisions/omp-wait-policy.md.

Work beside a deadline (``stream --learn``'s learner process, its snapshot loader thread) runs
:data:`NICE` steps below the loop (:func:`lower_priority`): on a busy CPU it yields to the loop.
"""

from __future__ import annotations

import os
import sys

NICE = 10  # steps of niceness below the loop


def configure_threads() -> None:
    """Waiting OpenMP threads sleep (``OMP_WAIT_POLICY=PASSIVE``) unless the environment says
    otherwise; call before torch is imported."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def lower_priority() -> None:
    """This thread (Linux schedules each thread) runs :data:`NICE` steps below where it ran;
    where that is not permitted, or not Linux, it keeps its priority."""
    if sys.platform != "linux":
        return
    try:
        os.setpriority(os.PRIO_PROCESS, 0, min(19, os.getpriority(os.PRIO_PROCESS, 0) + NICE))
    except OSError:
        pass
