"""The Manutec r3 kinematic chain against the closed-form geometry."""

import numpy as np
import pytest
import torch

from torchtraj.errors import ShapeError
from torchtraj.systems import ManutecR3


def closed_form_tip(q):
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    reach = 0.5 * np.sin(q2) + 0.98 * np.sin(q2 + q3)
    height = 0.5 * np.cos(q2) + 0.98 * np.cos(q2 + q3)
    return np.stack([np.cos(q1) * reach, np.sin(q1) * reach, height], -1)


def test_tip_matches_planar_geometry(rng):
    robot = ManutecR3()
    q = rng.uniform(-2.5, 2.5, (64, 3))
    tip = robot.end_effector(torch.tensor(q))
    assert tip.shape == (64, 3) and tip.dtype == torch.float64
    np.testing.assert_allclose(tip.numpy(), closed_form_tip(q), rtol=1e-12, atol=1e-12)


def test_tip_accepts_states_and_batches(rng):
    robot = ManutecR3()
    x = rng.uniform(-1, 1, (2, 5, 6))
    tip = robot.end_effector(x)
    assert tip.shape == (2, 5, 3)
    np.testing.assert_allclose(tip.numpy(), closed_form_tip(x[..., :3]), atol=1e-12)
    np.testing.assert_allclose(robot.end_effector([0.0, 0.0, 0.0]).numpy(), [0, 0, 1.48], atol=1e-15)
    assert robot.end_effector(torch.zeros(3, dtype=torch.float32)).dtype == torch.float32


def test_tip_rejects_bad_shapes():
    with pytest.raises(ShapeError):
        ManutecR3().end_effector(torch.zeros(4, 2))
