"""Thread pools on a CPU shared with other processes.

PyTorch's OpenMP threads spin while they wait for each other; beside a busy process a
spinning thread takes the core the working thread needs. With ``OMP_WAIT_POLICY=PASSIVE``
they sleep instead. The variable is read when OpenMP starts, so it is set before the first
``import torch`` (``terracld.cli`` sets it at import); a value in the environment wins.
Figures: docs/decisions/omp-wait-policy.md.
"""

from __future__ import annotations

import os


def configure_threads() -> None:
    """Waiting OpenMP threads sleep (``OMP_WAIT_POLICY=PASSIVE``) unless the environment says
    otherwise; call before torch is imported."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
