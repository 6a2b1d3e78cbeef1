"""The paths, the lock and the checked reading and writing of every file of one run directory
(:class:`RunDirectory`; the layout and the trust model: :mod:`torchtraj.run`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import re
from pathlib import Path

from torchtraj.dirlock import DirectoryLock
from torchtraj.errors import ConfigError, StoreError
from torchtraj.io import (
    TMP_SUFFIX,
    atomic_write_bytes,
    atomic_write_text,
    json_with_digest,
    load_checked,
    read_json_with_digest,
    remove_stray_tmp,
    save_checked,
)
from torchtraj.run.info import RunInfo

log = logging.getLogger("torchtraj.run")

CHECKPOINT_FORMAT = "torchtraj-checkpoint"
CHECKPOINT_VERSION = 2
_ATTEMPT_FILE = re.compile(r"^attempt_(\d{4,})\.pt$")


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class RunDirectory:
    """Paths, lock and checked I/O of one run directory."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.lock = DirectoryLock(self.root)

    @property
    def trajectories(self) -> Path:
        return self.root / "trajectories"

    @property
    def checkpoint(self) -> Path:
        return self.root / "checkpoint.pt"

    @property
    def latest_approximator(self) -> Path:
        return self.root / "approximator.pt"

    def approximator_at(self, attempt: int) -> Path:
        return self.root / "approximators" / f"attempt_{attempt:04d}.pt"

    @property
    def config(self) -> Path:
        return self.root / "config.yaml"

    @property
    def info(self) -> Path:
        return self.root / "run.json"

    @property
    def log(self) -> Path:
        return self.root / "log.csv"

    def fit_history_at(self, attempt: int) -> Path:
        return self.root / "fit_history" / f"attempt_{attempt:04d}.csv"

    def relative(self, path: Path) -> str:
        return Path(path).relative_to(self.root).as_posix()

    def remove_stray_tmp(self) -> list[Path]:
        """Delete temporary files a killed write left behind (hold :attr:`lock`)."""
        return [p for folder in (self.root, self.root / "approximators", self.trajectories)
                for p in remove_stray_tmp(folder)]

    # --- checkpoint ------------------------------------------------------------------
    def save_checkpoint(self, state: dict) -> None:
        """Write the loop state (tensors and plain data only) with its content digest."""
        save_checked({**state, "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION}, self.checkpoint)

    def load_checkpoint(self) -> dict | None:
        """The loop state, or None without a checkpoint; read with ``weights_only=True`` and verified."""
        if not self.checkpoint.exists():
            return None
        hint = ("; this run cannot be resumed: start a new run directory (load_policy still reads its "
                "approximator.pt)")
        state = load_checked(self.checkpoint, hint)
        if state.get("format") != CHECKPOINT_FORMAT or state.get("version") != CHECKPOINT_VERSION:
            raise StoreError(f"{self.checkpoint}: not a torchtraj {CHECKPOINT_VERSION} checkpoint{hint}")
        return state

    # --- approximator files ------------------------------------------------------------
    def save_approximator(self, approximator, path: Path) -> str:
        """``approximator.save(path)``; returns the file's SHA-256 (for the checkpoint's listing)."""
        approximator.save(path)
        return file_sha256(path)

    def load_approximator(self, attempt: int | None = None):
        """The approximator after ``attempt`` (0-based; ``None``: the latest), checked as
        :meth:`approximators.Approximator.load` checks it; a :class:`StoreError` if none was saved."""
        from approximators import Approximator

        path = self.latest_approximator if attempt is None else self.approximator_at(attempt)
        if not path.is_file():
            raise StoreError(f"{path}: no approximator saved for attempt {attempt}")
        return Approximator.load(path)

    def approximator_files(self) -> list[Path]:
        """The files in ``approximators/`` (without temporary files a kill left behind)."""
        folder = self.root / "approximators"
        if not folder.is_dir():
            return []
        return sorted(p for p in folder.iterdir()
                      if p.is_file() and not (p.name.startswith(".") and p.name.endswith(TMP_SUFFIX)))

    def verify_approximators(self, files: dict[str, str], completed: int) -> list[str]:
        """Check the approximator files the checkpoint lists (``relative path -> SHA-256``).

        Every listed file must exist and match; a file in ``approximators/`` of an attempt
        before ``completed`` must be listed (later ones are leftovers of the interrupted
        iteration and are written again).  ``approximator.pt`` can be rebuilt exactly from the
        checkpoint and is returned (in the list of files to rebuild) instead of refused."""
        rebuild = []
        for rel, sha in sorted(files.items()):
            path = self.root / rel
            if path.is_file() and file_sha256(path) == sha:
                continue
            if path == self.latest_approximator:
                rebuild.append(rel)
                continue
            if not path.is_file():
                raise StoreError(f"{path} is missing; it cannot be rebuilt exactly: restore it from a backup, or "
                                 f"continue without the run's history (`torchtraj forget_history --run_dir "
                                 f"{self.root}`), or start a new run directory")
            raise StoreError(f"{path} does not match the checksum in checkpoint.pt; it cannot be rebuilt exactly: "
                             "restore it from a backup or start a new run directory")
        for path in self.approximator_files():
            match = _ATTEMPT_FILE.match(path.name)
            if match and int(match.group(1)) >= completed:
                continue
            if self.relative(path) not in files:
                raise StoreError(f"{path}: not written by this run (not listed in checkpoint.pt); move it away")
        return rebuild

    def forget_history(self) -> list[str]:
        """Accept that the per-attempt approximators the checkpoint lists are gone (a run directory
        kept or copied without its ``approximators/`` folder, which is large): remove the missing
        ones from the checkpoint's listing, so that the run can be continued, and return them.

        Continuing stays exact (the checkpoint holds the latest approximator and the loop state);
        what is lost is evaluating the run at those attempts (``evaluate --budget``, ``load_policy``
        with an ``attempt``).  Files that exist are still verified: a damaged one is a
        :class:`StoreError`, as on resume.  The forgotten names are kept in the checkpoint
        (``"forgotten"``).  Takes the directory's lock."""
        with self.lock:
            state = self.load_checkpoint()
            if state is None:
                raise StoreError(f"{self.checkpoint}: missing; there is no run history to forget in {self.root}")
            files = dict(state.get("files", {}))
            gone = sorted(rel for rel in files
                          if rel.startswith("approximators/") and not (self.root / rel).is_file())
            for rel in gone:
                del files[rel]
            self.verify_approximators(files, state["attempt"])  # what is left must still be intact
            if gone:
                forgotten = sorted(set(state.get("forgotten", [])) | set(gone))
                self.save_checkpoint({**state, "files": files, "forgotten": forgotten})
                log.info("%s: forgot %d per-attempt approximator(s) (%s ... %s)", self.root, len(gone), gone[0],
                         gone[-1])
            return gone

    # --- the trajectory store's manifest (a run killed in its first iteration has no checkpoint) ----
    def read_store_manifest(self) -> tuple[str | None, list[str]] | None:
        """The fingerprint and the keys the manifest of ``trajectories/`` records, or None without one;
        an unreadable manifest is a :class:`StoreError` naming it."""
        from torchtraj.ocp.store import MANIFEST  # not at import: the ocp package loads CasADi

        manifest = self.trajectories / MANIFEST
        if not manifest.is_file():
            return None
        try:
            data = json.loads(manifest.read_text())
            return data["provenance"].get("fingerprint"), sorted(data["entries"])
        except (OSError, ValueError, AttributeError, KeyError, TypeError) as exc:
            raise StoreError(f"{manifest}: unreadable or corrupted manifest ({exc}); restore it from a "
                             "backup or start a new run directory") from exc

    # --- JSON records ----------------------------------------------------------------
    def write_json(self, path: Path, data: dict) -> None:
        """Write ``data`` as JSON with the SHA-256 of its canonical form under ``"sha256"``."""
        atomic_write_bytes(path, json_with_digest(data))

    def read_json(self, path: Path, required: bool = True) -> dict:
        """Read and verify a file of :meth:`write_json`; files without a checksum (older runs) are
        accepted unless ``required``.  Problems are :class:`StoreError` naming the file."""
        return read_json_with_digest(path, "; restore it from a backup or run `torchtraj fit` on the run again",
                                     required=required)

    # --- log --------------------------------------------------------------------------
    def write_log(self, records: list[dict]) -> None:
        if not records:
            return
        fields: list[str] = []
        for record in records:
            fields += [k for k in record if k not in fields]
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=fields)
        writer.writeheader()
        writer.writerows(records)
        atomic_write_bytes(self.log, buffer.getvalue().encode())

    def read_log(self) -> list[dict]:
        """The rows of ``log.csv`` (values as strings); a :class:`StoreError` without one."""
        if not self.log.is_file():
            raise StoreError(f"{self.log}: no log; is {self.root} a torchtraj run directory?")
        with open(self.log, newline="") as fh:
            return list(csv.DictReader(fh))

    def attempt_for_budget(self, budget: int) -> int:
        """The (0-based) attempt after which the run held ``budget`` successful trajectories, read
        from ``log.csv``; a :class:`ConfigError` if it never did."""
        for row in self.read_log():
            if int(row["successes"]) >= int(budget):
                return int(row["attempt"])
        raise ConfigError(f"{self.root} never reached {budget} successful trajectories; continue it with a "
                          "larger budget or pick a smaller one")

    def write_fit_history(self, attempt: int, history) -> None:
        """The approximator's per-epoch losses of its fit after ``attempt`` (records or columns) as
        ``fit_history/attempt_<n>.csv``."""
        import pandas as pd

        path = self.fit_history_at(attempt)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, pd.DataFrame(history).to_csv(index=False))

    # --- run.json: the run's record (torchtraj.run.info) ----------------------------------
    def write_info(self, info: RunInfo) -> None:
        """Write ``run.json`` from a :class:`~torchtraj.run.RunInfo`, with its checksum
        (``"sha256"``: SHA-256 of the canonical JSON of every other key)."""
        self.write_json(self.info, info.to_dict())

    def read_info(self) -> RunInfo:
        """The :class:`~torchtraj.run.RunInfo` of this run (current and 0.1.0 formats),
        its checksum verified (files of torchtraj 0.1.0 have none and are read as they are).

        Raises :class:`StoreError` naming ``run.json`` if there is none, it is truncated or
        edited, or it is not a run record."""
        if not self.info.is_file():
            raise StoreError(f"{self.info}: not a torchtraj run directory (no run.json)")
        return RunInfo.from_dict(self.read_json(self.info, required=False), str(self.info))
