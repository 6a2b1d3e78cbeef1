"""The abstract uncertainty-aware approximator: states ``(n, n_x)`` -> posterior over controls ``(n, n_u)``.

Modelled on BoTorch's model/posterior split.  A backend implements the
normalised-space hooks (``_fit``, ``_posterior``, ``_predict_mean``,
``_model_state`` / ``_load_model_state``); this base class does validation,
input/output standardisation, dtype/device handling, the training-set
bookkeeping and (de)serialisation.
"""

from __future__ import annotations

import os
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import torch

from approximators.filters import DataFilter, FilterResult, KeepAll, filter_from_config
from approximators.normalization import Standardizer
from approximators.posterior import Posterior
from torchtraj.errors import ConfigError, DeviceError, NotFittedError, ShapeError, StoreError
from torchtraj.io import atomic_torch_save, load_torch, verify_digest, with_digest
from torchtraj.validation import TRUST_ENV, as_tensor, check_finite, import_subclass, trusted_class_paths

FORMAT = "torchtraj-approximator"
#: version 2 files carry a content checksum; version 1 (torchtraj 0.1.0) files are still read
FORMAT_VERSION = 2
_READABLE_VERSIONS = (1, 2)

#: classes a stored ``class_path`` may name without the caller trusting more (installed backends
#: and filters); nothing else is imported from a file unless trusted, see :func:`trusted_class_paths`
BUILTIN_APPROXIMATORS = ("approximators.gp.ExactGP", "approximators.mc_dropout.MCDropoutMLP",
                         "approximators.ensemble.DeepEnsemble")
BUILTIN_FILTERS = ("approximators.filters.KeepAll", "approximators.filters.DistanceFilter",
                   "approximators.filters.QRFilter", "approximators.filters.PivotedCholeskyFilter")
_DTYPES = {"float64": torch.float64, "float32": torch.float32}


@dataclass(frozen=True)
class FitReport:
    """What one ``fit`` did.

    ``loss`` is the backend's final training objective in standardised units
    (GP: negative marginal log likelihood per point, summed over outputs;
    MLPs: mean squared error), ``iterations`` optimiser iterations (GP) or
    epochs (MLPs), ``val_loss`` the best validation loss where a split exists.
    """

    loss: float
    iterations: int
    wall_time: float
    n_points: int
    val_loss: float | None = None
    warm_start: bool = False
    message: str = ""


@dataclass(frozen=True)
class UpdateReport:
    """Result of :meth:`Approximator.add_data`: the filter's decision and the refit."""

    filter: FilterResult
    fit: FitReport

    def summary(self) -> str:
        return f"{self.filter.summary()}; refit in {self.fit.wall_time:.2f} s on {self.fit.n_points} points"


def parse_dtype(name: str) -> torch.dtype:
    """``"float64"`` / ``"float32"`` -> torch dtype (:class:`ConfigError` otherwise)."""
    if name not in _DTYPES:
        raise ConfigError(f"dtype must be one of {sorted(_DTYPES)}, got {name!r}")
    return _DTYPES[name]


class Approximator(ABC):
    """Maps states ``x (n, n_x)`` to a :class:`Posterior` over controls ``(n, n_u)``.

    ``n_inputs`` / ``n_outputs`` are inferred on the first :meth:`fit`.
    Standardisation of inputs and outputs is fitted on the training data and
    saved with the approximator; means and variances come back in output
    units.  Computation runs in the approximator's ``dtype`` (float64 by
    default) on the device of the last input; results follow the input's
    dtype and device.
    """

    #: whether the backend needs the whole training set at once (exact GP) or trains on minibatches
    needs_full_batch: ClassVar[bool] = False

    def __init__(self, *, seed: int = 0, dtype: str = "float64", data_filter: DataFilter | None = None) -> None:
        self.seed = int(seed)
        self.dtype = str(dtype)
        self._dtype = parse_dtype(self.dtype)
        if data_filter is not None and not isinstance(data_filter, DataFilter):
            raise ConfigError(f"data_filter must be a DataFilter or None, got {type(data_filter).__name__}")
        self.data_filter = data_filter
        self._n_inputs: int | None = None
        self._n_outputs: int | None = None
        self._x_train: torch.Tensor | None = None
        self._u_train: torch.Tensor | None = None
        self._x_norm: Standardizer | None = None
        self._u_norm: Standardizer | None = None
        self._fitted = False
        self._n_fits = 0
        self._device = torch.device("cpu")
        self._active_generator: torch.Generator | None = None

    # ------------------------------------------------------------------ backend hooks
    @abstractmethod
    def _init_args(self) -> dict[str, Any]:
        """Backend constructor arguments (primitives only), without ``seed``/``dtype``/``data_filter``."""

    @abstractmethod
    def _fit(self, xn: torch.Tensor, un: torch.Tensor, warm: bool) -> FitReport:
        """Fit on standardised ``xn (N, n_x)``, ``un (N, n_u)``; ``warm`` if fitted before."""

    @abstractmethod
    def _posterior(self, xn: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, Any] | Posterior:
        """Standardised ``xn (n, n_x)`` -> ``(mean (n, n_u), var (n, n_u), sampler or None)``, or a
        :class:`Posterior` in standardised units (e.g. a :class:`SamplePosterior` of function draws).

        The sampler maps ``num`` to standardised samples ``(num, n, n_u)``, drawing with
        :attr:`_active_generator` (``None``: the global RNG), fresh on every call.
        """

    def _predict_mean(self, xn: torch.Tensor) -> torch.Tensor:
        """Standardised ``xn (n, n_x)`` -> standardised mean ``(n, n_u)``; override for a fast path."""
        return self._posterior(xn)[0]

    def _mean_module(self) -> torch.nn.Module:
        """Hook of :meth:`mean_module` (called on a fitted model); backends that can export override it."""
        raise NotImplementedError(f"{type(self).__name__} has no plain-torch form of its mean (mean_module)")

    @abstractmethod
    def _model_state(self) -> dict[str, Any]:
        """Everything beyond data/normalisation needed to restore the fitted model (CPU tensors)."""

    @abstractmethod
    def _load_model_state(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`_model_state` (training data and normalisers are already set)."""

    def _move(self, device: torch.device) -> None:  # noqa: B027 - optional hook
        """Move backend tensors/modules to ``device``."""

    def check_environment(self) -> None:  # noqa: B027 - optional hook
        """Raise :class:`ConfigError` if this machine cannot train the approximator as configured
        (e.g. an accelerator it lacks).  ``fit`` calls it before the run directory is touched; the
        constructor does not check it, so that a run trained elsewhere still loads here."""

    def _default_filter(self) -> DataFilter:
        """Filter used by :meth:`add_data` when neither the call nor the constructor names one."""
        return KeepAll()

    def kernel_matrix(self, x1: torch.Tensor, x2: torch.Tensor) -> torch.Tensor | None:
        """Kernel ``(B, N1, N2)`` of the fitted model between raw inputs, or ``None`` (no kernel).

        Kernel-based filters fall back to a default kernel when this is ``None``.
        """
        return None

    # ------------------------------------------------------------------ properties
    @property
    def n_inputs(self) -> int | None:
        return self._n_inputs

    @property
    def n_outputs(self) -> int | None:
        return self._n_outputs

    @property
    def is_fitted(self) -> bool:
        return self._fitted

    @property
    def n_train(self) -> int:
        return 0 if self._x_train is None else int(self._x_train.shape[0])

    @property
    def training_data(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(x (N, n_x), u (N, n_u))`` the model was last fitted on, in raw units."""
        if self._x_train is None:
            return None
        return self._x_train, self._u_train

    @property
    def device(self) -> torch.device:
        return self._device

    @property
    def input_standardizer(self) -> Standardizer | None:
        """Standardisation of the inputs fitted on the training data (``None`` before a fit)."""
        return self._x_norm

    @property
    def output_standardizer(self) -> Standardizer | None:
        """Standardisation of the outputs fitted on the training data (``None`` before a fit)."""
        return self._u_norm

    def config(self) -> dict[str, Any]:
        """Constructor arguments that rebuild this approximator (jsonargparse-style values)."""
        cfg = dict(self._init_args())
        cfg["seed"] = self.seed
        cfg["dtype"] = self.dtype
        cfg["data_filter"] = None if self.data_filter is None else self.data_filter.to_config()
        return cfg

    # ------------------------------------------------------------------ validation
    def _check_pair(self, x, u) -> tuple[torch.Tensor, torch.Tensor]:
        x = as_tensor(x, "x")
        u = as_tensor(u, "u")
        if x.ndim != 2:
            raise ShapeError(f"x: expected shape (N, n_x), got {tuple(x.shape)}")
        if u.ndim != 2:
            raise ShapeError(f"u: expected shape (N, n_u), got {tuple(u.shape)}")
        if x.shape[0] != u.shape[0]:
            raise ShapeError(f"x has {x.shape[0]} rows but u has {u.shape[0]}")
        if x.shape[0] == 0 or x.shape[1] == 0 or u.shape[1] == 0:
            raise ShapeError(f"empty training data: x {tuple(x.shape)}, u {tuple(u.shape)}")
        if x.device != u.device:
            raise DeviceError(f"u is on {u.device} but x is on {x.device}")
        if self._n_inputs is not None and x.shape[1] != self._n_inputs:
            raise ShapeError(f"x: this approximator has n_inputs={self._n_inputs}, got {tuple(x.shape)}")
        if self._n_outputs is not None and u.shape[1] != self._n_outputs:
            raise ShapeError(f"u: this approximator has n_outputs={self._n_outputs}, got {tuple(u.shape)}")
        check_finite(x, "x")
        check_finite(u, "u")
        # mixed floating dtypes promote as torch does; the fit itself runs in the approximator's dtype
        return x.to(self._dtype), u.to(self._dtype)

    def _prepare_input(self, x) -> tuple[torch.Tensor, torch.dtype, torch.device]:
        if not self._fitted:
            raise NotFittedError(f"{type(self).__name__} is not fitted; call fit(x, u) first")
        x = as_tensor(x, "x")
        if x.ndim != 2 or x.shape[1] != self._n_inputs:
            raise ShapeError(f"x: expected shape (n, {self._n_inputs}), got {tuple(x.shape)}")
        check_finite(x, "x")
        if x.device != self._device:
            self.to(x.device)
        return self._x_norm.transform(x.to(self._dtype)), x.dtype, x.device

    # ------------------------------------------------------------------ public API
    def fit(self, x, u) -> FitReport:
        """Fit to training pairs ``x (N, n_x)``, ``u (N, n_u)`` (replacing earlier data).

        Refits are warm-started where the backend supports it.  Returns a :class:`FitReport`.
        """
        x, u = self._check_pair(x, u)
        if x.device != self._device:
            self.to(x.device)
        dims = self._n_inputs, self._n_outputs
        self._n_inputs, self._n_outputs = int(x.shape[1]), int(u.shape[1])
        x_norm, u_norm = self._standardizers(x, u)
        try:
            report = self._fit(x_norm.transform(x), u_norm.transform(u), self._fitted)
        except BaseException:
            self._n_inputs, self._n_outputs = dims  # the previous model (if any) is left intact
            raise
        self._x_train, self._u_train = x.clone(), u.clone()
        self._x_norm, self._u_norm = x_norm, u_norm
        self._fitted = True
        self._n_fits += 1
        self._after_fit()
        return report

    def _standardizers(self, x: torch.Tensor, u: torch.Tensor) -> tuple[Standardizer, Standardizer]:
        """Standardisation of a fit on ``x (N, n_x)``, ``u (N, n_u)``: fitted on them.  A backend may keep
        the previous one instead (the exact GP between hyperparameter refits, ``standardize="at_refit"``)."""
        return Standardizer.fit(x), Standardizer.fit(u)

    def _after_fit(self) -> None:  # noqa: B027 - optional hook
        """Called once data and normalisers are in place after a fit (e.g. to build caches)."""

    def add_data(self, x_new, u_new, data_filter: DataFilter | None = None) -> UpdateReport:
        """Offer new pairs ``x_new (M, n_x)``, ``u_new (M, n_u)``, filter the combined set, refit.

        The filter (argument, else the constructor's ``data_filter``, else the
        backend default: QR for the exact GP, none for MLPs) sees the current
        model's kernel and may also drop earlier points.
        """
        x_new, u_new = self._check_pair(x_new, u_new)
        flt = data_filter or self.data_filter or self._default_filter()
        if self._x_train is None:
            x_old = x_new.new_zeros((0, x_new.shape[1]))
            u_old = u_new.new_zeros((0, u_new.shape[1]))
        else:
            x_old, u_old = self._x_train.to(x_new.device), self._u_train.to(x_new.device)
        result = flt.select(x_old, x_new, kernel=self)
        keep = result.keep.to(x_new.device)
        x_all, u_all = torch.cat([x_old, x_new]), torch.cat([u_old, u_new])
        report = self.fit(x_all[keep], u_all[keep])
        return UpdateReport(result, report)

    def posterior(self, x, *, grad: bool = False) -> Posterior:
        """Posterior at ``x (n, n_x)``: ``mean``, ``variance (n, n_u)`` in output units, dtype/device of ``x``;
        ``rsample(sample_shape, generator)`` draws ``sample_shape x n x n_u`` afresh on every call
        (BoTorch's conventions, :mod:`approximators.posterior`)."""
        xn, dtype, device = self._prepare_input(x)
        with torch.set_grad_enabled(grad):
            result = self._posterior(xn)
            if isinstance(result, Posterior):
                standardised = result
            else:  # (mean, var, sampler(num) or None): a Gaussian-process-like backend
                mean, var, sampler = result
                standardised = Posterior(mean, var, None if sampler is None else self._with_generator(sampler))
            u_norm = self._u_norm
            standardised.grad = grad
            return standardised.mapped(lambda v: u_norm.inverse(v).to(dtype),
                                       lambda v: u_norm.inverse_variance(v.clamp_min(0.0)).to(dtype))

    def _with_generator(self, sampler):
        """``sampler(num)`` -> ``sampler(num, generator)``: the generator of the draw in progress is
        :attr:`_active_generator` while it runs (``None``: the global RNG)."""

        def draw(num: int, generator: torch.Generator | None) -> torch.Tensor:
            self._active_generator = generator
            try:
                return sampler(num)
            finally:
                self._active_generator = None

        return draw

    def predict_mean(self, x, *, grad: bool = False) -> torch.Tensor:
        """Posterior mean ``(n, n_u)`` at ``x (n, n_x)``: the policy; no autograd graph unless ``grad``."""
        xn, dtype, _ = self._prepare_input(x)
        with torch.set_grad_enabled(grad):
            return self._u_norm.inverse(self._predict_mean(xn)).to(dtype)

    def mean_module(self) -> torch.nn.Module:
        """The predictive mean as a plain ``torch.nn.Module`` in standardised units: ``xn (B, n_x)`` ->
        ``(B, n_u)``, the same operations as :meth:`predict_mean` without its validation and scaling
        (``xn = input_standardizer.transform(x)``, ``u = output_standardizer.inverse(module(xn))``).

        It holds copies of the fitted quantities (later fits do not change it) and needs torch only,
        so it traces with ``torch.export`` (:func:`torchtraj.export.export_policy`).  A
        :class:`NotFittedError` before a fit; ``NotImplementedError`` for a backend without one."""
        if not self._fitted:
            raise NotFittedError(f"{type(self).__name__} is not fitted; call fit(x, u) first")
        return self._mean_module()

    def to(self, device=None, dtype: torch.dtype | str | None = None) -> Approximator:
        """Move the approximator (data, normalisers, model) to ``device`` and/or compute in ``dtype``
        (``torch.float32`` / ``"float64"``, the constructor's ``dtype``); returns ``self``.
        Like ``torch.nn.Module.to``: ``approx.to("cuda")``, ``approx.to(dtype=torch.float32)``."""
        if isinstance(device, (torch.dtype, str)) and str(device).replace("torch.", "") in _DTYPES:
            device, dtype = None, device  # approx.to(torch.float32)
        if dtype is not None:
            name = str(dtype).replace("torch.", "")
            parse_dtype(name)
            if name != self.dtype:
                state = self.state_dict()
                state["config"] = {**state["config"], "dtype": name}
                self.load_state_dict(state)  # rebuilt in the new dtype (on this device)
        if device is None:
            return self
        device = torch.device(device)
        if self._x_train is not None:
            self._x_train, self._u_train = self._x_train.to(device), self._u_train.to(device)
        if self._x_norm is not None:
            self._x_norm, self._u_norm = self._x_norm.to(device), self._u_norm.to(device)
        self._device = device
        self._move(device)
        return self

    # ------------------------------------------------------------------ serialisation
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to rebuild the approximator: config, data, normalisers, model (CPU tensors)."""
        cls = type(self)
        state: dict[str, Any] = {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "class_path": f"{cls.__module__}.{cls.__qualname__}",
            "config": self.config(),
            "fitted": self._fitted,
            "n_fits": self._n_fits,
            "n_inputs": self._n_inputs,
            "n_outputs": self._n_outputs,
        }
        if self._fitted:
            state["x_train"] = self._x_train.detach().cpu().clone()
            state["u_train"] = self._u_train.detach().cpu().clone()
            state["x_norm"] = self._x_norm.state()
            state["u_norm"] = self._u_norm.state()
            state["model"] = self._model_state()
        return state

    def load_state_dict(self, state: dict[str, Any], trusted_classes=()) -> None:
        """Restore from :meth:`state_dict`, configuration included (the current one is replaced).

        A data filter in the stored configuration must be a built-in one or in ``trusted_classes``
        (see :meth:`from_state_dict`)."""
        _check_state(state)
        cls = type(self)
        if state["class_path"] != f"{cls.__module__}.{cls.__qualname__}":
            raise StoreError(f"state is for {state['class_path']}, not {cls.__module__}.{cls.__qualname__}")
        device = self._device
        type(self).__init__(self, **_decode_config(state["config"], trusted_classes))
        self._n_inputs, self._n_outputs = state["n_inputs"], state["n_outputs"]
        self._n_fits = int(state.get("n_fits", 0))
        if state["fitted"]:
            self._x_train = state["x_train"].to(self._dtype)
            self._u_train = state["u_train"].to(self._dtype)
            self._x_norm = Standardizer.from_state(state["x_norm"]).to(dtype=self._dtype)
            self._u_norm = Standardizer.from_state(state["u_norm"]).to(dtype=self._dtype)
            self._load_model_state(state["model"])
            self._fitted = True
            self._after_fit()
        if device.type != "cpu":
            self.to(device)

    @classmethod
    def from_state_dict(cls, state: dict[str, Any], trusted_classes=()) -> Approximator:
        """Build the approximator a :meth:`state_dict` describes (its own class, found by import path).

        The stored ``class_path`` (and a stored filter's) is checked *before* anything is
        imported: it must be an installed backend (:data:`BUILTIN_APPROXIMATORS`, filters
        :data:`BUILTIN_FILTERS`), ``cls`` itself when called on a concrete class, a class in
        ``trusted_classes`` (classes or dotted paths) or listed in ``$TORCHTRAJ_TRUSTED_CLASSES``;
        anything else raises :class:`StoreError`."""
        _check_state(state)
        own = () if cls is Approximator else (cls,)
        allowed = trusted_class_paths(BUILTIN_APPROXIMATORS, (*own, *(trusted_classes or ())))
        klass = import_subclass(state["class_path"], Approximator, StoreError, allowed=allowed,
                                hint=f"; if you trust this file, pass trusted_classes=[...] or list the class in "
                                     f"${TRUST_ENV}")
        if not issubclass(klass, cls):
            raise StoreError(f"stored approximator is a {state['class_path']}, not a {cls.__name__}")
        obj = klass(**_decode_config(state["config"], trusted_classes))
        obj.load_state_dict(state, trusted_classes)
        return obj

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`state_dict` with its content checksum to ``path`` atomically; returns the path.

        The file holds tensors and plain data only (it loads with ``weights_only=True``)."""
        return atomic_torch_save(with_digest(self.state_dict()), path)

    @classmethod
    def load(cls, path: str | os.PathLike, trusted_classes=()) -> Approximator:
        """Read an approximator written by :meth:`save` (any built-in backend when called on ``Approximator``).

        The file is read with ``weights_only=True`` (no code runs), its checksum verified, and
        its class checked against the allowed ones before import (see :meth:`from_state_dict`).
        Any problem is a :class:`StoreError` naming the file."""
        path = Path(path)
        hint = "; refit or restore the file from a backup"
        state = load_torch(path, hint)
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise StoreError(f"{path}: not a torchtraj approximator file")
        if state.get("version") != 1:  # version 1 files (torchtraj 0.1.0) have no checksum
            state = verify_digest(state, str(path), hint)
        try:
            return cls.from_state_dict(state, trusted_classes)
        except StoreError as exc:
            raise StoreError(f"{path}: {exc}") from exc
        except (TypeError, ValueError, KeyError, RuntimeError, AttributeError) as exc:
            raise StoreError(f"{path}: inconsistent approximator state ({type(exc).__name__}: {exc}){hint}") from exc

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self._init_args().items())
        fitted = f", fitted on {self.n_train} points" if self._fitted else ""
        return f"{type(self).__name__}({args}){fitted}"


def _check_state(state: Any) -> None:
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise StoreError("not a torchtraj approximator state")
    if state.get("version") not in _READABLE_VERSIONS:
        raise StoreError(f"unsupported approximator state version {state.get('version')}")
    for key in ("class_path", "config", "fitted"):
        if key not in state:
            raise StoreError(f"approximator state lacks {key!r}")


def _decode_config(config: dict[str, Any], trusted_classes=()) -> dict[str, Any]:
    if not isinstance(config, dict):
        raise StoreError(f"approximator config must be a dict, got {type(config).__name__}")
    config = dict(config)
    if config.get("data_filter") is not None:
        allowed = trusted_class_paths(BUILTIN_FILTERS, trusted_classes)
        try:
            config["data_filter"] = filter_from_config(config["data_filter"], allowed=allowed)
        except ConfigError as exc:
            raise StoreError(f"stored data filter: {exc}") from exc
    return config


def timed() -> float:
    """Monotonic wall clock, for FitReport.wall_time."""
    return time.perf_counter()
