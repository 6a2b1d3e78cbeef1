"""A directory of trajectories: one ``<key>.npz`` per trajectory plus ``manifest.json``.

Every file is written atomically (temporary file in the same directory, fsync,
then ``os.replace``), so an interrupted run leaves either the old or the new file,
never half of one.  The manifest holds the store's provenance (system, problem,
settings, seed, library versions) and, per key, the file's SHA-256, a summary and
caller metadata (e.g. a test-set start's distance group).  A truncated or
corrupted file raises :class:`~torchtraj.errors.StoreError` naming the file.

Each ``.npz`` is self-describing: it holds the caller metadata and a digest of its own
content too.  :meth:`TrajectoryStore.write` writes the file and the new manifest to
temporary files and renames the data file first, so a kill leaves at worst an intact file
without its manifest entry; opening the store rebuilds that entry exactly from the file.
Everything else that does not match (an entry without its file, a file that is damaged or
carries no digest, a missing manifest next to trajectory files) is refused with a
:class:`StoreError`.  One process writes a store at a time (callers hold a
:class:`~torchtraj.dirlock.DirectoryLock`).  A store opened with ``read_only=True`` (the
evaluation's test sets) is never written: neither created nor repaired (a rebuilt entry stays
in memory), so a test set on a read-only disk or shared folder is read as it is.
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
from torchtraj.io import atomic_write_bytes, atomic_write_many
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


def _array_digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        value = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{value.dtype.str}|{value.shape}|".encode())
        h.update(value.tobytes())
    return h.hexdigest()


def encode(traj: Trajectory, meta: dict | None = None) -> bytes:
    """The trajectory (and caller ``meta``, plain JSON data) as the bytes of an ``.npz`` (no
    pickles), with a digest of its own content."""
    arrays = {name: np.asarray(getattr(traj, name), dtype=np.float64) for name in _ARRAYS}
    if traj.xdot is not None:
        arrays["xdot"] = np.asarray(traj.xdot, dtype=np.float64)
    for name, value in (traj.solver_state or {}).items():
        arrays[f"solver_state.{name}"] = np.asarray(value, dtype=np.float64)
    scalars = {name: getattr(traj, name) for name in _SCALARS}
    scalars["caller_meta"] = dict(meta or {})
    arrays["meta"] = np.array(json.dumps(scalars))
    arrays["digest"] = np.array(_array_digest(arrays))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def decode(data: bytes, name: str = "<bytes>") -> Trajectory:
    """Inverse of :func:`encode`; raises :class:`StoreError` naming ``name`` on bad data."""
    return decode_entry(data, name)[0]


def decode_entry(data: bytes, name: str = "<bytes>") -> tuple[Trajectory, dict, bool]:
    """``(trajectory, caller meta, whether the file carried a digest)``; a digest that does not
    match the content raises :class:`StoreError` naming ``name``."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
        digest = str(arrays.pop("digest")) if "digest" in arrays else None
        if digest is not None and digest != _array_digest(arrays):
            raise StoreError(f"{name}: content does not match its digest (file corrupted)")
        meta = json.loads(str(arrays.pop("meta")))
        caller_meta = meta.pop("caller_meta", {})
        fields = {key: arrays.pop(key) for key in _ARRAYS}
        fields["xdot"] = arrays.pop("xdot", None)
        state = {key.split(".", 1)[1]: arrays.pop(key) for key in list(arrays) if key.startswith("solver_state.")}
        fields["solver_state"] = state or None
        fields.update({key: meta[key] for key in _SCALARS})
        return Trajectory(**fields), dict(caller_meta), digest is not None
    except StoreError:
        raise
    except (OSError, ValueError, KeyError, EOFError, TypeError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise StoreError(f"{name}: truncated or corrupted trajectory file ({type(exc).__name__}: {exc})") from exc


class TrajectoryStore:
    """Trajectories under ``root``, keyed by strings (``[A-Za-z0-9][A-Za-z0-9_.-]*``).

    ``provenance`` (system, problem, settings, seed, ...) is recorded when the store is
    created; reopening with a different one raises :class:`StoreError` (library
    versions may differ).  ``keys()`` are sorted.  ``read_only``: open an existing store for
    reading only (:class:`StoreError` if there is none); nothing is created or repaired, and
    :meth:`write` is refused.
    """

    def __init__(self, root: str | Path, provenance: dict | None = None, *, read_only: bool = False):
        self.root = Path(root)
        self.read_only = bool(read_only)
        self.manifest_path = self.root / MANIFEST
        if self.read_only and not self.manifest_path.is_file():
            raise StoreError(f"{self.root}: not a trajectory store (no {MANIFEST}); it is opened for reading, "
                             "so nothing is created there")
        self.root.mkdir(parents=True, exist_ok=True)
        if self.manifest_path.exists():
            self._manifest = self._read_manifest()
            self._check_provenance(provenance)
            self._cross_check()
        else:
            files = sorted(p.name for p in self.root.glob("*.npz"))
            if files:
                raise StoreError(f"{self.manifest_path}: missing, but {len(files)} trajectory file(s) are in "
                                 f"{self.root} (e.g. {files[0]}); their provenance cannot be rebuilt: restore "
                                 "the manifest from a backup or move the files away")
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

    def _manifest_bytes(self, manifest: dict) -> bytes:
        return json.dumps(manifest, indent=1, allow_nan=True).encode()

    def _write_manifest(self) -> None:
        atomic_write_bytes(self.manifest_path, self._manifest_bytes(self._manifest))

    @staticmethod
    def _entry(path: Path, data: bytes, traj: Trajectory, meta: dict) -> dict:
        return {"file": path.name, "sha256": hashlib.sha256(data).hexdigest(), "success": bool(traj.success),
                "status": traj.status, "cost": traj.cost, "final_time": traj.final_time, "meta": dict(meta)}

    def _cross_check(self) -> None:
        """Every manifest entry has its file and every file its entry; an entry missing after a
        kill is rebuilt from its (intact, self-describing) file, anything else is refused."""
        entries = self._manifest.setdefault("entries", {})
        if not isinstance(entries, dict):
            raise StoreError(f"{self.manifest_path}: corrupted manifest (entries is not a mapping)")
        files = {p.name[:-4]: p for p in self.root.glob("*.npz")}
        missing = sorted(key for key in entries if key not in files)
        if missing:
            raise StoreError(f"{self.root}: {len(missing)} trajectory file(s) listed in {MANIFEST} are missing "
                             f"({', '.join(self.root.name + '/' + k + '.npz' for k in missing[:5])}); restore them "
                             "from a backup or start a new directory")
        repaired = {}
        for key in sorted(set(files) - set(entries)):
            path = files[key]
            if not _KEY.match(key):
                raise StoreError(f"{path}: not a valid store key; move the file away")
            data = path.read_bytes()
            try:
                traj, meta, has_digest = decode_entry(data, str(path))
            except StoreError as exc:
                raise StoreError(f"{exc}; it has no entry in {MANIFEST} and cannot be verified: "
                                 "delete the file (it is solved again) or restore it from a backup") from exc
            if not has_digest:
                raise StoreError(f"{path}: has no entry in {MANIFEST} and no digest of its own, so it cannot be "
                                 "verified; delete it (it is solved again) or restore the manifest")
            repaired[key] = self._entry(path, data, traj, meta)
        if repaired:
            entries.update(repaired)
            self._manifest["entries"] = dict(sorted(entries.items()))
            if not self.read_only:  # opened for reading: the rebuilt entries are used, not written
                self._write_manifest()

    def verify(self) -> None:
        """Read every stored trajectory and check it against its checksum (:class:`StoreError` if not)."""
        for key in self.keys():
            self.read(key)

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
        if self.read_only:
            raise StoreError(f"{self.root}: the store was opened for reading only; cannot write {key!r}")
        path = self.path(key)
        meta = json.loads(json.dumps(dict(meta or {})))  # plain JSON data, as read back
        data = encode(traj, meta)
        manifest = {**self._manifest, "entries": {**self._manifest["entries"],
                                                  key: self._entry(path, data, traj, meta)}}
        # the data file first: a kill between the renames leaves an intact file whose entry is rebuilt
        atomic_write_many([(path, data), (self.manifest_path, self._manifest_bytes(manifest))])
        self._manifest = manifest
        return path

    def read(self, key: str) -> Trajectory:
        path = self.path(key)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise StoreError(f"{path}: no trajectory stored under key {key!r}") from None
        expected = self._manifest["entries"].get(key, {}).get("sha256")
        if expected is not None and hashlib.sha256(data).hexdigest() != expected:
            raise StoreError(f"{path}: checksum mismatch with {MANIFEST} (file corrupted, truncated or replaced); "
                             "restore it from a backup or start a new directory")
        return decode(data, str(path))

    def keys(self) -> list[str]:
        return sorted(self._manifest["entries"])

    def __contains__(self, key: str) -> bool:
        return key in self._manifest["entries"]

    def status(self, key: str) -> tuple[bool, str]:
        """``(success, solver status)`` of entry ``key``, from the manifest (no file is read)."""
        entry = self._manifest["entries"][key]
        return bool(entry.get("success")), str(entry.get("status", ""))

    def __len__(self) -> int:
        return len(self.keys())

    def load_all(self) -> list[Trajectory]:
        """Every trajectory, in :meth:`keys` order."""
        return [self.read(key) for key in self.keys()]

    def __repr__(self) -> str:
        return f"TrajectoryStore({str(self.root)!r}, {len(self)} trajectories)"
