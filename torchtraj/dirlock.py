"""One writer per directory: an exclusive lock (``filelock``) held while a run or store is written.

    with DirectoryLock(run_dir):      # raises LockedError at once if another process holds it
        ...

The lock is the kernel's (``flock``), so it is released when the holder exits, even after
``kill -9``; the lock file ``.torchtraj.lock`` stays (removing it would be racy).  While
holding the lock the holder writes ``.torchtraj.lock.json`` (pid, host, start time,
command) so that a refused process can name it; that file is removed on release.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path

from filelock import FileLock, Timeout

from torchtraj.errors import LockedError
from torchtraj.io import atomic_write_bytes

LOCK_NAME = ".torchtraj.lock"
INFO_NAME = ".torchtraj.lock.json"


class DirectoryLock:
    """Exclusive, non-blocking lock of ``root`` (created if missing); re-entrant in one object."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self._lock: FileLock | None = None
        self._depth = 0

    @property
    def lock_path(self) -> Path:
        return self.root / LOCK_NAME

    @property
    def info_path(self) -> Path:
        return self.root / INFO_NAME

    def holder(self) -> str:
        """Who holds the lock, as written by the holder (or why that is unknown)."""
        try:
            info = json.loads(self.info_path.read_text())
            return (f"pid {info.get('pid')} on host {info.get('host')} since {info.get('since')} "
                    f"({info.get('command')})")
        except (OSError, ValueError):
            return "a process that has not recorded itself yet"

    def acquire(self) -> DirectoryLock:
        if self._depth:
            self._depth += 1
            return self
        self.root.mkdir(parents=True, exist_ok=True)
        lock = FileLock(self.lock_path, timeout=0)
        try:
            lock.acquire()
        except Timeout:
            raise LockedError(f"{self.root} is in use by {self.holder()}; wait for it to finish or use another "
                              f"directory (lock file {self.lock_path})") from None
        info = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                "command": " ".join(sys.argv)[:300]}
        try:
            atomic_write_bytes(self.info_path, json.dumps(info).encode())
        except BaseException:
            lock.release()
            raise
        self._lock, self._depth = lock, 1
        return self

    def release(self) -> None:
        if not self._depth:
            return
        self._depth -= 1
        if self._depth:
            return
        try:
            self.info_path.unlink(missing_ok=True)
        finally:
            self._lock.release()
            self._lock = None

    @property
    def held(self) -> bool:
        return self._depth > 0

    def __enter__(self) -> DirectoryLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
