"""IPOPT options checked where they are given: IPOPT itself judges each one on a one-variable
problem (milliseconds), so a misspelt name, a value out of range or of the wrong type is a
:class:`~torchtraj.errors.ConfigError` naming the option before any run directory or store is
written, not a failed solve later."""

from __future__ import annotations

import re

from torchtraj.errors import ConfigError

__all__ = ["check_ipopt_options"]

#: CasADi's messages for a refused option, and what they say
_REASONS = (
    (re.compile(r"No such IPOPT option"), "IPOPT has no option of this name"),
    (re.compile(r"Invalid options were detected"), "{value!r} is not a valid setting of this IPOPT option "
                                                   "(IPOPT printed the valid ones above)"),
    (re.compile(r"type mismatch|is_(int|double|string)"), "{value!r} has the wrong type for this IPOPT option"),
)


def _reason(message: str, value) -> str:
    for pattern, reason in _REASONS:
        if pattern.search(message):
            return reason.format(value=value)
    lines = [line.strip() for line in message.splitlines() if line.strip()]
    return f"IPOPT refuses {value!r} ({lines[-1] if lines else 'no reason given'})"


def check_ipopt_options(options: dict | None, name: str = "ipopt_options") -> dict:
    """``options`` as a dict if IPOPT accepts every one of them; else a :class:`ConfigError`
    ``"<name>.<option>: <why>"`` (no such option, a value out of range, the wrong type)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ConfigError(f"{name} must be a mapping of IPOPT option names to values, got {options!r}")
    import casadi as ca

    x = ca.MX.sym("x")
    for key, value in options.items():
        if not isinstance(key, str) or isinstance(value, (dict, list, tuple, set)) or value is None:
            raise ConfigError(f"{name}.{key}: IPOPT options take a number or a string, got {value!r}")
        try:
            ca.nlpsol("ipopt_option_check", "ipopt", {"x": x, "f": x * x},
                      {"ipopt": {"print_level": 0, "sb": "yes", key: value}, "print_time": False})
        except RuntimeError as exc:
            raise ConfigError(f"{name}.{key}: {_reason(str(exc), value)}") from None
    return dict(options)
