"""Export a learned policy as a self-contained, torch-only artefact.

    path = torchtraj.load_policy("runs/manutec_r3_gp").export("policy.pt2")
    # or: torchtraj export --policy runs/manutec_r3_gp --out policy.pt2
    from torchtraj.exported import load_exported      # imports torch only
    law = load_exported(path)                           # x (B, n_x) -> u (B, n_u)

The artefact is a ``torch.export`` program of the whole law, ``u = clip(inverse_u(mean(
transform_x(x))))`` (the approximator's predictive mean, :meth:`Approximator.mean_module`,
between the input and output standardisation, clipped to the problem's control box), traced in
float64 with a dynamic batch dimension, saved with ``torch.export.save`` and a JSON record
(:mod:`torchtraj.exported` describes and reads it).  The export checks that the program
reproduces the library's controls on the probe states before it writes anything.  With the
``onnx`` extra installed, :func:`export_onnx` writes the same law as an ONNX model.
"""

from __future__ import annotations

import io
import json
import logging
import os
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch
from torch import nn

from torchtraj.errors import ConfigError, ExportError, NotFittedError
from torchtraj.exported import (
    FORMAT,
    FORMAT_VERSION,
    METADATA_NAME,
    PROBE_TOLERANCE,
    load_exported,
    program_tensors,
    weights_digest,
)
from torchtraj.io import atomic_write_bytes
from torchtraj.provenance import git_commit
from torchtraj.version import __version__

__all__ = ["ONNX_TOLERANCE", "PolicyModule", "export_onnx", "export_policy", "git_commit", "policy_module"]

log = logging.getLogger("torchtraj.export")

#: probe states recorded in the file besides the problem's start and goal
N_RANDOM_PROBES = 6
#: agreement of ONNX Runtime's controls with the library's (float64; absolute, control units): its
#: kernels (MatMul, Exp) round in another order than torch's, and a GP's weights amplify round-off
ONNX_TOLERANCE = 1e-9


class PolicyModule(nn.Module):
    """``x (B, n_x)`` -> ``u (B, n_u)``: standardise, ``mean`` (standardised units), unstandardise,
    clip to ``[lower, upper]``; the operations of :meth:`TrainedPolicy.__call__` in their order.
    Buffers ``x_mean``, ``x_std (n_x,)``, ``u_mean``, ``u_std``, ``lower``, ``upper (n_u,)``."""

    def __init__(self, mean: nn.Module, x_mean, x_std, u_mean, u_std, lower, upper, compute_dtype=torch.float64):
        super().__init__()
        self.mean = mean
        self.compute_dtype = compute_dtype
        for name, value in (("x_mean", x_mean), ("x_std", x_std), ("u_mean", u_mean), ("u_std", u_std)):
            self.register_buffer(name, torch.as_tensor(value).detach().to("cpu", compute_dtype).clone())
        for name, value in (("lower", lower), ("upper", upper)):
            self.register_buffer(name, torch.as_tensor(np.asarray(value), dtype=torch.float64).clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # traced with a float64 x
        if self.compute_dtype != torch.float64:  # a float32 approximator computes in float32
            xn = (x.to(self.compute_dtype) - self.x_mean) / self.x_std
            u = (self.mean(xn) * self.u_std + self.u_mean).to(torch.float64)
        else:
            u = self.mean((x - self.x_mean) / self.x_std) * self.u_std + self.u_mean
        return torch.maximum(torch.minimum(u, self.upper), self.lower)


def policy_module(policy) -> PolicyModule:
    """The :class:`PolicyModule` of a :class:`~torchtraj.policy.TrainedPolicy` (CPU, copies of the
    fitted quantities).  :class:`ExportError` for an unfitted approximator, a backend without a
    plain-torch mean, or a control box with an infinite bound."""
    approx = policy.approximator
    box = policy.problem.control_box
    if not (np.all(np.isfinite(box.lower)) and np.all(np.isfinite(box.upper))):
        names = getattr(policy.system, "control_names", [f"u{i}" for i in range(box.dim)])
        open_ = [n for n, lo, hi in zip(names, box.lower, box.upper) if not (np.isfinite(lo) and np.isfinite(hi))]
        raise ExportError(f"the control box is unbounded in {open_} (lower {box.lower.tolist()}, upper "
                          f"{box.upper.tolist()}): an exported policy clips to a finite box; give the problem a "
                          "bounded control_box")
    if not getattr(approx, "is_fitted", False):
        raise ExportError(f"the policy's approximator {type(approx).__name__} is not trained: nothing to export")
    if (approx.n_inputs, approx.n_outputs) != (policy.system.n_x, policy.system.n_u):
        raise ExportError(f"the approximator maps {approx.n_inputs} -> {approx.n_outputs} but the system has "
                          f"n_x={policy.system.n_x}, n_u={policy.system.n_u}")
    if approx.device.type != "cpu":
        raise ExportError(f"the approximator is on {approx.device}; move it to the CPU (approximator.to('cpu')) "
                          "before exporting")
    try:
        mean = approx.mean_module()
    except NotImplementedError as exc:
        raise ExportError(f"{type(approx).__name__} cannot be exported: {exc}") from exc
    except NotFittedError as exc:
        raise ExportError(str(exc)) from exc
    xs, us = approx.input_standardizer, approx.output_standardizer
    return PolicyModule(mean.to("cpu"), xs.mean, xs.std, us.mean, us.std, box.lower, box.upper,
                        compute_dtype=approx._dtype).eval()


def probe_states(policy, n_random: int = N_RANDOM_PROBES, seed: int = 0) -> torch.Tensor:
    """``(2 + n_random, n_x)`` float64: the problem's start, its goal (free components at 0) and
    states drawn uniformly from the state box widened by 10 %."""
    problem = policy.problem
    box = problem.state_box.widened(0.1)
    gen = torch.Generator().manual_seed(seed)
    lo, hi = torch.as_tensor(box.lower), torch.as_tensor(box.upper)
    finite = torch.isfinite(lo) & torch.isfinite(hi)
    lo, hi = torch.where(finite, lo, -torch.ones_like(lo)), torch.where(finite, hi, torch.ones_like(hi))
    rand = lo + (hi - lo) * torch.rand((n_random, lo.shape[0]), generator=gen, dtype=torch.float64)
    fixed = torch.as_tensor(np.stack([problem.x_start, np.nan_to_num(problem.x_goal)]), dtype=torch.float64)
    return torch.cat([fixed, rand])


def _names(system, attr: str, n: int, prefix: str) -> list[str]:
    names = getattr(system, attr, None)
    return [str(v) for v in names] if names is not None and len(names) == n else [f"{prefix}{i}" for i in range(n)]


def _handover(policy, handover: bool) -> tuple[dict | None, str | None]:
    if not handover:
        return None, "not requested"
    from torchtraj.controller import handover_record

    try:
        return handover_record(policy.closed_loop(handover=True)), None
    except ConfigError as exc:  # e.g. a system without declared positions
        log.warning("exporting without the hand-over: %s", exc)
        return None, str(exc)


def _check_out(out, overwrite: bool) -> Path:
    out = Path(out)
    if out.exists() and not overwrite:
        raise ExportError(f"{out} exists; pass overwrite=True (--overwrite) to replace it")
    if out.exists() and out.is_dir():
        raise ExportError(f"{out} is a directory; name the file to write")
    return out


def export_policy(policy, out: str | os.PathLike, overwrite: bool = False, *, handover: bool = True,
                  source: str | None = None, fused: bool = False) -> Path:
    """Write ``policy`` (a :class:`~torchtraj.policy.TrainedPolicy`) to ``out`` as a torch-only
    export file (see the module docstring); returns the path.

    ``handover`` records the LQR-PI hand-over the evaluation would build (gains, radii, rules)
    for :class:`~torchtraj.exported.Controller`; ``source`` (e.g. the run directory) is recorded
    as provenance.  ``fused`` writes the RBF exact GP's law in seven operations
    (:mod:`torchtraj.export_fused`: about twice as fast at one state, equal to the library's controls
    to :data:`~torchtraj.export_fused.FUSED_TOLERANCE` instead of bit for bit; the file's probes are
    then its own controls).  :class:`ExportError` for an existing ``out`` without ``overwrite``, an
    untrained approximator, an unbounded control box, or a program that does not reproduce the
    library's controls on the probes."""
    from torchtraj.export_fused import FUSED_TOLERANCE, fused_law

    out = _check_out(out, overwrite)
    module = fused_law(policy_module(policy)) if fused else policy_module(policy)
    tolerance = FUSED_TOLERANCE if fused else PROBE_TOLERANCE
    system, problem = policy.system, policy.problem
    n_x, n_u = system.n_x, system.n_u
    probes = probe_states(policy)
    with torch.no_grad():
        expected = policy(probes)
    batch = torch.export.Dim("batch", min=1)
    sample = probes[:4].clone()
    try:
        program = torch.export.export(module, (sample,), dynamic_shapes={"x": {0: batch}}, strict=False)
    except Exception as exc:  # noqa: BLE001 - report any tracing failure as the export's
        raise ExportError(f"torch.export could not trace the {type(policy.approximator).__name__} policy "
                          f"({type(exc).__name__}: {exc})") from exc
    with torch.no_grad():
        got = program.module()(probes)
    error = float((got - expected).abs().max())
    if not error <= tolerance:
        raise ExportError(f"the exported program differs from the library's policy by {error:.3g} on the probe "
                          f"states (tolerance {tolerance:g}); not written")
    record, why_not = _handover(policy, handover)
    approx = policy.approximator
    from torchtraj.systems import system_path

    metadata = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "torchtraj_version": __version__,
        "git_commit": git_commit(),
        "torch_version": torch.__version__,
        "source": None if source is None else str(source),
        "system": system_path(system),
        "system_config": system.config(),
        "backend": f"{type(approx).__module__}.{type(approx).__qualname__}",
        "approximator_config": approx.config(),
        "n_train": approx.n_train,
        "dtype": "float64",
        "n_x": n_x,
        "n_u": n_u,
        "state_names": _names(system, "state_names", n_x, "x"),
        "control_names": _names(system, "control_names", n_u, "u"),
        "state_box": problem.state_box.to_dict(),
        "control_box": problem.control_box.to_dict(),
        "x_goal": [None if not np.isfinite(v) else float(v) for v in problem.x_goal],
        "u_goal": problem.u_goal.tolist(),
        "handover": record,
        "handover_unavailable": why_not,
        "probes": {"x": probes.tolist(), "u": (got if fused else expected).tolist(), "tolerance": PROBE_TOLERANCE},
        "fused": bool(fused),
        "library_agreement": {"probes_max_difference": error, "tolerance": tolerance},
        "digest": weights_digest(program_tensors(program)),
    }
    buffer = io.BytesIO()
    torch.export.save(program, buffer, extra_files={METADATA_NAME: json.dumps(metadata, indent=1)})
    atomic_write_bytes(out, buffer.getvalue())
    load_exported(out)  # what was written reads back and reproduces the probes
    log.info("exported %s policy to %s", metadata["backend"], out)
    return out


def export_onnx(policy, out: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write the law of ``policy`` as an ONNX model (opset of ``torch.onnx``'s exporter, float64,
    dynamic batch: input ``x (B, n_x)``, output ``u (B, n_u)``) for controllers that are not
    Python; needs the ``onnx`` extra (``pip install 'torchtraj[onnx]'``: onnx, onnxscript,
    onnxruntime).  The record of :func:`export_policy` (names, boxes, versions, probes) is the
    model's metadata entry ``torchtraj_policy``.  ONNX Runtime's float64 kernels round in another
    order than torch's: its controls agree with the library's to :data:`ONNX_TOLERANCE`."""
    out = _check_out(out, overwrite)
    try:
        import onnx
        import onnxscript  # noqa: F401 - torch's ONNX exporter needs it
    except ImportError as exc:
        raise ExportError("ONNX export needs the onnx extra: pip install 'torchtraj[onnx]'") from exc
    module = policy_module(policy)
    probes = probe_states(policy)
    with torch.no_grad():
        expected = policy(probes)
    batch = torch.export.Dim("batch", min=1)
    try:
        onnx_program = torch.onnx.export(module, (probes[:4].clone(),), dynamo=True, input_names=["x"],
                                         output_names=["u"], dynamic_shapes={"x": {0: batch}}, verbose=False)
        model = onnx_program.model_proto
    except Exception as exc:  # noqa: BLE001 - report any exporter failure as the export's
        raise ExportError(f"the ONNX exporter failed ({type(exc).__name__}: {exc})") from exc
    system = policy.system
    record = {
        "format": FORMAT + "-onnx", "torchtraj_version": __version__, "git_commit": git_commit(),
        "backend": f"{type(policy.approximator).__module__}.{type(policy.approximator).__qualname__}",
        "n_x": system.n_x, "n_u": system.n_u,
        "state_names": _names(system, "state_names", system.n_x, "x"),
        "control_names": _names(system, "control_names", system.n_u, "u"),
        "state_box": policy.problem.state_box.to_dict(), "control_box": policy.problem.control_box.to_dict(),
        "probes": {"x": probes.tolist(), "u": expected.tolist(), "tolerance": ONNX_TOLERANCE},
    }
    entry = model.metadata_props.add()
    entry.key, entry.value = "torchtraj_policy", json.dumps(record)
    onnx.checker.check_model(model)
    atomic_write_bytes(out, model.SerializeToString())
    return out
