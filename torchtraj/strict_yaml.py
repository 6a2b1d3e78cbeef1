"""Reading YAML settings files strictly: UTF-8 text and no key given twice in one mapping.

    data = read_yaml("configs/double_integrator_gp.yaml")   # ConfigError naming the file and the key

PyYAML lets the last of two equal keys win silently, and a byte that is not UTF-8 ends in a
``UnicodeDecodeError`` that names no file; here both are a :class:`~torchtraj.errors.ConfigError`
that names the file (and the key, with the lines of both).  :func:`check_config_args` applies the
same checks to the ``--config`` files of a command line before the parser reads them.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from torchtraj.errors import ConfigError

__all__ = ["check_config_args", "load_yaml", "read_text", "read_yaml"]


def read_text(path: str | os.PathLike, what: str = "config file") -> str:
    """The text of the file at ``path``, decoded as UTF-8; a :class:`ConfigError` names the file and
    the offending byte otherwise."""
    path = Path(path)
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{what} {path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}, "
                          f"line {line}); save the file as UTF-8") from None


def _strict_loader():
    import yaml

    class StrictLoader(yaml.SafeLoader):
        """A safe loader that refuses a key given twice in one mapping (merge keys ``<<`` excepted)."""

        source = "YAML"

        def construct_mapping(self, node, deep=False):
            if isinstance(node, yaml.MappingNode):
                seen: dict = {}
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":
                        continue
                    key = self.construct_object(key_node, deep=True)
                    try:
                        hash(key)
                    except TypeError:
                        continue
                    line = key_node.start_mark.line + 1
                    if key in seen:
                        raise ConfigError(f"{self.source}: key {key!r} is given twice in one mapping (lines "
                                          f"{seen[key]} and {line}); keep one")
                    seen[key] = line
            return super().construct_mapping(node, deep=deep)

    return StrictLoader


def load_yaml(text: str, source: str = "YAML"):
    """The data of the YAML ``text`` (safe tags only); a key given twice in one mapping is a
    :class:`ConfigError` naming ``source`` and the key."""
    loader = _strict_loader()(text)
    loader.source = str(source)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_yaml(path: str | os.PathLike, what: str = "config file"):
    """The data of the YAML file at ``path``, read with :func:`read_text` and :func:`load_yaml`."""
    return load_yaml(read_text(path, what), f"{what} {path}")


def _config_paths(args: Sequence[str]) -> list[str]:
    paths = []
    for i, arg in enumerate(args):
        if arg in ("--config", "-c") and i + 1 < len(args):
            paths.append(args[i + 1])
        elif arg.startswith("--config="):
            paths.append(arg.partition("=")[2])
    return paths


def check_config_args(args: Sequence[str] | None) -> None:
    """Check every ``--config`` file of the command line ``args`` that exists: UTF-8, no key twice.
    Missing files and YAML syntax are left to the parser, which reports them."""
    import yaml

    if args is None or isinstance(args, (dict, str)):
        return
    for path in _config_paths([str(a) for a in args]):
        if not Path(path).is_file():
            continue
        try:
            read_yaml(path)
        except yaml.YAMLError:
            continue
