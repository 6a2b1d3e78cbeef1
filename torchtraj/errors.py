"""The error hierarchy of torchtraj.

Every error raised on bad *input* derives from :class:`TorchTrajError` and
from the matching builtin (``ValueError`` / ``TypeError`` / ``KeyError``), so
callers can catch either.  Failed optimal-control solves are *not* errors:
they come back as a ``Trajectory`` with ``success=False``.
"""

from __future__ import annotations


class TorchTrajError(Exception):
    """Base class of all errors raised by torchtraj on bad input."""


class ShapeError(TorchTrajError, ValueError):
    """An array has the wrong shape (names expected and received shapes)."""


class DTypeError(TorchTrajError, TypeError):
    """Arrays of mixed or unsupported dtypes were passed together."""


class DeviceError(TorchTrajError, ValueError):
    """Tensors on different devices were passed together."""


class NonFiniteError(TorchTrajError, ValueError):
    """An input holds NaN or infinite values."""


class OutOfBoundsError(TorchTrajError, ValueError):
    """A state or control lies outside its box."""


class ConfigError(TorchTrajError, KeyError):
    """A configuration names an unknown key or holds a value of the wrong type."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class StoreError(TorchTrajError, OSError):
    """A stored file is missing, truncated or corrupted (names the file)."""


class NotFittedError(TorchTrajError, RuntimeError):
    """A model was used for prediction before it was fitted."""


class ExportError(TorchTrajError, ValueError):
    """A policy cannot be exported as asked: no trained approximator, an unbounded control box, an
    output that exists (without ``overwrite``), a program that does not reproduce the library."""


class LockedError(TorchTrajError, RuntimeError):
    """A run directory or store is in use by another process (names the holder)."""


class NoSuccessError(TorchTrajError, RuntimeError):
    """A learning run ended without a single successful trajectory (what it computed is saved).

    ``result`` is the run's :class:`~torchtraj.learning.loop.LoopResult`."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class UnfaithfulConfigError(ConfigError):
    """An object's ``config()`` cannot rebuild it (an init argument it leaves out, one that is not plain
    data): it would be lost where the object is recorded (``run.json``, a run's fingerprint) or rebuilt
    from its class path in a worker process.  Names the class, the argument and the fix."""


class CellsFailedError(TorchTrajError, RuntimeError):
    """Cells of a study failed (their errors are in the study's ``cells.json``; the others finished).

    ``records`` are the study's cell records, the failed ones with their ``error``."""

    def __init__(self, message: str, records=None):
        super().__init__(message)
        self.records = records
