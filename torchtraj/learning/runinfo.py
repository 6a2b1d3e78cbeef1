"""Deprecated: ``run.json``'s record moved to :mod:`torchtraj.run` (``from torchtraj.run import RunInfo``).

This alias re-exports its names for one release and warns on import."""

import warnings

from torchtraj.run.info import RUN_FORMAT, RunInfo, class_path

__all__ = ["RUN_FORMAT", "RunInfo", "class_path"]

warnings.warn("torchtraj.learning.runinfo is deprecated and will be removed after 0.2; import RunInfo "
              "from torchtraj.run", DeprecationWarning, stacklevel=2)
