"""params.yaml -> typed, validated config objects.

`load_params(path, profile)` merges the named profile over the base sections and turns each
section into its frozen dataclass. Every key is checked: an unknown or mistyped key, a value of
the wrong type or out of the range declared in the dataclass field's metadata
(``min``/``max``/``choices``) stops with a one-line `ParamsError` naming the dotted key.

Stages never read YAML themselves; the package never reads params.yaml behind a stage's back.
"""
from __future__ import annotations

import dataclasses
import difflib
import json
import typing
from pathlib import Path
from typing import Any

import yaml

from socialwm.errors import PipelineError
from socialwm.schema import bound_problem

PROFILES = ("test", "default", "paper")


class ParamsError(PipelineError, ValueError):
    """A one-line, user-facing problem with params.yaml."""


def _section_types() -> dict[str, type]:
    """Section name -> dataclass (the table lives in `socialwm.sections`)."""
    from socialwm.sections import section_types

    return section_types()


def _deep_merge(base: dict, override: dict, where: str, profile: str = "", schema: Any = None) -> dict:
    """base with `profile`'s override merged in; a key the override adds must be a field of the
    schema (the section's dataclass at `where`), which `build` then checks with the base's keys."""
    out = dict(base)
    for key, value in override.items():
        fields = _fields(schema) if where else _section_types()
        if key not in base and (fields is None or key not in fields):
            _unknown(key, fields or base.keys(), where, profile)
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            out[key] = _deep_merge(base[key], value, f"{where}.{key}" if where else str(key), profile,
                                   fields.get(key) if fields else None)
        else:
            out[key] = value
    return out


def _fields(schema: Any) -> dict | None:
    """Field name -> type of a dataclass schema (None when it is not one)."""
    return typing.get_type_hints(schema) if dataclasses.is_dataclass(schema) else None


def _unknown(key: str, known, where: str, profile: str = ""):
    hint = difflib.get_close_matches(str(key), [str(k) for k in known], n=1)
    extra = f" (did you mean '{hint[0]}'?)" if hint else f" (known: {', '.join(map(str, known))})"
    name = f"{where}.{key}" if where else str(key)
    who = f"profile '{profile}' overrides unknown key" if profile else "unknown key"
    raise ParamsError(f"params.yaml: {who} '{name}'{extra}")


def _coerce(value: Any, typ: Any, key: str) -> Any:
    origin = typing.get_origin(typ)
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamsError(f"params.yaml: '{key}' must be a number, got {value!r}")
        return float(value)
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamsError(f"params.yaml: '{key}' must be an integer, got {value!r}")
        return value
    if typ is bool:
        if not isinstance(value, bool):
            raise ParamsError(f"params.yaml: '{key}' must be true or false, got {value!r}")
        return value
    if typ is str:
        if not isinstance(value, str):
            raise ParamsError(f"params.yaml: '{key}' must be a string, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ParamsError(f"params.yaml: '{key}' must be a list, got {value!r}")
        args = typing.get_args(typ)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif origin is list:
            args = (args[0] if args else Any,) * len(value)
        if len(args) != len(value):
            raise ParamsError(f"params.yaml: '{key}' must have {len(args)} items, got {value!r}")
        items = [_coerce(v, a, f"{key}[{i}]") if a is not Any else v for i, (v, a) in enumerate(zip(value, args))]
        return tuple(items) if origin is tuple else items
    if origin is typing.Union:  # Optional[X]
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, args[0], key)
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            raise ParamsError(f"params.yaml: '{key}' must be a mapping")
        return build(typ, value, key)
    return value


def build(cls: type, data: dict | None, where: str):
    """Build dataclass `cls` from a (partial) mapping, validating keys, types and ranges."""
    data = data or {}
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            _unknown(key, fields.keys(), where)
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        key = f"{where}.{name}"
        value = _coerce(data[name], hints[name], key)
        problem = bound_problem(f.metadata, value)
        if problem:
            raise ParamsError(f"params.yaml: '{key}' {problem}, got {value!r}")
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:  # __post_init__ cross-field checks
        raise ParamsError(f"params.yaml: '{where}': {err}") from None


def resolve_raw(path: str | Path, profile: str) -> dict:
    """The params mapping for `profile`: base sections with the profile's overrides merged in."""
    path = Path(path)
    if not path.exists():
        raise ParamsError(f"{path}: not found (run from the repository root)")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ParamsError(f"{path}: not valid YAML: {str(err).splitlines()[0]}") from None
    profiles = raw.pop("profiles", {}) or {}
    if profile not in profiles:
        raise ParamsError(f"params.yaml: unknown profile '{profile}' (choose one of {', '.join(profiles) or PROFILES})")
    known = _section_types()
    for section in raw:
        if section not in known:
            _unknown(section, known.keys(), "")
    merged = _deep_merge(raw, profiles[profile] or {}, "", profile)
    return merged


def load_params(path: str | Path = "params.yaml", profile: str = "default") -> dict[str, Any]:
    """Return {section name: frozen config dataclass} for `profile`."""
    merged = resolve_raw(path, profile)
    return {name: build(cls, merged.get(name), name) for name, cls in _section_types().items()}


def to_dict(cfg) -> dict:
    """Dataclass -> plain JSON-able dict (for stamps, manifests and reports)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))
