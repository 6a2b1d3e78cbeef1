"""A strategy's settings as plain data: what a run's fingerprint and ``run.json`` record of it.

:class:`Configured` (a base of :class:`~torchtraj.strategies.Strategy`) gives every strategy

- ``config()``: the init arguments that rebuild it, ``type(s)(**s.config())``.  A dataclass
  strategy's are its init fields (their current values); any other strategy's are the arguments
  it was built with, captured when it is created (defaults filled in).  Settings, not state:
  what a strategy learns while it runs belongs in ``state_dict()``;
- ``spec()``: ``{"class_path": ..., "init_args": config()}`` in plain data (numbers, strings,
  lists, dicts; a nested strategy as its own spec).

A setting that is not plain data (a function, an arbitrary object) raises
:class:`~torchtraj.errors.UnfaithfulConfigError`: no record could tell two such runs apart.  A
strategy then defines its own ``config()`` returning plain data.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys

import numpy as np

from torchtraj.errors import UnfaithfulConfigError

_INIT_ARGS = "_init_args"


def _signature(cls: type) -> inspect.Signature | None:
    """The signature of ``cls.__init__`` without ``self`` (None for ``object.__init__``)."""
    if cls.__init__ is object.__init__:
        return None
    sig = inspect.signature(cls.__init__)
    return sig.replace(parameters=list(sig.parameters.values())[1:])


def _dataclass_init(cls: type) -> bool:
    """Whether ``cls.__init__`` is the dataclass one (takes exactly the init fields)."""
    sig = _signature(cls)
    if not dataclasses.is_dataclass(cls) or sig is None:
        return False
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    return list(sig.parameters) == names


def plain(value, where: str):
    """``value`` as plain data; a nested :class:`Configured` as its spec; otherwise refused."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return value.item() if isinstance(value, np.generic) else value
    if isinstance(value, np.ndarray):
        return plain(value.tolist(), where)
    if isinstance(value, (list, tuple)):
        return [plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {k: plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, Configured):
        return value.spec()
    raise UnfaithfulConfigError(
        f"{where} is a {type(value).__name__} ({value!r:.60}), not plain data, so a run's fingerprint and run.json "
        "cannot record it: give the class a config() that returns its settings as numbers, strings, lists and "
        "dicts (rebuilding it with type(s)(**config))")


class Configured:
    """Objects whose settings are their init arguments (see the module docstring)."""

    #: the package whose exports are named by their public path (``torchtraj.strategies.HaltonStrategy``)
    _public_package: str | None = None

    def __new__(cls, *args, **kwargs):
        self = super().__new__(cls)
        sig = _signature(cls)
        if sig is None:
            if args or kwargs:
                raise TypeError(f"{cls.__name__}() takes no arguments")
            self.__dict__[_INIT_ARGS] = {}
            return self
        try:
            bound = sig.bind(*args, **kwargs)
        except TypeError:  # a copy or an unpickling (no arguments), or a wrong call that __init__ reports
            return self
        bound.apply_defaults()
        self.__dict__[_INIT_ARGS] = dict(bound.arguments)
        return self

    def config(self) -> dict:
        """The init arguments that rebuild this object, as plain data (``type(self)(**config())``)."""
        cls = type(self)
        if _dataclass_init(cls):
            values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        else:
            values = self.__dict__.get(_INIT_ARGS)
            if values is None:
                raise UnfaithfulConfigError(f"{cls.__name__} was not built by calling the class, so its init "
                                            f"arguments are unknown: give {cls.__name__} a config()")
            values = dict(values)
            params = _signature(cls).parameters if values else {}
            for name, param in params.items():
                if param.kind is param.VAR_KEYWORD:
                    values.update(values.pop(name))
                elif param.kind is param.VAR_POSITIONAL and values.pop(name):
                    raise UnfaithfulConfigError(f"{cls.__name__} was built with positional *{name}, which a "
                                                f"config of named arguments cannot hold: give it a config()")
        return {k: plain(v, f"{cls.__name__}.{k}") for k, v in values.items()}

    def spec(self) -> dict:
        """``{"class_path": ..., "init_args": config()}`` in plain data (JSON-ready)."""
        return {"class_path": class_path(type(self)),
                "init_args": plain(self.config(), f"{type(self).__name__}.config()")}


def class_path(cls: type) -> str:
    """``package.Name`` for a class its public package exports, else ``module.QualName``."""
    package = sys.modules.get(cls._public_package or "")
    if package is not None and getattr(package, cls.__name__, None) is cls:
        return f"{cls._public_package}.{cls.__name__}"
    return f"{cls.__module__}.{cls.__qualname__}"
