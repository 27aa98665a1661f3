"""Strict TOML → frozen-dataclass parsing: unknown keys and wrong types are rejected by name.

``parse_dataclass(cls, table, where, source)`` builds ``cls`` from a TOML table, checking every
key against the dataclass fields and every value against the field's type annotation.  Errors are
``ScenarioError``s whose message names the file, the dotted key and what was expected, so the CLI
can print one clear line and exit with code 2.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Dict, Mapping, Tuple, Union

__all__ = ["ScenarioError", "parse_dataclass", "type_name", "shipped_files", "resolve_named_file",
           "read_toml"]


class ScenarioError(ValueError):
    """A scenario/config file is malformed; the message names file, key and expectation."""


def type_name(tp: Any) -> str:
    """A user-facing name for a type annotation."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin in (Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        return " or ".join(type_name(a) for a in inner)
    if origin in (tuple, Tuple):
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of ({type_name(args[0])})"
        return f"a list of {len(args)} values ({', '.join(type_name(a) for a in args)})"
    if dataclasses.is_dataclass(tp):
        return "a table"
    if tp is Any:
        return "any value"
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    bad = ScenarioError(f"{source}: {key}: expected {type_name(tp)}, got {value!r}")
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, key, source)
            except ScenarioError as exc:
                errors.append(exc)
        raise bad
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    if origin in (tuple, Tuple):
        if not isinstance(value, (list, tuple)):
            raise bad
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _convert(v, args[0], f"{key}[{i}]", source) for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise bad
        return tuple(_convert(v, a, f"{key}[{i}]", source) for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise bad
        return parse_dataclass(tp, value, key, source)
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise bad


def parse_dataclass(cls: type, table: Mapping[str, Any], where: str, source: str) -> Any:
    """Build the frozen dataclass ``cls`` from ``table``; ``where`` is the dotted key prefix."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: {where}: expected a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    prefix = f"{where}." if where else ""
    unknown = [k for k in table if k not in names]
    if unknown:
        raise ScenarioError(
            f"{source}: {prefix}{unknown[0]}: unknown key; allowed keys here: {', '.join(names)}"
        )
    kwargs = {k: _convert(v, hints[k], f"{prefix}{k}", source) for k, v in table.items()}
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        raise ScenarioError(f"{source}: {prefix.rstrip('.') or cls.__name__}: {msg}") from exc


def shipped_files(directory: Path) -> Dict[str, Path]:
    """The shipped ``*.toml`` files of ``directory`` by name (the file stem)."""
    return {p.stem: p for p in sorted(Path(directory).glob("*.toml"))}


def resolve_named_file(name_or_path: str, directory: Path, kind: str, hint: str = "") -> Path:
    """A shipped file's name (a stem in ``directory``) or a path to a .toml file.

    ``kind`` ("scenario", "sweep") and ``hint`` only shape the error message.
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ScenarioError(f"{p}: no such {kind} file")
        return p
    shipped = shipped_files(directory)
    if name_or_path in shipped:
        return shipped[name_or_path]
    raise ScenarioError(
        f"{name_or_path}: unknown {kind}; {hint or 'shipped: ' + (', '.join(shipped) or 'none')}, "
        "or give a path to a .toml file"
    )


def read_toml(path: Path, kind: str) -> dict:
    """Parse a TOML file; a missing, malformed or non-UTF-8 file is a ``ScenarioError``."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such {kind} file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a UTF-8 text file") from exc
