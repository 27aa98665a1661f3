"""Strict TOML ⇄ frozen-dataclass conversion: one walker for every configuration table.

``parse_dataclass(cls, table, where, source)`` builds ``cls`` from a TOML table, checking every
key against the dataclass fields and converting every value by the field's type annotation.  A
field's ``metadata`` may add:

- ``"range"``: an interval such as ``"(0, 100]"`` or ``"[1, 1e4]"`` for a number (or for every
  number of a list of numbers); a number without one must lie in :data:`DEFAULT_RANGE`;
- ``"choices"``: the allowed strings;
- ``"pattern"``: a regular expression a string must match as a whole, with ``"pattern_doc"``
  saying in words what it allows (e.g. ``sim.constants.SAFE_NAME``: a file-name component);
- ``"derived"``: the dotted key the value comes from (not settable in a file, not written back);
- ``"internal"``: not part of the file at all (e.g. the file name a tree was read from).

Non-finite numbers (``nan``, ``inf``) are rejected everywhere.  Errors are ``ScenarioError``s
whose one-line message names the file, the dotted key and what was expected (the CLI exits 2).
``to_table`` and ``dumps_toml`` write a tree back (every default filled in), ``apply_override``
sets a dotted key in a parsed document (``--set`` and sweep grids), and ``reference_rows`` lists
every key with its type, default, range and meaning (the README's configuration reference).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Tuple, Union

__all__ = ["ScenarioError", "CustomTable", "parse_dataclass", "type_name", "shipped_files",
           "resolve_named_file", "read_toml", "to_table", "dumps_toml", "apply_override",
           "parse_assignment", "reference_rows", "check_range", "DEFAULT_RANGE"]


class ScenarioError(ValueError):
    """A scenario/config file is malformed; the message names file, key and expectation."""


class CustomTable:
    """A configuration table whose TOML form is not one field per key (e.g. ``[faults]``).

    Subclasses (frozen dataclasses) implement ``from_toml`` and ``to_toml``; the walker calls them.
    """

    @classmethod
    def from_toml(cls, value: Any, where: str, source: str) -> "CustomTable":
        raise NotImplementedError

    def to_toml(self) -> Any:
        raise NotImplementedError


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
    if isinstance(tp, type) and issubclass(tp, CustomTable):
        return "a table"
    if dataclasses.is_dataclass(tp):
        return "a table"
    if tp is Any:
        return "any value"
    return getattr(tp, "__name__", str(tp))


_INTERVAL = re.compile(r"^\s*([\[(])\s*([^,]+?)\s*,\s*([^,]+?)\s*([\])])\s*$")


def _parse_interval(spec: str) -> Tuple[float, float, bool, bool]:
    m = _INTERVAL.match(spec)
    if not m:
        raise ValueError(f"bad range metadata {spec!r}")
    lo, hi = float(m.group(2)), float(m.group(3))
    return lo, hi, m.group(1) == "[", m.group(4) == "]"


def check_range(value: float, spec: str) -> bool:
    """True when ``value`` lies in the interval ``spec`` ("[0, 1]", "(0, inf)", ...)."""
    lo, hi, lo_in, hi_in = _parse_interval(spec)
    above = value >= lo if lo_in else value > lo
    below = value <= hi if hi_in else value < hi
    return above and below


def describe_range(spec: str) -> str:
    """``"(0, inf)"`` → ``"> 0"``, ``"[0, inf)"`` → ``">= 0"``, otherwise ``"in [a, b]"``."""
    lo, hi, lo_in, _ = _parse_interval(spec)
    if math.isinf(hi) and not math.isinf(lo):
        return f"{'>=' if lo_in else '>'} {spec.strip()[1:].split(',')[0].strip()} (range {spec})"
    return f"in {spec}"


def _convert(value: Any, tp: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    bad = ScenarioError(f"{source}: {key}: expected {type_name(tp)}, got {value!r}")
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:  # Optional[X]: X's own message (it names the nested key)
            return _convert(value, inner[0], key, source)
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, key, source)
            except ScenarioError:
                continue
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
        if not math.isfinite(value):
            raise ScenarioError(f"{source}: {key}: expected a finite number, got {value!r}")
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
    if isinstance(tp, type) and issubclass(tp, CustomTable):
        return tp.from_toml(value, key, source)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise bad
        return parse_dataclass(tp, value, key, source)
    raise bad


def _numbers(value: Any):
    if isinstance(value, bool) or value is None:
        return
    if isinstance(value, (int, float)):
        yield value
    elif isinstance(value, tuple):
        for v in value:
            yield from _numbers(v)


#: The range of a number whose field states none: finite and at most a million in size, so that
#: no value can overflow what is computed from it (1e300 squared is inf).
DEFAULT_RANGE = "[-1e6, 1e6]"


def _is_numeric(tp: Any) -> bool:
    """True when the annotation holds numbers (a number, an integer, or lists/options of them)."""
    if tp in (float, int):
        return True
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType, tuple, Tuple):
        return any(_is_numeric(a) for a in typing.get_args(tp) if a is not Ellipsis)
    return False


def _check_metadata(f: dataclasses.Field, value: Any, key: str, source: str) -> None:
    spec = f.metadata.get("range", DEFAULT_RANGE)
    if spec is not None:
        for x in _numbers(value):
            if not check_range(x, spec):
                raise ScenarioError(f"{source}: {key}: expected a value {describe_range(spec)}, "
                                    f"got {value!r}")
    choices = f.metadata.get("choices")
    if choices is not None and value is not None and value not in choices:
        raise ScenarioError(f"{source}: {key}: expected one of {', '.join(map(str, choices))}, "
                            f"got {value!r}")
    pattern = f.metadata.get("pattern")
    if pattern is not None and isinstance(value, str) and not re.fullmatch(pattern, value):
        rule = f.metadata.get("pattern_doc", f"a string matching {pattern}")
        raise ScenarioError(f"{source}: {key}: expected {rule}, got {value!r}")


_LEADING_KEY = re.compile(r"^([A-Za-z_][\w.]*(?:\[\d+\])?)(?:\s*:\s*|\s+(?=must\b))(.*)$", re.DOTALL)


def _keyed_message(cls: type, prefix: str, msg: str) -> str:
    """``"<dotted key>: <what is wrong>"`` for a constructor's ``ValueError``.

    Constructors (``__post_init__``) name the field they reject first, either bare (``radius_m``)
    or with a dotted prefix of their own (``sim.lidar.beams``, ``obstacles.radius_m``): the
    message is re-based on the key where the table sits in this file (``pedestrians[2].radius_m``).
    """
    m = _LEADING_KEY.match(msg)
    if m:
        head, rest = m.group(1), m.group(2)
        base = head.split("[")[0]
        names = {f.name for f in dataclasses.fields(cls)}
        last = base.rsplit(".", 1)[-1]
        if last in names:
            return f"{prefix}{last}{head[len(base):]}: {rest}"
    return f"{prefix.rstrip('.') or cls.__name__}: {msg}"


@functools.cache
def _type_hints(cls: type) -> Mapping[str, Any]:
    """``typing.get_type_hints(cls)``, once per class: evaluating the string annotations was half
    the time of loading a scenario (``qolo scenarios`` loads every shipped one)."""
    return types.MappingProxyType(typing.get_type_hints(cls))


def _settable(cls: type) -> List[dataclasses.Field]:
    return [f for f in dataclasses.fields(cls)
            if f.init and not f.metadata.get("internal") and not f.metadata.get("derived")]


def parse_dataclass(cls: type, table: Mapping[str, Any], where: str, source: str,
                    fixed: Optional[Mapping[str, Any]] = None) -> Any:
    """Build the frozen dataclass ``cls`` from ``table``; ``where`` is the dotted key prefix.

    ``fixed`` are constructor arguments that do not come from the file (internal fields).
    """
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: {where}: expected a table, got {table!r}")
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    names = [f.name for f in _settable(cls)]
    prefix = f"{where}." if where else ""
    for k in table:
        if k in names:
            continue
        f = fields.get(k)
        if f is not None and f.metadata.get("derived"):
            raise ScenarioError(f"{source}: {prefix}{k}: not settable here; it is derived from "
                                f"{f.metadata['derived']}")
        raise ScenarioError(
            f"{source}: {prefix}{k}: unknown key; allowed keys here: {', '.join(names)}"
        )
    kwargs = dict(fixed or {})
    for f in _settable(cls):
        if (f.name not in table and f.name not in kwargs and f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING):  # type: ignore[misc]
            raise ScenarioError(f"{source}: {prefix}{f.name}: required key missing "
                                f"(expected {type_name(hints[f.name])})")
    for k, v in table.items():
        key = f"{prefix}{k}"
        kwargs[k] = _convert(v, hints[k], key, source)
        _check_metadata(fields[k], kwargs[k], key, source)
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (ValueError, TypeError) as exc:
        msg = " ".join(str(exc).split())  # one line
        raise ScenarioError(f"{source}: {_keyed_message(cls, prefix, msg)}") from exc


# --------------------------------------------------------------------------- writing back
def _plain(value: Any) -> Any:
    if isinstance(value, CustomTable):
        return value.to_toml()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_table(value)
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def to_table(obj: Any) -> Dict[str, Any]:
    """The TOML table of a dataclass tree: every settable field, ``None`` left out."""
    out: Dict[str, Any] = {}
    for f in _settable(type(obj)):
        v = getattr(obj, f.name)
        if v is None:
            continue
        out[f.name] = _plain(v)
    return out


_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else _scalar(k)


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):  # JSON escapes are TOML's, but for DEL, which TOML also forbids raw
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_scalar(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _emit(table: Mapping[str, Any], path: List[str], lines: List[str]) -> None:
    subs = []
    for k, v in table.items():
        if isinstance(v, dict) or _is_table_array(v):
            subs.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_scalar(v)}")
    for k, v in subs:
        p = path + [_key(k)]
        if isinstance(v, dict):
            only_tables = bool(v) and all(isinstance(x, dict) or _is_table_array(x)
                                          for x in v.values())
            if not only_tables:  # a header of sub-tables only is implied by theirs
                lines.append("")
                lines.append(f"[{'.'.join(p)}]")
            _emit(v, p, lines)
        else:
            for item in v:
                lines.append("")
                lines.append(f"[[{'.'.join(p)}]]")
                _emit(item, p, lines)


def dumps_toml(table: Mapping[str, Any], header: str = "") -> str:
    """A TOML document of ``table`` (nested dicts, lists, scalars; tables after their scalars)."""
    lines: List[str] = [f"# {h}" for h in header.splitlines()] if header else []
    _emit(table, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


# --------------------------------------------------------------------------- overrides
def apply_override(doc: Dict[str, Any], key: str, value: Any, where: str) -> None:
    """Set dotted ``key`` in the TOML document ``doc`` (creating tables; digits index arrays)."""
    parts = key.split(".")
    node: Any = doc
    for i, part in enumerate(parts[:-1]):
        sub = ".".join(parts[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"{where}: {key}: {sub}: index out of range or not an index "
                                    f"(array of {len(node)})")
            node = node[int(part)]
            continue
        if not isinstance(node, dict):
            raise ScenarioError(f"{where}: {key}: {sub} is not a table")
        if part not in node:
            node[part] = {}
        node = node[part]
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ScenarioError(f"{where}: {key}: index out of range or not an index")
        node[int(last)] = copy.deepcopy(value)
    elif isinstance(node, dict):
        node[last] = copy.deepcopy(value)
    else:
        raise ScenarioError(f"{where}: {key}: {'.'.join(parts[:-1])} is not a table")


def parse_assignment(text: str, where: str = "--set") -> Tuple[str, Any]:
    """``KEY=VALUE`` → (dotted key, value): VALUE is read as a TOML value (``0.4``, ``true``,
    ``[1, 2]``, ``"left"``), or taken as a plain string when it is not one (``left``).  The
    value is then converted and checked by the field's type when the tree is built."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or not all(p for p in key.split(".")):
        raise ScenarioError(f"{where}: {text!r}: expected KEY=VALUE with a dotted KEY")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


# --------------------------------------------------------------------------- reference
def _doc_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def _inner_dataclass(tp: Any) -> Optional[type]:
    """The dataclass a field holds (directly, Optional, or as a tuple of tables)."""
    if isinstance(tp, type) and issubclass(tp, CustomTable):
        return None
    if dataclasses.is_dataclass(tp):
        return tp
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType, tuple, Tuple):
        for a in typing.get_args(tp):
            d = _inner_dataclass(a)
            if d is not None:
                return d
    return None


_FIELD_COMMENT = re.compile(r"^\s+(\w+)\s*:[^#]*#\s*(.+?)\s*$")


def _field_comments(cls: type) -> Dict[str, str]:
    """``name: type = default  # meaning`` comments of a dataclass's source (meanings for fields
    without ``metadata["doc"]``)."""
    import inspect

    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    out: Dict[str, str] = {}
    for line in src.splitlines():
        m = _FIELD_COMMENT.match(line)
        if m and not m.group(2).startswith(("noqa", "type:")):
            out.setdefault(m.group(1), m.group(2))
    # then the first sentence of the class docstring that names the field (``name``)
    doc = " ".join((cls.__doc__ or "").split())
    for sentence in re.split(r"(?<=[.;])\s+|\s+-\s+", doc):
        for name in re.findall(r"``(\w+)``", sentence):
            text = sentence if len(sentence) <= 160 else sentence[:157] + "..."
            out.setdefault(name, text)
    return out


def reference_rows(cls: type, prefix: str = "") -> List[Dict[str, str]]:
    """One row per settable leaf key of ``cls``: key, type, default, range, meaning."""
    rows: List[Dict[str, str]] = []
    hints = _type_hints(cls)
    comments = _field_comments(cls)
    for f in _settable(cls):
        key = f"{prefix}{f.name}"
        tp = hints[f.name]
        sub = _inner_dataclass(tp)
        if sub is not None:
            is_array = typing.get_origin(tp) in (tuple, Tuple)
            rows.extend(reference_rows(sub, f"{key}[]." if is_array else f"{key}."))
            continue
        default = _doc_default(f)
        rng = f.metadata.get("range") or (DEFAULT_RANGE if _is_numeric(tp) else "") or (
            ", ".join(map(str, f.metadata["choices"])) if "choices" in f.metadata else "") or (
            f.metadata.get("pattern_doc", "") if "pattern" in f.metadata else "")
        if isinstance(tp, type) and issubclass(tp, CustomTable):
            shown = "{}"
        else:
            shown = "—" if default is None else _scalar(_plain(default))
        rows.append({"key": key, "type": type_name(tp), "default": shown, "range": rng,
                     "meaning": f.metadata.get("doc", comments.get(f.name, ""))})
    return rows


# --------------------------------------------------------------------------- files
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
