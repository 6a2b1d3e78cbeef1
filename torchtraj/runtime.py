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

:func:`end_with_parent` makes a worker process end when the process that started it dies
(every pool worker of :mod:`torchtraj.parallel` calls it first), so a killed ``torchtraj study``
leaves no worker solving on.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

__all__ = ["configure_threads", "end_with_parent"]

#: ``prctl`` option: the signal the kernel sends this process when its parent dies (linux/prctl.h)
PR_SET_PDEATHSIG = 1


def configure_threads(num_threads: int | None = None, wait_policy: str = "PASSIVE") -> None:
    """Set ``OMP_WAIT_POLICY`` (default ``PASSIVE``) and, with ``num_threads``, ``OMP_NUM_THREADS``
    unless already set, and ``torch.set_num_threads(num_threads)`` if torch is loaded."""
    os.environ.setdefault("OMP_WAIT_POLICY", wait_policy)
    if num_threads is not None:
        os.environ.setdefault("OMP_NUM_THREADS", str(int(num_threads)))
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(int(num_threads))


def _parent_death_signal(sig: int) -> bool:
    """Linux: ask the kernel to send ``sig`` to this process when its parent dies; False elsewhere
    (or where ``prctl`` refuses)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, poll_s: float) -> None:
    while True:
        if os.getppid() != parent:  # re-parented: the parent is gone
            os._exit(1)
        time.sleep(poll_s)


def end_with_parent(parent: int | None = None, poll_s: float = 1.0) -> None:
    """End this process when its parent process dies.

    On Linux the kernel sends ``SIGTERM`` at the parent's death (``prctl(PR_SET_PDEATHSIG)``);
    everywhere a daemon thread also polls :func:`os.getppid` every ``poll_s`` seconds and exits
    the process once it changes (the orphan is re-parented).  ``parent``: the pid the caller knows
    as the parent (a pool's creator); if this process has another one already, the parent died
    before this call and the process exits at once.  Call it first in a worker process."""
    parent = os.getppid() if parent is None else int(parent)
    _parent_death_signal(signal.SIGTERM)
    if os.getppid() != parent:  # died before the signal was armed (or between the checks)
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent, float(poll_s)), name="torchtraj-parent-watch",
                     daemon=True).start()
