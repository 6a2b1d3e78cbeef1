"""Where an evaluation of a run after ``k`` successful trajectories goes: ``<evaluation>/budget_<k>/``.

:func:`budget_dir_name` is the one spelling (``budget_010``, zero-padded to three digits so that the
folders sort by budget); :func:`budget_of` reads it back, and :func:`budget_dir` also finds the
unpadded folders (``budget_10``) that ``torchtraj curve`` wrote before this helper.
"""

from __future__ import annotations

import numbers
import re
from pathlib import Path

from torchtraj.errors import ConfigError

__all__ = ["budget_dir", "budget_dir_name", "budget_of"]

_BUDGET = re.compile(r"^budget_(\d+)$")


def budget_dir_name(budget: int) -> str:
    """``budget_<k>`` with ``k`` zero-padded to three digits; ``budget`` an integer of at least 1."""
    if isinstance(budget, bool) or not isinstance(budget, numbers.Integral) or budget < 1:
        raise ConfigError(f"budget must be an integer of at least 1, got {budget!r}")
    return f"budget_{int(budget):03d}"


def budget_of(name: str) -> int | None:
    """The budget of a folder named ``budget_<k>`` (padded or not), ``None`` for any other name."""
    match = _BUDGET.match(name)
    return int(match.group(1)) if match else None


def budget_dir(root: Path | str, budget: int) -> Path:
    """``root / budget_dir_name(budget)``, or the unpadded ``root / budget_<k>`` of an older layout where
    only that one exists."""
    out = Path(root) / budget_dir_name(budget)
    legacy = Path(root) / f"budget_{int(budget)}"
    return legacy if not out.exists() and legacy.is_dir() else out
