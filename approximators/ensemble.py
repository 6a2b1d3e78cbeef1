"""Deep-ensemble backend: ``n_members`` independently initialised MLPs trained together."""

from __future__ import annotations

from typing import Any

import torch

from approximators.filters import DataFilter
from approximators.neural import NeuralApproximator
from approximators.posterior import SamplePosterior
from torchtraj.errors import ConfigError


class DeepEnsemble(NeuralApproximator):
    """Ensemble of ``n_members`` MLPs (Lakshminarayanan et al., without the adversarial term).

    Members are held as one batched network (weights ``(E, d_in, d_out)``), so
    a fit is one Lightning run; each member has its own seeded initialisation
    and its own loss term, the minibatches are shared.  The posterior mean and
    variance are the mean and sample variance over members; ``Posterior.sample``
    returns randomly chosen members' predictions.  Arguments as for
    :class:`~approximators.mc_dropout.MCDropoutMLP`, without dropout.
    """

    def __init__(
        self,
        n_members: int = 5,
        width: int = 64,
        depth: int = 3,
        activation: str = "silu",
        lr: float = 1e-3,
        weight_decay: float = 1e-6,
        batch_size: int = 256,
        max_epochs: int = 1000,
        patience: int = 50,
        val_fraction: float = 0.1,
        warm_start: bool = False,
        progress: bool = False,
        accelerator: str = "auto",
        num_threads: int = 1,
        data_filter: DataFilter | None = None,
        seed: int = 0,
        dtype: str = "float64",
    ) -> None:
        if int(n_members) < 2:
            raise ConfigError(f"DeepEnsemble: n_members must be >= 2, got {n_members}")
        super().__init__(
            width=width, depth=depth, activation=activation, dropout=0.0, members=n_members, lr=lr,
            weight_decay=weight_decay, batch_size=batch_size, max_epochs=max_epochs, patience=patience,
            val_fraction=val_fraction, warm_start=warm_start, progress=progress, accelerator=accelerator,
            num_threads=num_threads, data_filter=data_filter, seed=seed, dtype=dtype,
        )
        self.n_members = int(n_members)

    def _init_args(self) -> dict[str, Any]:
        return {"n_members": self.n_members, **self._common_args()}

    def _predict_mean(self, xn: torch.Tensor) -> torch.Tensor:
        return self._net(xn).mean(dim=0)

    def _mean_module(self) -> torch.nn.Module:
        """The members' mean over a copy of the batched network."""
        from approximators.means import MemberMean, frozen_copy

        return MemberMean(frozen_copy(self._net))

    def _posterior(self, xn: torch.Tensor) -> SamplePosterior:
        """The members' outputs ``(E, n, n_u)`` as function draws; ``rsample`` picks members."""
        return SamplePosterior(self._net(xn))
