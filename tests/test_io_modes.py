"""Files written through torchtraj.io get the mode open() would give them (0o666 less the umask),
so a run or a test set on a shared machine is as readable as the figures beside it; the folder is
synced after each rename."""

from __future__ import annotations

import os
import stat

import pytest

from torchtraj import io as tio


@pytest.fixture
def umask():
    """Set the process's umask for one test, restored after."""
    saved = os.umask(0o022)
    os.umask(saved)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(saved)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.skipif(os.name == "nt", reason="POSIX modes")
@pytest.mark.parametrize(("mask", "expected"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_follow_the_umask(tmp_path, umask, mask, expected):
    umask(mask)
    assert tio.current_umask() == mask
    text = tio.atomic_write_text(tmp_path / "a" / "log.csv", "x\n")
    data = tio.atomic_write_bytes(tmp_path / "b.bin", b"\0")
    many = tio.atomic_write_many([(tmp_path / "c.npz", b"1"), (tmp_path / "manifest.json", b"{}")])
    checked = tmp_path / "d.pt"
    tio.save_checked({"x": 1}, checked)
    for path in (text, data, *many, checked):
        assert _mode(path) == expected, (path, oct(_mode(path)))
    plain = tmp_path / "plain.txt"  # what open() does under the same umask
    plain.write_text("x")
    assert _mode(plain) == expected


@pytest.mark.skipif(os.name == "nt", reason="POSIX modes")
def test_an_overwrite_gets_the_current_umask_mode(tmp_path, umask):
    umask(0o077)
    path = tio.atomic_write_text(tmp_path / "summary.json", "{}")
    assert _mode(path) == 0o600
    umask(0o022)
    tio.atomic_write_text(path, "{}")
    assert _mode(path) == 0o644 and path.read_text() == "{}"


def test_the_folder_is_synced_after_each_rename(tmp_path, monkeypatch):
    synced: list[str] = []
    renamed: list[str] = []
    real_commit, real_sync = tio._commit, tio._fsync_dir
    monkeypatch.setattr(tio, "_commit", lambda tmp, path: (renamed.append(path.name), real_commit(tmp, path)))
    monkeypatch.setattr(tio, "_fsync_dir", lambda folder: (synced.append((renamed[-1], folder)),
                                                           real_sync(folder)))
    tio.atomic_write_many([(tmp_path / "x" / "data.npz", b"1"), (tmp_path / "manifest.json", b"{}")])
    assert synced == [("data.npz", tmp_path / "x"), ("manifest.json", tmp_path)]
    assert not list(tmp_path.rglob(f"*{tio.TMP_SUFFIX}"))
