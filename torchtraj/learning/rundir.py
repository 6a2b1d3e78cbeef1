"""Everything a learning run produces lives under one directory:

    run_dir/
      run.json                 what the run learned for: system, problem, solver, hand-over, ... (any start)
      config.yaml              resolved configuration (written by the CLI and the study)
      trajectories/            TrajectoryStore: one file per attempt (failed solves too)
      approximators/           the approximator after every iteration (attempt_0007.pt, ...)
      approximator.pt          the latest approximator (what load_policy reads)
      checkpoint.pt            loop state after the last completed iteration (for resuming)
      log.csv                  per-iteration log
      lightning_logs/          metrics through Lightning's loggers (one version per session)
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import torch

from torchtraj.errors import StoreError
from torchtraj.io import atomic_torch_save, atomic_write_bytes


class RunDirectory:
    """Paths and atomic I/O of one run directory."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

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
    def log(self) -> Path:
        return self.root / "log.csv"

    def save_torch(self, obj, path: Path) -> None:
        atomic_torch_save(obj, path)

    def load_checkpoint(self) -> dict | None:
        if not self.checkpoint.exists():
            return None
        try:
            return torch.load(self.checkpoint, weights_only=False)
        except Exception as exc:  # noqa: BLE001 - any unpickling problem means a damaged file
            raise StoreError(f"{self.checkpoint}: unreadable checkpoint ({exc})") from exc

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

    # --- run.json: the run's record (torchtraj.learning.runinfo) --------------------------
    @property
    def info(self) -> Path:
        return self.root / "run.json"

    def write_info(self, info) -> None:
        """Write ``run.json`` from a :class:`~torchtraj.learning.runinfo.RunInfo` (atomically)."""
        import json

        atomic_write_bytes(self.info, json.dumps(info.to_dict(), indent=1).encode())

    def read_info(self):
        """The :class:`~torchtraj.learning.runinfo.RunInfo` of this run (current and 0.1.0 formats).

        Raises :class:`StoreError` if there is no ``run.json`` or it is not one."""
        import json

        from torchtraj.learning.runinfo import RunInfo

        if not self.info.is_file():
            raise StoreError(f"{self.info}: not a torchtraj run directory (no run.json)")
        try:
            data = json.loads(self.info.read_text())
        except (OSError, ValueError) as exc:
            raise StoreError(f"{self.info}: unreadable ({exc})") from exc
        return RunInfo.from_dict(data, str(self.info))
