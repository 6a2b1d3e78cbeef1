"""Process-wide thread settings, applied explicitly (never on import).

Idle OpenMP threads spin by default; on a small machine running several processes side by
side (a study's cells, a test set's solves) that slows torch by 10-100x.  The ``torchtraj``
command (:mod:`torchtraj.console`) and every worker of :mod:`torchtraj.parallel` call
:func:`configure_threads`; a library user does the same as the first thing in a script:

    import torchtraj.runtime
    torchtraj.runtime.configure_threads()      # before torch is imported
    import torch, torchtraj ...

The environment variables only take effect in a process whose OpenMP runtime is not
loaded yet (torch loads it); settings the user made already always win.
"""

from __future__ import annotations

import os
import sys

__all__ = ["configure_threads"]


def configure_threads(num_threads: int | None = None, wait_policy: str = "PASSIVE") -> None:
    """Set ``OMP_WAIT_POLICY`` (default ``PASSIVE``) and, with ``num_threads``, ``OMP_NUM_THREADS``
    unless already set, and ``torch.set_num_threads(num_threads)`` if torch is loaded."""
    os.environ.setdefault("OMP_WAIT_POLICY", wait_policy)
    if num_threads is not None:
        os.environ.setdefault("OMP_NUM_THREADS", str(int(num_threads)))
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(int(num_threads))
