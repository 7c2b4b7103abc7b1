"""Shared validation plumbing for the TOML files (scenarios, LAB.toml).

Both are pydantic v2 models with unknown keys forbidden; their errors are turned into one
line per problem naming the dotted field, the bad value and what is allowed, and raised
as a :class:`ProblemsError` subclass that the CLI turns into exit code 2.
"""
from __future__ import annotations

import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Iterable, Mapping, Sequence, Union

from pydantic import BaseModel, ConfigDict, ValidationError

from quadadrc.files import read_regular_file

__all__ = ["ProblemsError", "Strict", "format_value", "parse_toml_text", "read_toml_file", "TomlSyntaxError", "strictly_increasing",
           "validation_problems", "nesting_depth", "MAX_FILE_BYTES", "MAX_NESTING"]

#: Discriminator keys of the tagged unions in our files.
TAGS = ("model", "kind", "tuning", "source")

#: Largest configuration file read (bytes). The paper's scenarios are 5–10 kB and a
#: LAB.toml about 4 kB; 1 MiB leaves room for long comments and measured tables while
#: refusing a log or an image given by mistake before it is parsed.
MAX_FILE_BYTES = 1 << 20

#: Deepest nesting of tables and arrays accepted. Our schemas nest at most 6 levels
#: (``inner_loop.sticks.rates.roll.rc_rate``); 32 refuses pathological files long before
#: Python's recursion limit, in the parser or in the validator.
MAX_NESTING = 32

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


class ProblemsError(Exception):
    """A configuration file cannot be used; ``problems`` holds one line per problem.

    Parameters
    ----------
    problems : sequence of str
        One human-readable line each: dotted field path, bad value, what is allowed.
    source : str, optional
        The file (or other origin) the configuration came from, for the heading.
    """

    #: what the heading calls the thing, e.g. "scenario"
    what = "configuration"

    def __init__(self, problems: Sequence[str], source: str = ""):
        self.problems = list(problems)
        self.source = source
        head = f"invalid {self.what} {source}" if source else f"invalid {self.what}"
        super().__init__(head + ":\n" + "\n".join(f"  {p}" for p in self.problems))


class Strict(BaseModel):
    """Base of every table: unknown keys are errors, no silent type coercion."""

    model_config = ConfigDict(extra="forbid", strict=True, validate_default=True)


def strictly_increasing(xs: Sequence[float]) -> bool:
    """Whether every entry is larger than the one before (tables, breakpoints)."""
    return all(b > a for a, b in zip(xs, xs[1:]))


def nesting_depth(value: Any) -> int:
    """Nesting depth of tables and arrays (a scalar: 0), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, Mapping):
            children = node.values()
        elif isinstance(node, list):
            children = node
        else:
            continue
        depth += 1
        deepest = max(deepest, depth)
        if depth <= MAX_NESTING:
            stack.extend((c, depth) for c in children)
    return deepest


class TomlSyntaxError(ValueError):
    """The text is not TOML (as opposed to TOML that is refused for its size or depth)."""


def parse_toml_text(text: str) -> dict:
    """Parse TOML text, refusing what :mod:`tomllib` would turn into a traceback.

    Raises
    ------
    ValueError
        One line: the syntax error (line and column), a nesting deeper than
        :data:`MAX_NESTING`, or an integer too long to convert.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TomlSyntaxError(f"TOML syntax error: {exc}") from None
    except RecursionError:
        raise ValueError(f"TOML nested too deeply (more than {MAX_NESTING} levels of tables or arrays)") from None
    except ValueError as exc:  # an integer literal beyond Python's int-string limit (4300 digits)
        raise ValueError(f"TOML value refused: {exc}".split(";")[0]) from None
    if nesting_depth(data) > MAX_NESTING:
        raise ValueError(f"TOML nested too deeply (more than {MAX_NESTING} levels of tables or arrays)")
    return data


def _decode(raw: bytes) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ValueError(f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start} "
                         f"(line {line}, column {col}); TOML files must be UTF-8") from None


def read_toml_file(path: Path, error: type[ProblemsError], max_bytes: int = MAX_FILE_BYTES) -> dict:
    """Read and parse a TOML file; every failure raises ``error`` with one line saying which.

    Refused without blocking or a traceback: a missing or unreadable path; a directory,
    FIFO, device or socket; a file over ``max_bytes``; bytes that are not UTF-8 (the
    offset is given); a TOML syntax error; nesting deeper than :data:`MAX_NESTING`.
    """
    shown = str(path) if str(path).isprintable() else repr(str(path))  # a file name with a newline stays one line
    try:
        raw = read_regular_file(Path(path), max_bytes, "configuration file")
        return parse_toml_text(_decode(raw))
    except OSError as exc:
        raise error([f"cannot read {shown}: {exc.strerror or exc}"], shown) from None
    except ValueError as exc:
        text = str(exc)
        prefix = "" if text.startswith(("TOML", "not UTF-8")) else f"{shown} "
        raise error([prefix + text], shown) from None


def format_value(v: Any) -> str:
    """``repr`` of a value, shortened to 60 characters for one-line messages (an integer of
    over 57 digits by its length, a long list by its first 20 entries)."""
    if type(v).__module__ == "numpy" and hasattr(v, "item") and getattr(v, "ndim", None) == 0:
        v = v.item()  # np.float64(0.5) → 0.5, not its repr
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 190:
        digits = math.floor(math.log10(abs(v))) + 1   # the float log may round up at 99…9
        return f"an integer of {digits - 1 if abs(v) < 10 ** (digits - 1) else digits} digits"
    if isinstance(v, (list, tuple, dict)) and len(v) > 20:  # repr of a huge container is slow
        v = type(v)(list(v.items())[:20]) if isinstance(v, dict) else type(v)(list(v)[:20])
    try:
        s = repr(v)
    except (ValueError, RecursionError):  # an int beyond the int-string limit, a deep nest
        return f"(a {type(v).__name__})"
    return s if len(s) <= 60 else s[:57] + "..."


def _path(loc: Iterable[Any]) -> str:
    """Dotted path of an error location, each part cut to 40 characters."""
    out = []
    for part in loc:
        text = str(part)
        if not _BARE_KEY.match(text):  # a quoted TOML key: show it quoted, control characters escaped
            text = repr(text)
        out.append(text if len(text) <= 40 else text[:37] + "...")
    return ".".join(out)


def _strip_tags(loc: tuple, data: Any) -> tuple:
    """Remove the discriminator tags pydantic inserts into error locations."""
    out, node = [], data
    for part in loc:
        if isinstance(node, Mapping) and isinstance(part, str) and part not in node and \
                part in {node.get(k) for k in TAGS if isinstance(node.get(k), str)}:
            continue
        out.append(part)
        if isinstance(node, Mapping):
            node = node.get(part)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        else:
            node = None
    return tuple(out)


def _pick(ann: Any, node: Any) -> Any:
    """Unwrap Annotated/Optional and choose a union member by its discriminator value."""
    while True:
        origin = typing.get_origin(ann)
        if origin is Annotated:
            ann = typing.get_args(ann)[0]
        elif origin in (Union, types.UnionType):
            members = [a for a in typing.get_args(ann) if a is not type(None)]
            models = [a for a in members if isinstance(a, type) and issubclass(a, BaseModel)]
            if len(members) == 1:
                ann = members[0]
                continue
            chosen = None
            for m in models:
                for key in TAGS:
                    f = m.model_fields.get(key)
                    if f is not None and isinstance(node, Mapping) and node.get(key) in typing.get_args(f.annotation):
                        chosen = m
            return chosen if chosen is not None else ann
        else:
            return ann


def _model_at(loc: tuple, data: Any, root: type[BaseModel]) -> type[BaseModel] | None:
    """The table class at ``loc`` (tags already stripped), for listing allowed keys."""
    ann: Any = root
    node = data
    for part in loc:
        ann = _pick(ann, node)
        if isinstance(part, int):
            if typing.get_origin(ann) is list:
                ann = typing.get_args(ann)[0]
            node = node[part] if isinstance(node, list) and part < len(node) else None
            continue
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)) or part not in ann.model_fields:
            return None
        ann = ann.model_fields[part].annotation
        node = node.get(part) if isinstance(node, Mapping) else None
    ann = _pick(ann, node)
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


def validation_problems(err: ValidationError, data: Any, root: type[BaseModel],
                        reference: str = "the documentation") -> list[str]:
    """One line per pydantic error: dotted field, bad value, what is allowed.

    Parameters
    ----------
    err : pydantic.ValidationError
    data : mapping
        The raw data that was validated (to strip union tags and list allowed keys).
    root : pydantic model class
        The model ``data`` was validated against.
    reference : str
        Where to look when the allowed keys cannot be listed.
    """
    lines = []
    for e in err.errors():
        loc = _strip_tags(tuple(e["loc"]), data)
        where = _path(loc)
        kind, val, ctx = e["type"], e.get("input"), e.get("ctx") or {}
        if kind == "extra_forbidden":
            parent = _model_at(loc[:-1], data, root)
            allowed = ", ".join(parent.model_fields) if parent else f"see {reference}"
            lines.append(f"{where}: unknown key (value {format_value(val)}); allowed keys here: {allowed}")
        elif kind == "missing":
            lines.append(f"{where}: required field missing")
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            disc = ctx.get("discriminator", "").strip("'")
            tags = ctx.get("expected_tags", "")
            got = val.get(disc) if isinstance(val, Mapping) else val
            lines.append(f"{where}.{disc} = {format_value(got)}: must be one of {tags}")
        elif "field" in ctx:  # a table-level check that concerns one field
            field = f"{where}.{ctx['field']}" if where else ctx["field"]
            lines.append(f"{field} = {format_value(ctx['value'])}: {e['msg']}")
        elif isinstance(val, Mapping):
            lines.append(f"{where}: {e['msg']}")
        else:
            msg = e["msg"]
            lines.append(f"{where} = {format_value(val)}: {msg[0].lower() + msg[1:]}")
    return lines
