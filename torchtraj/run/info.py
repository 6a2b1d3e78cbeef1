"""``run.json``: what a learning run learned for (:class:`RunInfo`), written by whoever starts the run.

    {"format": 2,
     "system": {"class_path": "torchtraj.systems.ManutecR3", "init_args": {"load_mass": 0.0}},
     "problem": {...PointToPointProblem.to_dict()...},
     "solver": {"class_path": "torchtraj.learning.HermiteSimpson", "init_args": {...}},
     "approximator": {"class_path": "approximators.ExactGP", "config": {...}},
     "strategies": [{"class_path": ..., "init_args": {...}, "repr": ...}, ...], "data_filter": ...,
     "handover": {...Handover.to_dict()...} or null, "points_per_trajectory": 40,
     "versions": {...}, "fingerprint": "..."}

A strategy's ``class_path`` and ``init_args`` are :meth:`Strategy.spec` (what the fingerprint hashes;
``repr`` is for reading only); runs of torchtraj 0.2.0 recorded the module path and ``repr`` alone.
Runs of version 0.1.0 wrote ``{"system": "manutec_r3", "system_config": {...}, "problem": {...},
"fingerprint": ...}``; :meth:`RunInfo.from_dict` reads both.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, field, replace

from torchtraj.errors import StoreError
from torchtraj.problem import PointToPointProblem
from torchtraj.simulation.handover import Handover
from torchtraj.strategies.config import plain
from torchtraj.systems import ControlSystem, as_system, system_spec
from torchtraj.validation import jsonable

RUN_FORMAT = 2


def class_path(obj) -> str:
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


@dataclass
class RunInfo:
    """The contents of ``run.json`` (plain data); :meth:`build_system` / :meth:`build_problem` /
    :meth:`build_handover` turn it back into objects."""

    system: dict
    problem: dict
    fingerprint: str = ""
    solver: dict | None = None
    approximator: dict | None = None
    strategies: list = field(default_factory=list)
    data_filter: str | None = None
    points_per_trajectory: int | None = None
    handover: dict | None = None
    versions: dict = field(default_factory=dict)
    #: the source commit ("+dirty" if tracked files changed) and every library's version
    provenance: dict = field(default_factory=dict)
    format: int = RUN_FORMAT

    @classmethod
    def of_run(cls, system: ControlSystem, problem: PointToPointProblem, fingerprint: str, *, solver=None,
               approximator=None, strategies=(), data_filter=None, points_per_trajectory=None,
               handover: Handover | dict | None = None) -> RunInfo:
        """The record of a run of these objects."""
        from torchtraj.ocp.store import library_versions
        from torchtraj.provenance import provenance

        solver_info = None
        if solver is not None:
            solver_info = {"class_path": class_path(solver), "init_args": jsonable(solver.to_dict())}
        approx_info = None
        if approximator is not None:
            approx_info = {"class_path": class_path(approximator),
                           "config": jsonable(getattr(approximator, "config", dict)())}
        return cls(system=system_spec(system), problem=problem.to_dict(), fingerprint=fingerprint,
                   solver=solver_info, approximator=approx_info,
                   strategies=[{**plain(s, "strategy"), "repr": repr(s)} for s in strategies],
                   data_filter=None if data_filter is None else repr(data_filter),
                   points_per_trajectory=points_per_trajectory,
                   handover=None if handover is None else Handover.from_dict(handover).to_dict(),
                   versions=library_versions(), provenance=provenance())

    def resumed_from(self, previous: RunInfo) -> RunInfo:
        """This record for a run that continues ``previous`` (the ``run.json`` already there): the
        creation's ``provenance`` and ``versions`` are kept, and this process's commit and library
        versions are appended to ``provenance["resumes"]`` (a resume never rewrites where a run
        came from)."""
        resumes = list(previous.provenance.get("resumes", []))
        resumes.append({"commit": self.provenance.get("commit"), "versions": self.provenance.get("versions", {})})
        provenance = {**previous.provenance, "resumes": resumes}
        return replace(self, provenance=provenance, versions=previous.versions or self.versions)

    def to_dict(self) -> dict:
        return jsonable(asdict(self))

    @classmethod
    def from_dict(cls, data: dict, source: str = "run.json") -> RunInfo:
        if not isinstance(data, dict) or "system" not in data or "problem" not in data:
            raise StoreError(f"{source}: not a run record (needs 'system' and 'problem')")
        if isinstance(data["system"], str):  # format 1 (torchtraj 0.1.0): an alias and its arguments
            return cls(system={"class_path": data["system"], "init_args": dict(data.get("system_config") or {})},
                       problem=data["problem"], fingerprint=str(data.get("fingerprint", "")), format=1)
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in data.items() if k in known})

    def build_system(self, trusted=()) -> ControlSystem:
        """The recorded system.  Its class path is checked *before* anything is imported: it must be
        a built-in system, a class in ``trusted`` (classes or dotted paths), listed in
        ``$TORCHTRAJ_TRUSTED_CLASSES`` or of a module the process has imported already (run.json is
        data; importing a module runs its code)."""
        from torchtraj.systems import SYSTEMS, system_path
        from torchtraj.validation import TRUST_ENV, trusted_class_paths

        builtin = {*SYSTEMS, *(system_path(c) for c in SYSTEMS.values()),
                   *(f"{c.__module__}.{c.__qualname__}" for c in SYSTEMS.values())}
        ref = self.system.get("class_path") if isinstance(self.system, dict) else self.system
        module = str(ref).rpartition(".")[0]
        if ref not in trusted_class_paths(builtin, trusted) and module not in sys.modules:
            raise StoreError(f"run.json: system class {ref!r} is not a built-in system; if you trust this run "
                             f"directory, pass its system, import its module first or list the class in "
                             f"${TRUST_ENV}")
        return as_system(self.system)

    def build_problem(self) -> PointToPointProblem:
        return PointToPointProblem.from_dict(self.problem)

    def build_handover(self) -> Handover:
        """The run's hand-over settings (defaults scaled to the system where it recorded none)."""
        return Handover.from_dict(self.handover)
