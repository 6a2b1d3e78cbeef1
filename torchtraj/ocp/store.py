"""A directory of trajectories: one ``<key>.npz`` per trajectory plus ``manifest.json``.

Every file is written atomically (temporary file in the same directory, fsync,
then ``os.replace``), so an interrupted run leaves either the old or the new file,
never half of one.  The manifest holds the store's provenance (system, problem,
settings, seed, library versions) and, per key, the file's SHA-256, a summary and
caller metadata (e.g. a test-set start's distance group).  A truncated or
corrupted file raises :class:`~torchtraj.errors.StoreError` naming the file.
One process writes a store at a time.
"""

from __future__ import annotations

import hashlib
import io
import json
import platform
import re
import time
import zipfile
from pathlib import Path

import numpy as np

from torchtraj.errors import ConfigError, StoreError
from torchtraj.io import atomic_write_bytes
from torchtraj.ocp.trajectory import Trajectory

FORMAT = "torchtraj-trajectory-store/1"
MANIFEST = "manifest.json"
_KEY = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_ARRAYS = ("t", "x", "u", "costate", "x_start")
_SCALARS = ("final_time", "cost", "success", "status", "iterations", "wall_time", "method", "degree",
            "lagrange_cost", "settings")


def library_versions() -> dict:
    """Versions of the libraries a trajectory depends on (provenance)."""
    import casadi
    import torch

    from torchtraj.version import __version__

    return {"torchtraj": __version__, "casadi": casadi.__version__, "numpy": np.__version__,
            "torch": torch.__version__, "python": platform.python_version()}


def encode(traj: Trajectory) -> bytes:
    """The trajectory as the bytes of an ``.npz`` (no pickles)."""
    arrays = {name: np.asarray(getattr(traj, name), dtype=np.float64) for name in _ARRAYS}
    if traj.xdot is not None:
        arrays["xdot"] = np.asarray(traj.xdot, dtype=np.float64)
    for name, value in (traj.solver_state or {}).items():
        arrays[f"solver_state.{name}"] = np.asarray(value, dtype=np.float64)
    meta = {name: getattr(traj, name) for name in _SCALARS}
    arrays["meta"] = np.array(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def decode(data: bytes, name: str = "<bytes>") -> Trajectory:
    """Inverse of :func:`encode`; raises :class:`StoreError` naming ``name`` on bad data."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
        meta = json.loads(str(arrays.pop("meta")))
        fields = {key: arrays.pop(key) for key in _ARRAYS}
        fields["xdot"] = arrays.pop("xdot", None)
        state = {key.split(".", 1)[1]: arrays.pop(key) for key in list(arrays) if key.startswith("solver_state.")}
        fields["solver_state"] = state or None
        fields.update({key: meta[key] for key in _SCALARS})
        return Trajectory(**fields)
    except (OSError, ValueError, KeyError, EOFError, TypeError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise StoreError(f"{name}: truncated or corrupted trajectory file ({type(exc).__name__}: {exc})") from exc


class TrajectoryStore:
    """Trajectories under ``root``, keyed by strings (``[A-Za-z0-9][A-Za-z0-9_.-]*``).

    ``provenance`` (system, problem, settings, seed, ...) is recorded when the store is
    created; reopening with a different one raises :class:`StoreError` (library
    versions may differ).  ``keys()`` are sorted.
    """

    def __init__(self, root: str | Path, provenance: dict | None = None):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.manifest_path = self.root / MANIFEST
        if self.manifest_path.exists():
            self._manifest = self._read_manifest()
            self._check_provenance(provenance)
        else:
            self._manifest = {"format": FORMAT, "provenance": {**(provenance or {}), "versions": library_versions()},
                              "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "entries": {}}
            self._write_manifest()

    # --- manifest --------------------------------------------------------------------
    def _read_manifest(self) -> dict:
        try:
            manifest = json.loads(self.manifest_path.read_text())
        except (OSError, ValueError) as exc:
            raise StoreError(f"{self.manifest_path}: unreadable or corrupted manifest ({exc})") from exc
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise StoreError(f"{self.manifest_path}: not a trajectory-store manifest (format {FORMAT!r})")
        return manifest

    def _write_manifest(self) -> None:
        atomic_write_bytes(self.manifest_path, json.dumps(self._manifest, indent=1, allow_nan=True).encode())

    def _check_provenance(self, provenance: dict | None) -> None:
        if not provenance:
            return
        stored = self._manifest.get("provenance", {})
        differs = sorted(k for k, v in json.loads(json.dumps(provenance)).items()
                         if k != "versions" and stored.get(k) != v)
        if differs:
            raise StoreError(f"{self.root}: store was made with different provenance in {differs}; "
                             "use a new directory")

    @property
    def provenance(self) -> dict:
        return dict(self._manifest["provenance"])

    def meta(self, key: str) -> dict:
        """Caller metadata written with ``key`` (empty if none)."""
        return dict(self._manifest["entries"].get(key, {}).get("meta", {}))

    # --- access ----------------------------------------------------------------------
    def path(self, key: str) -> Path:
        if not isinstance(key, str) or not _KEY.match(key):
            raise ConfigError(f"invalid store key {key!r}: use letters, digits, '_', '.', '-'")
        return self.root / f"{key}.npz"

    def write(self, key: str, traj: Trajectory, meta: dict | None = None) -> Path:
        """Store ``traj`` under ``key`` (atomically, replacing an older one); returns the file."""
        path = self.path(key)
        data = encode(traj)
        atomic_write_bytes(path, data)
        self._manifest["entries"][key] = {
            "file": path.name, "sha256": hashlib.sha256(data).hexdigest(), "success": bool(traj.success),
            "status": traj.status, "cost": traj.cost, "final_time": traj.final_time, "meta": dict(meta or {}),
        }
        self._write_manifest()
        return path

    def read(self, key: str) -> Trajectory:
        path = self.path(key)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise StoreError(f"{path}: no trajectory stored under key {key!r}") from None
        expected = self._manifest["entries"].get(key, {}).get("sha256")
        if expected is not None and hashlib.sha256(data).hexdigest() != expected:
            raise StoreError(f"{path}: checksum mismatch with {MANIFEST} (file corrupted or truncated)")
        return decode(data, str(path))

    def keys(self) -> list[str]:
        return sorted(p.name[:-4] for p in self.root.glob("*.npz") if _KEY.match(p.name[:-4]))

    def __contains__(self, key: str) -> bool:
        return (self.root / f"{key}.npz").exists()

    def __len__(self) -> int:
        return len(self.keys())

    def load_all(self) -> list[Trajectory]:
        """Every trajectory, in :meth:`keys` order."""
        return [self.read(key) for key in self.keys()]

    def __repr__(self) -> str:
        return f"TrajectoryStore({str(self.root)!r}, {len(self)} trajectories)"
