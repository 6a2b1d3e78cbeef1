"""Test-set loading for the evaluation (one of its four jobs): reference trajectories from a store
or from memory, with their distance groups."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from torchtraj.errors import ConfigError, StoreError
from torchtraj.ocp.trajectory import Trajectory

__all__ = ["ReferenceCase", "load_testset"]


@dataclass(frozen=True, eq=False)
class ReferenceCase:
    """One reference: an optimal trajectory, its store key, distance group and start distance."""

    key: str
    trajectory: Trajectory
    group: str = "all"
    distance: float = math.nan


def load_testset(testset) -> list[ReferenceCase]:
    """Test cases from a trajectory-store directory, a ``TrajectoryStore``, or a list of
    ``Trajectory`` / ``ReferenceCase`` objects.  Failed reference solves are dropped.

    The group and distance come from the store's per-key metadata, else from
    ``traj.settings["group"]`` / ``["distance"]``.
    """
    if isinstance(testset, (str, os.PathLike)):
        from torchtraj.ocp.store import MANIFEST, TrajectoryStore

        root = Path(testset)
        if not root.exists():
            raise StoreError(f"{root}: the test set does not exist; generate it with `torchtraj testset` first")
        if not (root / MANIFEST).is_file():
            raise StoreError(f"{root}: not a trajectory store (no {MANIFEST}); generate it with "
                             "`torchtraj testset` first")
        testset = TrajectoryStore(root, read_only=True)  # read, never repaired (a read-only disk)
    if hasattr(testset, "load_all") and hasattr(testset, "keys"):
        store = testset
        items = []
        for key in store.keys():
            meta = store.meta(key) if hasattr(store, "meta") else {}
            items.append((key, store.read(key), meta))
    else:
        items = []
        for i, item in enumerate(testset):
            if isinstance(item, ReferenceCase):
                items.append((item.key, item.trajectory, {"group": item.group, "distance": item.distance}))
            elif isinstance(item, Trajectory):
                items.append((f"traj-{i:04d}", item, {}))
            else:
                raise ConfigError(f"test set item {i} is a {type(item).__name__}, not a Trajectory")
    cases = []
    for key, traj, meta in items:
        if not traj.success or traj.t.shape[0] < 2:
            continue
        group = meta.get("group", traj.settings.get("group", "all"))
        distance = meta.get("distance", traj.settings.get("distance", math.nan))
        cases.append(ReferenceCase(key, traj, str(group), float(distance)))
    if not cases:
        raise StoreError("the test set holds no successful reference trajectory")
    return cases
