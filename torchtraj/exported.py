"""Run an exported torchtraj policy with torch alone: the loader and the control-loop object.

This module imports nothing but the standard library and torch (not torchtraj, GPyTorch, CasADi
or Lightning): copy this one file next to a controller and

    from exported import Controller, load_exported
    law = load_exported("policy.pt2")       # x (B, n_x) -> u (B, n_u): mean, scaling, clipping
    u = law(x)
    controller = Controller.from_file("policy.pt2")  # the law plus the LQR-PI hand-over
    controller.reset()
    u = controller.step(x, dt)               # once per control period dt

An export file (written by ``torchtraj export`` / :func:`torchtraj.export.export_policy`) is a
``torch.export`` program (a ``.pt2`` archive, dynamic batch dimension, float64) with a JSON record
(:data:`METADATA_NAME`) inside: format and version, the state and control names, the boxes, the
backend, torchtraj's version and commit, the hand-over gains and a few probe states with the
controls the library computed there.  :func:`load_exported` checks the record, a checksum of
the program's weights and the probes (to ``1e-12``), so a corrupted or truncated file, or one
that computes something else, is an :class:`ExportedFileError` naming the file.  Like every
``torch.export`` archive the file is not safe to load from an untrusted source.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from pathlib import Path

import torch

__all__ = ["Controller", "ExportedFileError", "ExportedInputError", "ExportedPolicy", "load_exported"]

FORMAT = "torchtraj-exported-policy"
FORMAT_VERSION = 1
#: name of the JSON record inside the archive
METADATA_NAME = "torchtraj_policy.json"
#: largest difference tolerated between a probe's recorded and recomputed control
PROBE_TOLERANCE = 1e-12
#: modes of the hand-over (the library's ``SwitchedPolicy``: 0 learned, 1 PI)
LEARNED, PI = 0, 1


class ExportedFileError(OSError):
    """An export file is missing, truncated, corrupted, of another format or version, or computes
    other controls than it recorded (the message names the file)."""


class ExportedInputError(ValueError):
    """A state passed to an exported policy or a :class:`Controller` has the wrong shape or type,
    or a non-finite value (the message names the expected shape and states)."""


def weights_digest(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 over ``tensors`` (sorted by name: name, dtype, shape and bytes of each)."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def program_tensors(program) -> dict[str, torch.Tensor]:
    """The weights and constants an exported program holds, by name."""
    out = {f"state:{k}": v for k, v in program.state_dict.items()}
    out.update({f"const:{k}": v for k, v in program.constants.items() if isinstance(v, torch.Tensor)})
    return out


def _direct_call(program):
    """``x -> u`` calling the program's graph with its weights bound once (``ExportedProgram.module()``
    re-flattens and re-checks its inputs on every call, some hundred microseconds at one state);
    ``None`` where the signature is not one input and one output without mutated state."""
    from torch.export.graph_signature import InputKind, OutputKind

    sig = program.graph_signature
    bound, user = [], []
    for i, spec in enumerate(sig.input_specs):
        if spec.kind == InputKind.USER_INPUT:
            user.append(i)
            bound.append(None)
        elif spec.kind in (InputKind.PARAMETER, InputKind.BUFFER) and spec.target in program.state_dict:
            bound.append(program.state_dict[spec.target])
        elif spec.kind in (InputKind.CONSTANT_TENSOR, InputKind.BUFFER) and spec.target in program.constants:
            bound.append(program.constants[spec.target])
        else:
            return None
    if len(user) != 1 or [s.kind for s in sig.output_specs] != [OutputKind.USER_OUTPUT]:
        return None
    forward, position = program.graph_module.forward, user[0]  # no module hooks: a plain function
    before, after = bound[:position], bound[position + 1:]

    def call(x: torch.Tensor) -> torch.Tensor:
        return forward(*before, x, *after)[0]

    return call


class ExportedPolicy:
    """The exported control law ``u = clip(mean(x))``: ``x (B, n_x)`` -> ``u (B, n_u)``.

    Computes in float64 on the CPU; the result has ``x``'s floating dtype and device.  A state of
    the wrong width (or not 2-D, or non-finite with ``check_finite``) is an
    :class:`ExportedInputError`.  ``metadata`` is the file's record; ``program`` the
    ``torch.export.ExportedProgram``.
    """

    def __init__(self, program, metadata: dict, path: str | None = None, check_finite: bool = True):
        self.program, self.metadata, self.path = program, metadata, path
        self.n_x, self.n_u = int(metadata["n_x"]), int(metadata["n_u"])
        self.state_names = tuple(metadata["state_names"])
        self.control_names = tuple(metadata["control_names"])
        self.check_finite = bool(check_finite)
        self._dtype = getattr(torch, metadata.get("dtype", "float64"))
        self._module = _direct_call(program) or program.module()

    @property
    def control_box(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(lower (n_u,), upper (n_u,))`` the controls are clipped to."""
        box = self.metadata["control_box"]
        return torch.tensor(box["lower"], dtype=self._dtype), torch.tensor(box["upper"], dtype=self._dtype)

    @property
    def state_box(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(lower (n_x,), upper (n_x,))`` of the states the policy learned on."""
        box = self.metadata["state_box"]
        return torch.tensor(box["lower"], dtype=self._dtype), torch.tensor(box["upper"], dtype=self._dtype)

    def _input(self, x) -> torch.Tensor:
        if not isinstance(x, torch.Tensor):
            try:
                x = torch.as_tensor(x, dtype=self._dtype)
            except (TypeError, ValueError, RuntimeError) as exc:
                raise ExportedInputError(f"x: not convertible to a tensor ({exc})") from exc
        if x.ndim != 2 or x.shape[1] != self.n_x:
            raise ExportedInputError(f"x: expected shape (B, {self.n_x}) with columns {list(self.state_names)}, "
                                     f"got {tuple(x.shape)}")
        if x.dtype.is_complex or x.dtype == torch.bool:
            raise ExportedInputError(f"x: expected a real floating tensor, got {x.dtype}")
        # one reduction: a NaN or an infinity (of either sign) makes the sum non-finite
        if self.check_finite and x.numel() and not math.isfinite(x.sum().item()):
            if not bool(torch.isfinite(x).all()):
                raise ExportedInputError("x: holds NaN or infinite values")
        return x

    def __call__(self, x) -> torch.Tensor:
        """``u (B, n_u)`` for ``x (B, n_x)`` (float64 inside; ``x``'s floating dtype and device out)."""
        x = self._input(x)
        if x.shape[0] == 0:
            return x.new_zeros((0, self.n_u), dtype=x.dtype if x.dtype.is_floating_point else self._dtype)
        if x.dtype == self._dtype and x.device.type == "cpu" and not x.requires_grad:
            return self._module(x)  # the hot path of a control loop: nothing to convert
        with torch.no_grad():
            u = self._module(x.detach().to(device="cpu", dtype=self._dtype))
        if x.dtype.is_floating_point and x.dtype != self._dtype:
            u = u.to(x.dtype)
        return u if x.device.type == "cpu" else u.to(x.device)

    def verify(self, tolerance: float = PROBE_TOLERANCE) -> float:
        """Recompute the recorded probes; returns the largest difference, :class:`ExportedFileError`
        above ``tolerance``."""
        probes = self.metadata.get("probes") or {}
        x = torch.tensor(probes.get("x", []), dtype=self._dtype).reshape(-1, self.n_x)
        expected = torch.tensor(probes.get("u", []), dtype=self._dtype).reshape(-1, self.n_u)
        if x.shape[0] == 0 or x.shape[0] != expected.shape[0]:
            raise ExportedFileError(f"{self.path}: the record holds no usable probes")
        with torch.no_grad():
            got = self._module(x)
        error = float((got - expected).abs().max())
        if not error <= tolerance:
            raise ExportedFileError(f"{self.path}: the program computes controls up to {error:.3g} away from the "
                                    f"recorded probes (tolerance {tolerance:g}); the file is corrupted or was "
                                    "altered: export the policy again")
        return error

    def __repr__(self) -> str:
        return (f"ExportedPolicy({self.metadata.get('backend')}, n_x={self.n_x}, n_u={self.n_u}, "
                f"path={self.path!r})")


def read_metadata(path: str | os.PathLike) -> tuple[object, dict]:
    """``(program, record)`` of an export file, the record's format and version checked
    (:class:`ExportedFileError` otherwise); the probes are not run (see :func:`load_exported`)."""
    path = Path(path)
    if not path.is_file():
        raise ExportedFileError(f"{path}: no such export file")
    extra = {METADATA_NAME: ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            program = torch.export.load(str(path), extra_files=extra)
    except Exception as exc:  # noqa: BLE001 - any failure to read is the file's
        raise ExportedFileError(f"{path}: not a readable exported policy, truncated or corrupted "
                                f"({type(exc).__name__}: {str(exc)[:200]}); export the policy again") from exc
    raw = extra.get(METADATA_NAME) or ""
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    try:
        record = json.loads(raw)
    except ValueError as exc:
        raise ExportedFileError(f"{path}: the policy record {METADATA_NAME} is missing or corrupted ({exc})") from exc
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ExportedFileError(f"{path}: not a torchtraj exported policy (no {FORMAT!r} record)")
    if record.get("format_version") != FORMAT_VERSION:
        raise ExportedFileError(f"{path}: exported-policy format version {record.get('format_version')!r}; this "
                                f"loader reads version {FORMAT_VERSION}")
    for key in ("n_x", "n_u", "state_names", "control_names", "state_box", "control_box", "probes", "digest"):
        if key not in record:
            raise ExportedFileError(f"{path}: the policy record lacks {key!r}")
    return program, record


def load_exported(path: str | os.PathLike, *, verify: bool = True, check_finite: bool = True) -> ExportedPolicy:
    """The control law in an export file, ready to call: ``law(x (B, n_x)) -> u (B, n_u)``.

    Checks the record's format and version, the checksum of the program's weights and (with
    ``verify``) the recorded probes to :data:`PROBE_TOLERANCE`; any problem is an
    :class:`ExportedFileError` naming the file.  A file written by another torch version loads
    with a warning (``torch.export`` archives are not promised to be portable across versions).
    """
    program, record = read_metadata(path)
    digest = weights_digest(program_tensors(program))
    if digest != record["digest"]:
        raise ExportedFileError(f"{path}: the program's weights do not match the recorded checksum; the file is "
                                "corrupted: export the policy again")
    written = str(record.get("torch_version", ""))
    if written.split("+")[0].split(".")[:2] != torch.__version__.split("+")[0].split(".")[:2]:
        warnings.warn(f"{path} was exported with torch {written}; this is torch {torch.__version__}",
                      stacklevel=2)
    law = ExportedPolicy(program, record, str(path), check_finite=check_finite)
    if verify:
        law.verify()
    return law


class Controller:
    """A state-feedback controller for a fixed-rate loop: the learned law far from the goal and the
    LQR-designed PI controller near it (the paper's hand-over, the library's ``SwitchedPolicy``).

    ``law(x (B, n_x)) -> u (B, n_u)`` is the (clipped) learned policy; ``handover`` the record
    ``{K (n_u, n_x), K_i (n_u, n_i), x_goal (n_x,), u_goal (n_u,), joint_indices, c_in, c_out,
    on_exit, exit_distance, pi_control_box}`` that :func:`torchtraj.controller.handover_record`
    writes (``None``: the law alone, no integral state).

    :meth:`step` ``(x, dt)`` takes the measured state ``x (n_x,)`` (or a batch ``(B, n_x)``, one
    controller per row) and the period ``dt`` over which the returned control is held, and
    returns ``u (n_u,)`` (or ``(B, n_u)``).  The rule is the evaluation's: at the first step after
    :meth:`reset` the mode is PI where ``||q - q_goal|| <= c_in`` (integral zero); later, a learned
    row whose ``||q - q_goal||`` is at most ``c_in`` switches to PI with its integral reset to
    zero, and a PI row whose exit distance (``||x - x_goal||``, or ``||q - q_goal||`` with
    ``exit_distance="joints"``) is at least ``c_out`` switches back (``on_exit="switch_back"``)
    or is marked :attr:`failed` (``on_exit="fail"``: the evaluation ends such a run; the
    controller keeps the PI control and leaves the decision to the loop); a mode that holds its
    own guard at once transitions once more, as in the simulator.  In PI mode
    ``u = u_goal - K (x - x_goal) - K_i z``, clipped to ``pi_control_box``, and after the control
    the integral advances by forward Euler, ``z += dt (q - q_goal)``.
    """

    def __init__(self, law, n_x: int, n_u: int, handover: dict | None = None):
        self.law, self.n_x, self.n_u = law, int(n_x), int(n_u)
        self.handover = handover
        if handover is not None:
            kw = {"dtype": torch.float64}
            self.K = torch.tensor(handover["K"], **kw).reshape(self.n_u, self.n_x)
            self.joints = [int(i) for i in handover["joint_indices"]]
            self.K_i = torch.tensor(handover["K_i"], **kw).reshape(self.n_u, len(self.joints))
            self.x_goal = torch.tensor(handover["x_goal"], **kw).reshape(self.n_x)
            self.u_goal = torch.tensor(handover["u_goal"], **kw).reshape(self.n_u)
            self.c_in, self.c_out = float(handover["c_in"]), float(handover["c_out"])
            self.on_exit, self.exit_distance = str(handover["on_exit"]), str(handover["exit_distance"])
            if not 0 < self.c_in < self.c_out:
                raise ExportedInputError(f"hand-over: need 0 < c_in < c_out, got {self.c_in}, {self.c_out}")
            if self.on_exit not in ("fail", "switch_back") or self.exit_distance not in ("state", "joints"):
                raise ExportedInputError(f"hand-over: unknown on_exit {self.on_exit!r} or exit_distance "
                                         f"{self.exit_distance!r}")
            box = handover.get("pi_control_box")
            self.pi_box = None if box is None else (torch.tensor(box["lower"], **kw), torch.tensor(box["upper"], **kw))
            # the rule runs per row on Python floats (a few microseconds at one state, where torch's
            # per-operation cost would dominate); the same IEEE operations as the library's tensors
            self._K, self._Ki = self.K.tolist(), self.K_i.tolist()
            self._g, self._ug = self.x_goal.tolist(), self.u_goal.tolist()
            self._qg = [self._g[j] for j in self.joints]
            self._box = None if self.pi_box is None else (self.pi_box[0].tolist(), self.pi_box[1].tolist())
        self.reset()

    @classmethod
    def from_file(cls, path: str | os.PathLike, **load_options) -> Controller:
        """The controller of an export file: its law and the hand-over it recorded (if any)."""
        law = load_exported(path, **load_options)
        return cls(law, law.n_x, law.n_u, law.metadata.get("handover"))

    def reset(self) -> None:
        """Forget the mode, the integral states and the failure flags (a new run starts)."""
        self._modes: list[int] | None = None  # per row, LEARNED or PI
        self._z: list[list[float]] = []  # per row, the integrals of the joint errors
        self._failed: list[bool] = []
        self.steps = 0

    @property
    def mode(self) -> torch.Tensor | None:
        """``(B,)`` int64: each row's mode (LEARNED 0, PI 1); ``None`` before the first step."""
        return None if self._modes is None else torch.tensor(self._modes, dtype=torch.long)

    @property
    def integral(self) -> torch.Tensor | None:
        """``(B, n_i)`` float64: the integral states the next step's PI control uses."""
        return None if self._modes is None else torch.tensor(self._z, dtype=torch.float64).reshape(len(self._z), -1)

    @property
    def failed(self) -> torch.Tensor | None:
        """``(B,)`` bool: rows that left the PI region with ``on_exit="fail"`` (sticky until reset)."""
        return None if self._modes is None else torch.tensor(self._failed, dtype=torch.bool)

    # ------------------------------------------------------------------ the hand-over rule, per row
    def _distances(self, row: list[float]) -> tuple[float, float]:
        d_q = math.sqrt(sum((row[j] - q) ** 2 for j, q in zip(self.joints, self._qg)))
        if self.exit_distance == "joints":
            return d_q, d_q
        return d_q, math.sqrt(sum((a - g) ** 2 for a, g in zip(row, self._g)))

    def _guard(self, d_q: float, d_exit: float, mode: int) -> float:
        return d_exit - self.c_out if mode == PI else self.c_in - d_q

    def _transition(self, mode: int, z: list[float]) -> tuple[int, list[float], bool]:
        """The fired row's ``(mode, z, failed)`` after the switch."""
        if mode == LEARNED:
            return PI, [0.0] * len(z), False
        if self.on_exit == "fail":
            return mode, z, True
        return LEARNED, z, False

    def _update_row(self, k: int, row: list[float], first: bool) -> None:
        d_q, d_exit = self._distances(row)
        if first:
            mode, z = (PI if d_q <= self.c_in else LEARNED), [0.0] * len(self.joints)
            failed = False
            if self._guard(d_q, d_exit, mode) >= 0:
                mode, z, failed = self._transition(mode, z)
            self._modes.append(mode)
            self._z.append(z)
            self._failed.append(failed)
            return
        mode, z = self._modes[k], self._z[k]
        if self._guard(d_q, d_exit, mode) >= 0:
            mode, z, failed = self._transition(mode, z)
            if not failed and self._guard(d_q, d_exit, mode) >= 0:
                mode, z, failed = self._transition(mode, z)
            self._modes[k], self._z[k] = mode, z
            self._failed[k] = self._failed[k] or failed

    def _pi_row(self, row: list[float], z: list[float]) -> list[float]:
        dx = [a - g for a, g in zip(row, self._g)]
        u = []
        for i in range(self.n_u):
            acc = 0.0
            for kij, d in zip(self._K[i], dx):
                acc += d * kij
            v = self._ug[i] - acc
            acc = 0.0
            for kij, zi in zip(self._Ki[i], z):
                acc += zi * kij
            v = v - acc
            if self._box is not None:
                v = max(min(v, self._box[1][i]), self._box[0][i])
            u.append(v)
        return u

    def step(self, x, dt: float) -> torch.Tensor:
        """The control for the measured state ``x (n_x,)`` or ``(B, n_x)``, held for ``dt`` seconds."""
        if not isinstance(x, torch.Tensor):
            x = torch.as_tensor(x, dtype=torch.float64)
        single = x.ndim == 1
        x2 = x.reshape(1, -1) if single else x
        if x2.ndim != 2 or x2.shape[1] != self.n_x:
            raise ExportedInputError(f"x: expected shape ({self.n_x},) or (B, {self.n_x}), got {tuple(x.shape)}")
        dt = float(dt)
        if not (math.isfinite(dt) and dt >= 0):
            raise ExportedInputError(f"dt must be a finite number >= 0, got {dt}")
        self.steps += 1
        if self.handover is None:
            u = self.law(x2)
            return u[0] if single else u
        xd = x2 if x2.dtype == torch.float64 and x2.device.type == "cpu" else x2.to(torch.float64).cpu()
        rows = xd.tolist()
        if not all(math.isfinite(v) for row in rows for v in row):
            raise ExportedInputError("x: holds NaN or infinite values")
        first = self._modes is None
        if first:
            self._modes = []
        elif len(self._modes) != len(rows):
            raise ExportedInputError(f"x: this run has {len(self._modes)} rows, got {len(rows)}; reset() first")
        for k, row in enumerate(rows):
            self._update_row(k, row, first)
        n_pi = sum(m == PI for m in self._modes)
        if n_pi == len(rows):
            u = torch.tensor([self._pi_row(row, z) for row, z in zip(rows, self._z)], dtype=torch.float64)
        else:
            u = self.law(xd)
            if u.dtype != torch.float64:
                u = u.to(torch.float64)
            if n_pi:
                u = u.clone()
                for k, (row, z) in enumerate(zip(rows, self._z)):
                    if self._modes[k] == PI:
                        u[k] = torch.tensor(self._pi_row(row, z), dtype=torch.float64)
        for k, row in enumerate(rows):  # forward Euler on the integrals of the PI rows
            if self._modes[k] == PI:
                self._z[k] = [zi + dt * (row[j] - q) for zi, j, q in zip(self._z[k], self.joints, self._qg)]
        if x.dtype.is_floating_point and x.dtype != torch.float64:
            u = u.to(x.dtype)
        u = u if x.device.type == "cpu" else u.to(x.device)
        return u[0] if single else u

    @property
    def in_pi(self) -> bool:
        """Whether every row is in PI mode now (``False`` before the first step)."""
        return self._modes is not None and all(m == PI for m in self._modes)
