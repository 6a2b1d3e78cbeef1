"""The paper's hand-over (Sec. III-C) as settings: LQR weights, radii, exit rule, on-exit behaviour.

    handover = Handover(Q_x=[80, 350, 100, 0, 0, 0], Q_u=1.0, Q_i=[10, 4500, 800], c_in=0.15, c_out=0.6)
    policy = handover.build(system, learned, x_goal, u_goal)   # a SwitchedPolicy

A learning run records its hand-over settings in ``run.json`` (``handover:`` in a fit config);
:meth:`torchtraj.policy.TrainedPolicy.closed_loop` and the evaluation build the hand-over only
through :meth:`Handover.build`.  Settings left ``None`` scale to the system: the weights by
:func:`~torchtraj.simulation.lqr.default_weights`, ``c_in`` as 3 % of the norm of the position
half-widths of the state box, ``c_out`` as four times ``c_in``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.problem import weight_matrix
from torchtraj.simulation.lqr import _half_widths, design_lqr_pi, position_indices
from torchtraj.simulation.policies import Policy, SwitchedPolicy

__all__ = ["Handover", "read_settings_file"]

Weights = float | list[float] | list[list[float]] | None


@dataclass
class Handover:
    """Settings of the switch from the learned policy to the LQR-designed PI controller.

    Args:
        Q_x, Q_u, Q_i: LQR weights (scalar, diagonal or matrix) of the states, controls and the
            integrals of the position errors (default: scaled to the system).
        c_in: switch to the PI controller when ``||q - q_goal|| <= c_in`` (positions).
        c_out: while in PI mode, leaving ``c_out`` ends the run (``on_exit="fail"``) or switches back
            (``on_exit="switch_back"``).
        exit_distance: ``"state"`` (the paper: ``||x - x_goal||``) or ``"joints"`` (``||q - q_goal||``).
        joint_indices: the integrated positions (default: the system's ``position_indices``).
    """

    Q_x: Weights = None
    Q_u: Weights = None
    Q_i: Weights = None
    c_in: float | None = None
    c_out: float | None = None
    exit_distance: str = "state"
    on_exit: str = "fail"
    joint_indices: list[int] | None = None

    def __post_init__(self):
        if self.exit_distance not in ("state", "joints"):
            raise ConfigError(f"exit_distance must be 'state' or 'joints', got {self.exit_distance!r}")
        if self.on_exit not in ("fail", "switch_back"):
            raise ConfigError(f"on_exit must be 'fail' or 'switch_back', got {self.on_exit!r}")
        for name in ("c_in", "c_out"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, numbers.Real)
                                      or not math.isfinite(value) or value <= 0):
                raise ConfigError(f"handover.{name} must be a positive finite number (a radius), got {value!r}")
        if self.c_in is not None and self.c_out is not None and not self.c_in < self.c_out:
            raise ConfigError(f"handover.c_in must be below handover.c_out (0 < c_in < c_out), got "
                              f"c_in={self.c_in}, c_out={self.c_out}")
        if self.joint_indices is not None:
            joints = list(np.ravel(np.asarray(self.joint_indices, dtype=object)))
            if not joints or any(isinstance(i, bool) or not isinstance(i, numbers.Integral) or i < 0 for i in joints) \
                    or len(set(joints)) != len(joints):
                raise ConfigError(f"handover.joint_indices must be distinct non-negative integers (state indices), "
                                  f"got {self.joint_indices!r}")
        for name in ("Q_x", "Q_u", "Q_i"):
            value = getattr(self, name)
            if value is not None:
                array = np.asarray(value, dtype=np.float64) if _numeric(value) else None
                if array is None or array.ndim > 2 or (array.ndim == 2 and array.shape[0] != array.shape[1]):
                    raise ConfigError(f"handover.{name} must be a weight (a number, a diagonal or a square matrix), "
                                      f"got {value!r}")
                weight_matrix(array, 1 if array.ndim == 0 else array.shape[0], f"handover.{name}")

    def check(self, system, x_goal=None, u_goal=None) -> None:
        """Check these settings against ``system`` (and the goal the controller is designed at): the
        integrated positions inside the state, the radii, the LQR design itself; raises
        :class:`ConfigError` / :class:`~torchtraj.errors.ShapeError` naming the setting."""
        if self.joint_indices is not None:
            outside = [int(i) for i in self.joint_indices if int(i) >= system.n_x]
            if outside:
                raise ConfigError(f"handover.joint_indices {list(self.joint_indices)} must be indices into the "
                                  f"{system.n_x} states of {type(system).__name__}; {outside} lie outside")
        try:
            self.radii(system)
        except ConfigError as exc:
            raise ConfigError(f"handover.c_in, handover.c_out: {exc}") from exc
        goal = system.point_to_point().x_goal if x_goal is None else np.asarray(x_goal, dtype=np.float64)
        if np.all(np.isfinite(goal)):  # a goal with free components has no hand-over to design
            try:
                design_lqr_pi(system, goal, u_goal, Q_x=self.Q_x, Q_u=self.Q_u, Q_i=self.Q_i,
                              joint_indices=self.joint_indices)
            except ConfigError as exc:
                raise ConfigError(f"handover: the LQR-PI design for {type(system).__name__} fails: {exc}") from exc

    @classmethod
    def from_dict(cls, data: dict | Handover | str | None) -> Handover:
        """Settings from a dict, an instance, ``None`` (all defaults) or the path of a YAML file."""
        if isinstance(data, Handover):
            return data
        if isinstance(data, (str, os.PathLike)):
            data = read_settings_file(data)
        data = dict(data or {})
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ConfigError(f"unknown hand-over setting(s) {unknown}; known: "
                              f"{[f.name for f in dataclasses.fields(cls)]}")
        return cls(**data)

    def to_dict(self) -> dict:
        return _plain(dataclasses.asdict(self))

    def replace(self, **overrides) -> Handover:
        """These settings with ``overrides`` (``None`` values are ignored)."""
        return Handover.from_dict({**self.to_dict(), **{k: v for k, v in overrides.items() if v is not None}})

    def radii(self, system) -> tuple[float, float]:
        """``(c_in, c_out)``, the defaults scaled to ``system``; checks ``0 < c_in < c_out``."""
        c_in = self.c_in
        if c_in is None:
            joints = self.joint_indices if self.joint_indices is not None else position_indices(system)
            c_in = 0.03 * float(np.linalg.norm(_half_widths(system.state_box, joints)))
        c_out = 4.0 * c_in if self.c_out is None else self.c_out
        if not 0 < c_in < c_out:
            raise ConfigError(f"need 0 < c_in < c_out, got c_in={c_in}, c_out={c_out}")
        return float(c_in), float(c_out)

    def build(self, system, learned: Policy, x_goal=None, u_goal=None) -> SwitchedPolicy:
        """The :class:`SwitchedPolicy`: ``learned`` far from the goal, the PI controller designed at
        ``(x_goal, u_goal)`` (default: the system's problem) near it."""
        pi = design_lqr_pi(system, x_goal, u_goal, Q_x=self.Q_x, Q_u=self.Q_u, Q_i=self.Q_i,
                           joint_indices=self.joint_indices)
        c_in, c_out = self.radii(system)
        return SwitchedPolicy(learned, pi, c_in=c_in, c_out=c_out, on_exit=self.on_exit,
                              exit_distance=self.exit_distance)


def read_settings_file(path) -> dict:
    """The mapping of hand-over settings in the YAML file at ``path`` (only the keys it names)."""
    from torchtraj.strict_yaml import read_yaml

    path = Path(path)
    if not path.is_file() and not path.is_absolute():  # a shipped file (configs/handover/...) from anywhere
        from torchtraj.configfiles import resolve_reference

        path = resolve_reference(path) or path
    if not path.is_file():
        raise ConfigError(f"hand-over settings file {path} does not exist")
    data = read_yaml(path, "hand-over settings file") or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: hand-over settings must be a mapping, got {type(data).__name__}")
    return data


def _numeric(value) -> bool:
    try:
        np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return True


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
