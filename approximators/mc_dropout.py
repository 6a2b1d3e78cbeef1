"""MC-dropout MLP backend (Gal and Ghahramani): dropout in training and over ``T`` passes at prediction."""

from __future__ import annotations

from typing import Any

import torch

from approximators.filters import DataFilter
from approximators.neural import NeuralApproximator
from approximators.posterior import SamplePosterior
from torchtraj.errors import ConfigError

CHUNK = 1024  # states per batch of MC passes


class MCDropoutMLP(NeuralApproximator):
    """MLP with dropout after every hidden layer; the posterior is the mean and variance of ``num_samples`` passes.

    Prediction uses ``num_samples`` fixed dropout masks drawn once per fit
    from ``seed`` (each mask is one sampled sub-network shared by all
    inputs), so ``predict_mean`` is a deterministic, smooth function of the
    state that does not depend on the batch it is evaluated in, and a
    reloaded model predicts identically.  ``variance`` is the sample variance
    of the passes (epistemic only; no aleatoric ``1/tau`` term).
    ``Posterior.sample`` draws fresh masks.

    Args:
        width, depth, activation: hidden layers (activation in ``relu``, ``tanh``,
            ``silu`` (default, smooth), ``gelu``, ``elu``, ``softplus``).
        dropout: dropout rate in ``(0, 1)``.
        num_samples: stochastic passes ``T`` forming the posterior (default 50).
        lr, weight_decay, batch_size, max_epochs: Adam minibatch training.
        patience: early-stopping patience in epochs on the validation split (0: off).
        val_fraction: share of the data held out for validation/early stopping.
        warm_start: start a refit from the previous weights instead of a fresh seeded initialisation.
        fast_mean: let :meth:`predict_mean` use the dropout-free network (standard weight-scaling
            inference, ``num_samples`` times cheaper) instead of the MC mean; ``posterior`` is unchanged.
        progress: show Lightning's progress bar.
        accelerator: Lightning accelerator, ``"auto"`` follows the data's device.
        num_threads: CPU threads while training (default 1, fastest for small nets; 0 keeps torch's).
        data_filter: filter :meth:`add_data` applies (default: none).
        seed: fixes initialisation, batch order, training dropout and prediction masks.
        dtype: ``"float64"`` (default) or ``"float32"``.
    """

    def __init__(
        self,
        width: int = 64,
        depth: int = 3,
        activation: str = "silu",
        dropout: float = 0.1,
        num_samples: int = 50,
        lr: float = 1e-3,
        weight_decay: float = 1e-6,
        batch_size: int = 256,
        max_epochs: int = 1000,
        patience: int = 50,
        val_fraction: float = 0.1,
        warm_start: bool = False,
        fast_mean: bool = False,
        progress: bool = False,
        accelerator: str = "auto",
        num_threads: int = 1,
        data_filter: DataFilter | None = None,
        seed: int = 0,
        dtype: str = "float64",
    ) -> None:
        if not 0.0 < dropout < 1.0:
            raise ConfigError(f"MCDropoutMLP: dropout must lie in (0, 1), got {dropout}")
        if int(num_samples) < 2:
            raise ConfigError(f"MCDropoutMLP: num_samples must be >= 2, got {num_samples}")
        super().__init__(
            width=width, depth=depth, activation=activation, dropout=dropout, members=1, lr=lr,
            weight_decay=weight_decay, batch_size=batch_size, max_epochs=max_epochs, patience=patience,
            val_fraction=val_fraction, warm_start=warm_start, progress=progress, accelerator=accelerator,
            num_threads=num_threads, data_filter=data_filter, seed=seed, dtype=dtype,
        )
        self.dropout = float(dropout)
        self.num_samples = int(num_samples)
        self.fast_mean = bool(fast_mean)
        self._masks: list[torch.Tensor] | None = None

    def _init_args(self) -> dict[str, Any]:
        return {**self._common_args(), "dropout": self.dropout, "num_samples": self.num_samples,
                "fast_mean": self.fast_mean}

    def _on_new_network(self) -> None:
        gen = torch.Generator().manual_seed(self.seed + 7919)
        self._masks = self._net.sample_masks(self.num_samples, gen)

    def _passes(self, xn: torch.Tensor) -> torch.Tensor:
        """``(T, n, n_u)`` standardised outputs of the fixed-mask passes."""
        return self._net(xn, masks=self._masks)

    def _predict_mean(self, xn: torch.Tensor) -> torch.Tensor:
        if self.fast_mean:
            return self._net(xn)[0]
        return torch.cat([self._passes(c).mean(dim=0) for c in xn.split(CHUNK)])

    def _mean_module(self) -> torch.nn.Module:
        """What :meth:`predict_mean` computes: the fixed-mask MC mean (the dropout-free network with
        ``fast_mean``), over copies of the network and the masks."""
        from approximators.means import MaskedPassesMean, MemberMean, frozen_copy

        if self.fast_mean:
            return MemberMean(frozen_copy(self._net), first_only=True)
        return MaskedPassesMean(frozen_copy(self._net), self._masks)

    def _posterior(self, xn: torch.Tensor) -> SamplePosterior:
        """The fixed-mask passes as function draws; ``rsample`` draws fresh masks."""
        # chunks bound the (T, chunk, width) activations
        values = torch.cat([self._passes(chunk) for chunk in xn.split(CHUNK)], dim=1)
        net = self._net

        def draw(num: int, generator: torch.Generator | None) -> torch.Tensor:
            return net(xn, masks=net.sample_masks(num, generator))

        return SamplePosterior(values, draw)
