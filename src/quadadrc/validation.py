"""Shared validation plumbing for the TOML files (scenarios, LAB.toml).

Both are pydantic v2 models with unknown keys forbidden; their errors are turned into one
line per problem naming the dotted field, the bad value and what is allowed, and raised
as a :class:`ProblemsError` subclass that the CLI turns into exit code 2.
"""
from __future__ import annotations

import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Iterable, Mapping, Sequence, Union

from pydantic import BaseModel, ConfigDict, ValidationError

__all__ = ["ProblemsError", "Strict", "format_value", "read_toml_file", "strictly_increasing", "validation_problems"]

#: Discriminator keys of the tagged unions in our files.
TAGS = ("model", "kind", "tuning", "source")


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


def read_toml_file(path: Path, error: type[ProblemsError]) -> dict:
    """Read and parse a TOML file; an unreadable file or a syntax error raises ``error``
    with one line saying which."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise error([f"cannot read {path}: {exc.strerror or exc}"], str(path)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error([f"TOML syntax error: {exc}"], str(path)) from None


def format_value(v: Any) -> str:
    """``repr`` of a value, shortened to 60 characters for one-line messages."""
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def _path(loc: Iterable[Any]) -> str:
    return ".".join(str(p) for p in loc)


def _strip_tags(loc: tuple, data: Any) -> tuple:
    """Remove the discriminator tags pydantic inserts into error locations."""
    out, node = [], data
    for part in loc:
        if isinstance(node, Mapping) and isinstance(part, str) and part not in node and \
                part in {node.get(k) for k in TAGS}:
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
