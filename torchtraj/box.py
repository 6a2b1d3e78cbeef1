"""Axis-aligned boxes for states and controls."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torchtraj.errors import ShapeError


@dataclass(frozen=True, eq=False)
class Box:
    """Box ``lower <= v <= upper``; ``lower``, ``upper`` of shape ``(n,)`` (float64 numpy)."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lower = np.asarray(self.lower, dtype=np.float64).reshape(-1)
        upper = np.asarray(self.upper, dtype=np.float64).reshape(-1)
        if lower.shape != upper.shape:
            raise ShapeError(f"box bounds differ in shape: {lower.shape} vs {upper.shape}")
        if np.any(lower > upper):
            raise ValueError(f"box has lower > upper: {lower} > {upper}")
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @classmethod
    def symmetric(cls, upper) -> Box:
        upper = np.asarray(upper, dtype=np.float64)
        return cls(-upper, upper)

    @property
    def dim(self) -> int:
        return self.lower.shape[0]

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, Box)
            and np.array_equal(self.lower, other.lower)
            and np.array_equal(self.upper, other.upper)
        )

    def widened(self, fraction: float) -> Box:
        """The box scaled about its centre by ``1 + fraction`` (paper: 5 percent in simulation)."""
        centre, half = (self.upper + self.lower) / 2, (self.upper - self.lower) / 2
        return Box(centre - (1 + fraction) * half, centre + (1 + fraction) * half)

    def _bounds_like(self, v):
        """``(lower, upper)`` in ``v``'s kind: tensors in its dtype and device (made once per dtype and device:
        converting them costs more than clipping a small batch), else the numpy arrays."""
        if isinstance(v, torch.Tensor):
            cache = self.__dict__.setdefault("_tensors", {})  # not a field: frozen, compared and printed without it
            key = (v.dtype, v.device)
            if key not in cache:
                cache[key] = (torch.as_tensor(self.lower, dtype=v.dtype, device=v.device),
                              torch.as_tensor(self.upper, dtype=v.dtype, device=v.device))
            return cache[key]
        return self.lower, self.upper

    def __getstate__(self):  # the tensor cache is rebuilt lazily (it may live on a GPU)
        return {k: v for k, v in self.__dict__.items() if k != "_tensors"}

    def contains(self, v, tol: float = 0.0):
        """Whether each ``v (..., n)`` lies inside (boolean of shape ``(...)``)."""
        lo, hi = self._bounds_like(v)
        inside = (v >= lo - tol) & (v <= hi + tol)
        return inside.all(-1) if isinstance(v, torch.Tensor) else np.all(inside, axis=-1)

    def clip(self, v):
        """``v (..., n)`` clipped into the box, same type as ``v``."""
        lo, hi = self._bounds_like(v)
        if isinstance(v, torch.Tensor):
            return torch.maximum(torch.minimum(v, hi), lo)
        return np.clip(v, lo, hi)

    def to_dict(self) -> dict:
        return {"lower": self.lower.tolist(), "upper": self.upper.tolist()}
