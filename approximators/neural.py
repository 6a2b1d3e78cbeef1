"""Shared part of the neural-network backends (MC dropout, deep ensemble): building and training the MLP."""

from __future__ import annotations

import numbers
from typing import Any

import torch

from approximators.base import Approximator, FitReport, timed
from approximators.data import TrainingDataModule
from approximators.filters import DataFilter
from approximators.lightning_module import MLPRegression, fit_regression
from approximators.network import ACTIVATIONS, MLPNetwork
from torchtraj.errors import ConfigError

#: Lightning's accelerator names besides those of its registry
_ACCELERATOR_ALIASES = {"auto": (), "gpu": ("cuda", "mps")}


def accelerator_names() -> set[str]:
    """The ``accelerator`` values Lightning takes (``auto``, ``cpu``, ``gpu``, ``cuda``, ``mps``, ...)."""
    from lightning.pytorch.accelerators import AcceleratorRegistry

    return set(AcceleratorRegistry.available_accelerators()) | set(_ACCELERATOR_ALIASES)


def accelerator_available(name: str) -> bool:
    """Whether accelerator ``name`` can train here (``gpu``: CUDA or MPS; ``auto``: always)."""
    from lightning.pytorch.accelerators import AcceleratorRegistry

    if name == "auto":
        return True
    return any(AcceleratorRegistry[n]["accelerator"].is_available() for n in _ACCELERATOR_ALIASES.get(name, (name,)))


class NeuralApproximator(Approximator):
    """An MLP approximator trained by minibatch Adam in a fresh Lightning ``Trainer`` per fit.

    Subclasses choose ``members`` / ``dropout`` and how the posterior is formed.
    Seeding: ``seed`` fixes initialisation, minibatch order, dropout during
    training and the prediction masks; the global RNG is left untouched.
    """

    needs_full_batch = False

    #: the per-epoch losses of the last fit (``epoch``, ``train_loss``, ``val_loss`` rows)
    fit_history: list[dict] = []  # noqa: RUF012 - replaced, never mutated

    def __init__(
        self,
        *,
        width: int,
        depth: int,
        activation: str,
        dropout: float,
        members: int,
        lr: float,
        weight_decay: float,
        batch_size: int,
        max_epochs: int,
        patience: int,
        val_fraction: float,
        warm_start: bool,
        progress: bool,
        accelerator: str,
        num_threads: int,
        data_filter: DataFilter | None,
        seed: int,
        dtype: str,
    ) -> None:
        super().__init__(seed=seed, dtype=dtype, data_filter=data_filter)
        if activation not in ACTIVATIONS:
            raise ConfigError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        for name, value in (("width", width), ("depth", depth), ("batch_size", batch_size),
                            ("max_epochs", max_epochs)):
            if int(value) < 1:
                raise ConfigError(f"{type(self).__name__}: {name} must be >= 1, got {value}")
        if not 0.0 <= dropout < 1.0:
            raise ConfigError(f"{type(self).__name__}: dropout must lie in [0, 1), got {dropout}")
        if not lr > 0 or weight_decay < 0 or int(patience) < 0:
            raise ConfigError(f"{type(self).__name__}: need lr > 0, weight_decay >= 0, patience >= 0")
        if isinstance(val_fraction, bool) or not isinstance(val_fraction, numbers.Real) \
                or not 0.0 <= float(val_fraction) < 1.0:  # 1: no training data left (found at the first fit)
            raise ConfigError(f"{type(self).__name__}: val_fraction must lie in [0, 1), got {val_fraction!r}")
        if str(accelerator) not in accelerator_names():
            raise ConfigError(f"{type(self).__name__}: accelerator must be one of {sorted(accelerator_names())}, "
                              f"got {accelerator!r}")
        self.width, self.depth, self.activation = int(width), int(depth), str(activation)
        self._dropout, self._members = float(dropout), int(members)
        self.lr, self.weight_decay = float(lr), float(weight_decay)
        self.batch_size, self.max_epochs, self.patience = int(batch_size), int(max_epochs), int(patience)
        self.val_fraction, self.warm_start = float(val_fraction), bool(warm_start)
        self.progress, self.accelerator = bool(progress), str(accelerator)
        if int(num_threads) < 0:
            raise ConfigError(f"{type(self).__name__}: num_threads must be >= 0, got {num_threads}")
        self.num_threads = int(num_threads)
        self._net: MLPNetwork | None = None

    def check_environment(self) -> None:
        """The accelerator named must exist on this machine (``auto`` always does: the data's device)."""
        if not accelerator_available(self.accelerator):
            raise ConfigError(f"{type(self).__name__}: accelerator {self.accelerator!r} is not available on this "
                              "machine; use 'auto' (the data's device) or 'cpu'")

    def _common_args(self) -> dict[str, Any]:
        return {
            "width": self.width, "depth": self.depth, "activation": self.activation, "lr": self.lr,
            "weight_decay": self.weight_decay, "batch_size": self.batch_size, "max_epochs": self.max_epochs,
            "patience": self.patience, "val_fraction": self.val_fraction, "warm_start": self.warm_start,
            "progress": self.progress, "accelerator": self.accelerator, "num_threads": self.num_threads,
        }

    def _new_network(self, d_in: int, d_out: int) -> MLPNetwork:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            net = MLPNetwork(d_in, d_out, self.width, self.depth, self.activation, self._dropout, self._members)
        return net.to(dtype=self._dtype, device=self._device)

    def _fit(self, xn: torch.Tensor, un: torch.Tensor, warm: bool) -> FitReport:
        start = timed()
        if warm and self.warm_start and self._net is not None:
            net = MLPNetwork(xn.shape[1], un.shape[1], self.width, self.depth, self.activation,
                             self._dropout, self._members).to(dtype=self._dtype, device=self._device)
            net.load_state_dict(self._net.state_dict())
        else:
            net = self._new_network(xn.shape[1], un.shape[1])
        data = TrainingDataModule(batch_size=self.batch_size, val_fraction=self.val_fraction, seed=self.seed)
        data.set_data(xn, un)
        module = MLPRegression(net, lr=self.lr, weight_decay=self.weight_decay)
        info = fit_regression(module, data, max_epochs=self.max_epochs, patience=self.patience, seed=self.seed,
                              progress=self.progress, accelerator=self.accelerator, dtype=self._dtype,
                              num_threads=self.num_threads)
        self.fit_history = info["history"]  # per-epoch losses of this fit (the learning loop stores them)
        net = module.network.to(dtype=self._dtype, device=self._device).eval()
        for p in net.parameters():
            p.requires_grad_(False)
        self._net = net
        self._on_new_network()
        return FitReport(
            loss=info["train_loss"], iterations=info["epochs"], wall_time=timed() - start,
            n_points=int(xn.shape[0]), val_loss=info["val_loss"], warm_start=warm and self.warm_start,
            message=f"best epoch {info['best_epoch']}",
        )

    def _on_new_network(self) -> None:  # noqa: B027 - optional hook
        """Called after a (re)trained or loaded network is in place."""

    def _model_state(self) -> dict[str, Any]:
        return {"network": {k: v.detach().cpu().clone() for k, v in self._net.state_dict().items()}}

    def _load_model_state(self, state: dict[str, Any]) -> None:
        net = self._new_network(self._n_inputs, self._n_outputs)
        net.load_state_dict({k: v.to(dtype=self._dtype) for k, v in state["network"].items()})
        for p in net.parameters():
            p.requires_grad_(False)
        self._net = net.eval()
        self._on_new_network()

    def _move(self, device: torch.device) -> None:
        if self._net is not None:
            self._net = self._net.to(device)
            self._on_new_network()
