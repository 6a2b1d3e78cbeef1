"""The posterior an approximator returns, in BoTorch's conventions (``botorch.posteriors.Posterior``).

- ``mean``, ``variance`` ``(n, n_u)`` in output units (``variance``: the epistemic, model variance,
  never negative), ``stddev``, ``device``, ``dtype``;
- ``rsample(sample_shape, generator=None)`` draws function values jointly over the ``n`` states,
  shape ``sample_shape x n x n_u``; every call draws afresh (reproducible through ``generator``
  or the global RNG's seed); ``sample`` is the same without autograd graph.

:class:`Posterior` is the Gaussian-process kind (a sampler of joint draws); :class:`SamplePosterior`
is represented by function draws ``values (s, n, n_u)`` (the fixed-mask passes of MC dropout, the
members of a deep ensemble): mean and variance are theirs, and ``rsample`` either resamples them
or draws new ones (fresh dropout masks).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from torchtraj.errors import ConfigError

#: ``sampler(num, generator) -> (num, n, n_u)``
Sampler = Callable[[int, "torch.Generator | None"], torch.Tensor]

__all__ = ["Posterior", "SamplePosterior", "Sampler"]


def _sample_shape(sample_shape) -> torch.Size:
    if sample_shape is None:
        return torch.Size([1])
    if isinstance(sample_shape, int):  # sample(4): the 0.1.0 form
        sample_shape = (sample_shape,)
    try:
        shape = torch.Size([int(s) for s in sample_shape])
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"sample_shape must be a torch.Size or a tuple of ints, got {sample_shape!r}") from exc
    if any(s < 1 for s in shape):
        raise ConfigError(f"sample_shape must have positive sizes, got {tuple(shape)}")
    return shape


class Posterior:
    """Posterior over controls at ``n`` states (see the module docstring)."""

    def __init__(self, mean: torch.Tensor, variance: torch.Tensor, sampler: Sampler | None = None,
                 grad: bool = True) -> None:
        self.mean = mean
        self.variance = variance
        self._sampler = sampler
        #: whether draws carry an autograd graph (``Approximator.posterior(x, grad=...)``)
        self.grad = bool(grad)

    @property
    def stddev(self) -> torch.Tensor:
        """``(n, n_u)`` standard deviation."""
        return self.variance.sqrt()

    @property
    def device(self) -> torch.device:
        return self.mean.device

    @property
    def dtype(self) -> torch.dtype:
        return self.mean.dtype

    @property
    def supports_sampling(self) -> bool:
        return self._sampler is not None

    def _extended_shape(self, sample_shape: torch.Size = torch.Size()) -> torch.Size:  # noqa: B008
        """Shape of ``rsample(sample_shape)``: ``sample_shape x n x n_u``."""
        return torch.Size(sample_shape) + self.mean.shape

    def rsample(self, sample_shape: torch.Size | tuple | None = None,
                generator: torch.Generator | None = None) -> torch.Tensor:
        """Joint draws ``sample_shape x n x n_u`` (default ``sample_shape = (1,)``), fresh on every call."""
        if self._sampler is None:
            raise NotImplementedError(f"{type(self).__name__} does not support sampling")
        shape = _sample_shape(sample_shape)
        with torch.set_grad_enabled(self.grad and torch.is_grad_enabled()):
            draws = self._sampler(math.prod(shape), generator)
        return draws.reshape(self._extended_shape(shape))

    def sample(self, sample_shape: torch.Size | tuple | int | None = None,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """:meth:`rsample` without autograd graph."""
        with torch.no_grad():
            return self.rsample(sample_shape, generator)

    def mapped(self, values: Callable[[torch.Tensor], torch.Tensor],
               variances: Callable[[torch.Tensor], torch.Tensor]) -> Posterior:
        """The posterior of an affine output map: ``values`` maps means and draws, ``variances`` variances."""
        sampler = None if self._sampler is None else (lambda num, gen: values(self._sampler(num, gen)))
        return Posterior(values(self.mean), variances(self.variance), sampler, self.grad)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n={self.mean.shape[0]}, n_u={self.mean.shape[-1]}, dtype={self.mean.dtype})"


class SamplePosterior(Posterior):
    """A posterior represented by function draws ``values (s, n, n_u)``, ``s >= 2``.

    ``mean`` and ``variance`` (unbiased) are the draws'.  ``rsample`` resamples the draws with
    replacement (an ensemble's members), or calls ``draw(num, generator)`` for new ones (MC dropout:
    fresh masks).
    """

    def __init__(self, values: torch.Tensor, draw: Sampler | None = None, grad: bool = True) -> None:
        if values.ndim != 3 or values.shape[0] < 2:
            raise ConfigError(f"SamplePosterior needs values of shape (s >= 2, n, n_u), got {tuple(values.shape)}")
        self.values = values
        self._draw = draw
        super().__init__(values.mean(dim=0), values.var(dim=0, correction=1), self._sample_values, grad)

    def _sample_values(self, num: int, generator: torch.Generator | None) -> torch.Tensor:
        if self._draw is not None:
            return self._draw(num, generator)
        idx = torch.randint(self.values.shape[0], (num,), generator=generator,
                            device=generator.device if generator is not None else "cpu")
        return self.values[idx.to(self.values.device)]

    def mapped(self, values, variances) -> SamplePosterior:
        draw = None if self._draw is None else (lambda num, gen: values(self._draw(num, gen)))
        return SamplePosterior(values(self.values), draw, self.grad)
