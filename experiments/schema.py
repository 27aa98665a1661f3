"""Strict TOML ⇄ frozen-dataclass conversion: one walker for every configuration table.

``parse_dataclass(cls, table, where, source)`` builds ``cls`` from a TOML table, checking every
key against the dataclass fields and converting every value by the field's type annotation.  A
field's ``metadata`` may add:

- ``"range"``: an interval such as ``"(0, 100]"`` or ``"[1, 1e4]"`` for a number (or for every
  number of a list of numbers); a number without one must lie in :data:`DEFAULT_RANGE`;
  ``"range_reason"`` says why, when the bound is not obvious (it ends the error message);
- ``"choices"``: the allowed strings;
- ``"pattern"``: a regular expression a string must match as a whole, with ``"pattern_doc"``
  saying in words what it allows (e.g. ``sim.constants.SAFE_NAME``: a file-name component);
- ``"derived"``: the dotted key the value comes from (not settable in a file, not written back);
- ``"internal"``: not part of the file at all (e.g. the file name a tree was read from).

Non-finite numbers (``nan``, ``inf``) are rejected everywhere.  Errors are ``ScenarioError``s
whose one-line message names the file, the dotted key and what was expected (the CLI exits 2).
``to_table`` and ``dumps_toml`` write a tree back (every default filled in), ``apply_override``
sets a dotted key in a parsed document (``--set`` and sweep grids), and ``reference_rows`` lists
every key with its type, default, range and meaning (docs/configuration.md), all
from the fields' metadata: ``"doc"`` (the meaning, with its unit), and ``"used_when"``: a
``(sibling field, values)`` pair for a field or table read only when a sibling selects it (e.g.
the parameters of one detector), which ``inert_reason`` reports.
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
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple, Union

__all__ = ["ScenarioError", "CustomTable", "parse_dataclass", "type_name", "shipped_files",
           "resolve_named_file", "read_toml", "to_table", "dumps_toml", "apply_override",
           "parse_assignment", "settable_fields",
           "plain", "check_range", "DEFAULT_RANGE", "check_document",
           "read_text_bounded", "read_json", "MAX_FILE_BYTES", "MAX_DEPTH", "MAX_KEY_CHARS"]


#: Bounds of what a configuration file may hold, so that reading and checking it takes bounded
#: time and memory and every error stays one readable line.
MAX_FILE_BYTES = 1 << 20
MAX_DEPTH = 32  # tables and lists nested in each other
MAX_KEY_CHARS = 128
MAX_MESSAGE_CHARS = 1000
#: The largest integer accepted anywhere (int64): a float field converts it exactly enough, an
#: int field (a seed, a count) never overflows numpy or a file name.
MAX_INT = 2**63 - 1


def _clip(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, its start kept and the full length said."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


class ScenarioError(ValueError):
    """A scenario/config file is malformed; the message names file, key and expectation.

    The message is cut to :data:`MAX_MESSAGE_CHARS` (its start, with the file and the key, kept):
    a huge key or value in the file does not make a huge error line."""

    def __init__(self, message: str = "", *args: Any) -> None:
        super().__init__(_clip(str(message), MAX_MESSAGE_CHARS), *args)


class CustomTable:
    """A configuration table whose TOML form is not one field per key (e.g. ``[faults]``).

    Subclasses (frozen dataclasses) implement ``from_toml`` and ``to_toml``; the walker calls them.
    """

    @classmethod
    def from_toml(cls, value: Any, where: str, source: str) -> CustomTable:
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
    bad = ScenarioError(f"{source}: {key}: expected {type_name(tp)}, got {_clip(repr(value), 200)}")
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
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_INT:
        # named by its size: its digits may be more than str() converts (and than a line holds)
        raise ScenarioError(f"{source}: {key}: expected a value in [-2^63+1, 2^63-1], got an "
                            f"integer of {value.bit_length()} bits")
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
        if _SURROGATE.search(value):  # from a command line that was not UTF-8: unwritable
            raise ScenarioError(f"{source}: {key}: expected UTF-8 text, got "
                                f"{_clip(ascii(value), 200)}")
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
                why = f.metadata.get("range_reason")
                raise ScenarioError(f"{source}: {key}: expected a value {describe_range(spec)}, "
                                    f"got {_clip(repr(value), 200)}" + (f" ({why})" if why else ""))
    choices = f.metadata.get("choices")
    if choices is not None and value is not None and value not in choices:
        raise ScenarioError(f"{source}: {key}: expected one of {', '.join(map(str, choices))}, "
                            f"got {_clip(repr(value), 200)}")
    pattern = f.metadata.get("pattern")
    if pattern is not None and isinstance(value, str) and not re.fullmatch(pattern, value):
        rule = f.metadata.get("pattern_doc", f"a string matching {pattern}")
        raise ScenarioError(f"{source}: {key}: expected {rule}, got {_clip(repr(value), 200)}")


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
        raise ScenarioError(f"{source}: {where}: expected a table, got {_clip(repr(table), 200)}")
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


#: What a TOML comment may not hold raw (control characters but tab, DEL), what would break its
#: line for a reader splitting lines as Python does, and lone surrogates (not UTF-8 encodable).
_UNSAFE_IN_COMMENT = re.compile("[\x00-\x08\x0a-\x1f\x7f-\x9f\u2028\u2029\ud800-\udfff]")
_SURROGATE = re.compile("[\ud800-\udfff]")


def _comment(line: str) -> str:
    """``line`` as the text of a TOML comment: every character a comment may not hold escaped
    (``\\x01``, ``\\u2028``), so a path quoted in a run's header never breaks its replay."""
    return _UNSAFE_IN_COMMENT.sub(
        lambda m: f"\\x{ord(m.group()):02x}" if ord(m.group()) < 0x100
        else f"\\u{ord(m.group()):04x}", line)


def dumps_toml(table: Mapping[str, Any], header: str = "") -> str:
    """A TOML document of ``table`` (nested dicts, lists, scalars; tables after their scalars);
    ``header``'s lines (split at newlines only) become comments, escaped by :func:`_comment`."""
    lines: List[str] = [f"# {_comment(h)}" for h in header.split("\n")] if header else []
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
    except ValueError as exc:  # an integer of more digits than Python converts
        raise ScenarioError(f"{where}: {_clip(key, 200)}: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{where}: {key}: the value is nested deeper than {MAX_DEPTH} "
                            "levels") from None
    long = next((p for p in key.split(".") if len(p) > MAX_KEY_CHARS), None)
    if long is not None:
        raise ScenarioError(f"{where}: {long[:40]}...: key of {len(long)} characters; at most "
                            f"{MAX_KEY_CHARS}")
    check_document(value, f"{where}: {_clip(key, 200)}")
    return key, value


# --------------------------------------------------------------------------- reference
def settable_fields(cls: type) -> List[dataclasses.Field]:
    """The fields of ``cls`` a file sets (neither internal nor derived)."""
    return _settable(cls)


def plain(value: Any) -> Any:
    """The TOML form of a configuration value (tables as dicts, tuples as lists)."""
    return _plain(value)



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


def check_document(doc: Any, source: str) -> None:
    """``ScenarioError`` when a parsed document nests deeper than :data:`MAX_DEPTH` or has a key
    longer than :data:`MAX_KEY_CHARS` (iterative: any depth is checked without recursion)."""
    stack: List[Tuple[Any, str, int]] = [(doc, "", 0)]
    while stack:
        node, where, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(f"{source}: {_clip(where, 200)}: nested deeper than {MAX_DEPTH} "
                                "levels")
        if isinstance(node, Mapping):
            for k, v in node.items():
                k = str(k)
                if len(k) > MAX_KEY_CHARS:
                    raise ScenarioError(f"{source}: {where + '.' if where else ''}{k[:40]}...: key "
                                        f"of {len(k)} characters; at most {MAX_KEY_CHARS}")
                stack.append((v, f"{where}.{k}" if where else k, depth + 1))
        elif isinstance(node, (list, tuple)):
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(node))


def read_text_bounded(path: Path, kind: str) -> str:
    """The UTF-8 text of a configuration file of at most :data:`MAX_FILE_BYTES` (only that much
    and one byte more is read); a missing, larger or non-UTF-8 file is a ``ScenarioError``."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such {kind} file")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read this {kind} file: {exc.strerror}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(f"{path}: {kind} file larger than {MAX_FILE_BYTES / 2**20:g} MiB; "
                            "a configuration file is at most that")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file") from None


def read_toml(path: Path, kind: str) -> dict:
    """Parse a TOML file; a missing, malformed, non-UTF-8, oversized or too deeply nested file is
    a ``ScenarioError``."""
    path = Path(path)
    text = read_text_bounded(path, kind)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from exc
    except ValueError as exc:  # an integer of more digits than Python converts
        raise ScenarioError(f"{path}: malformed TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: nested deeper than {MAX_DEPTH} levels") from None
    check_document(doc, str(path))
    return doc


def read_json(path: Path, kind: str, parse_constant: Optional[Callable[[str], Any]] = None) -> Any:
    """Parse a JSON file with the bounds of :func:`read_toml`; ``ValueError`` (or
    ``ScenarioError``) when it is malformed.  ``parse_constant`` as in :func:`json.loads`
    (e.g. ``str``, to keep ``NaN`` and ``Infinity`` as their names)."""
    path = Path(path)
    text = read_text_bounded(path, kind)
    try:
        doc = json.loads(text, parse_constant=parse_constant)
    except RecursionError:
        raise ScenarioError(f"{path}: nested deeper than {MAX_DEPTH} levels") from None
    check_document(doc, str(path))
    return doc
