"""Loading frozen dataclass configs from TOML/YAML files or dicts, strictly."""

from __future__ import annotations

import dataclasses
import functools
import numbers
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml

from adafuse.errors import ConfigError

T = TypeVar("T")


# ---- strict types and declared ranges, checked whenever a config is built ------------------------------------------

@dataclasses.dataclass(frozen=True)
class Limit:
    """Allowed values of a config field (of each element for a tuple field; None passes): bounds and choices."""

    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple | None = None

    def problem(self, v: Any) -> str | None:
        """Why ``v`` is not allowed, or None."""
        if self.choices is not None:
            return None if v in self.choices else f"must be one of {list(self.choices)}"
        checks = ((self.gt, lambda b: v > b, ">"), (self.ge, lambda b: v >= b, ">="),
                  (self.lt, lambda b: v < b, "<"), (self.le, lambda b: v <= b, "<="))
        for bound, ok, op in checks:
            if bound is not None and not ok(bound):
                return f"must be {op} {bound:g}"
        return None


def limit(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING, gt: float | None = None,
          ge: float | None = None, lt: float | None = None, le: float | None = None,
          choices: tuple | None = None) -> Any:
    """A dataclass field with a declared range: ``radius: float = limit(2.0, gt=0)``."""
    meta = {"limit": Limit(gt, ge, lt, le, tuple(choices) if choices is not None else None)}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_ok(value: Any, hint: Any) -> bool:
    """Strict: a string is not a float, a bool is not an int (numpy scalars are numbers)."""
    origin = typing.get_origin(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if origin in (tuple, list):
        if not isinstance(value, (tuple, list)):
            return False
        args = typing.get_args(hint)
        if origin is tuple and args and args[-1] is not Ellipsis:
            return len(value) == len(args) and all(_type_ok(v, a) for v, a in zip(value, args))
        return all(_type_ok(v, args[0]) for v in value) if args else True
    if hint is bool:
        return isinstance(value, (bool, np.bool_))
    if hint is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if hint is float:
        return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    if isinstance(hint, type):
        return isinstance(value, hint)
    return True


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def check_fields(cfg: Any) -> None:
    """Raise ``ConfigError`` naming the first field of the dataclass ``cfg`` of a wrong type or out of range."""
    cls = type(cfg)
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        hint = _hints(cls)[f.name]
        where = f"{cls.__name__}.{f.name}"
        if not _type_ok(value, hint):
            raise ConfigError(f"{where}: expected {_hint_name(hint)}, got {value!r}")
        items = value if isinstance(value, (tuple, list)) else (value,)
        if any(isinstance(v, numbers.Real) and not np.isfinite(v) for v in items):
            raise ConfigError(f"{where} must be finite, got {value!r}")  # TOML's nan/inf: NaN cameras or losses
        lim = f.metadata.get("limit")
        if lim is None or value is None:
            continue
        for v in (value if isinstance(value, (tuple, list)) else (value,)):
            why = lim.problem(v)
            if why:
                raise ConfigError(f"{where} {why}, got {value!r}")


def check_order(cfg: Any, *names: str) -> None:
    """Each (min, max) tuple field named must have min <= max."""
    for name in names:
        lo, hi = getattr(cfg, name)
        if lo > hi:
            raise ConfigError(f"{type(cfg).__name__}.{name} must be (min, max) with min <= max, got {(lo, hi)!r}")


def _hint_name(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


class Checked:
    """Mixin of the frozen config dataclasses: types and ``limit`` ranges are checked whenever one is built
    (``Cls(...)``, ``dataclasses.replace``, ``load_config``). A class with more rules overrides ``__post_init__``
    and calls ``super().__post_init__()`` first."""

    def __post_init__(self) -> None:
        check_fields(self)


def _convert(value: Any, hint: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table for {hint.__name__}, got {type(value).__name__}")
        return merge_config(hint(), value, where)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, args[0], where)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(hint)
        item = args[0] if args else Any
        out = [_convert(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if hint is float:
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if hint in (int, str, bool) and not isinstance(value, hint):
        raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
    if hint is int and isinstance(value, bool):
        raise ConfigError(f"{where}: expected int, got {value!r}")
    return value


def merge_config(base: T, updates: dict[str, Any], where: str = "config") -> T:
    """Return a copy of the dataclass ``base`` with ``updates`` applied; unknown keys raise ``ConfigError``."""
    fields = {f.name: f for f in dataclasses.fields(base)}
    hints = _hints(type(base))
    odd = [k for k in updates if not isinstance(k, str)]
    if odd:
        raise ConfigError(f"{where}: keys must be names, got {odd[0]!r}")
    unknown = sorted(set(updates) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed keys: {sorted(fields)}")
    changes = {}
    for key, value in updates.items():
        current = getattr(base, key)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            changes[key] = merge_config(current, value, f"{where}.{key}")
        else:
            changes[key] = _convert(value, hints[key], f"{where}.{key}")
    try:
        return dataclasses.replace(base, **changes)
    except ConfigError as exc:  # a range rule of __post_init__: say which file/table
        raise ConfigError(f"{where}: {exc}") from None


def read_mapping(path: str | Path) -> dict[str, Any]:
    """Read a TOML (.toml) or YAML (.yaml/.yml) file into a dict; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (expected a TOML or YAML config)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file ({exc.strerror})") from exc
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else yaml.safe_load(text)
    except (tomllib.TOMLDecodeError, yaml.YAMLError, RecursionError) as exc:
        first = " ".join(str(exc).split())[:200]  # YAML errors span several lines: keep the message one line
        raise ConfigError(f"{path}: not valid {'TOML' if path.suffix == '.toml' else 'YAML'}: {first}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table at the top level")
    return data


def load_config(path: str | Path, cls: type[T]) -> T:
    """Load the file at ``path`` into the frozen dataclass ``cls`` (defaults for missing keys)."""
    return merge_config(cls(), read_mapping(path), where=str(path))


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain dicts/lists (for saving beside checkpoints)."""
    def clean(v: Any) -> Any:
        if isinstance(v, tuple):
            return [clean(x) for x in v]
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if x is not None}
        return v

    return clean(dataclasses.asdict(cfg))
