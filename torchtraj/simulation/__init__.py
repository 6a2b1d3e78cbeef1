"""Closed-loop simulation: batched policies, the LQR-designed PI controller, the simulator."""

from torchtraj.simulation.lqr import PAPER_Q_I, PAPER_Q_U, PAPER_Q_X, LQRDesign, design_lqr_pi
from torchtraj.simulation.policies import (
    CallablePolicy,
    ConstantControl,
    LearnedPolicy,
    LinearFeedback,
    LQRPIController,
    Policy,
    SwitchedPolicy,
)
from torchtraj.simulation.simulator import EVENTS, SimulationResult, simulate

__all__ = [
    "EVENTS", "PAPER_Q_I", "PAPER_Q_U", "PAPER_Q_X", "CallablePolicy", "ConstantControl", "LQRDesign",
    "LQRPIController", "LearnedPolicy", "LinearFeedback", "Policy", "SimulationResult", "SwitchedPolicy",
    "design_lqr_pi", "simulate",
]
