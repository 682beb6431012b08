"""The override engine of :class:`~jaxvis.training.config.RunConfig` (and any frozen
dataclass config): values coerced by the field's annotation, nested overrides applied one
``dataclasses.replace`` per level (so each config's ``__post_init__`` validates), layers
merged, and the overrides read from a YAML/TOML file or a ``--set key.path=value`` string.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NoReturn

import yaml


def _type_name(annotation: Any) -> str:
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def _fail_type(key: str, annotation: Any, value: Any) -> NoReturn:
    raise ValueError(f"{key}: expected {_type_name(annotation)}, got {value!r}")


def coerce_value(key: str, annotation: Any, value: Any) -> Any:
    """``value`` converted to the field type ``annotation``, or ValueError naming ``key``.

    Accepts exact types only (no bool for int, no int for bool, lists for tuples), plus an
    int or a numeric string for a float: PyYAML reads ``1e-3`` (no dot) as a string.
    """
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is types.UnionType or origin is typing.Union:
        # Only ``X | None`` occurs among the config fields.
        (inner,) = [a for a in args if a is not type(None)]
        if value is None and type(None) in args:
            return None
        return coerce_value(key, inner, value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            _fail_type(key, annotation, value)
        return tuple(coerce_value(f"{key}[{i}]", args[0], v) for i, v in enumerate(value))
    if annotation is float:
        return _coerce_float(key, value)
    if annotation in (int, bool, str) and type(value) is annotation:
        return value
    _fail_type(key, annotation, value)


def _coerce_float(key: str, value: Any) -> float:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    _fail_type(key, float, value)


def apply_overrides(config: Any, overrides: Mapping[str, Any], prefix: str = "RunConfig") -> Any:
    """``config`` (a frozen dataclass) with the nested ``overrides`` applied, one
    ``dataclasses.replace`` per dataclass level so its ``__post_init__`` validates.

    Raises:
        ValueError: an unknown key (naming it and the allowed ones), a wrong type, or a value
            the config's own validation rejects.
    """
    if not isinstance(overrides, Mapping):
        raise ValueError(f"{prefix}: expected a mapping of field names, got {overrides!r}")
    hints = typing.get_type_hints(type(config))
    changes = {}
    # Scalars first, so a bad top-level value is named before a nested config trips on it.
    nested_last = sorted(overrides.items(), key=lambda item: isinstance(item[1], Mapping))
    for name, value in nested_last:
        key = f"{prefix}.{name}"
        if name not in hints:
            raise ValueError(f"unknown key {key!r}; allowed: {', '.join(hints)}")
        current, optional = getattr(config, name), _optional_dataclass(hints[name])
        if value is None and optional is not None:
            changes[name] = None  # an optional nested config turned off
        elif dataclasses.is_dataclass(current):
            changes[name] = apply_overrides(current, value, key)
        elif optional is not None:
            changes[name] = new_config(optional, value, key)
        else:
            changes[name] = coerce_value(key, hints[name], value)
    return dataclasses.replace(config, **changes)


def _optional_dataclass(annotation: Any) -> type | None:
    """``X`` of an ``X | None`` annotation whose ``X`` is a dataclass, else None."""
    if typing.get_origin(annotation) not in (types.UnionType, typing.Union):
        return None
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    return args[0] if len(args) == 1 and dataclasses.is_dataclass(args[0]) else None


def new_config(cls: type, overrides: Mapping[str, Any], prefix: str) -> Any:
    """A ``cls`` (a frozen dataclass) built from ``overrides`` alone, which must give its
    fields without a default: how an optional nested config that is None gets turned on.

    Raises:
        ValueError: as :func:`apply_overrides`, or a required field missing (naming it).
    """
    if not isinstance(overrides, Mapping):
        raise ValueError(f"{prefix}: expected a mapping of field names, got {overrides!r}")
    unset = dataclasses.MISSING
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is unset and f.default_factory is unset]  # fmt: skip
    missing = [name for name in required if name not in overrides]
    if missing:
        raise ValueError(
            f"{prefix}.{missing[0]} is required: {prefix} is None (off), and "
            f"{sorted(overrides)} alone do not say which one to turn on"
        )
    hints = typing.get_type_hints(cls)
    first = {n: coerce_value(f"{prefix}.{n}", hints[n], overrides[n]) for n in required}
    rest = {k: v for k, v in overrides.items() if k not in required}
    return apply_overrides(cls(**first), rest, prefix)


def merge_overrides(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of nested dicts; later layers win, mappings merge key by key."""
    merged: dict[str, Any] = {}
    for layer in layers:
        for name, value in layer.items():
            if isinstance(value, Mapping) and isinstance(merged.get(name), Mapping):
                merged[name] = merge_overrides(merged[name], value)
            else:
                merged[name] = dict(value) if isinstance(value, Mapping) else value
    return merged


def load_override_file(path: str | Path) -> dict[str, Any]:
    """The nested overrides in a ``.yaml``/``.yml`` (safe_load) or ``.toml`` file.

    Raises:
        ValueError: unknown suffix, unreadable file, malformed content or a non-mapping top.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".yaml", ".yml", ".toml"):
        raise ValueError(
            f"config file {str(path)!r}: suffix {suffix!r}; allowed: .yaml, .yml, .toml"
        )
    try:
        text = path.read_text()
        data = tomllib.loads(text) if suffix == ".toml" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, tomllib.TOMLDecodeError) as error:
        raise ValueError(f"config file {str(path)!r} could not be read: {error}") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"config file {str(path)!r}: expected a mapping at the top, got {data!r}")
    return data


def parse_set_override(text: str) -> dict[str, Any]:
    """``'agent.network.attention=luong'`` -> ``{'agent': {'network': {'attention': 'luong'}}}``.

    The value is read as a YAML scalar or flow list (``3``, ``1.0e-3``, ``true``, ``[16, 32]``).
    """
    return dotted_override(*split_set_override(text))


def split_set_override(text: str) -> tuple[str, Any]:
    """``'agent.gamma=0.9'`` -> ``('agent.gamma', 0.9)``: the value read as YAML."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not all(key.split(".")):
        raise ValueError(f"--set {text!r}: expected key.path=value, e.g. agent.gamma=0.99")
    try:
        return key, yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise ValueError(f"--set {text!r}: the value is not valid YAML: {error}") from error


def dotted_override(key: str, value: Any) -> dict[str, Any]:
    """``('agent.network.arch', 2)`` -> ``{'agent': {'network': {'arch': 2}}}``."""
    nested: dict[str, Any] = {}
    for part in reversed(key.split(".")):
        nested = {part: nested or value}
    return nested
