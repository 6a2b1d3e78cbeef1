"""The learning loop (paper Fig. 1), its settings and run directories."""

from torchtraj.learning.loop import LearningLoop, LoopResult
from torchtraj.learning.rundir import RunDirectory
from torchtraj.learning.settings import HermiteSimpson, Radau, StrategySimulation, Transcription, Trapezoidal

__all__ = ["HermiteSimpson", "LearningLoop", "LoopResult", "Radau", "RunDirectory", "StrategySimulation",
           "Transcription", "Trapezoidal"]
