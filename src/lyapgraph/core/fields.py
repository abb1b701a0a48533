"""The checks every options group shares: fields with their ranges, and the builder that
validates a plain mapping into a frozen dataclass with errors that name the key.

The systems (:mod:`lyapgraph.systems`) declare their parameters with :func:`option` and are
built by :func:`build`, as :mod:`lyapgraph.core.params` builds every other group.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import typing
from dataclasses import field
from typing import Any, Callable, Mapping

MAX_SEED = 2 ** 32 - 1   # seeds are unsigned 32-bit, as numpy's and SB3's generators take them


class ParamsError(ValueError):
    """A parameter is missing, unknown, malformed or out of range. The message names the key."""


def option(doc: str, lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
           choices: tuple[str, ...] | None = None,
           parse: Callable[[str, Any], Any] | None = None, **kw: Any) -> Any:
    """A dataclass field carrying its doc, its allowed range, for strings its choices, and
    for a value of its own shape the ``parse(key, value)`` that checks and converts it."""
    return field(metadata={"doc": doc, "lo": lo, "hi": hi, "open_lo": open_lo,
                           "choices": choices, "parse": parse}, **kw)


def show(value: Any, limit: int = 60) -> str:
    """A value as an error message quotes it: plain numbers, at most ``limit`` characters."""
    if isinstance(value, float) or type(value).__module__ == "numpy":
        try:
            text = f"{float(value):g}"
        except (TypeError, ValueError):
            text = repr(value)
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(show(v, limit) for v in value[:8]) + (
            ", ...]" if len(value) > 8 else "]")
    else:
        text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def key_name(name: Any) -> str:
    """A key as an error message names it: plain text, at most 40 characters."""
    text = str(name)
    return text if len(text) <= 40 else text[:37] + "..."


def check_number(key: str, value: Any, tp: type, meta: Mapping[str, Any]) -> Any:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f"{key}: expected a number, got {show(value)}")
    if not math.isfinite(value):
        raise ParamsError(f"{key}: must be finite, got {show(value)}")
    if tp is int:
        if float(value) != int(value):
            raise ParamsError(f"{key}: expected an integer, got {show(value)}")
        value = int(value)
    else:
        value = float(value)
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (value < lo or (meta.get("open_lo") and value == lo)):
        op = ">" if meta.get("open_lo") else ">="
        raise ParamsError(f"{key}: must be {op} {show(lo)}, got {show(value)}")
    if hi is not None and value > hi:
        raise ParamsError(f"{key}: must be <= {show(hi)}, got {show(value)}")
    return value


def field_range(cls: type, name: str) -> tuple[float | None, float | None, bool]:
    """(lo, hi, open_lo) of a numeric field, as validation applies it."""
    m = {f.name: f.metadata for f in dataclasses.fields(cls)}[name]
    return m.get("lo"), m.get("hi"), bool(m.get("open_lo"))


def build(cls: type, data: Any, prefix: str) -> Any:
    """Build dataclass ``cls`` from ``data``, checking every field; errors name the key."""
    if not isinstance(data, Mapping):
        raise ParamsError(f"{prefix}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(map(str, data)) - names)
    if unknown:
        raise ParamsError(f"{prefix}.{key_name(unknown[0])}: unknown key (allowed: "
                          f"{', '.join(sorted(names))})")
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}"
        if f.name not in data:
            raise ParamsError(f"{key}: missing")
        value, tp = data[f.name], hints[f.name]
        if f.metadata.get("parse") is not None:
            out[f.name] = f.metadata["parse"](key, value)
        elif dataclasses.is_dataclass(tp):
            out[f.name] = build(tp, value, key)
        elif tp is bool:
            if not isinstance(value, bool):
                raise ParamsError(f"{key}: expected true or false, got {show(value)}")
            out[f.name] = value
        elif tp in (int, float):
            out[f.name] = check_number(key, value, tp, f.metadata)
        elif tp is str:
            choices = f.metadata.get("choices")
            if not isinstance(value, str) or (choices and value not in choices):
                raise ParamsError(f"{key}: expected one of {', '.join(choices or ())}, got "
                                  f"{show(value)}")
            out[f.name] = value
        elif f.name in ("pi_arch", "vf_arch", "hidden"):
            if not isinstance(value, list) or not value:
                raise ParamsError(f"{key}: expected a non-empty list of layer widths")
            if len(value) > 16:
                raise ParamsError(f"{key}: at most 16 hidden layers, got {len(value)}")
            out[f.name] = tuple(check_number(f"{key}[{i}]", v, int, {"lo": 1, "hi": 4096})
                                for i, v in enumerate(value))
        elif tp == tuple[float, float]:
            out[f.name] = point(key, value, 2)
        elif tp == tuple[float, ...]:
            if not isinstance(value, list) or not 1 <= len(value) <= 64:
                raise ParamsError(f"{key}: expected a list of 1 to 64 numbers")
            out[f.name] = tuple(check_number(f"{key}[{i}]", v, float, f.metadata)
                                for i, v in enumerate(value))
        else:  # pragma: no cover - a field type this loader does not know is a bug here
            raise TypeError(f"no loader for {key} of type {tp}")
    return cls(**out)


def point(key: str, value: Any, dim: int) -> tuple[float, ...]:
    """A state of ``dim`` coordinates, each a finite number within +-1e3."""
    if not isinstance(value, list) or len(value) != dim:
        names = ", ".join(f"x{i + 1}" for i in range(dim))
        raise ParamsError(f"{key}: expected a point [{names}], got {show(value)}")
    return tuple(check_number(f"{key}[{i}]", v, float, {"lo": -1e3, "hi": 1e3})
                 for i, v in enumerate(value))


def digest(*objs: Any) -> str:
    """A short stable hash of dataclasses / plain values (keys the node cache). A value with
    ``key_fields()`` (a system) is hashed as what that returns."""
    def plain(o: Any) -> Any:
        if hasattr(o, "key_fields"):           # a system: what names it in a key
            return plain(o.key_fields())
        if dataclasses.is_dataclass(o) and not isinstance(o, type):
            return {k: plain(v) for k, v in dataclasses.asdict(o).items()}
        if isinstance(o, (list, tuple)):
            return [plain(v) for v in o]
        if isinstance(o, dict):
            return {str(k): plain(v) for k, v in o.items()}
        if isinstance(o, float):
            return repr(o)
        return o
    blob = json.dumps([plain(o) for o in objs], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
