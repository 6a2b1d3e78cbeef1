"""Every backend against the shared approximator contract (approximators/testing.py).

Accuracy bounds (``max_rmse_ratio``: held-out RMSE over the constant predictor's) are set per
backend at 2.5x the measured ratio on the contract data (torch 2.13, CPU, seed 0): ExactGP
0.0065, MC dropout 0.137, deep ensemble 0.118.  A backend that gets 2.5x worse fails.
"""

from approximators import DeepEnsemble, ExactGP, MCDropoutMLP
from approximators.testing import ApproximatorContract


class TestExactGPContract(ApproximatorContract):
    max_rmse_ratio = 0.016
    def make_approximator(self):
        return ExactGP(max_iter=40, seed=0)


class TestMCDropoutContract(ApproximatorContract):
    max_rmse_ratio = 0.34
    def make_approximator(self):
        return MCDropoutMLP(width=32, depth=2, dropout=0.05, num_samples=30, batch_size=64, max_epochs=120,
                            patience=30, lr=3e-3, seed=0)


class TestDeepEnsembleContract(ApproximatorContract):
    max_rmse_ratio = 0.3
    def make_approximator(self):
        return DeepEnsemble(n_members=4, width=32, depth=2, batch_size=64, max_epochs=120, patience=30,
                            lr=3e-3, seed=0)
