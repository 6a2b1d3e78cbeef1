"""Closed-loop simulation: batched policies, the LQR-designed PI controller, the simulator."""

from torchtraj.simulation.handover import Handover
from torchtraj.simulation.lqr import LQRDesign, default_weights, design_lqr_pi
from torchtraj.simulation.policies import (
    CallablePolicy,
    ConstantControl,
    LearnedPolicy,
    LinearFeedback,
    LQRPIController,
    Policy,
    SwitchedPolicy,
)
from torchtraj.simulation.sampled import Disturbance, SampledResult, simulate_sampled
from torchtraj.simulation.simulator import EVENTS, SimulationResult, simulate

__all__ = [
    "EVENTS", "CallablePolicy", "ConstantControl", "Handover", "LQRDesign", "default_weights",
    "LQRPIController", "LearnedPolicy", "LinearFeedback", "Policy", "SimulationResult", "SwitchedPolicy",
    "design_lqr_pi", "simulate", "Disturbance", "SampledResult", "simulate_sampled",
]
