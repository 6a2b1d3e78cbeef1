"""The LightningModule that trains an :class:`~approximators.network.MLPNetwork`, and a fresh-Trainer fit."""

from __future__ import annotations

import contextlib
import copy
import logging
import warnings

import lightning as L
import torch
from torch.nn import functional as F

from approximators.data import TrainingDataModule
from approximators.network import MLPNetwork


class MLPRegression(L.LightningModule):
    """Mean-squared-error regression of standardised controls; dropout active in training (Gal and Ghahramani).

    The loss averages over ensemble members, so each member is trained independently.
    """

    def __init__(self, network: MLPNetwork, lr: float = 1e-3, weight_decay: float = 1e-6) -> None:
        super().__init__()
        self.network = network
        self.lr = float(lr)
        self.weight_decay = float(weight_decay)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x (n, d_in) -> (members, n, d_out)``."""
        return self.network(x)

    def _loss(self, batch) -> torch.Tensor:
        x, u = batch
        return F.mse_loss(self.network(x), u.unsqueeze(0).expand(self.network.members, *u.shape))

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        loss = self._loss(batch)
        self.log("train_loss", loss, on_step=False, on_epoch=True, batch_size=batch[0].shape[0])
        return loss

    def validation_step(self, batch, batch_idx: int) -> None:
        self.log("val_loss", self._loss(batch), on_epoch=True, batch_size=batch[0].shape[0])

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=self.lr, weight_decay=self.weight_decay)


class KeepBest(L.Callback):
    """Remember the weights with the lowest ``monitor`` and restore them when the fit ends (in memory)."""

    def __init__(self, monitor: str = "val_loss") -> None:
        self.monitor = monitor
        self.best = float("inf")
        self.state: dict | None = None
        self.best_epoch = -1

    def _update(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        value = trainer.callback_metrics.get(self.monitor)
        if value is not None and float(value) < self.best:
            self.best = float(value)
            self.best_epoch = trainer.current_epoch
            self.state = copy.deepcopy(module.state_dict())

    def on_validation_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if not trainer.sanity_checking:
            self._update(trainer, module)

    def on_train_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if self.monitor == "train_loss":
            self._update(trainer, module)

    def on_fit_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if self.state is not None:
            module.load_state_dict(self.state)


class EpochHistory(L.Callback):
    """The losses of every epoch: ``rows`` of ``{"epoch", "train_loss", "val_loss"}`` (NaN where absent)."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def on_train_epoch_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        metrics = trainer.callback_metrics
        value = {k: float(metrics[k]) if k in metrics else float("nan") for k in ("train_loss", "val_loss")}
        self.rows.append({"epoch": int(trainer.current_epoch), **value})


@contextlib.contextmanager
def quiet_lightning():
    """Silence Lightning's banner and its advice warnings for inner fits."""
    loggers = [logging.getLogger(n) for n in ("lightning.pytorch", "lightning.fabric", "lightning")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*does not have many workers.*")
            warnings.filterwarnings("ignore", message=".*number of training batches.*")
            warnings.filterwarnings("ignore", message=".*GPU available but not used.*")
            warnings.filterwarnings("ignore", message=".*LeafSpec.*")
            warnings.filterwarnings("ignore", category=UserWarning, module="lightning.*")
            yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def fit_regression(
    module: MLPRegression,
    data: TrainingDataModule,
    *,
    max_epochs: int,
    patience: int,
    seed: int,
    progress: bool = False,
    accelerator: str = "auto",
    dtype: torch.dtype = torch.float64,
    num_threads: int = 1,
) -> dict:
    """Train ``module`` on ``data`` with a fresh ``lightning.Trainer``; early stopping on the validation split.

    ``accelerator="auto"`` follows the data's device.  Returns a dict with
    ``epochs``, ``train_loss``, ``val_loss`` (best, or None), ``best_epoch`` and ``history`` (the
    losses of every epoch, :class:`EpochHistory`);
    the module ends with its best weights.  Global RNG state is restored
    afterwards, so fits neither depend on nor disturb other random draws.
    ``num_threads`` intra-op CPU threads during the fit (0: keep torch's
    setting); small networks train fastest on one thread, and on a shared
    machine OpenMP threads of tiny kernels spin and slow everything down
    (10x measured with two cores and other jobs).
    """
    has_val = data.has_validation
    monitor = "val_loss" if has_val else "train_loss"
    keep = KeepBest(monitor)
    history = EpochHistory()
    callbacks: list[L.Callback] = [keep, history]
    if has_val and patience > 0:
        callbacks.append(L.pytorch.callbacks.EarlyStopping(monitor="val_loss", patience=patience, mode="min"))
    device = data.x.device
    if accelerator == "auto":
        accelerator = "gpu" if device.type == "cuda" else "cpu"
    fork_devices = [device.index or 0] if device.type == "cuda" else []
    default_dtype = torch.get_default_dtype()
    deterministic = torch.are_deterministic_algorithms_enabled()
    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=fork_devices), quiet_lightning():
        torch.manual_seed(seed)
        if num_threads > 0:
            torch.set_num_threads(num_threads)
        try:
            trainer = L.Trainer(
                max_epochs=max_epochs,
                accelerator=accelerator,
                devices=1,
                precision="64-true" if dtype == torch.float64 else "32-true",
                logger=False,
                enable_checkpointing=False,
                enable_progress_bar=progress,
                enable_model_summary=False,
                deterministic=True,
                callbacks=callbacks,
                num_sanity_val_steps=0,
                **({} if has_val else {"limit_val_batches": 0}),
            )
            trainer.fit(module, datamodule=data)
        finally:  # Trainer(deterministic=True) and precision="64-true" change process-wide settings
            torch.set_default_dtype(default_dtype)
            torch.use_deterministic_algorithms(deterministic)
            torch.set_num_threads(threads)
    metrics = trainer.callback_metrics
    return {
        "epochs": int(trainer.current_epoch),
        "train_loss": float(metrics["train_loss"]) if "train_loss" in metrics else float("nan"),
        "val_loss": keep.best if has_val else None,
        "best_epoch": keep.best_epoch,
        "history": history.rows,
    }
