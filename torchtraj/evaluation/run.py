"""``torchtraj evaluate``: resolve the policy, simulate it on a stored test set, write the files and
figures (the evaluation's last job; the others live in :mod:`~torchtraj.evaluation.testset`,
:mod:`~torchtraj.evaluation.resolve` and :mod:`~torchtraj.evaluation.evaluate`)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from torchtraj.errors import ConfigError, ShapeError
from torchtraj.evaluation import metrics as M
from torchtraj.evaluation.evaluate import check_settings, evaluate_cases
from torchtraj.evaluation.match import check_testset_matches
from torchtraj.evaluation.resolve import resolve
from torchtraj.evaluation.testset import load_testset
from torchtraj.io import atomic_write_text
from torchtraj.simulation import Handover, Policy
from torchtraj.systems import ControlSystem, as_system, system_spec

__all__ = ["check_plant", "evaluate"]


def check_plant(plant, model: ControlSystem) -> ControlSystem:
    """The plant ``plant`` (an instance, an alias, a class path or class_path/init_args) the closed loop of a
    policy designed on ``model`` is simulated on; a :class:`ShapeError` naming both when its state or control
    dimension differs from the model's."""
    plant = as_system(plant)
    if (plant.n_x, plant.n_u) != (model.n_x, model.n_u):
        raise ShapeError(f"the plant {plant.name} has {plant.n_x} states and {plant.n_u} controls but the model "
                         f"{model.name} {model.n_x} and {model.n_u}: a plant must have the model's dimensions")
    return plant


def evaluate(
    policy: str | Policy,
    testset: Path | str,
    out_dir: Path | str = Path("evaluation"),
    system: ControlSystem | str | None = None,
    system_config: dict | None = None,
    problem: dict | None = None,
    plant: dict | str | ControlSystem | None = None,
    handover: bool = False,
    handover_settings: Handover | str | None = None,
    c_in: float | None = None,
    c_out: float | None = None,
    exit_distance: str | None = None,
    on_exit: str | None = None,
    c_succ: float = M.C_SUCC,
    reach_tol: float = M.REACH_TOL,
    horizon_factor: float = 3.0,
    handover_horizon: float = 10.0,
    method: str = "dopri5",
    rtol: float = 1e-8,
    atol: float = 1e-9,
    step_size: float = 1e-3,
    n_grid: int = 1001,
    nmse_points: int = 100,
    batch_size: int = 100,
    limit: int | None = None,
    n_plot: int = 5,
    label: str | None = None,
    progress: bool = True,
    attempt: int | None = None,
    budget: int | None = None,
) -> dict:
    """Evaluate ``policy`` on the test set at ``testset`` and write the results to ``out_dir``.

    Args:
        policy: a run directory, an entry point ``"package.module:attribute"`` (a Policy, an
            approximator with ``predict_mean``, a trained policy, or a factory of one), or a Policy.
        testset: a trajectory-store directory (e.g. from ``torchtraj testset``).
        out_dir: where ``per_trajectory.csv``, ``summary.json`` and the figures go.
        system: the system (an alias, a class path or class_path/init_args).  A run directory brings
            its own: then it overrides the run's, and another system class than the run's is a ConfigError.
        system_config: the system's constructor arguments (adjusting the run's or ``system``'s).
        problem: overrides of the run's problem (or of the system's default problem).
        plant: the system the closed loop is simulated on (class_path/init_args, an alias or a class path, or a
            system object; default: the model).  The policy, the hand-over and the test set keep the model
            they were designed for (the run's ``system``): a plant with another load, friction the model does
            not have (:mod:`torchtraj.systems.perturbed`), ...  Other state or control dimensions than the
            model's are a ShapeError.
        handover: switch to the LQR-designed PI controller near the goal (paper Sec. III-C).
        handover_settings: hand-over settings (a dict or a YAML file of them adjusts the run's; default:
            the run's, else scaled to the system); the next four override single settings.
        c_in: the hand-over radius: the PI controller takes over inside it.
        c_out: the exit radius: leaving it after the hand-over ends the run (or switches back).
        exit_distance: ``"state"`` (the paper: ``||x - x_goal|| > c_out`` ends the run) or ``"joints"``.
        on_exit: ``"fail"`` or ``"switch_back"`` (to the learned policy) on leaving ``c_out``.
        c_succ: success threshold of the final distance.
        reach_tol: radius of the goal ball (reached).
        horizon_factor: horizon in units of the reference's ``t_f`` (no hand-over).
        handover_horizon: horizon in seconds with hand-over.
        method: the integrator, ``"dopri5"`` (adaptive) or fixed-step ``"rk4"``.
        rtol: relative tolerance of ``dopri5``.
        atol: absolute tolerance of ``dopri5``.
        step_size: the step of ``rk4``.
        n_grid: output-grid points over the horizon.
        nmse_points: common-grid points for eq. 15 (NMSE against the reference).
        batch_size: trajectories simulated together; the table is rewritten after each batch.
        limit: evaluate only the first ``limit`` test trajectories.
        n_plot: trajectories drawn in joint space and Cartesian space.
        label: name of this policy in the figures (default: ``out_dir``'s name).
        progress: show a progress bar over the batches.
        attempt: evaluate the run directory's approximator after this (0-based) attempt.
        budget: evaluate the run directory's approximator after its ``budget``-th successful
            trajectory (a point of a learning curve; no retraining).

    Returns the summary (also written to ``summary.json``).
    """
    from torchtraj.evaluation import plots

    check_settings(limit=limit, c_succ=c_succ, reach_tol=reach_tol, horizon_factor=horizon_factor,
                   handover_horizon=handover_horizon, method=method, rtol=rtol, atol=atol, step_size=step_size)
    overridden = system is not None or bool(system_config)  # another system on purpose: its arguments may differ
    if system_config and system is None:
        raise ConfigError("system_config given without system")
    if system_config:
        if isinstance(system, str):
            system = {"class_path": system, "init_args": dict(system_config)}
        elif isinstance(system, dict):  # class_path/init_args: system_config adjusts its arguments
            system = {**system, "init_args": {**dict(system.get("init_args") or {}), **dict(system_config)}}
        else:
            raise ConfigError("system_config goes with a system name or class path, not an instance")
    resolved = resolve(policy, system, problem, handover, handover_settings, attempt=attempt, budget=budget,
                       c_in=c_in, c_out=c_out, exit_distance=exit_distance, on_exit=on_exit)
    model, problem, closed_loop = resolved.system, resolved.problem, resolved.closed_loop
    plant_system = model if plant is None else check_plant(plant, model)
    cases = load_testset(testset)
    check_testset_matches(testset, cases, model, problem, policy=f"policy {resolved.source}",
                          compare_args=not overridden)
    if limit is not None:
        cases = cases[: int(limit)]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    table_path = out / "per_trajectory.csv"
    label = label or out.name

    def save(table: pd.DataFrame) -> None:
        atomic_write_text(table_path, table.to_csv(index=False))

    failures: list[dict] = []
    table, rollouts = evaluate_cases(
        closed_loop, cases, plant_system, problem, handover=handover, horizon_factor=horizon_factor,
        handover_horizon=handover_horizon, method=method, rtol=rtol, atol=atol, step_size=step_size,
        c_succ=c_succ, reach_tol=reach_tol, n_grid=n_grid, nmse_points=nmse_points,
        batch_size=batch_size, keep_rollouts=n_plot, keep_failures=n_plot, progress=progress, on_batch=save,
        failures=failures)
    save(table)
    summary = M.summarize(table)
    summary["settings"] = {
        "policy": policy if isinstance(policy, str) else type(policy).__name__,
        "testset": str(testset), "system": system_spec(model), "problem": problem.to_dict(),
        "plant": None if plant is None else system_spec(plant_system),
        "handover": handover,
        "handover_settings": None if resolved.handover is None else resolved.handover.to_dict(),
        "c_succ": c_succ, "reach_tol": reach_tol,
        "horizon_factor": horizon_factor, "handover_horizon": handover_horizon, "method": method,
        "rtol": rtol, "atol": atol, "step_size": step_size, "n_grid": n_grid,
        "nmse_points": nmse_points, "label": label, "n_cases": len(cases), "attempt": attempt, "budget": budget,
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False, default=float))
    plots.plot_fig2({label: table}, out / "fig2_evaluation.png")
    plots.plot_fig3({label: table}, out / "fig3_evaluation.png")
    if failures:
        plots.plot_failures(failures, model, out / "failures_vs_reference.png")
    if rollouts:
        plots.plot_joint_space(rollouts, model, out / "trajectories_joint_space.png")
        if hasattr(model, "end_effector"):
            plots.plot_tip_path(rollouts, model, out / "tip_path_cartesian.png")
    return summary
