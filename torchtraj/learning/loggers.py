"""The run's Lightning logger: a shorthand (``"csv"``, ``"tensorboard"``, ``"none"``), a
``{class_path, init_args}`` mapping of any :class:`lightning.pytorch.loggers.Logger`
(``CSVLogger``, ``TensorBoardLogger``, ``MLFlowLogger``, ``WandbLogger``, ...) or an instance.

A run keeps one log across resumes: where the logger class takes them and the config leaves
them out, ``save_dir`` is the run directory, ``name`` is ``lightning_logs`` and ``version`` is 0,
so a resumed run appends to the log it started (``lightning_logs/version_0``) instead of opening
a new version.
"""

from __future__ import annotations

import inspect
import warnings
from pathlib import Path
from typing import Any

from lightning.pytorch.loggers import CSVLogger, Logger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter

from torchtraj.errors import ConfigError
from torchtraj.validation import import_subclass

__all__ = ["LOGGER_SHORTHANDS", "RunCSVLogger", "make_logger"]

#: the shorthands and the logger class each stands for
LOGGER_SHORTHANDS = {"csv": "torchtraj.learning.loggers.RunCSVLogger",
                     "tensorboard": "lightning.pytorch.loggers.TensorBoardLogger"}


class _AppendingWriter(ExperimentWriter):
    """Lightning's CSV writer that continues an existing ``metrics.csv`` (Lightning's deletes it)."""

    def _check_log_dir_exists(self) -> None:
        if self._fs.isfile(self.metrics_file_path):
            with self._fs.open(self.metrics_file_path, "r", newline="") as fh:
                header = fh.readline().strip()
            self.metrics_keys = sorted(k for k in header.split(",") if k)


class RunCSVLogger(CSVLogger):
    """:class:`lightning.pytorch.loggers.CSVLogger` that appends to its version's ``metrics.csv``
    when a run resumes (Lightning's own starts the file again), so a run keeps one log."""

    @property
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _AppendingWriter(log_dir=self.log_dir)
        return self._experiment


def make_logger(spec: Any, run_dir: str | Path):
    """The logger ``spec`` names for the run in ``run_dir`` (``None`` for ``"none"``/``None``/``False``).

    Raises :class:`~torchtraj.errors.ConfigError` for an unknown shorthand, a class that is not a
    Lightning logger or init arguments the class does not take.
    """
    if spec is None or spec is False or spec == "none":
        return None
    if isinstance(spec, Logger):
        return spec
    if isinstance(spec, str):
        if spec not in LOGGER_SHORTHANDS:
            raise ConfigError(f"logger must be one of {sorted(LOGGER_SHORTHANDS) + ['none']} or a "
                              f"{{class_path, init_args}} mapping of a Lightning logger, got {spec!r}")
        spec = {"class_path": LOGGER_SHORTHANDS[spec]}
    if not isinstance(spec, dict) or "class_path" not in spec:
        raise ConfigError(f"logger: expected a shorthand or a mapping with class_path, got {spec!r}")
    unknown = set(spec) - {"class_path", "init_args"}
    if unknown:
        raise ConfigError(f"logger: unknown keys {sorted(unknown)} (use class_path and init_args)")
    klass = import_subclass(spec["class_path"], Logger, ConfigError)
    args = dict(spec.get("init_args") or {})
    accepted = inspect.signature(klass.__init__).parameters
    defaults = {"save_dir": str(Path(run_dir)), "name": "lightning_logs", "version": 0}
    for key, value in defaults.items():
        if key in accepted and key not in args:
            args[key] = value
    try:
        with warnings.catch_warnings():  # resuming into version_0 is the point, not a mistake
            warnings.filterwarnings("ignore", message=".*exists and is not empty.*")
            return klass(**args)
    except TypeError as exc:
        raise ConfigError(f"logger {spec['class_path']}: {exc}") from exc
