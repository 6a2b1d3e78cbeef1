"""Uncertainty-aware approximators of the control policy: one interface, three backends.

``Approximator`` maps states ``(n, n_x)`` to a ``Posterior`` over controls
``(n, n_u)`` (mean and epistemic variance).  Backends: ``ExactGP`` (GPyTorch),
``MCDropoutMLP`` and ``DeepEnsemble`` (Lightning).  Filters for the training
data live in :mod:`approximators.filters`.  Every component is named by its class path
(``approximators.ExactGP``, ``approximators.filters.QRFilter``) in configs and saved files.
"""

from approximators.base import Approximator, FitReport, UpdateReport
from approximators.data import TrainingDataModule
from approximators.ensemble import DeepEnsemble
from approximators.filters import (
    DataFilter,
    DistanceFilter,
    FilterResult,
    KeepAll,
    PivotedCholeskyFilter,
    QRFilter,
)
from approximators.gp import ExactGP
from approximators.mc_dropout import MCDropoutMLP
from approximators.posterior import Posterior, SamplePosterior

__all__ = [
    "Approximator",
    "DataFilter",
    "DeepEnsemble",
    "DistanceFilter",
    "ExactGP",
    "FilterResult",
    "FitReport",
    "KeepAll",
    "MCDropoutMLP",
    "PivotedCholeskyFilter",
    "Posterior",
    "SamplePosterior",
    "QRFilter",
    "TrainingDataModule",
    "UpdateReport",
]
