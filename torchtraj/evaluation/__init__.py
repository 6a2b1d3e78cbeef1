"""Evaluation of learned policies, one module per job: test sets (``testset``), policy resolution
(``resolve``), simulation with the paper's metrics (``evaluate``, ``metrics``), files and figures
(``run``, ``plots``)."""

from torchtraj.evaluation.curve import learning_curve
from torchtraj.evaluation.evaluate import FAILURE_EVENTS, evaluate_cases
from torchtraj.evaluation.metrics import summarize
from torchtraj.evaluation.plots import compare_runs
from torchtraj.evaluation.resolve import resolve_policy
from torchtraj.evaluation.robustness import robustness
from torchtraj.evaluation.run import evaluate
from torchtraj.evaluation.testset import ReferenceCase, load_testset

__all__ = ["FAILURE_EVENTS", "ReferenceCase", "compare_runs", "evaluate", "evaluate_cases", "learning_curve",
           "load_testset", "resolve_policy", "robustness", "summarize"]
