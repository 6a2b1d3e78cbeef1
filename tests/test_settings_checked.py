"""Every setting is checked where it is defined, before anything is written (issue 30, items 1, 2
(budget and attempt), 4 and 6): each refusal is a typed error whose message starts with the
setting's name and says what is expected."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import torchtraj
from approximators import ExactGP
from tests.test_integrity_settings import CONFIGS, FAST, fit, snapshot
from torchtraj.cli import main
from torchtraj.errors import ConfigError, NoSuccessError
from torchtraj.evaluation import evaluate
from torchtraj.evaluation.evaluate import evaluate_cases
from torchtraj.evaluation.match import check_testset_matches
from torchtraj.evaluation.testset import load_testset
from torchtraj.experiment import load_fit_config
from torchtraj.learning import HermiteSimpson, LearningLoop, Radau, StrategySimulation
from torchtraj.ocp.testsets import generate_testset
from torchtraj.problem import PointToPointProblem
from torchtraj.simulation import ConstantControl, Handover
from torchtraj.strategies import (
    AdjointStrategy,
    DAggerStrategy,
    GoalBallStrategy,
    HaltonStrategy,
    LatinHypercubeStrategy,
    SensitivityStrategy,
    SimulationStrategy,
    UniformBallStrategy,
)
from torchtraj.strict_yaml import load_yaml, read_yaml
from torchtraj.systems import DoubleIntegrator, Pendulum


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    run = tmp_path_factory.mktemp("checked") / "run"
    fit(run)
    return run


@pytest.fixture(scope="module")
def di_testset(tmp_path_factory):
    out = tmp_path_factory.mktemp("checked_testset") / "di"
    generate_testset(out=out, system="double_integrator", n_per_group=1, intervals=10, executor="serial",
                     progress=False)
    return out


# --- the problem ----------------------------------------------------------------------------
@pytest.mark.parametrize("overrides, match", [
    ({"Q": -1.0}, r"^Q: weights must be positive semi-definite"),
    ({"Q": [1.0, -0.5]}, r"^Q: weights must be positive semi-definite"),
    ({"Q_f": [[1.0, 2.0], [2.0, 1.0]]}, r"^Q_f: weights must be positive semi-definite"),
    ({"R": -0.1}, r"^R: weights must be positive semi-definite"),
    ({"R": math.nan}, r"^R: weights must be finite"),
    ({"time_weight": -1.0}, r"^time_weight must be a finite number >= 0"),
    ({"time_weight": math.nan}, r"^time_weight must be a finite number >= 0"),
    ({"time_weight": "1"}, r"^time_weight must be a finite number >= 0"),
    ({"final_time_bounds": [0.0, 1.0]}, r"^final_time_bounds\[0\] \(lower\) must be a positive finite number"),
    ({"final_time_bounds": [-1.0, 1.0]}, r"^final_time_bounds\[0\] \(lower\) must be a positive finite number"),
    ({"final_time_bounds": [0.1, math.inf]}, r"^final_time_bounds\[1\] \(upper\) must be a positive finite"),
    ({"final_time_bounds": [math.nan, 1.0]}, r"^final_time_bounds\[0\] \(lower\) must be a positive finite"),
    ({"final_time_bounds": [2.0, 1.0]}, r"^final_time_bounds must be ordered \(0 < lower <= upper\)"),
    ({"final_time_bounds": [1.0]}, r"^final_time_bounds must be two numbers"),
    ({"final_time": 0.0}, r"^final_time must be a positive finite number"),
    ({"final_time": -2.0}, r"^final_time must be a positive finite number"),
])
def test_problem_weights_and_time_settings_are_checked_where_the_problem_is_made(overrides, match):
    base = DoubleIntegrator().point_to_point()
    with pytest.raises(ConfigError, match=match):
        PointToPointProblem.from_dict(overrides, base=base)


def test_a_negative_weight_or_bad_time_bound_stops_fit_before_the_run_directory_exists(tmp_path):
    for problem in ('{"Q": -1.0}', '{"time_weight": -1.0}', '{"final_time_bounds": [0, 1]}'):
        with pytest.raises(ConfigError):
            fit(tmp_path / "new", "--problem", problem)
        assert not (tmp_path / "new").exists()
    assert PointToPointProblem.from_dict({"Q": [1.0, 0.0], "time_weight": 0}, base=DoubleIntegrator().point_to_point())


# --- strategies -----------------------------------------------------------------------------
@pytest.mark.parametrize("make, match", [
    (lambda: HaltonStrategy(mu=math.nan), r"^HaltonStrategy\.mu must be a positive finite number, got nan"),
    (lambda: HaltonStrategy(mu=-0.3), r"^HaltonStrategy\.mu must be a positive finite number"),
    (lambda: HaltonStrategy(mu="0.3"), r"^HaltonStrategy\.mu must be a positive finite number"),
    (lambda: HaltonStrategy(start_index=-1), r"^HaltonStrategy\.start_index must be an integer of at least 0"),
    (lambda: HaltonStrategy(nu_max=1.5), r"^HaltonStrategy\.nu_max must be a number in \[0, 1\]"),
    (lambda: AdjointStrategy(mu=math.inf), r"^AdjointStrategy\.mu must be a positive finite number"),
    (lambda: AdjointStrategy(peak_prominence=-0.1), r"^AdjointStrategy\.peak_prominence must be a finite number >= 0"),
    (lambda: AdjointStrategy(nu_max=math.nan), r"^AdjointStrategy\.nu_max must be a number in \[0, 1\]"),
    (lambda: SensitivityStrategy(eps=0.0), r"^SensitivityStrategy\.eps must be a positive finite number"),
    (lambda: SensitivityStrategy(delta_t=-0.05), r"^SensitivityStrategy\.delta_t must be a positive finite number"),
    (lambda: SensitivityStrategy(grid_points=1), r"^SensitivityStrategy\.grid_points must be an integer of at least 2"),
    (lambda: SimulationStrategy(grid_points=2.5), r"^SimulationStrategy\.grid_points must be an integer"),
    (lambda: UniformBallStrategy(radius=0.0), r"^UniformBallStrategy\.radius must be a positive finite number"),
    (lambda: LatinHypercubeStrategy(samples=0), r"^LatinHypercubeStrategy\.samples must be an integer of at least 1"),
    (lambda: LatinHypercubeStrategy(half_width=math.nan), r"^LatinHypercubeStrategy\.half_width must be a positive"),
    (lambda: GoalBallStrategy(count=-1), r"^GoalBallStrategy\.count must be an integer of at least 0"),
    (lambda: DAggerStrategy(horizon=math.nan), r"^DAggerStrategy\.horizon must be a positive finite number"),
    (lambda: DAggerStrategy(margin=1.0), r"^DAggerStrategy\.margin must be a number in \[0, 1\)"),
])
def test_strategy_settings_are_checked_in_the_base_class(make, match):
    with pytest.raises(ConfigError, match=match):
        make()


def test_every_strategy_builds_with_its_defaults():
    for cls in (HaltonStrategy, AdjointStrategy, SensitivityStrategy, SimulationStrategy, UniformBallStrategy,
                LatinHypercubeStrategy, GoalBallStrategy, DAggerStrategy):
        cls()
    assert AdjointStrategy(peak_prominence=1.01).peak_prominence == 1.01  # "no peak qualifies" stays allowed


def test_a_nan_strategy_setting_in_a_config_file_stops_fit_before_the_run_directory_exists(tmp_path):
    config = tmp_path / "nan.yaml"
    config.write_text("strategies:\n  - class_path: torchtraj.strategies.HaltonStrategy\n    init_args:\n"
                      "      mu: .nan\n")
    with pytest.raises(ConfigError, match=r"^HaltonStrategy\.mu must be a positive finite number, got nan"):
        main(["fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"), "--config", str(config),
              "--run.run_dir", str(tmp_path / "new"), "--run.progress", "false", "--run.logger", "none"])
    assert not (tmp_path / "new").exists()


# --- integrator tolerances ------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"rollout_rtol": 1e300}, r"^simulation\.rollout_rtol must lie in \(0, 0\.1\)"),
    ({"flow_rtol": 0.1}, r"^simulation\.flow_rtol must lie in \(0, 0\.1\)"),
    ({"flow_rtol": 0.0}, r"^simulation\.flow_rtol must be a positive finite number"),
    ({"rollout_atol": -1e-8}, r"^simulation\.rollout_atol must be a positive finite number"),
    ({"flow_atol": math.nan}, r"^simulation\.flow_atol must be a positive finite number"),
])
def test_simulation_tolerances_are_checked_where_they_are_defined(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        StrategySimulation(**kwargs)


def test_a_huge_rtol_on_the_command_line_is_the_settings_own_error(tmp_path):
    with pytest.raises(ConfigError, match=r"^simulation\.rollout_rtol must lie in \(0, 0\.1\)"):
        fit(tmp_path / "new", "--simulation", '{"rollout_rtol": 1e300, "flow_rtol": 1e300}')
    assert not (tmp_path / "new").exists()


# --- the hand-over --------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"c_in": -1.0}, r"^handover\.c_in must be a positive finite number"),
    ({"c_out": math.nan}, r"^handover\.c_out must be a positive finite number"),
    ({"c_in": 0.6, "c_out": 0.15}, r"^handover\.c_in must be below handover\.c_out"),
    ({"joint_indices": [-1]}, r"^handover\.joint_indices must be distinct non-negative integers"),
    ({"joint_indices": [0, 0]}, r"^handover\.joint_indices must be distinct non-negative integers"),
    ({"joint_indices": [0.5]}, r"^handover\.joint_indices must be distinct non-negative integers"),
    ({"Q_x": -1.0}, r"^handover\.Q_x: weights must be positive semi-definite"),
    ({"Q_i": [[1.0, 2.0]]}, r"^handover\.Q_i must be a weight"),
])
def test_handover_settings_are_checked_where_they_are_defined(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Handover(**kwargs)


@pytest.mark.parametrize("handover, match", [
    ('{"joint_indices": [99]}', r"^handover\.joint_indices \[99\] must be indices into the 2 states of "
                                r"DoubleIntegrator"),
    ('{"c_out": 1.0e-9}', r"^handover\.c_in, handover\.c_out: need 0 < c_in < c_out"),
    ('{"c_in": 0.6, "c_out": 0.15}', r"^handover\.c_in must be below handover\.c_out"),
    ('{"c_in": -1}', r"^handover\.c_in must be a positive finite number"),
])
def test_fit_checks_the_handover_against_the_system_before_the_run_directory_exists(tmp_path, handover, match):
    with pytest.raises(ConfigError, match=match):
        fit(tmp_path / "new", "--handover", handover)
    assert not (tmp_path / "new").exists()


# --- sizes ----------------------------------------------------------------------------------
def test_sizes_have_stated_upper_bounds(tmp_path):
    with pytest.raises(ConfigError, match=r"^points_per_trajectory must be an integer in \[2, 10000\], got 100000000"):
        LearningLoop(DoubleIntegrator(), ExactGP(), [HaltonStrategy()], tmp_path / "run", points_per_trajectory=10**8)
    for make in (lambda: HermiteSimpson(intervals=10**9), lambda: Radau(intervals=10**9),
                 lambda: HermiteSimpson(intervals=2.5)):
        with pytest.raises(ConfigError, match=r"^intervals must be an integer in \[1, 10000\]"):
            make()
    with pytest.raises(ConfigError, match=r"^intervals must be an integer in \[1, 10000\], got 100000000"):
        generate_testset(out=tmp_path / "set", system="double_integrator", intervals=10**8, executor="serial",
                         progress=False)
    assert not (tmp_path / "run").exists() and not (tmp_path / "set").exists()


# --- config files ---------------------------------------------------------------------------
def test_a_key_given_twice_is_an_error_naming_the_file_and_the_key(tmp_path):
    config = tmp_path / "dup.yaml"
    config.write_text("budget: 1\nrun:\n  progress: false\nbudget: 2\n")
    with pytest.raises(ConfigError, match=rf"^config file {config}: key 'budget' is given twice in one mapping "
                                          r"\(lines 1 and 4\)"):
        main(["fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"), "--config", str(config),
              "--run.run_dir", str(tmp_path / "new")])
    with pytest.raises(ConfigError, match=rf"^fit config {config}: key 'budget' is given twice"):
        load_fit_config([CONFIGS / "double_integrator_gp.yaml", config])
    handover = tmp_path / "handover.yaml"
    handover.write_text("c_in: 0.1\nc_in: 0.2\n")
    with pytest.raises(ConfigError, match=rf"^hand-over settings file {handover}: key 'c_in' is given twice"):
        Handover.from_dict(str(handover))
    with pytest.raises(ConfigError, match=r"^YAML: key 'a' is given twice"):
        load_yaml("x: {a: 1, a: 2}")
    assert load_yaml("base: &b {a: 1}\nother:\n  <<: *b\n  a: 2\n") == {"base": {"a": 1}, "other": {"a": 2}}
    assert not (tmp_path / "new").exists()


def test_a_file_that_is_not_utf8_is_an_error_naming_the_file(tmp_path):
    config = tmp_path / "latin1.yaml"
    config.write_bytes("budget: 1  # caf\u00e9\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=rf"^config file {config}: not UTF-8 text \(byte 0xe9 at offset 16, line 1\)"):
        main(["fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"), "--config", str(config),
              "--run.run_dir", str(tmp_path / "new")])
    with pytest.raises(ConfigError, match=rf"^problem file {config}: not UTF-8 text"):
        PointToPointProblem.from_yaml(config)
    assert read_yaml(CONFIGS / "double_integrator_gp.yaml")["budget"] == 4
    assert not (tmp_path / "new").exists()


def test_an_empty_run_dir_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"^run\.run_dir must name a directory, got an empty string"):
        main(["fit", "--config", str(CONFIGS / "double_integrator_gp.yaml"), "--run.run_dir", "", *FAST])
    with pytest.raises(ConfigError, match=r"^run_dir must name a directory, got ''"):
        torchtraj.experiment.fit("double_integrator", ExactGP(), [HaltonStrategy()], "")
    assert list(tmp_path.iterdir()) == []


# --- test sets ------------------------------------------------------------------------------
def test_a_testset_without_a_successful_solve_fails(tmp_path):
    out = tmp_path / "set"
    args = dict(out=out, system="double_integrator", n_per_group=1, intervals=10, executor="serial", progress=False,
                ipopt_options={"max_iter": 1})
    with pytest.raises(NoSuccessError, match=r"none of the 6 solves of test set 'distance_groups' succeeded"):
        generate_testset(**args)
    assert len(list(out.glob("*.npz"))) == 6  # the failed solves are kept: a rerun does not repeat them
    with pytest.raises(NoSuccessError, match="none of the 6 solves"):
        main(["testset", "--out", str(out), "--system", "double_integrator", "--n_per_group", "1", "--intervals",
              "10", "--executor", "serial", "--progress", "false", "--ipopt_options", '{"max_iter": 1}'])


# --- the evaluation -------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"limit": -1}, r"^limit must be an integer of at least 1"),
    ({"limit": 0}, r"^limit must be an integer of at least 1"),
    ({"limit": 1.5}, r"^limit must be an integer of at least 1"),
    ({"horizon_factor": 0.0}, r"^horizon_factor must be a positive finite number"),
    ({"handover_horizon": 0.0}, r"^handover_horizon must be a positive finite number"),
    ({"c_succ": -1.0}, r"^c_succ must be a positive finite number"),
    ({"reach_tol": -1.0}, r"^reach_tol must be a positive finite number"),
    ({"rtol": 1.0}, r"^rtol must be a number in \(0, 0\.1\)"),
    ({"atol": math.nan}, r"^atol must be a positive finite number"),
    ({"method": "rk4", "step_size": 1e9}, r"^step_size must be a number in \(0, 1\]"),
    ({"step_size": -1e-3}, r"^step_size must be a positive finite number"),
])
def test_evaluation_settings_are_refused_before_anything_is_written(finished, di_testset, tmp_path, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        evaluate(str(finished), di_testset, tmp_path / "out", progress=False, n_plot=0, **kwargs)
    assert not (tmp_path / "out").exists()


def test_an_rk4_step_longer_than_the_horizon_is_refused(di_testset):
    cases = load_testset(di_testset)
    with pytest.raises(ConfigError, match=r"^step_size 0\.5 s must not exceed the simulation horizon"):
        evaluate_cases(ConstantControl([0.0]), cases, DoubleIntegrator(), method="rk4", step_size=0.5,
                       horizon_factor=0.01, progress=False)


def test_a_policy_and_a_testset_of_other_systems_or_goals_are_refused_naming_both(finished, di_testset, tmp_path):
    before = snapshot(di_testset)
    with pytest.raises(ConfigError, match=r"^testset .* does not belong to policy .* \(another goal\): the test set "
                                          r"was solved for torchtraj\.systems\.DoubleIntegrator .*goal \[0, 0\]\), "
                                          r"the policy is evaluated for .*goal \[0\.5, 0\]\)"):
        evaluate(str(finished), di_testset, tmp_path / "out", problem={"x_goal": [0.5, 0.0]}, progress=False)
    assert not (tmp_path / "out").exists() and snapshot(di_testset) == before
    cases = load_testset(di_testset)
    pendulum = SimpleNamespace(provenance={"solver": {"system": "pendulum", "system_config": {},
                                                      "problem": Pendulum().point_to_point().to_dict()}})
    system, problem = DoubleIntegrator(), DoubleIntegrator().point_to_point()
    with pytest.raises(ConfigError, match=r"does not belong to the policy \(another system and another goal\): "
                                          r"the test set was solved for torchtraj\.systems\.Pendulum .*, the policy is "
                                          r"evaluated for torchtraj\.systems\.DoubleIntegrator"):
        check_testset_matches(pendulum, cases, system, problem)
    # the reverse: a pendulum policy on the double-integrator store (same dimensions, another class)
    with pytest.raises(ConfigError, match=r"another system"):
        check_testset_matches(di_testset, cases, Pendulum(), Pendulum().point_to_point())
    heavier = SimpleNamespace(provenance={"solver": {"system": "torchtraj.systems.DoubleIntegrator",
                                                     "system_config": {"u_max": 2.0}, "problem": problem.to_dict()}})
    with pytest.raises(ConfigError, match=r"other system arguments\): .*\"u_max\": 2\.0"):
        check_testset_matches(heavier, cases, system, problem)
    check_testset_matches(heavier, cases, system, problem, compare_args=False)  # an override on purpose
    wider = [SimpleNamespace(trajectory=SimpleNamespace(x=np.zeros((2, 4)), u=np.zeros((2, 1))))]
    with pytest.raises(ConfigError, match=r"other dimensions"):
        check_testset_matches(wider, wider, system, problem)
    check_testset_matches(di_testset, cases, system, problem)  # the matching pair passes


def test_the_matching_pair_is_evaluated(finished, di_testset, tmp_path):
    summary = evaluate(str(finished), di_testset, tmp_path / "out", limit=2, progress=False, n_plot=0)
    assert summary["settings"]["n_cases"] == 2 and (tmp_path / "out" / "per_trajectory.csv").is_file()


# --- load_policy ----------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"budget": True}, r"^budget must be an integer of at least 1, got True"),
    ({"budget": 2.7}, r"^budget must be an integer of at least 1, got 2\.7"),
    ({"budget": "1"}, r"^budget must be an integer of at least 1, got '1'"),
    ({"budget": 0}, r"^budget must be an integer of at least 1, got 0"),
    ({"attempt": 1.5}, r"^attempt must be an integer of at least 0, got 1\.5"),
    ({"attempt": "1"}, r"^attempt must be an integer of at least 0, got '1'"),
    ({"attempt": -1}, r"^attempt must be an integer of at least 0, got -1"),
])
def test_budget_and_attempt_are_integers_or_refused(finished, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        torchtraj.load_policy(finished, **kwargs)
    assert torchtraj.load_policy(finished, attempt=np.int64(0)).system.n_x == 2
