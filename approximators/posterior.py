"""The posterior an approximator returns: mean, epistemic variance and (where possible) samples."""

from __future__ import annotations

from collections.abc import Callable

import torch


class Posterior:
    """Posterior over controls at ``n`` states.

    ``mean (n, n_u)`` and ``variance (n, n_u)`` are in output units;
    ``variance`` is the epistemic (model) variance only, never negative.
    ``sample(num)`` draws ``(num, n, n_u)`` function values jointly over the
    ``n`` states where the backend supports it.
    """

    def __init__(
        self,
        mean: torch.Tensor,
        variance: torch.Tensor,
        sampler: Callable[[int], torch.Tensor] | None = None,
    ) -> None:
        self.mean = mean
        self.variance = variance
        self._sampler = sampler

    @property
    def stddev(self) -> torch.Tensor:
        """``(n, n_u)`` standard deviation."""
        return self.variance.sqrt()

    @property
    def supports_sampling(self) -> bool:
        return self._sampler is not None

    def sample(self, num: int = 1) -> torch.Tensor:
        """Draw ``num`` joint samples, shape ``(num, n, n_u)``."""
        if self._sampler is None:
            raise NotImplementedError("this posterior does not support sampling")
        if int(num) < 1:
            from torchtraj.errors import ConfigError

            raise ConfigError(f"sample: num must be a positive integer, got {num}")
        return self._sampler(int(num))

    def __repr__(self) -> str:
        return f"Posterior(n={self.mean.shape[0]}, n_u={self.mean.shape[-1]}, dtype={self.mean.dtype})"
