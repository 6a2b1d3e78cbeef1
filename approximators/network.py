"""A plain MLP that can hold several independent members (a deep ensemble) and apply fixed dropout masks."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from torchtraj.errors import ConfigError

ACTIVATIONS = {
    "relu": nn.ReLU,
    "tanh": nn.Tanh,
    "silu": nn.SiLU,
    "gelu": nn.GELU,
    "elu": nn.ELU,
    "softplus": nn.Softplus,
}


class MemberLinear(nn.Module):
    """``E`` independent affine maps: ``(E or 1 or T, n, d_in) -> (E or T, n, d_out)`` by broadcasting."""

    def __init__(self, d_in: int, d_out: int, members: int = 1) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, d_in, d_out))
        self.bias = nn.Parameter(torch.empty(members, 1, d_out))
        bound = 1.0 / math.sqrt(d_in)  # torch.nn.Linear's default initialisation range
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        if self.weight.shape[0] == 1:  # one member: a single (T*n, d_in) x (d_in, d_out) product
            return torch.addmm(self.bias[0], h.reshape(-1, h.shape[-1]), self.weight[0]).reshape(
                *h.shape[:-1], -1
            )
        if h.shape[0] == 1:
            h = h.expand(self.weight.shape[0], *h.shape[1:])
        return torch.baddbmm(self.bias, h, self.weight)


class MLPNetwork(nn.Module):
    """``depth`` hidden layers of ``width`` units, ``activation``, dropout after each hidden layer.

    ``forward(x (n, d_in))`` returns ``(members, n, d_out)``.  With ``masks``
    (a list, one ``(T, 1, width)`` 0/1 tensor per hidden layer) the network
    runs ``T`` passes with those fixed dropout masks (a single member only)
    and returns ``(T, n, d_out)``; each pass is one sampled sub-network,
    shared by all ``n`` inputs.
    """

    def __init__(
        self, d_in: int, d_out: int, width: int = 64, depth: int = 3, activation: str = "silu",
        dropout: float = 0.0, members: int = 1,
    ) -> None:
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ConfigError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        if int(width) < 1 or int(depth) < 1 or int(members) < 1:
            raise ConfigError(f"width, depth and members must be >= 1, got {width}, {depth}, {members}")
        if not 0.0 <= dropout < 1.0:
            raise ConfigError(f"dropout must lie in [0, 1), got {dropout}")
        self.members, self.width, self.depth, self.dropout = int(members), int(width), int(depth), float(dropout)
        sizes = [d_in] + [self.width] * self.depth
        self.hidden = nn.ModuleList(MemberLinear(a, b, self.members) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out = MemberLinear(self.width, d_out, self.members)
        self.act = ACTIVATIONS[activation]()

    def forward(self, x: torch.Tensor, masks: list[torch.Tensor] | None = None) -> torch.Tensor:
        h = x.unsqueeze(0) if x.ndim == 2 else x
        keep = 1.0 - self.dropout
        for i, layer in enumerate(self.hidden):
            h = self.act(layer(h))
            if masks is not None:
                h = h * (masks[i] / keep)
            elif self.training and self.dropout > 0.0:
                h = F.dropout(h, p=self.dropout, training=True)
        out = self.out(h)
        if out.shape[0] == 1 and self.members > 1:
            out = out.expand(self.members, *out.shape[1:])
        return out

    def sample_masks(self, num: int, generator: torch.Generator | None) -> list[torch.Tensor]:
        """``depth`` Bernoulli(1 - dropout) masks of shape ``(num, 1, width)``."""
        p = self.weight_like()
        # drawn in float64 whatever the network's dtype: the same masks after .to(dtype=...)
        return [
            torch.bernoulli(torch.full((num, 1, self.width), 1.0 - self.dropout, dtype=torch.float64),
                            generator=generator).to(device=p.device, dtype=p.dtype)
            for _ in range(self.depth)
        ]

    def weight_like(self) -> torch.Tensor:
        return self.out.weight
