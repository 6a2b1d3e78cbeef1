"""A LightningDataModule over the growing training set of ``(x, u)`` pairs."""

from __future__ import annotations

import lightning as L
import torch
from torch.utils.data import DataLoader, TensorDataset

from torchtraj.errors import ConfigError, NotFittedError, ShapeError
from torchtraj.validation import as_tensor, check_finite


class TrainingDataModule(L.LightningDataModule):
    """Training pairs ``x (N, n_x)``, ``u (N, n_u)`` that grow by :meth:`append`.

    ``batch_size=None`` (or ``full_batch=True``) yields the whole training
    split as one batch, as the exact GP needs; otherwise shuffled minibatches
    (seeded).  A random validation split of ``val_fraction`` is held out when
    it gives at least ``min_val`` points (else there is no validation split
    and :attr:`has_validation` is false).
    """

    def __init__(
        self,
        batch_size: int | None = 256,
        val_fraction: float = 0.1,
        min_val: int = 2,
        full_batch: bool = False,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if batch_size is not None and int(batch_size) < 1:
            raise ConfigError(f"TrainingDataModule: batch_size must be >= 1 or None, got {batch_size}")
        if not 0.0 <= val_fraction < 1.0:
            raise ConfigError(f"TrainingDataModule: val_fraction must lie in [0, 1), got {val_fraction}")
        self.batch_size = None if batch_size is None else int(batch_size)
        self.val_fraction = float(val_fraction)
        self.min_val = int(min_val)
        self.full_batch = bool(full_batch) or batch_size is None
        self.seed = int(seed)
        self._x: torch.Tensor | None = None
        self._u: torch.Tensor | None = None
        self._train_idx: torch.Tensor | None = None
        self._val_idx: torch.Tensor | None = None

    # ------------------------------------------------------------------ data
    def append(self, x, u) -> None:
        """Add pairs ``x (M, n_x)``, ``u (M, n_u)`` (same widths, dtype and device as before)."""
        x = as_tensor(x, "x")
        u = as_tensor(u, "u", dtype=x.dtype, device=x.device)
        if x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0]:
            raise ShapeError(f"expected x (M, n_x) and u (M, n_u) with equal M, got {tuple(x.shape)}, {tuple(u.shape)}")
        check_finite(x, "x")
        check_finite(u, "u")
        if self._x is None:
            self._x, self._u = x.clone(), u.clone()
        else:
            if x.shape[1] != self._x.shape[1] or u.shape[1] != self._u.shape[1]:
                raise ShapeError(
                    f"new pairs are ({x.shape[1]}, {u.shape[1]}) wide, the set is "
                    f"({self._x.shape[1]}, {self._u.shape[1]})"
                )
            self._x = torch.cat([self._x, x.to(self._x)])
            self._u = torch.cat([self._u, u.to(self._u)])
        self._train_idx = self._val_idx = None

    def set_data(self, x, u) -> None:
        """Replace the training set."""
        self._x = self._u = None
        self.append(x, u)

    @property
    def x(self) -> torch.Tensor:
        if self._x is None:
            raise NotFittedError("TrainingDataModule holds no data yet")
        return self._x

    @property
    def u(self) -> torch.Tensor:
        if self._u is None:
            raise NotFittedError("TrainingDataModule holds no data yet")
        return self._u

    def __len__(self) -> int:
        return 0 if self._x is None else int(self._x.shape[0])

    # ------------------------------------------------------------------ splits
    def setup(self, stage: str | None = None) -> None:
        n = len(self)
        if n == 0:
            raise NotFittedError("TrainingDataModule holds no data yet")
        gen = torch.Generator().manual_seed(self.seed)
        perm = torch.randperm(n, generator=gen)
        n_val = int(self.val_fraction * n)
        if n_val < self.min_val or n - n_val < 1:
            n_val = 0
        self._val_idx, self._train_idx = perm[:n_val].sort().values, perm[n_val:].sort().values

    @property
    def has_validation(self) -> bool:
        if self._val_idx is None:
            self.setup()
        return self._val_idx.numel() > 0

    def _dataset(self, idx: torch.Tensor) -> TensorDataset:
        idx = idx.to(self.x.device)
        return TensorDataset(self.x[idx], self.u[idx])

    def _batch(self, n: int) -> int:
        return n if self.full_batch else min(self.batch_size, n)

    def train_dataloader(self) -> DataLoader:
        if self._train_idx is None:
            self.setup()
        n = self._train_idx.numel()
        gen = torch.Generator().manual_seed(self.seed + 1)
        return DataLoader(self._dataset(self._train_idx), batch_size=self._batch(n),
                          shuffle=not self.full_batch, generator=gen)

    def val_dataloader(self) -> DataLoader | list:
        if self._val_idx is None:
            self.setup()
        n = self._val_idx.numel()
        if n == 0:
            return []
        return DataLoader(self._dataset(self._val_idx), batch_size=self._batch(n) if self.full_batch else 4096)
