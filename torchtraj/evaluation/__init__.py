"""Evaluation of learned policies: the paper's metrics, the evaluation run and its figures."""

from torchtraj.evaluation.curve import learning_curve
from torchtraj.evaluation.evaluate import (
    FAILURE_EVENTS,
    ReferenceCase,
    evaluate,
    evaluate_cases,
    load_testset,
    resolve_policy,
)
from torchtraj.evaluation.metrics import summarize
from torchtraj.evaluation.plots import compare_runs

__all__ = ["FAILURE_EVENTS", "ReferenceCase", "compare_runs", "evaluate", "evaluate_cases", "learning_curve",
           "load_testset", "resolve_policy", "summarize"]
