"""Forward kinematics of the Manutec r3's first three joints with pytorch-kinematics.

The chain is described in ``data/manutec_r3.urdf``.  pytorch-kinematics' URDF
builder stores joint offsets in float32 (0.98 m becomes 0.98000002 m), so the
frames are assembled here from the parsed URDF with float64 transforms.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import pytorch_kinematics as pk
import torch
from pytorch_kinematics import frame, transforms
from pytorch_kinematics.urdf import JOINT_TYPE_MAP
from pytorch_kinematics.urdf_parser_py.urdf import URDF

from torchtraj.errors import ShapeError
from torchtraj.validation import as_tensor, check_finite


@lru_cache(maxsize=1)
def _urdf() -> str:
    return resources.files("torchtraj.systems").joinpath("data/manutec_r3.urdf").read_text()


def _offset(origin) -> transforms.Transform3d:
    if origin is None:
        return transforms.Transform3d(dtype=torch.float64)
    rpy = torch.tensor(origin.rpy, dtype=torch.float64)
    return transforms.Transform3d(rot=transforms.quaternion_from_euler(rpy, "sxyz"),
                                  pos=origin.xyz, dtype=torch.float64)


def _serial_chain_float64(urdf_text: str, end_link: str) -> pk.SerialChain:
    robot = URDF.from_xml_string(urdf_text)
    by_parent = {joint.parent: joint for joint in robot.joints}
    child_links = {joint.child for joint in robot.joints}
    root_name = next(link.name for link in robot.links if link.name not in child_links)
    root = frame.Frame(root_name, link=frame.Link(root_name), joint=frame.Joint())
    current = root
    while current.link.name in by_parent:
        j = by_parent[current.link.name]
        limits = (j.limit.lower, j.limit.upper) if j.limit is not None else None
        child = frame.Frame(j.child, link=frame.Link(j.child), joint=frame.Joint(
            j.name, offset=_offset(j.origin), joint_type=JOINT_TYPE_MAP[j.type], axis=j.axis, limits=limits,
            dtype=torch.float64))
        current.children = [child]
        current = child
    return pk.SerialChain(pk.Chain(root, dtype=torch.float64), end_link, dtype=torch.float64)


@lru_cache(maxsize=8)
def manutec_r3_chain(dtype: torch.dtype = torch.float64, device: str = "cpu") -> pk.SerialChain:
    """The serial chain base -> tip, cached per dtype and device."""
    return _serial_chain_float64(_urdf(), "tip").to(dtype=dtype, device=device)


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
