"""Sampled-data closed loop: a digital controller at a fixed rate on a continuous plant.

:func:`simulate_sampled` flies any :class:`~torchtraj.simulation.Policy` (the learned policy, a linear
law, the switched LQR-PI hand-over with its integral states) the way a real controller does:

- the controller runs at the sample times ``t_k = k h`` (``sample_time`` ``h``) on the state it
  *measures*, ``y_k = x(t_k) + noise_k`` (seeded Gaussian noise, drawn per sample);
- its output is held between samples (zero-order hold) and reaches the actuator ``delay`` whole
  samples later (before the first delayed command arrives the actuator holds ``u_initial``,
  by default the first command);
- its own states live in discrete time: the mode changes at samples where :meth:`Policy.guard`
  of the measurement is non-negative (the hand-over, its exit), the auxiliary states (the PI
  integrals) advance by forward Euler, ``aux_{k+1} = aux_k + h * aux_derivative(t_k, y_k, aux_k)``;
- the plant, which may differ from the model the policy was designed on (another load, friction),
  integrates ``xdot = f_plant(x, u_held + d(t))`` by RK4 substeps of at most ``max_step`` inside each
  sample; ``d(t)`` is the input disturbance of :class:`Disturbance` (constant, step, band-limited
  noise; held over each substep at its value at the substep's start), in control units (for the
  Manutec r3 volts: the joint torque is ``GEAR * d``).

Events per row, in the simulator's names (:data:`~torchtraj.simulation.simulator.EVENTS`): ``"left_box"``
(the *true* state left the widened state box), ``"reached_goal"`` (the true state within
``reach_tol``), the policy's failure event at a sample (``"left_pi_region"``), ``"horizon"``,
``"non_finite"``.  Box and goal are checked at every substep end, so event times are resolved to
one substep.  Batch dimension first; delays, noise levels and disturbances may differ per row, so a
sweep over their magnitudes runs in one batched simulation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from torchtraj.box import Box
from torchtraj.errors import ConfigError, NonFiniteError, ShapeError
from torchtraj.simulation.policies import Policy
from torchtraj.simulation.simulator import (
    EVENTS,
    HORIZON,
    LEFT_BOX,
    NON_FINITE,
    POLICY_FAIL,
    REACHED,
    final_times,
    goal_vector,
)
from torchtraj.validation import as_tensor, check_finite

__all__ = ["Disturbance", "SampledResult", "simulate_sampled", "validate_sampled_settings"]

Values = float | Sequence[float] | Sequence[Sequence[float]]


@dataclass(frozen=True)
class Disturbance:
    """An input (torque) disturbance ``d(t)``, added to the held control before it enters the plant.

    ``d(t) = constant + step * [t >= step_time] + n(t)``; each of ``constant``, ``step`` and
    ``noise_std`` is a scalar, a vector ``(n_u,)`` or per row ``(B, n_u)``.  ``n(t)`` is Gaussian
    noise held over each control sample: white per sample (``noise_bandwidth=None``), or a
    first-order low-pass (Ornstein-Uhlenbeck) process with cut-off ``noise_bandwidth`` [Hz] and
    stationary standard deviation ``noise_std``, discretised exactly at the sample time.  Seeded by
    ``seed`` (independent of the measurement noise).
    """

    constant: Values = 0.0
    step: Values = 0.0
    step_time: float = 0.0
    noise_std: Values = 0.0
    noise_bandwidth: float | None = None
    seed: int = 0

    @classmethod
    def from_dict(cls, data: dict | Disturbance | None) -> Disturbance | None:
        if data is None or isinstance(data, Disturbance):
            return data
        if not isinstance(data, dict):
            raise ConfigError(f"a disturbance is a mapping of {[f.name for f in dataclasses.fields(cls)]}, "
                              f"got {type(data).__name__}")
        unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ConfigError(f"unknown disturbance setting(s) {unknown}; known: "
                              f"{[f.name for f in dataclasses.fields(cls)]}")
        return cls(**data)

    def to_dict(self) -> dict:
        from torchtraj.validation import jsonable

        return jsonable(dataclasses.asdict(self))

    def replace(self, **changes) -> Disturbance:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, eq=False)
class SampledResult:
    """Sampled-data rollouts of a batch (tensors in the dtype/device of ``x0``).

    On the recorded sample grid (every ``record_every``-th sample): ``t (B, K)``, the true states
    ``x (B, K, n_x)``, the controls applied over the following sample ``u (B, K, n_u)`` (held,
    delayed, without the disturbance), ``mode (B, K)`` (-1 after the event); NaN after each
    row's event.  Per row: ``event`` (names), ``event_time (B,)``, ``x_final (B, n_x)``,
    ``u_final (B, n_u)`` (the control applied when the row ended), ``aux_final``, ``mode_final``,
    ``switch_time (B,)`` (first mode change, NaN if none), ``closest_distance`` /
    ``closest_time (B,)`` (over substep ends, NaN without a goal), ``n_samples (B,)`` int64.
    ``settings``: the sample time, substeps, delays, noise, disturbance and seeds used.
    """

    t: torch.Tensor
    x: torch.Tensor
    u: torch.Tensor
    mode: torch.Tensor
    event: list[str]
    event_time: torch.Tensor
    x_final: torch.Tensor
    u_final: torch.Tensor
    aux_final: torch.Tensor
    mode_final: torch.Tensor
    switch_time: torch.Tensor
    closest_distance: torch.Tensor
    closest_time: torch.Tensor
    n_samples: torch.Tensor
    settings: dict = field(default_factory=dict)

    @property
    def batch_size(self) -> int:
        return self.x_final.shape[0]

    def events_equal(self, name: str) -> torch.Tensor:
        """Boolean ``(B,)``: which rows ended with event ``name``."""
        return torch.tensor([e == name for e in self.event], device=self.x_final.device)


# ------------------------------------------------------------------------------------------------ validation
def _rows(value, B: int, n: int, name: str, kw: dict, *, nonnegative: bool = True) -> torch.Tensor:
    """``value`` (scalar, ``(n,)``, ``(B, 1)`` or ``(B, n)``) as a finite ``(B, n)`` tensor."""
    t = as_tensor(value, name, **kw)
    if t.ndim == 1 and t.shape[0] == B and n != B and B != 1:
        raise ShapeError(f"{name}: a per-row value needs shape ({B}, 1) or ({B}, {n}), got {tuple(t.shape)}")
    try:
        t = torch.broadcast_to(t, (B, n))
    except RuntimeError:
        raise ShapeError(f"{name}: expected a scalar or shape ({n},), ({B}, 1) or ({B}, {n}), "
                         f"got {tuple(t.shape)}") from None
    check_finite(t, name)
    if nonnegative and bool((t < 0).any()):
        raise ConfigError(f"{name} must be non-negative")
    return t.clone()


def _delays(delay, delay_time, h: float, B: int, device) -> torch.Tensor:
    """Per-row delays in whole samples ``(B,)`` int64 from ``delay`` (samples) or ``delay_time`` (s)."""
    if delay_time is not None:
        if delay not in (0, None):
            raise ConfigError("give the delay either in samples (delay) or in seconds (delay_time), not both")
        seconds = as_tensor(delay_time, "delay_time").reshape(-1)
        check_finite(seconds, "delay_time")
        samples = seconds / h
        whole = samples.round()
        if bool(((samples - whole).abs() > 1e-9 * whole.abs().clamp_min(1.0)).any()):
            raise ConfigError(f"delay_time {seconds.tolist()} s is not a whole number of samples of {h} s")
        value = whole
    else:
        value = as_tensor(0 if delay is None else delay, "delay").reshape(-1)
        check_finite(value, "delay")
        if bool((value != value.round()).any()):
            raise ConfigError(f"delay must be a whole number of samples, got {value.tolist()}")
    if bool((value < 0).any()):
        raise ConfigError(f"delay must be non-negative, got {value.tolist()}")
    if value.numel() not in (1, B):
        raise ShapeError(f"delay: expected one value or {B} (one per row), got {value.numel()}")
    return value.to(torch.long).to(device).expand(B).clone()


def _sample_time(sample_time) -> float:
    if isinstance(sample_time, bool) or not isinstance(sample_time, (int, float)):
        raise ConfigError(f"sample_time must be a number of seconds, got {sample_time!r}")
    h = float(sample_time)
    if math.isnan(h) or math.isinf(h):
        raise NonFiniteError(f"sample_time must be finite, got {h}")
    if not h > 0:
        raise ConfigError(f"sample_time must be positive (a control rate above zero), got {h}")
    return h


def validate_sampled_settings(plant, policy, *, sample_time, delay=0, delay_time=None, noise_std=0.0,
                              disturbance: Disturbance | dict | None = None, max_step: float = 1e-3,
                              model=None, n_rows: int = 1) -> dict:
    """Check the settings of :func:`simulate_sampled` without simulating (the same checks it runs first).

    Raises :class:`ShapeError` for a plant whose state or control dimension differs from the
    model's (or the policy's), :class:`ConfigError` for a non-positive sample time or
    ``max_step``, a negative delay or one that is not a whole number of samples, a negative noise
    level, :class:`NonFiniteError` for a non-finite one.  Returns the checked settings.
    """
    if not isinstance(policy, Policy):
        raise ConfigError(f"policy must be a torchtraj.simulation.Policy, got {type(policy).__name__}")
    for attribute in ("n_x", "n_u", "dynamics"):
        if not hasattr(plant, attribute):
            raise ConfigError(f"the plant must be a ControlSystem, got {type(plant).__name__}")
    if model is not None and (plant.n_x, plant.n_u) != (model.n_x, model.n_u):
        raise ShapeError(f"the plant {plant.name} has {plant.n_x} states and {plant.n_u} controls but the model "
                         f"{model.name} {model.n_x} and {model.n_u}: a plant must have the model's dimensions")
    if policy.n_u != plant.n_u:
        raise ShapeError(f"policy gives {policy.n_u} controls but the plant {plant.name} takes {plant.n_u}")
    h = _sample_time(sample_time)
    if not (isinstance(max_step, (int, float)) and 0 < float(max_step) < math.inf):
        raise ConfigError(f"max_step must be positive and finite, got {max_step!r}")
    kw = {"dtype": torch.float64}
    delays = _delays(delay, delay_time, h, n_rows, None)
    noise = _rows(noise_std, n_rows, plant.n_x, "noise_std", kw)
    dist = Disturbance.from_dict(disturbance)
    if dist is not None:
        for name in ("constant", "step"):
            _rows(getattr(dist, name), n_rows, plant.n_u, f"disturbance.{name}", kw, nonnegative=False)
        _rows(dist.noise_std, n_rows, plant.n_u, "disturbance.noise_std", kw)
        if not math.isfinite(float(dist.step_time)):
            raise NonFiniteError(f"disturbance.step_time must be finite, got {dist.step_time}")
        bw = dist.noise_bandwidth
        if bw is not None and not (isinstance(bw, (int, float)) and 0 < float(bw) < math.inf):
            raise ConfigError(f"disturbance.noise_bandwidth must be positive and finite (Hz) or None, got {bw!r}")
    return {"sample_time": h, "delay": delays, "noise_std": noise, "disturbance": dist,
            "substeps": max(1, math.ceil(h / float(max_step) - 1e-9))}


# ------------------------------------------------------------------------------------------------ simulation
def _generator(seed: int) -> torch.Generator:
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"a seed must be an integer, got {seed!r}")
    return torch.Generator(device="cpu").manual_seed(int(seed))


def simulate_sampled(
    plant,
    policy: Policy,
    x0,
    t_final,
    *,
    sample_time: float,
    delay=0,
    delay_time=None,
    max_step: float = 1e-3,
    noise_std: Values = 0.0,
    noise_seed: int = 0,
    disturbance: Disturbance | dict | None = None,
    u_initial=None,
    model=None,
    state_box: Box | None = None,
    box_widening: float = 0.05,
    check_box: bool = True,
    goal=None,
    reach_tol: float = 1e-3,
    stop_at_goal: bool = True,
    record_every: int | None = 1,
) -> SampledResult:
    """Fly ``policy`` as a digital controller on ``plant`` from ``x0 (B, n_x)`` (or ``(n_x,)``).

    Args:
        plant: the simulated system (a ``ControlSystem``); ``model`` (optional) is the system the
            policy was designed on, only checked for equal dimensions.
        t_final: horizon, a float or ``(B,)``; the last sample of a row is shortened to end on it.
        sample_time: the controller's sample time ``h`` [s] (control rate ``1 / h``).
        delay: whole samples between a measurement and the actuator applying its command (an int,
            or ``(B,)`` per row); or ``delay_time`` in seconds, a whole multiple of ``h``.
        max_step: the largest RK4 substep inside a sample (``ceil(h / max_step)`` substeps).
        noise_std: standard deviation of the measurement noise, scalar, ``(n_x,)``, ``(B, 1)`` or
            ``(B, n_x)``; drawn per sample for every row of the batch from ``noise_seed``.
        disturbance: a :class:`Disturbance` (or its dict) on the plant's input.
        u_initial: the actuator's command until the first delayed one arrives, ``(n_u,)`` or
            ``(B, n_u)`` (default: each row's first command).
        state_box, box_widening, check_box, goal, reach_tol, stop_at_goal: as :func:`simulate`
            (the box is the plant's by default; both are checked on the true state).
        record_every: record the state every that many samples (``None``: only start and end).

    Every setting is checked before the simulation starts (:func:`validate_sampled_settings`).
    Returns a :class:`SampledResult`.
    """
    x0 = as_tensor(x0, "x0")
    if x0.ndim == 1:
        x0 = x0.unsqueeze(0)
    if x0.ndim != 2 or x0.shape[1] != getattr(plant, "n_x", -1):
        raise ShapeError(f"x0: expected shape (B, {getattr(plant, 'n_x', '?')}), got {tuple(x0.shape)}")
    check_finite(x0, "x0")
    B = x0.shape[0]
    kw = {"dtype": x0.dtype, "device": x0.device}
    checked = validate_sampled_settings(plant, policy, sample_time=sample_time, delay=delay, delay_time=delay_time,
                                        noise_std=noise_std, disturbance=disturbance, max_step=max_step,
                                        model=model, n_rows=B)
    h, n_sub, dist = checked["sample_time"], checked["substeps"], checked["disturbance"]
    delays = checked["delay"].to(x0.device)
    noise = checked["noise_std"].to(**kw)
    n_x, n_u, n_aux = plant.n_x, plant.n_u, policy.n_aux
    t_end = final_times(t_final, B, kw)
    if record_every is not None and (isinstance(record_every, bool) or not isinstance(record_every, int)
                                     or record_every < 1):
        raise ConfigError(f"record_every must be a positive integer or None, got {record_every!r}")
    goal = goal_vector(goal, n_x, kw)
    if u_initial is not None:
        u_initial = _rows(u_initial, B, n_u, "u_initial", kw, nonnegative=False)
    box = (state_box if state_box is not None else plant.state_box).widened(box_widening) if check_box else None
    lo = torch.as_tensor(box.lower, **kw) if box is not None else None
    hi = torch.as_tensor(box.upper, **kw) if box is not None else None
    zeros_u = torch.zeros(B, n_u, **kw)
    if dist is not None:
        d_const = _rows(dist.constant, B, n_u, "disturbance.constant", kw, nonnegative=False)
        d_step = _rows(dist.step, B, n_u, "disturbance.step", kw, nonnegative=False)
        d_std = _rows(dist.noise_std, B, n_u, "disturbance.noise_std", kw)
        d_time = float(dist.step_time)
        a = 0.0 if dist.noise_bandwidth is None else math.exp(-2 * math.pi * float(dist.noise_bandwidth) * h)
        d_gen = _generator(dist.seed) if bool((d_std > 0).any()) else None
    else:
        d_const = d_step = d_std = zeros_u
        d_time, a, d_gen = 0.0, 0.0, None
    m_gen = _generator(noise_seed) if bool((noise > 0).any()) else None

    n_samples = int(math.ceil(float(t_end.max()) / h - 1e-9)) if B else 0
    n_samples = max(n_samples, 0)
    record = list(range(0, n_samples + 1, record_every)) if record_every is not None else [0]
    if record[-1] != n_samples:
        record.append(n_samples)
    slot = {k: j for j, k in enumerate(record)}
    K = len(record)
    nan = math.nan
    rec_x = torch.full((B, K, n_x), nan, **kw)
    rec_u = torch.full((B, K, n_u), nan, **kw)
    rec_mode = torch.full((B, K), -1, dtype=torch.long, device=x0.device)
    code = torch.zeros(B, dtype=torch.long, device=x0.device)
    event_time = torch.full((B,), nan, **kw)
    x_final = torch.full((B, n_x), nan, **kw)
    u_final = torch.full((B, n_u), nan, **kw)
    aux_final = torch.full((B, n_aux), nan, **kw)
    mode_final = torch.full((B,), -1, dtype=torch.long, device=x0.device)
    switch_time = torch.full((B,), nan, **kw)
    closest_d = torch.full((B,), nan, **kw)
    closest_t = torch.full((B,), nan, **kw)
    count = torch.zeros(B, dtype=torch.long, device=x0.device)
    d_max = int(delays.max()) if B else 0

    f = getattr(plant, "_torch_dynamics", None) or plant.dynamics
    has_dist = dist is not None
    # the working set: the rows still running and their per-row settings, compacted when rows end
    W = {"rows": torch.arange(B, device=x0.device), "x": x0.clone(), "t": torch.zeros(B, **kw), "t_end": t_end,
         "delay": delays, "noise": noise, "buffer": torch.zeros(B, d_max + 1, n_u, **kw),
         "u_first": torch.zeros(B, n_u, **kw), "u_held": torch.zeros(B, n_u, **kw)}
    if has_dist:
        W.update(d_const=d_const, d_step=d_step, d_std=d_std, d_noise=torch.zeros(B, n_u, **kw))

    def finish(e, codes, **now):
        """End the working rows ``e`` (bool) with ``codes``; ``now`` overrides working entries (t, u)."""
        r = W["rows"][e]
        code[r], event_time[r] = codes[e], now.get("t", W["t"])[e]
        x_final[r], u_final[r] = W["x"][e], now.get("u", W["u_held"])[e]
        aux_final[r], mode_final[r] = W["aux"][e], W["mode"][e]
        keep = ~e
        for name, value in W.items():
            W[name] = value[keep]
        return keep

    for k in range(n_samples + 1):
        if not W["rows"].numel():
            break
        m = W["rows"].numel()
        if k in slot:
            rec_x[W["rows"], slot[k]] = W["x"]
        # -- rows at their horizon end here (a shortened last sample lands on t_final exactly)
        if k:
            done = W["t"] >= W["t_end"] - 1e-9 * h
            if bool(done.any()):
                finish(done, torch.full_like(W["rows"], HORIZON))
                m = W["rows"].numel()
                if not m:
                    break
        t_k = torch.full((m,), k * h, **kw)
        W["t"] = t_k
        x = W["x"]
        # -- the controller: measure, switch, command
        y = x
        if m_gen is not None:
            w = torch.randn(B, n_x, generator=m_gen, dtype=torch.float64).to(**kw)
            y = x + W["noise"] * (w if m == B else w[W["rows"]])
        if k == 0:
            W["aux"], W["mode"] = policy.initial_aux(y), policy.initial_mode(y)
            switch_time[W["rows"][W["mode"] != 0]] = 0.0
        aux, mode = W["aux"], W["mode"]
        failed = None
        g = policy.guard(t_k, y, aux, mode)
        if g is not None:
            fired = g >= 0
            if bool(fired.any()):
                aux, new_mode, failed = policy.transition(t_k, y, aux, mode, fired)
                again = (policy.guard(t_k, y, aux, new_mode) >= 0) & ~failed & fired
                if bool(again.any()):
                    aux, new_mode, failed2 = policy.transition(t_k, y, aux, new_mode, again)
                    failed = failed | (failed2 & again)
                first = (new_mode != mode) & ~failed & torch.isnan(switch_time[W["rows"]])
                switch_time[W["rows"][first]] = 0.0 + t_k[first]
                W["aux"], W["mode"] = aux, mode = aux, new_mode
        u_cmd = policy.control(t_k, y, aux, mode)
        if k == 0:
            W["u_first"] = u_cmd.clone() if u_initial is None else u_initial.clone()
        buffer = W["buffer"]
        buffer[:, k % (d_max + 1)] = u_cmd
        if d_max:
            u_app = buffer[torch.arange(m, device=x0.device), (k - W["delay"]) % (d_max + 1)]
            u_app = torch.where((W["delay"] > k).unsqueeze(-1), W["u_first"], u_app)
        else:
            u_app = u_cmd
        if k in slot:
            rec_u[W["rows"], slot[k]], rec_mode[W["rows"], slot[k]] = u_app, mode
        # -- rows that end at this sample: the policy failed, a non-finite command, a zero horizon
        ends = torch.where(torch.isfinite(u_app).all(-1), 0, NON_FINITE)
        if k == 0:
            ends = torch.where(W["t_end"] <= 0, HORIZON, ends)
        if failed is not None:
            ends = torch.where(failed, POLICY_FAIL, ends)
        e = ends > 0
        if bool(e.any()):
            keep = finish(e, ends, u=u_app)
            u_app, y = u_app[keep], y[keep]
            m = W["rows"].numel()
            if not m:
                break
        W["u_held"] = u_app
        count[W["rows"]] += 1
        # -- the controller's discrete states (PI integrals) advance by forward Euler
        if n_aux:
            W["aux"] = W["aux"] + h * policy.aux_derivative(W["t"], y, W["aux"], W["mode"])
        # -- the disturbance's noise for this sample (drawn for the full batch: a row's draws do not
        # depend on which other rows still run)
        if d_gen is not None:
            w = torch.randn(B, n_u, generator=d_gen, dtype=torch.float64).to(**kw)
            w = w if m == B else w[W["rows"]]
            W["d_noise"] = a * W["d_noise"] + math.sqrt(1.0 - a * a) * W["d_std"] * w if k else W["d_std"] * w
        # -- the plant over [t_k, min(t_k + h, t_final)], RK4 substeps, box and goal at each substep end
        t_k = W["t"]
        t_next = torch.where(t_k + h >= W["t_end"] - 1e-9 * h, W["t_end"], t_k + h)
        hs = (t_next - t_k) / n_sub
        for i in range(n_sub):
            if not W["rows"].numel():
                break
            x = W["x"]
            # the disturbance is held over each substep, at its value at the substep's start
            uu = W["u_held"]
            if has_dist:
                step_on = (W["t"] >= d_time).to(x.dtype).unsqueeze(-1)
                uu = uu + W["d_const"] + W["d_noise"] + W["d_step"] * step_on
            # one classical RK4 substep with the control held (the plant's unchecked torch dynamics: an
            # overflowing unstable loop gives NaN, which ends the row as non_finite)
            hc = hs.unsqueeze(-1)
            k1 = f(x, uu)
            k2 = f(x + hc / 2 * k1, uu)
            k3 = f(x + hc / 2 * k2, uu)
            k4 = f(x + hc * k3, uu)
            W["x"] = x = x + hc / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            W["t"] = t = t_k + (i + 1) * hs if i + 1 < n_sub else t_next
            ends = torch.where(torch.isfinite(x).all(-1), 0, NON_FINITE)
            if lo is not None:
                ends = torch.where((torch.maximum(lo - x, x - hi).amax(-1) >= 0) & (ends == 0), LEFT_BOX, ends)
            if goal is not None:
                r = W["rows"]
                dd = (x - goal).norm(dim=-1)
                better = ~(dd >= closest_d[r])  # NaN (not yet tracked) counts as better
                closest_d[r] = torch.where(better, dd, closest_d[r])
                closest_t[r] = torch.where(better, t, closest_t[r])
                if stop_at_goal:
                    ends = torch.where((dd <= reach_tol) & (ends == 0), REACHED, ends)
            e = ends > 0
            if bool(e.any()):
                keep = finish(e, ends)
                t_k, t_next, hs = t_k[keep], t_next[keep], hs[keep]
    names = list(EVENTS)
    names[POLICY_FAIL] = policy.failure_event
    grid = torch.tensor([k * h for k in record], **kw).expand(B, K)
    settings = {
        "sample_time": h, "substeps": n_sub, "max_step": float(max_step),
        "delay": delays.cpu().tolist() if bool((delays != delays[:1]).any()) else (int(delays[0]) if B else 0),
        "noise_std": _plain(noise), "noise_seed": int(noise_seed),
        "disturbance": None if dist is None else dist.to_dict(),
        "u_initial": None if u_initial is None else _plain(u_initial),
    }
    return SampledResult(
        t=grid, x=rec_x, u=rec_u, mode=rec_mode, event=[names[int(c)] for c in code.cpu()],
        event_time=event_time, x_final=x_final, u_final=u_final, aux_final=aux_final, mode_final=mode_final,
        switch_time=switch_time, closest_distance=closest_d, closest_time=closest_t, n_samples=count,
        settings=settings,
    )


def _plain(values: torch.Tensor):
    """A ``(B, n)`` setting as plain data: a scalar when all equal, one row when the rows agree."""
    if values.numel() and bool((values == values.reshape(-1)[0]).all()):
        return float(values.reshape(-1)[0])
    if values.shape[0] and bool((values == values[:1]).all()):
        return values[0].cpu().tolist()
    return values.cpu().tolist()
