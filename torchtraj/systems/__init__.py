"""Control systems: the Manutec r3 and small systems for tests.

A system is named by its class path (``torchtraj.systems.ManutecR3``, ``mypkg.MyArm``) and its
constructor arguments (:meth:`ControlSystem.config`); the short names of :data:`SYSTEMS` are
aliases of the built-in ones.
"""

from __future__ import annotations

from torchtraj.box import Box
from torchtraj.errors import ConfigError
from torchtraj.systems.base import ControlSystem
from torchtraj.systems.faithful import checked_config
from torchtraj.systems.manutec_r3 import ManutecR3
from torchtraj.systems.simple import CartPole, DoubleIntegrator, Pendulum
from torchtraj.validation import import_subclass

#: short aliases of the built-in systems (any class path works as well)
SYSTEMS: dict[str, type[ControlSystem]] = {
    "manutec_r3": ManutecR3,
    "double_integrator": DoubleIntegrator,
    "pendulum": Pendulum,
    "cartpole": CartPole,
}


def system_class(ref: str | type) -> type[ControlSystem]:
    """The system class named by an alias of :data:`SYSTEMS` or a class path ``"pkg.module.Class"``."""
    if isinstance(ref, type):
        if not issubclass(ref, ControlSystem):
            raise ConfigError(f"{ref.__name__} is not a ControlSystem")
        return ref
    if not isinstance(ref, str) or not ref:
        raise ConfigError(f"a system is named by an alias or a class path, got {ref!r}")
    if ref in SYSTEMS:
        return SYSTEMS[ref]
    if "." not in ref:
        raise ConfigError(f"unknown system {ref!r}: give a class path (e.g. 'mypkg.MyArm') or one of the "
                          f"aliases {sorted(SYSTEMS)}")
    return import_subclass(ref, ControlSystem, ConfigError)


def make_system(ref: str | type, **kwargs) -> ControlSystem:
    """Build a system from an alias or a class path (e.g. ``make_system("manutec_r3", load_mass=5)``,
    ``make_system("mypkg.MyArm")``)."""
    return system_class(ref)(**kwargs)


def system_path(system: ControlSystem | type) -> str:
    """The class path that rebuilds ``system`` (public ``torchtraj.systems.X`` for the built-in ones)."""
    cls = system if isinstance(system, type) else type(system)
    if cls in SYSTEMS.values():
        return f"torchtraj.systems.{cls.__name__}"
    return f"{cls.__module__}.{cls.__qualname__}"


def system_name(system: ControlSystem) -> str:
    """A name that rebuilds ``system`` with :func:`make_system`: its alias if it is a built-in one
    (so that the fingerprints of existing runs stay the same), else its class path."""
    for name, cls in SYSTEMS.items():
        if type(system) is cls:
            return name
    return system_path(system)


def system_spec(system: ControlSystem) -> dict:
    """``{"class_path": ..., "init_args": ...}`` of ``system`` (plain data, JSON-ready); refuses a system
    whose ``config()`` would not rebuild it (:func:`~torchtraj.systems.faithful.checked_config`)."""
    from torchtraj.validation import jsonable

    return {"class_path": system_path(system), "init_args": jsonable(checked_config(system))}


def as_system(value, **kwargs) -> ControlSystem:
    """A system from an instance, an alias or class path (with ``kwargs`` as constructor arguments),
    or a ``{"class_path", "init_args"}`` dict."""
    if isinstance(value, ControlSystem):
        if kwargs:
            raise ConfigError("system arguments given together with a system instance")
        return value
    if isinstance(value, dict):
        if set(value) - {"class_path", "init_args"} or "class_path" not in value:
            raise ConfigError(f"a system dict has keys class_path and init_args, got {sorted(value)}")
        return make_system(value["class_path"], **{**dict(value.get("init_args") or {}), **kwargs})
    return make_system(value, **kwargs)


__all__ = ["Box", "CartPole", "ControlSystem", "DoubleIntegrator", "ManutecR3", "Pendulum",
           "SYSTEMS", "as_system", "checked_config", "make_system", "system_class", "system_name", "system_path",
           "system_spec"]
