"""Small input checks shared by all modules; they raise typed errors, never ``assert``."""

from __future__ import annotations

import importlib
from collections.abc import Sequence

import numpy as np
import torch

from torchtraj.errors import DeviceError, DTypeError, NonFiniteError, ShapeError

DEFAULT_DTYPE = torch.float64


def as_tensor(
    value, name: str, *, dtype: torch.dtype | None = None, device=None
) -> torch.Tensor:
    """Convert ``value`` to a floating tensor (float64 unless it already is a floating tensor).

    Integer and boolean tensors become float64; complex values are a :class:`DTypeError`."""
    if isinstance(value, torch.Tensor):
        if value.is_complex():
            raise DTypeError(f"{name}: expected a real tensor, got {value.dtype}")
        if not value.is_floating_point():
            value = value.to(dtype or DEFAULT_DTYPE)
        if dtype is not None and value.dtype != dtype:
            value = value.to(dtype)
        if device is not None:
            value = value.to(device)
        return value
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DTypeError(f"{name}: expected a numeric array, got {type(value).__name__}") from exc
    return torch.as_tensor(array, dtype=dtype or DEFAULT_DTYPE, device=device)


def check_last_dim(tensor: torch.Tensor, size: int, name: str) -> None:
    """Raise :class:`ShapeError` unless ``tensor`` has shape ``(..., size)``."""
    if tensor.ndim == 0 or tensor.shape[-1] != size:
        raise ShapeError(f"{name}: expected shape (..., {size}), got {tuple(tensor.shape)}")


def check_matrix(tensor: torch.Tensor, size: int, name: str) -> None:
    """Raise :class:`ShapeError` unless ``tensor`` has shape ``(n, size)``."""
    if tensor.ndim != 2 or tensor.shape[-1] != size:
        raise ShapeError(f"{name}: expected shape (n, {size}), got {tuple(tensor.shape)}")


def check_finite(tensor: torch.Tensor, name: str) -> None:
    """Raise :class:`NonFiniteError` if ``tensor`` holds NaN or inf."""
    if not bool(torch.isfinite(tensor).all()):
        bad = int((~torch.isfinite(tensor)).sum())
        raise NonFiniteError(f"{name}: {bad} non-finite value(s) (NaN or inf)")


def broadcast_batch(a: Sequence[int], b: Sequence[int]) -> tuple[int, ...] | None:
    """Broadcast of two shapes, or None if they do not broadcast (``torch.broadcast_shapes``
    costs ~100 us a call, which matters in the simulator's inner loop)."""
    if tuple(a) == tuple(b):
        return tuple(a)
    n = max(len(a), len(b))
    a, b = (1,) * (n - len(a)) + tuple(a), (1,) * (n - len(b)) + tuple(b)
    out = []
    for i, j in zip(a, b):
        if i != j and i != 1 and j != 1:
            return None
        out.append(j if i == 1 else i)
    return tuple(out)


def check_state_control(
    x, u, n_x: int, n_u: int, *, finite: bool = True
) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate a pair ``x (..., n_x)``, ``u (..., n_u)`` and return them as tensors.

    Non-tensor input takes the other one's dtype and device (float64 if neither is a tensor);
    two floating tensors of different dtypes are promoted as :func:`torch.result_type` does
    (float32 with float64 gives float64) and must be on one device.  Leading (batch) shapes must
    broadcast.
    """
    x_was_tensor, u_was_tensor = isinstance(x, torch.Tensor), isinstance(u, torch.Tensor)
    x = as_tensor(x, "x")
    u = as_tensor(u, "u", dtype=x.dtype if not u_was_tensor else None,
                  device=x.device if not u_was_tensor else None)
    if not x_was_tensor and u_was_tensor:
        x = x.to(dtype=u.dtype, device=u.device)
    check_last_dim(x, n_x, "x")
    check_last_dim(u, n_u, "u")
    if x.device != u.device:
        raise DeviceError(f"u is on {u.device} but x is on {x.device}")
    if x.dtype != u.dtype:
        common = torch.promote_types(x.dtype, u.dtype)
        x, u = x.to(common), u.to(common)
    if broadcast_batch(x.shape[:-1], u.shape[:-1]) is None:
        raise ShapeError(f"batch shapes of x {tuple(x.shape)} and u {tuple(u.shape)} do not broadcast")
    if finite and not bool(torch.isfinite(x).all() & torch.isfinite(u).all()):
        check_finite(x, "x")
        check_finite(u, "u")
    return x, u


#: environment variable: comma-separated dotted class paths the user trusts in stored files
TRUST_ENV = "TORCHTRAJ_TRUSTED_CLASSES"


def trusted_class_paths(builtin, trusted=()) -> frozenset[str]:
    """Dotted class paths a stored ``class_path`` may name: ``builtin``, the ``trusted`` classes
    (class objects or dotted paths) and those listed in ``$TORCHTRAJ_TRUSTED_CLASSES``."""
    import os

    def dotted(item) -> str:
        return f"{item.__module__}.{item.__qualname__}" if isinstance(item, type) else str(item)

    env = [p.strip() for p in os.environ.get(TRUST_ENV, "").split(",") if p.strip()]
    return frozenset(builtin) | {dotted(t) for t in trusted or ()} | frozenset(env)


def import_subclass(class_path: str, base: type, error: type[Exception], allowed=None, hint: str = "") -> type:
    """The class at dotted ``class_path``, which must subclass ``base``; raises ``error`` naming it.

    With ``allowed`` (a collection of dotted paths), any other ``class_path`` whose module is not
    imported yet is refused *before* anything is imported (importing a module runs its code; a
    module the process has already imported runs nothing new)."""
    import sys

    module_name, _, name = str(class_path).rpartition(".")
    if allowed is not None and class_path not in allowed and module_name not in sys.modules:
        raise error(f"{base.__name__} class {class_path!r} is not allowed here (allowed: {sorted(allowed)}, or a "
                    f"class of a module already imported){hint}")
    try:
        klass = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise error(f"cannot import {base.__name__} class {class_path!r}") from exc
    if not (isinstance(klass, type) and issubclass(klass, base)):
        raise error(f"{class_path!r} is not a {base.__name__}")
    return klass


def jsonable(value):
    """``value`` with numpy arrays / scalars and tuples turned into JSON-ready lists and numbers."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value
