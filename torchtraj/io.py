"""Atomic file writes and safe, self-checking torch files.

Atomic writes: a temporary file in the same folder, fsync, then a rename and an fsync of the
folder (so the rename itself survives a power cut).  An interrupted write leaves the old file
or the new one, never half of one; every store, checkpoint, log and result of torchtraj is
written through here.  A written file gets the mode ``open()`` would give it, ``0o666`` less
the process's umask (``mkstemp``'s private 0600 would hide a run from the rest of a group).
:func:`atomic_write_many` writes several files and renames them in the given order, so a
caller chooses an order whose every prefix can be recovered (e.g. a data file before the index
that lists it).  Every rename goes through :func:`_commit`, the single fault-injection point of
the kill tests.

Torch files of a run directory hold tensors and plain data only (``dict``, ``list``,
``str``, numbers, ``None``) and are read with ``torch.load(..., weights_only=True)``:
loading never runs code from the file.  :func:`save_checked` adds the SHA-256 of the
*content* (:func:`content_digest`) under ``"sha256"``; :func:`load_checked` verifies it,
so a flipped byte that still unpickles is caught as well.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import tempfile
from pathlib import Path
from typing import Any

from torchtraj.errors import StoreError

DIGEST_KEY = "sha256"
TMP_SUFFIX = ".tmp"


def _commit(tmp: str, path: Path) -> None:
    """Rename a fully written temporary file onto ``path`` (the one commit of every write)."""
    os.replace(tmp, path)


def current_umask() -> int:
    """The process's umask, read without changing it where the system tells it (Linux's
    ``/proc/self/status``); elsewhere set and restored at once."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode of a newly written file: what ``open(path, "w")`` would create (``0o666 & ~umask``)."""
    return 0o666 & ~current_umask()


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened or synced)."""
    if os.name == "nt":
        return
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:  # some network file systems refuse to sync a folder
        pass
    finally:
        os.close(fd)


def _write_tmp(path: Path, data: bytes, mode: int) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    try:
        if hasattr(os, "fchmod"):
            os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def atomic_write_many(items: list[tuple[str | os.PathLike, bytes]]) -> list[Path]:
    """Write every ``(path, data)`` to a temporary file first, then rename them in order.

    A crash leaves a prefix of the renames done (and, after a hard kill, stray ``.*.tmp``
    files, see :func:`remove_stray_tmp`); on an exception the temporary files are removed."""
    pending: list[tuple[str, Path]] = []
    mode = file_mode()
    try:
        for path, data in items:
            path = Path(path)
            pending.append((_write_tmp(path, data, mode), path))
        while pending:
            tmp, path = pending[0]
            _commit(tmp, path)
            pending.pop(0)
            _fsync_dir(path.parent)  # this rename on disk before the next one
    finally:
        for tmp, _ in pending:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return [Path(path) for path, _ in items]


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (creating its folder); returns the path."""
    return atomic_write_many([(path, data)])[0]


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    return atomic_write_bytes(path, text.encode())


def remove_stray_tmp(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files a killed :func:`atomic_write_many` left in ``folder``
    (call it only while holding the folder's lock); returns what was removed."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    stray = sorted(p for p in folder.glob(f".*{TMP_SUFFIX}") if p.is_file())
    for p in stray:
        p.unlink()
    return stray


def torch_bytes(obj) -> bytes:
    """``torch.save(obj)`` into bytes."""
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def atomic_torch_save(obj, path: str | os.PathLike) -> Path:
    """``torch.save(obj)`` to ``path`` atomically."""
    return atomic_write_bytes(path, torch_bytes(obj))


# --- content digests -----------------------------------------------------------------
def _feed(h, obj: Any) -> None:
    import torch

    if isinstance(obj, dict):
        h.update(b"d%d:" % len(obj))
        for key in sorted(obj, key=lambda k: (type(k).__name__, str(k))):
            _feed(h, key)
            _feed(h, obj[key])
    elif isinstance(obj, (list, tuple)):
        h.update(b"l%d:" % len(obj))
        for item in obj:
            _feed(h, item)
    elif isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        h.update(f"t{t.dtype}{tuple(t.shape)}:".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    elif isinstance(obj, bool) or obj is None:
        h.update(f"b{obj!r};".encode())
    elif isinstance(obj, int):
        h.update(f"i{obj};".encode())
    elif isinstance(obj, float):
        h.update(b"f" + struct.pack("<d", obj))
    elif isinstance(obj, str):
        data = obj.encode()
        h.update(b"s%d:" % len(data) + data)
    elif isinstance(obj, bytes):
        h.update(b"y%d:" % len(obj) + obj)
    else:
        raise TypeError(f"cannot digest a {type(obj).__name__}: store tensors and plain data only")


def content_digest(obj: Any) -> str:
    """SHA-256 (hex) of nested plain data and tensors, independent of how they are serialised."""
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()


def with_digest(state: dict) -> dict:
    """``state`` plus its :func:`content_digest` under ``"sha256"``."""
    body = {k: v for k, v in state.items() if k != DIGEST_KEY}
    return {**body, DIGEST_KEY: content_digest(body)}


def verify_digest(state: dict, name: str, hint: str = "") -> dict:
    """``state`` without its digest; raises :class:`StoreError` naming ``name`` if it is missing
    or does not match the content."""
    if not isinstance(state, dict) or DIGEST_KEY not in state:
        raise StoreError(f"{name}: no checksum in the file (damaged or not written by torchtraj){hint}")
    body = {k: v for k, v in state.items() if k != DIGEST_KEY}
    try:
        actual = content_digest(body)
    except TypeError as exc:
        raise StoreError(f"{name}: unexpected content ({exc}){hint}") from exc
    if actual != state[DIGEST_KEY]:
        raise StoreError(f"{name}: checksum mismatch (the file is corrupted or was edited){hint}")
    return body


def load_torch(path: str | os.PathLike, hint: str = "") -> Any:
    """``torch.load(path, weights_only=True)`` on CPU: tensors and plain data only, never code.

    Anything else (a missing, truncated or damaged file, or one holding pickled objects)
    raises :class:`StoreError` naming the file; ``hint`` says what to do about it."""
    import pickle

    import torch

    path = Path(path)
    if not path.is_file():
        raise StoreError(f"{path}: no such file{hint}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[-1][:200] if str(exc).strip() else type(exc).__name__
        raise StoreError(f"{path}: refused to load: the file holds objects other than tensors and plain data "
                         f"(loading it could run code; an older torchtraj's file, or a damaged or forged one: "
                         f"{first}){hint}") from exc
    except Exception as exc:  # noqa: BLE001 - whatever a damaged file makes the reader raise
        raise StoreError(f"{path}: unreadable (truncated or corrupted: {type(exc).__name__}){hint}") from exc


def save_checked(state: dict, path: str | os.PathLike) -> bytes:
    """Write ``state`` (tensors and plain data) atomically with its content digest; returns
    the bytes written (for an index that records the file's SHA-256)."""
    data = torch_bytes(with_digest(state))
    atomic_write_bytes(path, data)
    return data


def load_checked(path: str | os.PathLike, hint: str = "") -> dict:
    """Inverse of :func:`save_checked`: :func:`load_torch` and :func:`verify_digest`."""
    return verify_digest(load_torch(path, hint), str(path), hint)


def canonical_json(data: Any) -> bytes:
    """JSON with sorted keys and no spaces (what a JSON digest is computed over)."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True).encode()


def json_with_digest(data: dict) -> bytes:
    """``data`` as indented JSON with the SHA-256 of its :func:`canonical_json` under ``"sha256"``."""
    body = {k: v for k, v in data.items() if k != DIGEST_KEY}
    body[DIGEST_KEY] = hashlib.sha256(canonical_json(body)).hexdigest()
    return json.dumps(body, indent=1, allow_nan=True).encode()


def read_json_with_digest(path: str | os.PathLike, hint: str = "", required: bool = True) -> dict:
    """Read JSON written with :func:`json_with_digest`, verifying it; a file without a digest (or
    not an object) is returned as it is only if not ``required``.  Every problem is a
    :class:`StoreError` naming the file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise StoreError(f"{path}: no such file{hint}") from None
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path}: unreadable or truncated JSON ({exc}){hint}") from exc
    if not isinstance(data, dict) or DIGEST_KEY not in data:
        if required:
            raise StoreError(f"{path}: no checksum in the file{hint}")
        return data
    body = {k: v for k, v in data.items() if k != DIGEST_KEY}
    if hashlib.sha256(canonical_json(body)).hexdigest() != data[DIGEST_KEY]:
        raise StoreError(f"{path}: checksum mismatch (the file is corrupted or was edited){hint}")
    return body
