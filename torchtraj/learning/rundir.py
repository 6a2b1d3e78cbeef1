"""Deprecated: the run directory moved to :mod:`torchtraj.run` (``from torchtraj.run import RunDirectory``).

This alias re-exports its names for one release and warns on import."""

import warnings

from torchtraj.run.directory import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, RunDirectory, file_sha256

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "RunDirectory", "file_sha256"]

warnings.warn("torchtraj.learning.rundir is deprecated and will be removed after 0.2; import RunDirectory "
              "from torchtraj.run", DeprecationWarning, stacklevel=2)
