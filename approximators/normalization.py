"""Affine standardisation of inputs and outputs, fitted on the training data."""

from __future__ import annotations

import torch


class Standardizer:
    """``z = (v - mean) / std`` per column; columns with (near) zero spread keep ``std = 1``.

    ``mean`` and ``std`` have shape ``(d,)``.  The state round-trips through
    :meth:`state` / :meth:`from_state`.
    """

    def __init__(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean = mean
        self.std = std

    @classmethod
    def fit(cls, data: torch.Tensor, min_rel_std: float = 1e-12) -> Standardizer:
        """Fit on ``data (N, d)``; the population standard deviation is used (``N = 1`` is allowed)."""
        mean = data.mean(dim=0)
        std = data.std(dim=0, correction=0) if data.shape[0] > 1 else torch.zeros_like(mean)
        scale = torch.clamp(mean.abs(), min=1.0)
        std = torch.where(std > min_rel_std * scale, std, torch.ones_like(std))
        return cls(mean, std)

    def transform(self, v: torch.Tensor) -> torch.Tensor:
        """``(..., d) -> (..., d)`` standardised."""
        return (v - self.mean) / self.std

    def inverse(self, z: torch.Tensor) -> torch.Tensor:
        """``(..., d)`` standardised -> original units."""
        return z * self.std + self.mean

    def inverse_variance(self, var: torch.Tensor) -> torch.Tensor:
        """Variances ``(..., d)`` in standardised units -> original units."""
        return var * self.std**2

    def to(self, device=None, dtype=None) -> Standardizer:
        return Standardizer(self.mean.to(device=device, dtype=dtype), self.std.to(device=device, dtype=dtype))

    def state(self) -> dict[str, torch.Tensor]:
        return {"mean": self.mean.detach().cpu().clone(), "std": self.std.detach().cpu().clone()}

    @classmethod
    def from_state(cls, state: dict[str, torch.Tensor]) -> Standardizer:
        return cls(state["mean"].clone(), state["std"].clone())
