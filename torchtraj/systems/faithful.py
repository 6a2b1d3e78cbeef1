"""A system's ``config()``, refused where it cannot rebuild the system.

A system is recorded (``run.json``, a run's fingerprint, an evaluation's summary) and sent to worker
processes as its class path plus :meth:`~torchtraj.systems.ControlSystem.config`, and rebuilt there as
``type(system)(**config)``.  :func:`checked_config` returns that config after checking that the
rebuild keeps every init argument: each one is in the config, or the system holds its default under
the argument's name (how the built-in systems leave out settings at their defaults); the config names
no argument ``__init__`` does not take.  Otherwise it raises :class:`UnfaithfulConfigError`, so a system
with init arguments and the default ``config()`` (``{}``) is refused instead of silently rebuilt with
its defaults.
"""

from __future__ import annotations

import inspect

from torchtraj.errors import UnfaithfulConfigError
from torchtraj.validation import jsonable

_MISSING = object()


def init_parameters(cls: type) -> tuple[dict[str, inspect.Parameter], bool]:
    """The named parameters of ``cls.__init__`` (without ``self``) and whether it takes ``**kwargs``."""
    if cls.__init__ is object.__init__:
        return {}, False
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    named = {p.name: p for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    return named, any(p.kind is p.VAR_KEYWORD for p in params)


def _same(a, b) -> bool:
    try:
        return bool(jsonable(a) == jsonable(b))
    except Exception:  # values that do not compare plainly are not known to be equal
        return False


def checked_config(system) -> dict:
    """``system.config()`` if ``type(system)(**config)`` rebuilds ``system``; else :class:`UnfaithfulConfigError`."""
    cls = type(system)
    config = system.config()
    fix = (f"; write {cls.__name__}.config() to return every init argument (it rebuilds the system as "
           f"{cls.__name__}(**config) in worker processes and from run.json)")
    if not isinstance(config, dict) or not all(isinstance(k, str) for k in config):
        raise UnfaithfulConfigError(f"{cls.__name__}.config() must return a dict of init arguments by name, "
                                    f"got {config!r}")
    params, var_kw = init_parameters(cls)
    unknown = sorted(set(config) - set(params))
    if unknown and not var_kw:
        raise UnfaithfulConfigError(f"{cls.__name__}.config() returns {unknown}, which {cls.__name__}.__init__ "
                                    f"does not take{fix}")
    for name, param in params.items():
        if name in config:
            continue
        if param.default is param.empty:
            raise UnfaithfulConfigError(f"{cls.__name__}.config() leaves out the required init argument "
                                        f"{name!r}{fix}")
        held = vars(system).get(name, _MISSING)
        if held is _MISSING or not _same(held, param.default):
            what = "is not held under that name" if held is _MISSING else f"is {held!r}"
            raise UnfaithfulConfigError(f"{cls.__name__}.config() leaves out the init argument {name!r} (default "
                                        f"{param.default!r}; the system's {name} {what}): it would be rebuilt "
                                        f"with the default{fix}")
    return config
