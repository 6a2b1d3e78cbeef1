"""Forward kinematics of the Manutec r3's first three joints with pytorch-kinematics."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import pytorch_kinematics as pk
import torch

from torchtraj.errors import ShapeError
from torchtraj.validation import as_tensor, check_finite


@lru_cache(maxsize=1)
def _urdf() -> bytes:
    return resources.files("torchtraj.systems").joinpath("data/manutec_r3.urdf").read_bytes()


@lru_cache(maxsize=8)
def manutec_r3_chain(dtype: torch.dtype = torch.float64, device: str = "cpu") -> pk.SerialChain:
    """The serial chain base -> tip, cached per dtype and device."""
    return pk.build_serial_chain_from_urdf(_urdf(), "tip").to(dtype=dtype, device=device)


def manutec_r3_tip(q) -> torch.Tensor:
    """Tip positions ``(..., 3)`` [m] for joint angles ``q (..., 3)`` or full states ``(..., 6)``."""
    q = as_tensor(q, "q")
    if q.ndim == 0 or q.shape[-1] not in (3, 6):
        raise ShapeError(f"q: expected shape (..., 3) or (..., 6), got {tuple(q.shape)}")
    check_finite(q, "q")
    q = q[..., :3]
    batch = q.shape[:-1]
    chain = manutec_r3_chain(q.dtype, str(q.device))
    frames = chain.forward_kinematics(q.reshape(-1, 3))
    return frames.get_matrix()[:, :3, 3].reshape(*batch, 3)
