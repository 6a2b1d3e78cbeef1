"""Every backend against the shared approximator contract (approximators/testing.py)."""

from approximators import DeepEnsemble, ExactGP, MCDropoutMLP
from approximators.testing import ApproximatorContract


class TestExactGPContract(ApproximatorContract):
    def make_approximator(self):
        return ExactGP(max_iter=40, seed=0)


class TestMCDropoutContract(ApproximatorContract):
    def make_approximator(self):
        return MCDropoutMLP(width=32, depth=2, dropout=0.05, num_samples=30, batch_size=64, max_epochs=120,
                            patience=30, lr=3e-3, seed=0)


class TestDeepEnsembleContract(ApproximatorContract):
    def make_approximator(self):
        return DeepEnsemble(n_members=4, width=32, depth=2, batch_size=64, max_epochs=120, patience=30,
                            lr=3e-3, seed=0)
