"""The learning loop (paper Fig. 1), its settings and its callbacks; run directories are
:mod:`torchtraj.run` (``RunDirectory`` is re-exported here)."""

from torchtraj.learning.callbacks import IterationEnd, LoopCallback
from torchtraj.learning.loop import LearningLoop, LoopResult
from torchtraj.learning.settings import HermiteSimpson, Radau, StrategySimulation, Transcription, Trapezoidal
from torchtraj.run import RunDirectory

__all__ = ["HermiteSimpson", "IterationEnd", "LearningLoop", "LoopCallback", "LoopResult", "Radau", "RunDirectory",
           "StrategySimulation", "Transcription", "Trapezoidal"]
