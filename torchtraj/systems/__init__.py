"""Control systems: the Manutec r3 and small systems for tests, with a name registry."""

from torchtraj.box import Box
from torchtraj.errors import ConfigError
from torchtraj.systems.base import ControlSystem
from torchtraj.systems.manutec_r3 import ManutecR3
from torchtraj.systems.simple import CartPole, DoubleIntegrator, Pendulum

#: name -> class, for configs and for rebuilding a system inside worker processes
SYSTEMS: dict[str, type[ControlSystem]] = {
    "manutec_r3": ManutecR3,
    "double_integrator": DoubleIntegrator,
    "pendulum": Pendulum,
    "cartpole": CartPole,
}


def make_system(name: str, **kwargs) -> ControlSystem:
    """Build a registered system by name (e.g. ``make_system("manutec_r3", load_mass=5)``)."""
    try:
        cls = SYSTEMS[name]
    except KeyError:
        raise ConfigError(f"unknown system {name!r}; registered: {sorted(SYSTEMS)}") from None
    return cls(**kwargs)


def system_name(system: ControlSystem) -> str:
    """Registry name of a system instance (inverse of :func:`make_system`)."""
    for name, cls in SYSTEMS.items():
        if type(system) is cls:
            return name
    raise ConfigError(f"{type(system).__name__} is not registered in torchtraj.systems.SYSTEMS")


__all__ = ["Box", "CartPole", "ControlSystem", "DoubleIntegrator", "ManutecR3", "Pendulum",
           "SYSTEMS", "make_system", "system_name"]
