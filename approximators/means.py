"""Plain ``torch.nn.Module`` forms of the backends' predictive means, in standardised units.

Each module maps standardised states ``xn (B, n_x)`` to the standardised mean ``(B, n_u)`` with
the same operations, in the same order, as the backend's ``_predict_mean`` (so the two agree to
round-off, usually bit for bit), without GPyTorch or Lightning objects: what
:func:`torchtraj.export.export_policy` traces with ``torch.export``.  The modules hold copies of
the fitted quantities (buffers), never views of the approximator's own tensors.  Get one from
:meth:`approximators.Approximator.mean_module`.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn


def _copy(t: torch.Tensor) -> torch.Tensor:
    return t.detach().clone().contiguous()


class KernelMean(nn.Module):
    """Exact GP mean ``m + k(xn, X) alpha`` per output.

    ``correlation(zs (n_out, B, d), z_aug_t) -> (n_out, B, N)`` is the unit-scale kernel;
    ``lengthscale (n_out, 1, d)``, ``z_aug_t (n_out, d + 2, N)``, ``mean3 (n_out, 1, 1)`` and
    ``alpha_scaled (n_out, N, 1)`` (the signal variance times ``(K + s^2 I)^-1 (y - m)``) come from
    the GP's prediction cache.
    """

    def __init__(self, correlation: Callable, lengthscale: torch.Tensor, z_aug_t: torch.Tensor,
                 mean3: torch.Tensor, alpha_scaled: torch.Tensor) -> None:
        super().__init__()
        self.correlation = correlation
        self.register_buffer("lengthscale", _copy(lengthscale))
        self.register_buffer("z_aug_t", _copy(z_aug_t))
        self.register_buffer("mean3", _copy(mean3))
        self.register_buffer("alpha_scaled", _copy(alpha_scaled))

    def forward(self, xn: torch.Tensor) -> torch.Tensor:
        k0 = self.correlation(xn.unsqueeze(0) / self.lengthscale, self.z_aug_t)
        return torch.baddbmm(self.mean3, k0, self.alpha_scaled).squeeze(-1).T


class MaskedPassesMean(nn.Module):
    """MC-dropout mean: the average over ``T`` passes of ``network`` with fixed dropout ``masks``
    (a list, one ``(T, 1, width)`` tensor per hidden layer)."""

    def __init__(self, network: nn.Module, masks: list[torch.Tensor]) -> None:
        super().__init__()
        self.network = network
        self.n_masks = len(masks)
        keep = 1.0 - network.dropout
        for i, mask in enumerate(masks):  # the scaled masks MLPNetwork forms on every call, formed once
            self.register_buffer(f"mask{i}", _copy(mask / keep))

    def forward(self, xn: torch.Tensor) -> torch.Tensor:
        # MLPNetwork.forward with masks (one member), the scale folded into float64 buffers (an exporter
        # must not round the Python scalar 1 / keep, as ONNX's does to float32)
        net, h = self.network, xn.unsqueeze(0)
        for i, layer in enumerate(net.hidden):
            h = net.act(layer(h)) * getattr(self, f"mask{i}")
        return net.out(h).mean(dim=0)


class MemberMean(nn.Module):
    """The mean over the members of a batched network ``network(xn) -> (E, B, n_u)``; with
    ``first_only`` the first (only) member's output (the dropout-free MC network)."""

    def __init__(self, network: nn.Module, first_only: bool = False) -> None:
        super().__init__()
        self.network = network
        self.first_only = bool(first_only)

    def forward(self, xn: torch.Tensor) -> torch.Tensor:
        out = self.network(xn)
        return out[0] if self.first_only else out.mean(dim=0)


def frozen_copy(network: nn.Module) -> nn.Module:
    """An independent copy of ``network`` in eval mode without gradients."""
    import copy

    net = copy.deepcopy(network).eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net
