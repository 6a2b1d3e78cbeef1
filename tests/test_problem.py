"""Problem data: serialisation, YAML, cost terms, errors."""

import numpy as np
import pytest
import torch
import yaml

from torchtraj import PointToPointProblem
from torchtraj.box import Box
from torchtraj.errors import ConfigError, ShapeError
from torchtraj.systems import ManutecR3, Pendulum


def test_round_trip_through_dict_and_yaml(tmp_path):
    problem = ManutecR3().point_to_point().replace(x_goal=[1, -1.95, 1, None, 0, 0])
    assert problem.goal_fixed.tolist() == [True, True, True, False, True, True]
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(problem.to_dict()))
    again = PointToPointProblem.from_yaml(path)
    for key, value in problem.to_dict().items():
        assert again.to_dict()[key] == value, key


def test_overrides_on_a_base_problem():
    base = Pendulum().point_to_point()
    changed = PointToPointProblem.from_dict({"final_time": 2.0, "x_start": [0.1, 0.0]}, base=base)
    assert changed.final_time == 2.0 and not changed.free_final_time
    np.testing.assert_array_equal(changed.x_goal, base.x_goal)


def test_unknown_key_and_bad_shapes_fail_clearly():
    base = Pendulum().point_to_point()
    with pytest.raises(ConfigError, match="x_strat"):
        PointToPointProblem.from_dict({"x_strat": [0, 0]}, base=base)
    with pytest.raises(ShapeError, match="x_start"):
        base.replace(x_start=[0.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="R"):
        base.replace(R=np.eye(3))
    with pytest.raises(ValueError, match="lower > upper"):
        Box([1.0], [0.0])


def test_cost_terms():
    problem = ManutecR3().point_to_point()
    u = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    x = torch.zeros(2, 6, dtype=torch.float64)
    torch.testing.assert_close(problem.running_cost(x, u), torch.tensor([14e-3, 0.0], dtype=torch.float64))
    torch.testing.assert_close(problem.terminal_cost(0.5, x[0]), torch.tensor(0.5, dtype=torch.float64))
