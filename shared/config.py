"""One config system for every section: dataclass <-> dict, strict, recursive; command-line overrides.

Every config section of the toolkit (``TrainConfig``, ``EnvConfig``,
``RewardConfig``, ``PPOConfig``, ``OptionsConfig``, ``HybridConfig``,
``MPCConfig``, ``CurriculumConfig``, ``CompareConfig``) is a plain dataclass
with a docstring under each field, as CleanRL's ``Args``. This module converts
any of them to JSON-ready dicts and back:

    data = config_to_dict(config)                  # nested dicts, tuples as lists
    config = config_from_dict(TrainConfig, data)   # unknown keys refused at any depth

and applies overrides written the same way on every command
(``arl train --set ppo.learning_rate=1e-3 env.difficulty=2``)::

    config = apply_overrides(config, ["ppo.learning_rate=1e-3", "env.difficulty=2"])

Errors are :class:`~arl.shared.errors.ToolkitError` with one line naming the
source, the dotted key and what is wrong.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from arl.shared.errors import ToolkitError
from arl.shared.files import read_text

T = TypeVar("T")


def _fields(cls) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls) if f.init and f.metadata.get("save", True)}


def config_to_dict(config: Any) -> dict[str, Any]:
    """A dataclass (recursively) as a JSON-ready dict; fields marked ``metadata={"save": False}`` are left out."""
    out: dict[str, Any] = {}
    for name in _fields(type(config)):
        out[name] = _plain(getattr(config, name))
    return out


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return config_to_dict(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _hints(cls) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # pragma: no cover - a forward reference that cannot be resolved
        return {f.name: f.type for f in dataclasses.fields(cls)}


#: the largest whole number a config field takes: numpy, torch and the seeders work in 64 bits
INT_LIMIT = 2**63 - 1


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:40]}... ({len(text)} characters)"


def _non_finite(value: Any) -> Any:
    """The first number in ``value`` (a list or dict at any depth) that is NaN or infinite (as a string:
    ``"nan"``, ``"inf"``) or a whole number beyond 64 bits (the number itself); None if there is none."""
    if isinstance(value, bool):
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else repr(value)
    if isinstance(value, int):
        return None if abs(value) <= INT_LIMIT else value
    items = value.values() if isinstance(value, dict) else value if isinstance(value, (list, tuple)) else ()
    for item in items:
        found = _non_finite(item)
        if found is not None:
            return found
    return None


def _convert(value: Any, hint: Any, source: str, key: str) -> Any:
    """``value`` (from JSON or the command line) as type ``hint``; dataclasses recurse.

    Numbers must be finite (no NaN, Infinity or ``1e400``, which JSON reads as
    infinity) and whole numbers within 64 bits, in every field, lists and
    free-form sections included: a NaN weight would train silently on NaN.
    """
    def bad(expected: str) -> ToolkitError:
        return ToolkitError(f"{source}: field {key!r} expects {expected}, got {_shown(value)}")

    if not dataclasses.is_dataclass(hint):
        found = _non_finite(value)
        if found is not None:
            if isinstance(found, str):
                raise ToolkitError(f"{source}: field {key!r} takes finite numbers only, got {found}")
            raise ToolkitError(f"{source}: field {key!r} takes whole numbers within +-(2^63 - 1), "
                               f"got {_shown(found)}")

    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [o for o in typing.get_args(hint) if o is not type(None)]
        if value is None and len(options) < len(typing.get_args(hint)):
            return None
        first: ToolkitError | None = None
        for option in options:
            try:
                return _convert(value, option, source, key)
            except ToolkitError as err:
                first = first or err
        raise first or bad("a value")
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if not isinstance(value, dict):
            raise bad(f"a section of {hint.__name__} fields")
        return _from_dict(hint, value, source, f"{key}.")
    if origin is tuple or hint is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad("a list")
        args = typing.get_args(hint)
        item = args[0] if args else Any
        return tuple(_convert(v, item, source, f"{key}[{i}]") for i, v in enumerate(value))
    if origin is list or hint is list:
        if not isinstance(value, (list, tuple)):
            raise bad("a list")
        return list(value)
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise bad("an object")
        return dict(value)
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise bad("true or false")
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
            raise bad("a whole number")
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise bad("a string")
        return value
    return value  # Any, or a type this module does not check


def _from_dict(cls, data: Any, source: str, prefix: str):
    if not isinstance(data, dict):
        raise ToolkitError(f"{source}: {prefix.rstrip('.') or 'the config'} must be an object of "
                           f"{cls.__name__} fields, got {type(data).__name__}")
    fields = _fields(cls)
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ToolkitError(f"{source}: unknown field {prefix + unknown[0]!r} ({cls.__name__} has: "
                           f"{', '.join(sorted(fields))})")
    hints = _hints(cls)
    kwargs = {name: _convert(value, hints.get(name, Any), source, prefix + name) for name, value in data.items()}
    try:
        return cls(**kwargs)
    except ToolkitError as err:
        raise ToolkitError(f"{source}: {prefix}{err}") from None
    except (TypeError, ValueError) as err:
        raise ToolkitError(f"{source}: {cls.__name__}: {err}") from None


def config_from_dict(cls: type[T], data: dict[str, Any], source: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys at any depth are refused with their dotted name.

    Missing keys take the field's default; ``source`` (a file name, ``--set``)
    starts every error message.
    """
    return _from_dict(cls, data, source, "")


def parse_value(text: str) -> Any:
    """A command-line value: JSON when it parses (numbers, true/false, null, lists), else the string."""
    try:
        return json.loads(text)
    except ValueError:   # not JSON, or a number of more than 4,300 digits (Python's int limit)
        return text


def apply_overrides(config: T, assignments: list[str] | None, where: str = "--set") -> T:
    """``config`` with ``KEY=VALUE`` assignments applied; ``KEY`` is dotted (``ppo.learning_rate``).

    The result is rebuilt through :func:`config_from_dict`, so an override is
    checked exactly like a config file (unknown key, wrong type, invalid value).
    """
    if not assignments:
        return config
    data = config_to_dict(config)
    for text in assignments:
        key, sep, raw = text.partition("=")
        if not sep or not key:
            raise ToolkitError(f"{where} {text!r}: expected KEY=VALUE, e.g. ppo.learning_rate=1e-3")
        node: Any = data
        parts = key.split(".")
        for depth, part in enumerate(parts[:-1]):
            if not isinstance(node, dict) or part not in node or not isinstance(node[part], dict):
                raise ToolkitError(f"{where} {text!r}: {'.'.join(parts[:depth + 1])!r} is not a config section")
            node = node[part]
        if parts[-1] not in node:
            raise ToolkitError(f"{where} {text!r}: unknown field {key!r}; known here: {', '.join(sorted(node))}")
        node[parts[-1]] = parse_value(raw)
    return config_from_dict(type(config), data, where)


def load_config_file(cls: type[T], path: str | Path) -> T:
    """A config saved as JSON (e.g. a run's ``config.json``); one-line errors name the file and key."""
    path = Path(path)
    try:
        text = read_text(path)   # a device, an oversized or non-UTF-8 file: one line
    except FileNotFoundError:
        raise ToolkitError(f"{path}: no such config file") from None
    except OSError as err:
        raise ToolkitError(f"{path}: cannot read ({err})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ToolkitError(f"{path}: not valid JSON (line {err.lineno}: {err.msg})") from None
    except (ValueError, RecursionError) as err:   # an integer of more than 4,300 digits, deep nesting
        raise ToolkitError(f"{path}: not usable JSON ({type(err).__name__})") from None
    return config_from_dict(cls, data, str(path))


class Section:
    """Mixin for config dataclasses: ``to_dict()`` and ``from_dict()`` through this module's one conversion."""

    def to_dict(self) -> dict[str, Any]:
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "config"):
        return config_from_dict(cls, data, source)


def require(condition: bool, field: str, problem: str) -> None:
    """Config validation in ``__post_init__``: a one-line error naming the field."""
    if not condition:
        raise ToolkitError(f"{field} {problem}")
