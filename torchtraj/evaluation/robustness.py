"""``torchtraj robustness``: success and reach of policies against the size of one perturbation.

A sweep flies one or several policies (run directories) from the same test-set starts under *base
conditions* (a plant other than the model, a control rate, a delay, measurement noise, an input
disturbance; all optional) with one perturbation's magnitude varied:

- ``"plant"``: the plant's constructor argument ``parameter`` (the Manutec r3's ``load_mass`` or
  ``link_scale``, a :class:`~torchtraj.systems.perturbed.Friction`'s ``viscous``, ...);
- ``"sample_time"``: the controller's sample time [s] (0: continuous feedback);
- ``"delay"``: the delay in whole samples;
- ``"noise"``: the standard deviation of the measurement noise (all state components);
- ``"disturbance"``: a constant input disturbance ``magnitude * direction`` (control units).

Without a sample time the closed loop is the continuous one of :func:`evaluate_cases` (on the plant):
with no perturbation at all it *is* today's evaluation.  With one, :func:`evaluate_sampled_cases`
flies the policy as a digital controller (:func:`~torchtraj.simulation.sampled.simulate_sampled`), and
the delay, noise and disturbance sweeps run all starts and all magnitudes in one batched simulation.
Success, reach and the failure events follow the evaluation (:mod:`~torchtraj.evaluation.metrics`,
:data:`~torchtraj.evaluation.evaluate.FAILURE_EVENTS`).  The *margin* of a policy is the largest
magnitude up to which (from the nominal one on) the reach rate (or the success rate without hand-over)
stays at or above ``margin_level``.

Writes ``robustness.csv`` (one row per policy and magnitude), ``per_trajectory.csv``, ``summary.json``
(every setting and seed, the margins) and ``robustness.png`` / ``.pdf`` (rate against magnitude, one line
per policy, the nominal point marked).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from torchtraj.errors import ConfigError
from torchtraj.evaluation import metrics as M
from torchtraj.evaluation.evaluate import FAILURE_EVENTS, evaluate_cases
from torchtraj.evaluation.metric_table import values, view
from torchtraj.evaluation.resolve import resolve
from torchtraj.evaluation.testset import ReferenceCase, load_testset
from torchtraj.io import atomic_write_text
from torchtraj.simulation.sampled import Disturbance, simulate_sampled, validate_sampled_settings
from torchtraj.systems import ControlSystem, as_system, system_spec

__all__ = ["PERTURBATIONS", "evaluate_conditions", "evaluate_sampled_cases", "margin", "robustness"]

PERTURBATIONS = ("plant", "sample_time", "delay", "noise", "disturbance")
#: the columns of the per-magnitude table: the condition, then the robustness view of the metric table
TABLE_COLUMNS = ("policy", "perturbation", "magnitude", "nominal", *(m.name for m in view("robustness")))


def _row(case: ReferenceCase, system, x_goal, event: str, t_event: float, x_fin, d: float, t_close: float,
         switch: float, c_succ: float, reach_tol: float) -> dict:
    """One per-trajectory row, decided as :func:`evaluate_cases` decides it."""
    failed = event in FAILURE_EVENTS
    component, excess = "", math.nan
    if event == "left_box":
        component, excess = M.box_exit(x_fin, system.state_box.lower, system.state_box.upper, system.state_names)
    t_f = float(case.trajectory.final_time)
    return {
        "key": case.key, "group": case.group, "distance": case.distance, "t_f_ref": t_f, "event": event,
        "event_time": t_event, "end_time": t_close, "final_distance": d,
        "end_time_ratio": M.end_time_ratio(t_close, t_f) if math.isfinite(t_close) else math.nan,
        "success": bool(M.success(d, c_succ)) and not failed,
        "reached": bool(event == "reached_goal" or M.reached(d, reach_tol)) and not failed,
        "time_to_goal": t_event if event == "reached_goal" else math.nan, "handover_time": switch,
        "left_component": component, "left_excess": excess,
        "failure_time_fraction": t_event / t_f if failed else math.nan,
        "failure_distance": float(np.linalg.norm(x_fin - x_goal)) if failed else math.nan,
    }


def evaluate_sampled_cases(policy, cases: list[ReferenceCase], plant: ControlSystem, problem, *, model=None,
                           sample_time: float, delay=0, noise_std=0.0, noise_seed: int = 0,
                           disturbance: Disturbance | dict | None = None, max_step: float = 1e-3,
                           handover: bool = False, horizon_factor: float = 3.0, handover_horizon: float = 10.0,
                           c_succ: float = M.C_SUCC, reach_tol: float = M.REACH_TOL,
                           box_widening: float = 0.05) -> pd.DataFrame:
    """Fly ``policy`` as a sampled-data controller on ``plant`` from every case's start; one batched
    simulation.  ``delay (N,)``, ``noise_std (N, 1)`` / ``(N, n_x)`` and the disturbance's ``constant
    (N, n_u)`` may give one value per case.  Returns the per-trajectory table (the columns of
    :func:`evaluate_cases` that do not need the rollout on a grid: no NMSE, no cost ratio)."""
    x_goal = np.asarray(problem.x_goal, dtype=np.float64)
    if not np.all(np.isfinite(x_goal)):
        raise ConfigError("evaluation needs a fully specified goal state (no free components)")
    if not cases:
        return pd.DataFrame()
    t_ref = np.array([c.trajectory.final_time for c in cases])
    horizon = np.full(len(cases), float(handover_horizon)) if handover else horizon_factor * t_ref
    x0 = torch.tensor(np.stack([c.trajectory.x[0] for c in cases]), dtype=torch.float64)
    res = simulate_sampled(plant, policy, x0, torch.tensor(horizon), sample_time=sample_time, delay=delay,
                           max_step=max_step, noise_std=noise_std, noise_seed=noise_seed, disturbance=disturbance,
                           model=model, goal=x_goal, reach_tol=reach_tol, box_widening=box_widening,
                           record_every=None)
    rows = []
    for b, case in enumerate(cases):
        x_fin = res.x_final[b].numpy()
        d, t_close = float(res.closest_distance[b]), float(res.closest_time[b])
        d0 = float(np.linalg.norm(case.trajectory.x[0] - x_goal))
        if not d0 > d:  # never closer than at the start (the start is the first point of eq. 12)
            d, t_close = d0, 0.0
        rows.append(_row(case, plant, x_goal, res.event[b], float(res.event_time[b]), x_fin, d, t_close,
                         float(res.switch_time[b]), c_succ, reach_tol))
    return pd.DataFrame(rows)


def evaluate_conditions(policy, cases: list[ReferenceCase], model: ControlSystem, problem, *, plant=None,
                        sample_time: float | None = None, delay=0, noise_std=0.0, noise_seed: int = 0,
                        disturbance: Disturbance | dict | None = None, max_step: float = 1e-3,
                        handover: bool = False, horizon_factor: float = 3.0, handover_horizon: float = 10.0,
                        c_succ: float = M.C_SUCC, reach_tol: float = M.REACH_TOL, method: str = "dopri5",
                        rtol: float = 1e-8, atol: float = 1e-9, batch_size: int = 100) -> pd.DataFrame:
    """The per-trajectory table of ``policy`` (designed on ``model``) under the given conditions.

    Without ``sample_time`` the continuous closed loop of :func:`evaluate_cases` on ``plant`` (default:
    the model; then it is exactly today's evaluation); delay, noise and disturbance need a sample time.
    """
    plant = model if plant is None else as_system(plant)
    if (plant.n_x, plant.n_u) != (model.n_x, model.n_u):
        validate_sampled_settings(plant, policy, sample_time=1.0, model=model)  # raises the ShapeError
    if sample_time is None:
        dist = Disturbance.from_dict(disturbance)
        perturbed = bool(np.any(np.asarray(delay) != 0)) or bool(np.any(np.asarray(noise_std) != 0)) or (
            dist is not None and dist != Disturbance(seed=dist.seed))
        if perturbed:
            raise ConfigError("a delay, measurement noise or a disturbance needs a sample_time (a control rate)")
        table, _ = evaluate_cases(policy, cases, plant, problem, handover=handover, horizon_factor=horizon_factor,
                                  handover_horizon=handover_horizon, method=method, rtol=rtol, atol=atol,
                                  c_succ=c_succ, reach_tol=reach_tol, batch_size=batch_size, progress=False)
        return table
    return evaluate_sampled_cases(policy, cases, plant, problem, model=model, sample_time=sample_time, delay=delay,
                                  noise_std=noise_std, noise_seed=noise_seed, disturbance=disturbance,
                                  max_step=max_step, handover=handover, horizon_factor=horizon_factor,
                                  handover_horizon=handover_horizon, c_succ=c_succ, reach_tol=reach_tol)


def margin(magnitudes, rates, nominal: float, level: float = 0.95) -> float | None:
    """The largest magnitude ``>= nominal`` up to which every rate stays ``>= level`` (``None`` if the
    nominal one already falls short)."""
    pairs = sorted((float(m), float(r)) for m, r in zip(magnitudes, rates) if float(m) >= nominal)
    best = None
    for m, r in pairs:
        if not r >= level:
            break
        best = m
    return best


def _default_nominal(perturbation: str, base: dict, plant_spec: dict | None, parameter: str | None) -> float:
    if perturbation == "plant":
        value = (plant_spec or {}).get("init_args", {}).get(parameter)
        return float(value) if isinstance(value, (int, float)) else 0.0
    if perturbation == "sample_time":
        return float(base["sample_time"]) if base.get("sample_time") is not None else 0.0
    return 0.0


def _summary_row(table: pd.DataFrame) -> dict:
    row = values("robustness", table)
    return {k: json.dumps(v, sort_keys=True) if isinstance(v, dict) else v for k, v in row.items()}


def robustness(
    policies: list[str] | dict[str, str],
    testset: Path | str,
    perturbation: str,
    magnitudes: list[float],
    out_dir: Path | str = Path("robustness"),
    parameter: str | None = None,
    nominal: float | None = None,
    plant: dict | None = None,
    sample_time: float | None = None,
    delay: int = 0,
    noise_std: float = 0.0,
    noise_seed: int = 0,
    disturbance: Disturbance | dict | None = None,
    direction: list[float] | None = None,
    max_step: float = 1e-3,
    handover: bool = True,
    handover_settings: dict | str | None = None,
    budget: int | None = None,
    handover_horizon: float = 10.0,
    horizon_factor: float = 3.0,
    c_succ: float = M.C_SUCC,
    reach_tol: float = M.REACH_TOL,
    margin_level: float = 0.95,
    limit: int | None = None,
    method: str = "dopri5",
    rtol: float = 1e-8,
    atol: float = 1e-9,
) -> dict:
    """Sweep one perturbation's magnitude for one or several policies on the same test-set starts.

    Args:
        policies: run directories (a list, labelled by their names, or a mapping label -> run directory).
        testset: a trajectory-store directory (``torchtraj testset``); every policy flies from its starts.
        perturbation: ``plant``, ``sample_time``, ``delay``, ``noise`` or ``disturbance``.
        magnitudes: the values swept (the nominal one is added when missing).
        out_dir: where robustness.csv, per_trajectory.csv, summary.json and robustness.png go.
        parameter: the plant's constructor argument swept (``perturbation: plant``), e.g. ``load_mass``.
        nominal: the magnitude without perturbation (default: the base plant's parameter, the base
            sample time, else 0); marked in the figure, and where the margin is counted from.
        plant: the base plant (class_path/init_args; default: each policy's model).
        sample_time: the base control sample time [s] (``None``: continuous feedback).
        delay: the base delay in whole samples.
        noise_std: the base measurement-noise standard deviation.
        noise_seed: the seed of the measurement noise.
        disturbance: the base input disturbance (constant, step, step_time, noise_std, noise_bandwidth, seed).
        direction: the disturbance sweep's direction in control space (default: all ones).
        max_step: the largest RK4 substep of the sampled plant [s].
        handover: with the run's LQR-PI hand-over near the goal (margin by the reach rate; without,
            by the success rate).
        handover_settings: hand-over settings over each run's (a dict, or a YAML file such as
            ``configs/handover/manutec_r3_fast_integral.yaml``): the hand-over design as a lever.
        budget: every run's policy after this many successful trajectories (default: its last).
        handover_horizon: horizon with hand-over [s].
        horizon_factor: horizon without hand-over, in units of the reference's t_f.
        c_succ: success threshold: a rollout succeeds when its closest approach to the goal is below it
            (and no failure event).
        reach_tol: the goal ball: a rollout has reached the goal when its closest approach is below it.
        margin_level: the rate the margin keeps (0.95: reach at or above 95 percent).
        limit: only the first limit test starts.
        method: the integrator of the continuous closed loop (without a sample_time), e.g. ``dopri5``.
        rtol: relative tolerance of the continuous closed loop's integrator.
        atol: absolute tolerance of the continuous closed loop's integrator.

    Returns the summary (also written to summary.json).
    """
    from torchtraj.evaluation.plots import paper_style, save_figure

    if perturbation not in PERTURBATIONS:
        raise ConfigError(f"perturbation must be one of {list(PERTURBATIONS)}, got {perturbation!r}")
    if perturbation == "plant" and not parameter:
        raise ConfigError("perturbation 'plant' needs the parameter swept (e.g. parameter: load_mass)")
    if perturbation in ("delay", "noise", "disturbance") and sample_time is None:
        raise ConfigError(f"a {perturbation} sweep needs a sample_time (the controller's rate)")
    values = [float(m) for m in magnitudes]
    if not values or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"magnitudes must be a non-empty list of finite numbers, got {magnitudes!r}")
    if isinstance(policies, (str, Path)):
        policies = [policies]
    labelled = {str(k): str(v) for k, v in policies.items()} if isinstance(policies, dict) else \
        {Path(p).name: str(p) for p in policies}
    if not labelled or (not isinstance(policies, dict) and len(labelled) != len(policies)):
        raise ConfigError("policies: give at least one run directory, no two with the same name (or a mapping "
                          "label -> run directory)")
    dist = Disturbance.from_dict(disturbance)
    cases = load_testset(testset)
    if limit is not None:
        cases = cases[: int(limit)]
    base = {"sample_time": sample_time, "delay": delay, "noise_std": noise_std, "noise_seed": noise_seed,
            "disturbance": dist, "max_step": max_step}
    resolved = {label: resolve(path, handover=handover, handover_settings=handover_settings if handover else None,
                               budget=budget) for label, path in labelled.items()}
    # every setting is checked before the first simulation
    for r in resolved.values():
        base_plant = r.system if plant is None else as_system(plant)
        if sample_time is not None or perturbation == "sample_time":
            positive = [v for v in values if v > 0] if perturbation == "sample_time" else []
            validate_sampled_settings(base_plant, r.closed_loop, sample_time=sample_time or min(positive or [1.0]),
                                      delay=delay, noise_std=noise_std, disturbance=dist, max_step=max_step,
                                      model=r.system)
        elif (base_plant.n_x, base_plant.n_u) != (r.system.n_x, r.system.n_u):
            validate_sampled_settings(base_plant, r.closed_loop, sample_time=1.0, model=r.system)
    first = next(iter(resolved.values()))
    plant_spec = system_spec(as_system(plant) if plant is not None else first.system)
    if nominal is None:
        nominal = _default_nominal(perturbation, base, plant_spec, parameter)
    if float(nominal) not in values:
        values.append(float(nominal))
    values = sorted(set(values))
    if perturbation == "plant":
        for v in values:  # a plant that cannot be built fails now
            as_system({**plant_spec, "init_args": {**plant_spec["init_args"], parameter: v}})
    if perturbation == "delay" and not all(float(v).is_integer() and v >= 0 for v in values):
        raise ConfigError(f"delay magnitudes must be whole numbers of samples, got {values}")
    if perturbation == "sample_time" and not all(v >= 0 for v in values):
        raise ConfigError(f"sample_time magnitudes must be non-negative (0: continuous feedback), got {values}")
    if perturbation == "noise" and not all(v >= 0 for v in values):
        raise ConfigError(f"noise magnitudes must be non-negative, got {values}")

    common = {"handover": handover, "horizon_factor": horizon_factor, "handover_horizon": handover_horizon,
              "c_succ": c_succ, "reach_tol": reach_tol}
    tables, rows = [], []
    for label, r in resolved.items():
        model = r.system
        base_plant = as_system(plant) if plant is not None else model
        per_policy = []
        if perturbation in ("delay", "noise", "disturbance"):
            # all magnitudes and all starts in one batched simulation: one value per row
            n = len(cases)
            stacked = cases * len(values)
            per_row = np.repeat(np.asarray(values), n)
            kw = {"delay": delay, "noise_std": noise_std, "disturbance": dist}
            if perturbation == "delay":
                kw["delay"] = torch.as_tensor(per_row + delay, dtype=torch.long)
            elif perturbation == "noise":
                kw["noise_std"] = torch.as_tensor(per_row, dtype=torch.float64).unsqueeze(-1)
            else:
                d_dir = np.ones(model.n_u) if direction is None else np.asarray(direction, dtype=np.float64)
                if d_dir.shape != (model.n_u,):
                    raise ConfigError(f"direction: expected {model.n_u} values, got {d_dir.size}")
                base_dist = dist or Disturbance()
                constant = np.broadcast_to(np.asarray(base_dist.constant, dtype=np.float64), (model.n_u,))
                kw["disturbance"] = base_dist.replace(constant=(constant + per_row[:, None] * d_dir).tolist())
            table = evaluate_sampled_cases(r.closed_loop, stacked, base_plant, r.problem, model=model,
                                           sample_time=sample_time, noise_seed=noise_seed, max_step=max_step,
                                           **kw, **common)
            for i, v in enumerate(values):
                per_policy.append((v, table.iloc[i * n:(i + 1) * n].reset_index(drop=True)))
        else:
            for v in values:
                conditions = dict(base)
                the_plant = base_plant
                if perturbation == "plant":
                    the_plant = as_system({**plant_spec, "init_args": {**plant_spec["init_args"], parameter: v}})
                else:  # 0: the continuous closed loop
                    conditions["sample_time"] = v if v > 0 else None
                table = evaluate_conditions(r.closed_loop, cases, model, r.problem, plant=the_plant,
                                            method=method, rtol=rtol, atol=atol, **conditions, **common)
                per_policy.append((v, table))
        for v, table in per_policy:
            table = table.assign(policy=label, perturbation=perturbation, magnitude=v)
            tables.append(table)
            rows.append({"policy": label, "perturbation": perturbation, "magnitude": v,
                         "nominal": v == float(nominal), **_summary_row(table)})
    summary_table = pd.DataFrame(rows, columns=list(TABLE_COLUMNS))
    metric = "reached_rate" if handover else "success_rate"
    margins = {}
    for label in resolved:
        part = summary_table[summary_table["policy"] == label]
        margins[label] = margin(part["magnitude"], part[metric], float(nominal), margin_level)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "robustness.csv", summary_table.to_csv(index=False))
    atomic_write_text(out / "per_trajectory.csv", pd.concat(tables, ignore_index=True).to_csv(index=False))
    summary = {
        "perturbation": perturbation, "parameter": parameter, "nominal": float(nominal), "metric": metric,
        "margin_level": margin_level, "margins": margins,
        "table": json.loads(summary_table.to_json(orient="records")),
        "settings": {
            "policies": labelled, "testset": str(testset), "n_cases": len(cases), "magnitudes": values,
            "plant": plant_spec if plant is not None else None,
            "models": {label: system_spec(r.system) for label, r in resolved.items()},
            "handover": handover, "budget": budget,
            "handover_settings": {label: None if r.handover is None else r.handover.to_dict()
                                  for label, r in resolved.items()},
            "sample_time": sample_time, "delay": delay, "noise_std": noise_std, "noise_seed": noise_seed,
            "disturbance": None if dist is None else dist.to_dict(), "direction": direction,
            "max_step": max_step, "handover_horizon": handover_horizon, "horizon_factor": horizon_factor,
            "c_succ": c_succ, "reach_tol": reach_tol, "limit": limit, "method": method, "rtol": rtol, "atol": atol,
        },
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    with paper_style():
        from matplotlib.figure import Figure

        fig = Figure(figsize=(3.5, 2.6))
        ax = fig.add_subplot()
        for label in resolved:
            part = summary_table[summary_table["policy"] == label].sort_values("magnitude")
            line, = ax.plot(part["magnitude"], 100 * part[metric], marker="o", markersize=3, label=label)
            at = part[part["nominal"]]
            ax.plot(at["magnitude"], 100 * at[metric], marker="*", markersize=9, linestyle="none",
                    color=line.get_color(), gid="nominal")
        ax.axhline(100 * margin_level, color="grey", linewidth=0.6, linestyle=":")
        ax.axvline(float(nominal), color="grey", linewidth=0.6, linestyle="--", gid="nominal_line")
        what = {"plant": parameter, "sample_time": "sample time [s]", "delay": "delay [samples]",
                "noise": "measurement noise std", "disturbance": "input disturbance [control units]"}
        ax.set_xlabel(what[perturbation])
        ax.set_ylabel(("reached 1e-3" if handover else "success") + " [% of test starts]")
        ax.set_ylim(-3, 103)
        ax.legend(loc="best")
        ax.set_title(f"robustness to {what[perturbation]} (nominal: star)")
        save_figure(fig, out / "robustness.png")
    return summary
