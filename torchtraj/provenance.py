"""Where a result came from: the source commit and the versions of the libraries it ran with.

Recorded in every run's ``run.json`` (``provenance``) and in exported policies, so that tables
built from many runs can refuse to mix code versions (``scripts/seed_table.py``).
"""

from __future__ import annotations

import os
import subprocess
from importlib import metadata
from pathlib import Path

#: the distributions whose versions a run records beyond a trajectory store's (torchtraj, casadi, numpy, torch)
LIBRARIES = ("gpytorch", "linear_operator", "lightning", "scipy")


def git_commit(path: str | os.PathLike | None = None) -> str | None:
    """The commit of the git checkout holding ``path`` (default: torchtraj's source), ``"+dirty"``
    appended where tracked files changed; ``None`` outside a checkout or without git."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=where,
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


def versions() -> dict[str, str | None]:
    """A trajectory store's versions (:func:`torchtraj.ocp.store.library_versions`: torchtraj, casadi,
    numpy, torch, Python) and those of :data:`LIBRARIES` (``None`` where not installed)."""
    from torchtraj.ocp.store import library_versions

    out: dict[str, str | None] = dict(library_versions())
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance() -> dict:
    """``{"commit": ..., "versions": {...}}`` of this process."""
    return {"commit": git_commit(), "versions": versions()}
