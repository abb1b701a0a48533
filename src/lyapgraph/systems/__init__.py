"""The registered systems, and the one place a system is chosen by name.

``params.yaml`` says ``system: {name: <registered name>, ...its parameters}``;
:func:`build_system` validates the parameters as every options group is validated and returns
the system value the rest of the kit is written against (:class:`System`). A new system is
one module defining a :class:`System` subclass and one :func:`register` call.
"""

from __future__ import annotations

from typing import Any, Mapping

from ..core.fields import ParamsError, build, show
from .base import (System, ball_volume, grid, obstacle_distance, sample_shell,
                   sphere_directions)
from .paper import GaussianField

REGISTRY: dict[str, type[System]] = {}


def register(cls: type[System]) -> type[System]:
    """Add a system class under its ``name`` (the class is returned, so this decorates)."""
    if cls.name in REGISTRY and REGISTRY[cls.name] is not cls:
        raise ValueError(f"a system named {cls.name!r} is registered already")
    REGISTRY[cls.name] = cls
    return cls


register(GaussianField)


def build_system(data: Any, prefix: str = "system") -> System:
    """The system ``data`` names (``name``: a registered system), its parameters checked."""
    if not isinstance(data, Mapping):
        raise ParamsError(f"{prefix}: expected a mapping with a name and its parameters")
    name = data.get("name")
    if name not in REGISTRY:
        raise ParamsError(f"{prefix}.name: expected one of {', '.join(sorted(REGISTRY))}, got "
                          f"{show(name)}")
    return build(REGISTRY[name], {k: v for k, v in data.items() if k != "name"}, prefix)


__all__ = ["REGISTRY", "System", "ball_volume", "build_system", "grid", "obstacle_distance",
           "register", "sample_shell", "sphere_directions"]
