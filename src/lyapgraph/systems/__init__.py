"""The registered systems, and the one place a system is chosen by name.

``params.yaml`` says ``system: {name: <registered name>, ...its parameters}``;
:func:`build_system` validates the parameters as every options group is validated and returns
the system value the rest of the kit is written against (:class:`System`). A new system is
one module defining a :class:`System` subclass and one :func:`register` call. A module outside
this package is imported before a system is looked up when ``$LYAPGRAPH_SYSTEMS`` names it
(comma-separated module names) or a ``lyapgraph.systems`` entry point of an installed
distribution does.
"""

from __future__ import annotations

import functools
import importlib
import os
from importlib.metadata import entry_points
from typing import Any, Mapping

from ..core.fields import ParamsError, build, show
from .base import System, ball_volume, grid, obstacle_distance, sample_shell, sphere_directions
from .paper import GaussianField
from .pendulum import Pendulum
from .robot import InertialRobot

REGISTRY: dict[str, type[System]] = {}


def register(cls: type[System]) -> type[System]:
    """Add a system class under its ``name`` (the class is returned, so this decorates)."""
    if cls.name in REGISTRY and REGISTRY[cls.name] is not cls:
        raise ValueError(f"a system named {cls.name!r} is registered already")
    REGISTRY[cls.name] = cls
    return cls


register(GaussianField)
register(Pendulum)
register(InertialRobot)


def load_plugins() -> None:
    """Import the modules that register systems from outside the package: those named in
    ``$LYAPGRAPH_SYSTEMS`` and the ``lyapgraph.systems`` entry points (each once)."""
    names = [n.strip() for n in os.environ.get("LYAPGRAPH_SYSTEMS", "").split(",") if n.strip()]
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as err:
            raise ParamsError(f"LYAPGRAPH_SYSTEMS: cannot import {name!r} ({err})") from None
    _load_entry_points()


@functools.cache
def _load_entry_points() -> None:
    """The installed distributions' ``lyapgraph.systems`` entry points, loaded once a process
    (scanning every distribution's metadata is the slow part of a params load)."""
    for ep in entry_points(group="lyapgraph.systems"):
        ep.load()


def build_system(data: Any, prefix: str = "system") -> System:
    """The system ``data`` names (``name``: a registered system), its parameters checked."""
    load_plugins()
    if not isinstance(data, Mapping):
        raise ParamsError(f"{prefix}: expected a mapping with a name and its parameters")
    name = data.get("name")
    if name not in REGISTRY:
        raise ParamsError(f"{prefix}.name: expected one of {', '.join(sorted(REGISTRY))}, got "
                          f"{show(name)}")
    return build(REGISTRY[name], {k: v for k, v in data.items() if k != "name"}, prefix)


__all__ = ["REGISTRY", "System", "ball_volume", "build_system", "grid", "load_plugins",
           "obstacle_distance",
           "register", "sample_shell", "sphere_directions"]
