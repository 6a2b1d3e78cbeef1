"""Studies: the scenario x approximator x seed grid of learning runs, their evaluation and report."""

from torchtraj.study.report import write_report
from torchtraj.study.sweep import Cell, run_study

__all__ = ["Cell", "run_study", "write_report"]
