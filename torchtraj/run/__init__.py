"""A learning run: its directory and every file in it, read and written here and nowhere else.

The learning loop writes a run (:mod:`torchtraj.learning`), the policy, the evaluation and the
study read it; none of them reads another stage's files.  :class:`RunDirectory` holds the paths,
the lock and the checked I/O, :class:`RunInfo` the record in ``run.json``.  This package imports
only the layers below the stages (utilities, systems, the trajectory store, approximators,
strategies' plain settings; ``tests/test_layering.py``).

Everything a learning run produces lives under one directory:

    run_dir/
      run.json                 what the run learned for: system, problem, solver, hand-over, ... (with its checksum)
      config.yaml              resolved configuration (written by the CLI and the study)
      trajectories/            TrajectoryStore: one file per attempt (failed solves too)
      approximators/           the approximator after every iteration (attempt_0007.pt, ...)
      approximator.pt          the latest approximator (what load_policy reads)
      checkpoint.pt            loop state after the last completed iteration (for resuming)
      log.csv                  per-iteration log (rebuilt from the checkpoint)
      fit_history/             a neural approximator's per-epoch losses of each fit (attempt_0007.csv, ...)
      lightning_logs/          metrics through Lightning's loggers (one version per session)
      .torchtraj.lock          the lock of the process writing the run (see torchtraj.dirlock)

Trust model: nothing in a run directory is executed.  Torch files hold tensors and plain
data only and are read with ``weights_only=True``; a stored class path is checked against
the allowed classes before it is imported (see :meth:`approximators.Approximator.load`).
Checksums: ``checkpoint.pt`` and every approximator file carry a digest of their content,
``run.json`` the SHA-256 of its canonical JSON, trajectories theirs in the store's manifest;
the checkpoint lists the SHA-256 of every approximator file written before it.  A mismatch
is a :class:`~torchtraj.errors.StoreError` naming the file and what to do.
"""

from torchtraj.run.directory import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, RunDirectory, file_sha256
from torchtraj.run.info import RUN_FORMAT, RunInfo, class_path

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "RUN_FORMAT", "RunDirectory", "RunInfo", "class_path",
           "file_sha256"]
