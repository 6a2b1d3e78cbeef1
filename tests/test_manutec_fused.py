"""The Manutec r3's fused torch right-hand side against the component-wise one, on both sides of the switch."""

import numpy as np
import torch

from torchtraj.systems import ManutecR3
from torchtraj.systems.base import ControlSystem
from torchtraj.systems.manutec_r3 import FUSED_MAX_BATCH


def test_fused_equals_component_wise_at_both_batch_regimes():
    rng = np.random.default_rng(7)
    robot = ManutecR3(load_mass=5.0)
    for n in (1, FUSED_MAX_BATCH, FUSED_MAX_BATCH + 1):
        x = torch.tensor(rng.uniform(robot.state_box.lower, robot.state_box.upper, (n, 6)))
        u = torch.tensor(rng.uniform(robot.control_box.lower, robot.control_box.upper, (n, 3)))
        torch.testing.assert_close(robot.dynamics(x, u), ControlSystem._torch_dynamics(robot, x, u),
                                   rtol=1e-12, atol=1e-12)


def test_fused_tables_follow_dtype_and_survive_pickling():
    import pickle

    robot = ManutecR3()
    x = torch.zeros(4, 6, dtype=torch.float32)
    u = torch.zeros(4, 3, dtype=torch.float32)
    assert robot.dynamics(x, u).dtype == torch.float32
    clone = pickle.loads(pickle.dumps(robot))
    assert "_fused_torch" not in clone.__dict__
    torch.testing.assert_close(clone.dynamics(x.double(), u.double()), robot.dynamics(x.double(), u.double()))
