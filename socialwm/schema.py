"""Field bounds and their checks, shared by every config dataclass; imports nothing but the standard library.

A config field declares its range in ``field(metadata=...)``: ``min``, ``max`` or ``choices``. The
params loader (`socialwm.config`) validates YAML values against it, and each dataclass's
``__post_init__`` calls `check_bounds` so a config built directly in Python is checked the same way.
"""
from __future__ import annotations

from dataclasses import fields


def bound_problem(meta, value) -> str | None:
    """What is wrong with `value` under a field's metadata bounds (min/max/choices), or None."""
    if "choices" in meta and value not in meta["choices"]:
        return f"must be one of {list(meta['choices'])}"
    if "min" in meta and value is not None and value < meta["min"]:
        return f"must be >= {meta['min']}"
    if "max" in meta and value is not None and value > meta["max"]:
        return f"must be <= {meta['max']}"
    return None


def check_bounds(cfg) -> None:
    """Raise ValueError naming the first field of a dataclass outside its metadata bounds."""
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        problem = bound_problem(f.metadata, value)
        if problem:
            raise ValueError(f"{type(cfg).__name__}.{f.name}={value!r}: {problem}")
