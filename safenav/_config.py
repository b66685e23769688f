"""Building the library's frozen config dataclasses from plain dicts (e.g. composed configuration)."""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any, TypeVar

T = TypeVar("T")


def check_keys(cls: type, values: dict[str, Any], what: str) -> None:
    """ValueError naming unknown keys and the valid ones, before anything is built."""
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown {what}(s) {unknown}; valid: {sorted(names)}")


def build(cls: type[T], values: dict[str, Any], what: str) -> T:
    """``cls(**values)`` after :func:`check_keys`; lists become tuples (config files give lists)."""
    check_keys(cls, values, what)
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def is_finite_number(value: Any) -> bool:
    """True for an int or float that is finite: not NaN, not +-inf, not a bool, not a string."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def require_finite(name: str, value: Any) -> None:
    """ValueError unless ``value`` is a finite number (see :func:`is_finite_number`)."""
    if not is_finite_number(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


def require_int(name: str, value: Any, minimum: int) -> None:
    """ValueError unless ``value`` is an integer (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
