"""A controller object for a fixed-rate loop, built from a learned policy or an export file.

    controller = torchtraj.load_policy("runs/manutec_r3_gp").controller()   # library law + hand-over
    controller = Controller.from_file("policy.pt2")                          # torch only
    controller.reset()
    u = controller.step(x, dt)   # x (n_x,) -> u (n_u,), held for dt seconds

:class:`Controller` itself lives in :mod:`torchtraj.exported` (torch only, so that it can be
copied out with the loader); this module adds what needs the library: the hand-over record of a
:class:`~torchtraj.simulation.SwitchedPolicy` (the gains, radii and rules :meth:`Handover.build`
designed) and the controller of a :class:`~torchtraj.policy.TrainedPolicy`.
"""

from __future__ import annotations

import numpy as np

from torchtraj.errors import ConfigError
from torchtraj.exported import LEARNED, PI, Controller, ExportedInputError
from torchtraj.simulation.policies import SwitchedPolicy

__all__ = ["LEARNED", "PI", "Controller", "ExportedInputError", "controller_from_policy", "handover_record"]


def _plain(value) -> list:
    return np.asarray(value.detach().cpu() if hasattr(value, "detach") else value, dtype=np.float64).tolist()


def handover_record(switched: SwitchedPolicy) -> dict:
    """The JSON-ready record of a hand-over a :class:`Controller` runs: ``K (n_u, n_x)``,
    ``K_i (n_u, n_i)``, ``x_goal (n_x,)``, ``u_goal (n_u,)``, ``joint_indices``, ``c_in``, ``c_out``,
    ``on_exit``, ``exit_distance`` and the PI controller's clipping box (``None``: unclipped)."""
    if not isinstance(switched, SwitchedPolicy):
        raise ConfigError(f"expected the SwitchedPolicy of a hand-over, got {type(switched).__name__}")
    if switched.learned.n_aux:
        raise ConfigError("the learned part of the hand-over carries states of its own; a Controller cannot run it")
    pi = switched.pi
    box = pi.control_box
    return {
        "K": _plain(pi.K), "K_i": _plain(pi.K_i), "x_goal": _plain(pi.x_goal), "u_goal": _plain(pi.u_goal),
        "joint_indices": [int(i) for i in pi.joint_indices], "c_in": float(switched.c_in),
        "c_out": float(switched.c_out), "on_exit": switched.on_exit, "exit_distance": switched.exit_distance,
        "pi_control_box": None if box is None else box.to_dict(),
    }


def controller_from_policy(policy, handover: bool = True, **settings) -> Controller:
    """The :class:`Controller` of a :class:`~torchtraj.policy.TrainedPolicy`: its clipped mean as the
    law and, with ``handover``, the LQR-PI hand-over the evaluation builds (the run's settings,
    ``settings`` overriding them as in :meth:`TrainedPolicy.closed_loop`)."""
    system = policy.system
    record = handover_record(policy.closed_loop(handover=True, **settings)) if handover else None
    return Controller(policy, system.n_x, system.n_u, record)
