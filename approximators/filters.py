"""Training-data filters (paper Sec. II-C): which offered points enter the training set.

Every filter has one method, ``select(x_train (N, n_x), x_new (M, n_x), kernel=None)``,
returning a :class:`FilterResult` whose ``keep`` indexes the combined set
``cat([x_train, x_new])``.  Kernel-based filters (QR, pivoted Cholesky) may
also drop earlier points, as the paper's QR filter does.  ``kernel`` is an
approximator (its ``kernel_matrix`` is used, i.e. the GP's current
hyperparameters), a callable ``k(x1 (N1, d), x2 (N2, d)) -> (N1, N2) or (B, N1, N2)``,
or ``None``; without a kernel (or for a backend without one, e.g. the MLPs)
an RBF kernel on standardised inputs with lengthscale ``default_lengthscale``
is used.  A batch of ``B`` kernels (one per GP output, each with its own
lengthscales) is combined into the mean of the unit-diagonal kernels
``K_b / max diag K_b``: a point is kept when it is independent for at least
one output (intersecting per-output selections would keep only what the
most degenerate output needs).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import torch

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.validation import as_tensor, check_finite, import_subclass


@dataclass(frozen=True)
class FilterResult:
    """Which points of ``cat([x_train, x_new])`` to keep.

    ``keep`` is a sorted int64 tensor of indices into the combined set
    (``n_train + n_offered`` points); indices ``>= n_train`` are new points.
    """

    keep: torch.Tensor
    n_train: int
    n_offered: int

    @property
    def n_kept(self) -> int:
        """Number of offered (new) points kept."""
        return int((self.keep >= self.n_train).sum())

    @property
    def n_dropped_train(self) -> int:
        """Number of earlier training points dropped."""
        return self.n_train - int((self.keep < self.n_train).sum())

    @property
    def n_total(self) -> int:
        """Size of the kept training set."""
        return int(self.keep.numel())

    def summary(self) -> str:
        """E.g. ``"40 points offered, 31 kept"`` (plus earlier points dropped, if any)."""
        text = f"{self.n_offered} points offered, {self.n_kept} kept"
        if self.n_dropped_train:
            text += f", {self.n_dropped_train} earlier points dropped"
        return text


KernelLike = Callable[[torch.Tensor, torch.Tensor], Any] | Any | None


class DataFilter(ABC):
    """One job: decide which of the combined training points to keep."""

    @abstractmethod
    def select(self, x_train, x_new, kernel: KernelLike = None) -> FilterResult:
        """``x_train (N, n_x)``, ``x_new (M, n_x)`` -> :class:`FilterResult` over the combined set."""

    def init_args(self) -> dict[str, Any]:
        return {}

    def to_config(self) -> dict[str, Any]:
        """``{"class_path": ..., "init_args": {...}}`` (jsonargparse style)."""
        cls = type(self)
        return {"class_path": f"{cls.__module__}.{cls.__qualname__}", "init_args": self.init_args()}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.init_args().items())
        return f"{type(self).__name__}({args})"


def _check_inputs(x_train, x_new) -> tuple[torch.Tensor, torch.Tensor]:
    x_new = as_tensor(x_new, "x_new")
    if x_new.ndim != 2:
        raise ShapeError(f"x_new: expected shape (M, n_x), got {tuple(x_new.shape)}")
    if x_train is None:
        x_train = x_new.new_zeros((0, x_new.shape[1]))
    x_train = as_tensor(x_train, "x_train").to(dtype=x_new.dtype, device=x_new.device)
    if x_train.ndim != 2 or x_train.shape[1] != x_new.shape[1]:
        raise ShapeError(
            f"x_train {tuple(x_train.shape)} and x_new {tuple(x_new.shape)} must be (N, n_x) and (M, n_x)"
        )
    check_finite(x_train, "x_train")
    check_finite(x_new, "x_new")
    return x_train, x_new


def _result(keep, n_train: int, n_offered: int) -> FilterResult:
    keep = torch.as_tensor(np.sort(np.asarray(keep, dtype=np.int64)), dtype=torch.int64)
    return FilterResult(keep=keep, n_train=n_train, n_offered=n_offered)


class KeepAll(DataFilter):
    """Keep every point (the MLP backends' default)."""

    def select(self, x_train, x_new, kernel: KernelLike = None) -> FilterResult:
        x_train, x_new = _check_inputs(x_train, x_new)
        n, m = x_train.shape[0], x_new.shape[0]
        return _result(np.arange(n + m), n, m)


class DistanceFilter(DataFilter):
    """Eq. 10: reject a new point closer than ``min_distance`` (Euclidean, raw units) to a kept one.

    New points are taken in order; each is compared with the training set and
    with the new points accepted before it.  Earlier points are never dropped.
    """

    def __init__(self, min_distance: float = 0.01) -> None:
        if not min_distance >= 0.0:
            raise ConfigError(f"DistanceFilter: min_distance must be >= 0, got {min_distance}")
        self.min_distance = float(min_distance)

    def init_args(self) -> dict[str, Any]:
        return {"min_distance": self.min_distance}

    def select(self, x_train, x_new, kernel: KernelLike = None) -> FilterResult:
        x_train, x_new = _check_inputs(x_train, x_new)
        n, m = x_train.shape[0], x_new.shape[0]
        x_new64 = x_new.to(torch.float64)
        if n:
            d_old = torch.cdist(x_new64, x_train.to(torch.float64)).min(dim=1).values
        else:
            d_old = torch.full((m,), float("inf"), dtype=torch.float64, device=x_new.device)
        ok = (d_old >= self.min_distance).cpu().numpy()
        d_new = torch.cdist(x_new64, x_new64).cpu().numpy()
        accepted: list[int] = []
        for i in range(m):
            if ok[i] and (not accepted or d_new[i, accepted].min() >= self.min_distance):
                accepted.append(i)
        return _result(np.concatenate([np.arange(n), n + np.asarray(accepted, dtype=np.int64)]), n, m)


def rbf_default_kernel(x_ref: torch.Tensor, lengthscale: float) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """Unit-variance RBF kernel on inputs standardised by ``x_ref (N, d)``'s mean and spread."""
    x64 = x_ref.to(torch.float64)
    mean = x64.mean(dim=0)
    std = x64.std(dim=0, correction=0) if x64.shape[0] > 1 else torch.ones_like(mean)
    std = torch.where(std > 1e-12, std, torch.ones_like(std))

    def k(x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor:
        z1 = (x1.to(torch.float64) - mean) / (std * lengthscale)
        z2 = (x2.to(torch.float64) - mean) / (std * lengthscale)
        return torch.exp(-0.5 * torch.cdist(z1, z2).square())

    return k


def kernel_matrix(kernel: KernelLike, x: torch.Tensor, default_lengthscale: float) -> np.ndarray:
    """Kernel matrix ``(N, N)`` (float64 numpy) of ``x (N, d)`` under ``kernel`` (see module doc)."""
    K = None
    if kernel is not None and hasattr(kernel, "kernel_matrix"):
        if getattr(kernel, "is_fitted", True):
            K = kernel.kernel_matrix(x, x)
    elif kernel is not None:
        if not callable(kernel):
            raise ConfigError(f"kernel must be an approximator, a callable or None, got {type(kernel).__name__}")
        K = kernel(x, x)
    if K is None:
        K = rbf_default_kernel(x, default_lengthscale)(x, x)
    if hasattr(K, "to_dense"):
        K = K.to_dense()
    K = torch.as_tensor(K).detach().to(torch.float64)
    if K.ndim == 2:
        K = K.unsqueeze(0)
    if K.ndim != 3 or K.shape[-2:] != (x.shape[0], x.shape[0]):
        raise ShapeError(f"kernel returned shape {tuple(K.shape)} for {x.shape[0]} points")
    if K.shape[0] > 1:
        scale = K.diagonal(dim1=-2, dim2=-1).amax(dim=-1).clamp_min(1e-300)
        K = (K / scale.reshape(-1, 1, 1)).mean(dim=0, keepdim=True)
    return K[0].cpu().numpy()


def qr_independent_columns(K: np.ndarray, tol: float) -> np.ndarray:
    """Indices of columns of ``K (N, N)`` kept by QR with column pivoting: ``|R_kk| > tol |R_00|``."""
    if K.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    R, perm = scipy.linalg.qr(K, mode="r", pivoting=True, overwrite_a=True, check_finite=False)
    diag = np.abs(np.diag(R))
    if diag[0] == 0.0:
        return np.asarray(perm[:1], dtype=np.int64)
    rank = int(np.count_nonzero(diag > tol * diag[0]))
    return np.asarray(perm[: max(rank, 1)], dtype=np.int64)


def pivoted_cholesky_columns(K: np.ndarray, tol: float) -> np.ndarray:
    """Columns kept by LAPACK's pivoted Cholesky (``dpstrf``): pivots ``d_k > tol * max_i K_ii``.

    ``d_k`` is the diagonal of the Schur complement (the GP's posterior variance
    at the candidate given the points chosen before it), the analogue of QR's
    ``|R_kk|`` for a positive semi-definite matrix.
    """
    n = K.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    d0 = float(np.max(np.diag(K)))
    if d0 <= 0.0:
        return np.zeros(1, dtype=np.int64)
    _, piv, rank, info = scipy.linalg.lapack.dpstrf(K, tol=tol * d0, lower=1, overwrite_a=1)
    if info < 0:
        raise ConfigError(f"dpstrf: illegal argument {-info}")
    return np.asarray(piv[: max(int(rank), 1)] - 1, dtype=np.int64)


class _KernelFilter(DataFilter):
    """Shared part of the kernel-column filters."""

    def __init__(self, tol: float = 1e-9, default_lengthscale: float = 1.0) -> None:
        if not 0.0 < tol < 1.0:
            raise ConfigError(f"{type(self).__name__}: tol must lie in (0, 1), got {tol}")
        if not default_lengthscale > 0.0:
            raise ConfigError(f"{type(self).__name__}: default_lengthscale must be > 0, got {default_lengthscale}")
        self.tol = float(tol)
        self.default_lengthscale = float(default_lengthscale)

    def init_args(self) -> dict[str, Any]:
        return {"tol": self.tol, "default_lengthscale": self.default_lengthscale}

    @staticmethod
    @abstractmethod
    def _columns(K: np.ndarray, tol: float) -> np.ndarray: ...

    def select(self, x_train, x_new, kernel: KernelLike = None) -> FilterResult:
        x_train, x_new = _check_inputs(x_train, x_new)
        n, m = x_train.shape[0], x_new.shape[0]
        x_all = torch.cat([x_train, x_new])
        K = np.ascontiguousarray(kernel_matrix(kernel, x_all, self.default_lengthscale))
        return _result(self._columns(K, self.tol), n, m)


class QRFilter(_KernelFilter):
    """Paper Sec. II-C: QR with column pivoting on the kernel matrix of all points, keep ``|R_kk| > tol |R_00|``."""

    _columns = staticmethod(qr_independent_columns)


class PivotedCholeskyFilter(_KernelFilter):
    """Faster alternative to :class:`QRFilter`: pivoted Cholesky, keep pivots ``> tol * max diag``."""

    _columns = staticmethod(pivoted_cholesky_columns)


def filter_from_config(config: dict[str, Any], allowed=None) -> DataFilter:
    """Inverse of :meth:`DataFilter.to_config`; with ``allowed`` (dotted class paths) any other
    ``class_path`` is refused before it is imported."""
    if not isinstance(config, dict) or "class_path" not in config:
        raise ConfigError(f"filter config needs a class_path, got {config!r}")
    klass = import_subclass(config["class_path"], DataFilter, ConfigError, allowed=allowed)
    return klass(**dict(config.get("init_args") or {}))
