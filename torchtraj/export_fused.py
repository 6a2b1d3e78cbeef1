"""The exact RBF GP's exported law in fewer operations: a latency option of :func:`export_policy`.

:class:`~torchtraj.export.PolicyModule` replays the library's prediction step by step (standardise,
scale, augmented kernel product, ``exp``, weighted sum, unstandardise, clip: about 28 ATen calls at
one state, whose dispatch, not their arithmetic, is the one-state latency).  :class:`FusedRBFLaw`
folds the input standardisation and the lengthscales into one affine map, the output scale into
the weights and the output mean into the constant, leaving seven operations:

    zs = b + x * W                                     (n_out, B, d)
    e  = c + zs Z - |zs|^2 / 2   = -|zs - z|^2 / 2      (n_out, B, N)
    u  = clip(m + exp(e) alpha)                        (B, n_out)

The folding rounds in another order than the library, so the controls agree with the library's to
round-off amplified by the GP's weights, not bit for bit: :data:`FUSED_TOLERANCE`, checked on the
probe states before a file is written (``export_policy(..., fused=True)``).
"""

from __future__ import annotations

import torch
from torch import nn

from torchtraj.errors import ExportError

__all__ = ["FUSED_TOLERANCE", "FusedRBFLaw", "fused_law"]

#: largest difference (control units) tolerated between the fused law and the library on the probes
FUSED_TOLERANCE = 1e-10


class FusedRBFLaw(nn.Module):
    """``x (B, n_x) -> u (B, n_u)`` for an exact GP with an RBF kernel, in float64.

    Buffers: ``W``, ``b (n_u, 1, n_x)`` (the standardisation over the lengthscales), ``Z (n_u, n_x, N)``
    (the scaled training inputs), ``c (n_u, 1, N)`` (``-|z|^2 / 2``), ``alpha (n_u, N, 1)`` (the weights
    times the output scale), ``m (n_u, 1, 1)`` (the constant mean, unstandardised), ``lower``,
    ``upper (n_u,)``.
    """

    def __init__(self, W, b, Z, c, alpha, m, lower, upper) -> None:
        super().__init__()
        for name, value in (("W", W), ("b", b), ("Z", Z), ("c", c), ("alpha", alpha), ("m", m),
                            ("lower", lower), ("upper", upper)):
            self.register_buffer(name, torch.as_tensor(value, dtype=torch.float64).detach().clone().contiguous())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        zs = torch.addcmul(self.b, x.unsqueeze(0), self.W)
        e = torch.baddbmm(self.c, zs, self.Z) - zs.square().sum(-1, keepdim=True) * 0.5
        u = torch.baddbmm(self.m, e.exp(), self.alpha).squeeze(-1).T
        return torch.clamp(u, self.lower, self.upper)


def fused_law(module) -> FusedRBFLaw:
    """The :class:`FusedRBFLaw` of a :class:`~torchtraj.export.PolicyModule` whose mean is an RBF
    exact GP's (:class:`approximators.means.KernelMean` over ``_correlation(\"rbf\", ...)``);
    :class:`ExportError` for any other backend or kernel, or a float32 approximator."""
    from approximators.means import KernelMean

    mean = module.mean
    kernel = getattr(getattr(mean, "correlation", None), "args", (None,))[0]
    if not isinstance(mean, KernelMean) or kernel != "rbf":
        raise ExportError("the fused export is the exact GP's with an RBF kernel; this policy's mean is "
                          f"{type(mean).__name__}" + (f" ({kernel})" if kernel else "") + ": export it unfused")
    if module.compute_dtype != torch.float64:
        raise ExportError("the fused export computes in float64; this approximator computes in "
                          f"{module.compute_dtype}: export it unfused")
    d = mean.lengthscale.shape[-1]
    scale = module.x_std * mean.lengthscale                     # (n_u, 1, d)
    u_std = module.u_std.reshape(-1, 1, 1)
    return FusedRBFLaw(W=1.0 / scale, b=-module.x_mean / scale, Z=mean.z_aug_t[:, :d, :],
                       c=mean.z_aug_t[:, d + 1:d + 2, :], alpha=mean.alpha_scaled * u_std,
                       m=mean.mean3 * u_std + module.u_mean.reshape(-1, 1, 1),
                       lower=module.lower, upper=module.upper).eval()
