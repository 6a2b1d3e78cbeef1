"""The configurations shipped with torchtraj, and file references inside configurations.

The package holds every configuration of the repository's ``configs/`` folder (in the repository
``torchtraj/configs`` is a link to it; a wheel holds the files themselves), so that
``torchtraj fit --config manutec_r3_fast`` works from any directory after ``pip install``::

    torchtraj configs list                      # the shipped configurations, by name
    torchtraj configs copy manutec_r3_fast .    # a copy to edit

A ``--config`` value that is not a file is looked up here: ``manutec_r3_fast``,
``evaluate/quickstart.yaml`` and ``configs/manutec_r3_fast.yaml`` (the repository's path, from
another directory) all name the shipped file.  A file named inside a configuration (the hand-over
settings of ``handover: configs/handover/manutec_r3_paper.yaml``) is looked up next to the
configuration that names it, then in the working directory, then among the shipped files
(:func:`resolve_reference`).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from torchtraj.errors import ConfigError

__all__ = ["CONFIG_DIR", "copy_config", "find_config", "list_configs", "resolve_reference"]

#: the shipped configurations (the package's ``configs`` folder)
CONFIG_DIR = Path(__file__).parent / "configs"
SUFFIXES = (".yaml", ".yml")


def list_configs() -> list[str]:
    """The names of the shipped configurations (paths below :data:`CONFIG_DIR` without the suffix)."""
    if not CONFIG_DIR.is_dir():
        return []
    names = {p.relative_to(CONFIG_DIR).with_suffix("").as_posix()
             for p in CONFIG_DIR.rglob("*") if p.suffix in SUFFIXES and p.is_file()}
    return sorted(names)


def _shipped(name: str) -> Path | None:
    """The shipped file ``name`` (relative, with or without its suffix, ``configs/`` allowed in front)."""
    parts = Path(name).parts
    if not parts or Path(name).is_absolute() or ".." in parts:
        return None
    candidates = [Path(*parts)]
    if parts[0] == "configs" and len(parts) > 1:
        candidates.append(Path(*parts[1:]))
    for rel in candidates:
        for path in (CONFIG_DIR / rel, *(CONFIG_DIR / rel.with_name(rel.name + s) for s in SUFFIXES)):
            if path.suffix in SUFFIXES and path.is_file():
                return path
    return None


def find_config(name: str | os.PathLike) -> Path | None:
    """The configuration file ``name`` means: the file itself if it exists, else the shipped file of
    that name (``manutec_r3_fast``, ``evaluate/quickstart.yaml``, ``configs/manutec_r3.yaml``);
    ``None`` if neither exists."""
    path = Path(name)
    if path.is_file():
        return path
    return _shipped(str(name))


def resolve_reference(ref: str | os.PathLike, bases: list[Path] | tuple[Path, ...] = ()) -> Path | None:
    """The file a configuration's reference ``ref`` names: an absolute path as it is; a relative one
    next to each configuration in ``bases`` (folders, the latest configuration first), then in the
    working directory, then among the shipped files.  ``None`` if none exists."""
    path = Path(os.path.expanduser(str(ref)))
    if path.is_absolute():
        return path if path.exists() else None
    for base in (*bases, Path.cwd()):
        candidate = Path(base) / path
        if candidate.exists():
            return candidate.absolute()
    shipped = _shipped(str(path))
    return None if shipped is None else shipped.absolute()


def copy_config(name: str, dest: str | os.PathLike, overwrite: bool = False) -> Path:
    """Copy the shipped configuration ``name`` into the folder ``dest`` (created); returns the copy.

    Files the configuration names (``handover: configs/handover/...``) are found among the shipped
    files from anywhere, so the copy works on its own."""
    source = _shipped(name)
    if source is None:
        raise ConfigError(f"no shipped configuration {name!r}; `torchtraj configs list` shows them")
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise ConfigError(f"{dest}: not a folder")
    target = dest / source.name
    if target.exists() and not overwrite:
        raise ConfigError(f"{target} exists; remove it or copy into another folder")
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, target)
    return target


def main(argv: list[str] | None = None) -> None:
    """``torchtraj configs list`` / ``torchtraj configs copy NAME [DIR]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="torchtraj configs",
                                     description="The configurations shipped with torchtraj: list them, or copy "
                                                 "one to edit. `--config NAME` of any subcommand uses one as it is.")
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("list", help="print the shipped configurations' names",
                        description="Print the names of the shipped configurations (for --config NAME).")
    copy = commands.add_parser("copy", help="copy a shipped configuration into a folder",
                               description="Copy a shipped configuration into a folder, to edit it.")
    copy.add_argument("name", help="the configuration's name, e.g. manutec_r3_fast or evaluate/quickstart")
    copy.add_argument("dir", nargs="?", default=".", help="the folder to copy it into (default: the working "
                                                          "directory)")
    copy.add_argument("--overwrite", action="store_true", help="replace a file of that name in the folder")
    options = parser.parse_args(argv)
    if options.command == "list":
        for name in list_configs():
            print(name)
    else:
        print(copy_config(options.name, options.dir, overwrite=options.overwrite))
