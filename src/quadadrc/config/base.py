"""The base of every configuration file (scenarios, LAB.toml): strict models, the one TOML
reader, ``--set`` overrides, ``extends``, renamed fields and one-line problems.

Every table is a pydantic v2 model with unknown keys forbidden; their errors are turned
into one line per problem naming the dotted field, the bad value and what is allowed, and
raised as a :class:`ProblemsError` subclass that the CLI turns into exit code 2.
"""
from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Callable, Iterable, Mapping, Sequence, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PrivateAttr, ValidationError
from pydantic_core import PydanticCustomError

from quadadrc.files import read_regular_file

__all__ = ["ProblemsError", "Strict", "format_value", "parse_toml_text", "read_toml_file", "TomlSyntaxError",
           "strictly_increasing", "validation_problems", "nesting_depth", "MAX_FILE_BYTES", "MAX_NESTING",
           "MAX_EXTENDS", "parse_overrides", "apply_overrides", "deep_merge", "read_toml_extends", "Renamed",
           "rename_fields", "rename_key", "renamer", "read_config", "name_old_keys", "FileSpec", "PositiveFloat",
           "NonNegativeFloat", "FiniteFloat", "Vec3",
           "NonNegativeVec3", "HurwitzGain", "Fraction", "WholeNumber", "multiple_of", "check_table"]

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

#: Longest chain of ``extends`` files.
MAX_EXTENDS = 16

#: Relative tolerance when checking that durations are integer multiples of steps.
MULTIPLE_TOL = 1e-9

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

    # defer_build: a table's validator is built on first use, not at import (the CLI's
    # parser imports the schemas; `quadadrc --help` should not pay for every one)
    model_config = ConfigDict(extra="forbid", strict=True, validate_default=True, defer_build=True)


class FileSpec(Strict):
    """Base of a whole file's model: what loading found worth a look is kept on
    :attr:`warnings` (deprecated names, a design near a limit …)."""

    _warnings: list = PrivateAttr(default_factory=list)

    @property
    def warnings(self) -> tuple[str, ...]:
        """Warnings found at load (one line each, dotted field first); the configuration
        is usable, but a user would want to know."""
        return tuple(self._warnings)


def _hurwitz_positive(v: float) -> float:
    if not (v > 0 and math.isfinite(v)):
        raise PydanticCustomError(
            "not_hurwitz", "gives a non-Hurwitz polynomial; allowed: a finite number > 0")
    return v


def _whole(v: float) -> float:
    if v != int(v):
        raise PydanticCustomError("integer", "must be a whole number (Betaflight's CLI value is an integer)")
    return v


#: A gain or pole parameter that must be positive for the polynomial to be Hurwitz.
HurwitzGain = Annotated[float, AfterValidator(_hurwitz_positive)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]
#: A float that must be a whole number (67 or 67.0, not 67.5): Betaflight's integer CLI units.
WholeNumber = Annotated[float, Field(allow_inf_nan=False), AfterValidator(_whole)]
Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
NonNegativeVec3 = Annotated[list[NonNegativeFloat], Field(min_length=3, max_length=3)]


def multiple_of(a: float, b: float) -> bool:
    """Whether ``a`` is a positive integer multiple of ``b`` (within a relative tolerance)."""
    q = a / b
    if not math.isfinite(q):
        return False
    n = round(q)
    return n >= 1 and abs(a - n * b) <= MULTIPLE_TOL * max(abs(a), abs(b))


def strictly_increasing(xs: Sequence[float]) -> bool:
    """Whether every entry is larger than the one before (tables, breakpoints)."""
    return all(b > a for a, b in zip(xs, xs[1:]))


def check_table(model: BaseModel, x: str, y: str, increasing: Sequence[str]) -> None:
    """A table of two columns ``x`` → ``y``: as many entries in each, the ``increasing``
    columns strictly increasing; raises the one-field validation error otherwise."""
    xs, ys = getattr(model, x), getattr(model, y)
    if len(xs) != len(ys):
        raise PydanticCustomError("table_len", "has {n} entries but {x} has {m}",
                                  {"field": y, "value": ys, "n": len(ys), "x": x, "m": len(xs)})
    for key in increasing:
        if not strictly_increasing(getattr(model, key)):
            raise PydanticCustomError("increasing", "must be strictly increasing",
                                      {"field": key, "value": getattr(model, key)})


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


# --------------------------------------------------------------------------- --set overrides

def parse_overrides(items: Sequence[str], error: type[ProblemsError] = ProblemsError) -> list[tuple[list[str], Any]]:
    """Parse ``a.b.c=value`` strings; the value is read as TOML, else taken as a string.

    Parameters
    ----------
    items : sequence of str
        Override strings, e.g. ``run.duration_s=3`` or ``outer_loop.observer.z.wn=40``.
    error : ProblemsError subclass
        Raised for a bad item (the file kind's error, e.g. ``ScenarioError``).

    Returns
    -------
    list of (path, value)

    Raises
    ------
    ProblemsError
        An item without ``=`` or with an empty key (as ``error``).
    """
    out, problems = [], []
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        shown = format_value(item)
        if not sep or not key or any(not p for p in key.split(".")):
            problems.append(f"--set {shown}: expected KEY=VALUE with a dotted key, e.g. run.duration_s=3")
            continue
        if not all(_BARE_KEY.match(p) for p in key.split(".")):
            problems.append(f"--set {shown}: each part of the key may use only letters, digits, '_' and '-'")
            continue
        if any(c in raw for c in "\n\r"):
            problems.append(f"--set {shown}: the value must be on one line")
            continue
        try:
            value = parse_toml_text(f"v = {raw.strip()}")["v"]
        except TomlSyntaxError:
            value = raw.strip()
        except ValueError as exc:  # nested too deeply, an integer beyond 4300 digits
            problems.append(f"--set {key[:80]}: {exc}")
            continue
        path = key.split(".")
        if len(path) + nesting_depth(value) > MAX_NESTING:
            problems.append(f"--set {key[:60]}: nested too deeply (more than {MAX_NESTING} levels of keys, "
                            f"tables and arrays)")
            continue
        out.append((path, value))
    if problems:
        raise error(problems, "overrides")
    return out


def _shown_key(path: Sequence[str]) -> str:
    """A dotted key for a message, each part cut to 24 characters."""
    return ".".join(p if len(p) <= 24 else p[:21] + "..." for p in path)


def _index(part: str, n: int) -> int | None:
    """``part`` as an index into a list of ``n`` entries, or None."""
    if part.isascii() and part.isdigit() and len(part) <= 9 and int(part) < n:
        return int(part)
    return None


def apply_overrides(data: dict, overrides: Sequence[tuple[list[str], Any]],
                    error: type[ProblemsError] = ProblemsError) -> dict:
    """Set each override in the raw mapping (tables created as needed).

    Integer path parts index lists (``reference.segments.0.amp_m=[1, 1, 0.5]``).

    Raises
    ------
    ProblemsError
        A path that walks through a value that is neither a table nor a list (as ``error``).
    """
    problems = []
    for path, value in overrides:
        node: Any = data
        ok = True
        shown = _shown_key(path)
        for i, part in enumerate(path[:-1]):
            if isinstance(node, list):
                if _index(part, len(node)) is None:
                    problems.append(f"--set {shown}: {_shown_key(path[:i + 1])} must index the list of "
                                    f"{len(node)} entries (0 … {len(node) - 1})")
                    ok = False
                    break
                node = node[int(part)]
            elif isinstance(node, dict):
                node = node.setdefault(part, {})
            else:
                problems.append(f"--set {shown}: {_shown_key(path[:i])} = {format_value(node)} is not a table")
                ok = False
                break
        if not ok:
            continue
        last = path[-1]
        if isinstance(node, list):
            if _index(last, len(node)) is None:
                problems.append(f"--set {shown}: index must be 0 … {len(node) - 1}" if node else
                                f"--set {shown}: {_shown_key(path[:-1])} is an empty list")
                continue
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            problems.append(f"--set {shown}: {_shown_key(path[:-1])} = {format_value(node)} is not a table")
    if problems:
        raise error(problems, "overrides")
    return data


# --------------------------------------------------------------------------- extends

def deep_merge(base: dict, over: Mapping) -> dict:
    """Tables merge key by key; every other value (arrays included) replaces the base's."""
    out = dict(base)
    for k, v in over.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def read_toml_extends(path: Path, error: type[ProblemsError], seen: tuple[Path, ...] = (),
                      prepare: Callable[[dict, str], dict] | None = None) -> dict:
    """Read a TOML file, resolving ``extends = "other.toml"`` (relative to the file) by
    :func:`deep_merge`, at most :data:`MAX_EXTENDS` files deep, refusing cycles.
    ``prepare(data, source)`` is applied to each file's own table before the merge (e.g.
    renaming its old fields, so that a file and the one it extends may differ in age)."""
    data = read_toml_file(path, error)
    if prepare is not None:
        data = prepare(data, str(path))
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise error([f"extends = {format_value(parent)}: must be a file name (string)"], str(path))
    ppath = (path.parent / parent).resolve()
    if ppath in seen:
        raise error([f"extends = {format_value(parent)}: circular extension"], str(path))
    if len(seen) >= MAX_EXTENDS:
        raise error([f"extends = {format_value(parent)}: more than {MAX_EXTENDS} files extend each other"],
                    str(path))
    return deep_merge(read_toml_extends(ppath, error, seen + (path.resolve(),), prepare), data)


# --------------------------------------------------------------------------- renamed fields

@dataclasses.dataclass(frozen=True)
class Renamed:
    """A field that moved: ``old`` and ``new`` dotted paths (``new`` None: removed).

    ``keep`` True: the old name still works, moved to the new place with a deprecation
    warning; False: the old name is refused with a problem naming the new one. ``note``
    is added to either message (e.g. a changed unit or meaning).
    """

    old: str
    new: str | None
    keep: bool = True
    note: str = ""


def _pop_path(data: dict, path: Sequence[str]) -> Any:
    """Remove and return the value at ``path`` (present), then the tables it leaves empty."""
    chain = [data]
    for part in path[:-1]:
        chain.append(chain[-1][part])
    value = chain[-1].pop(path[-1])
    for depth in range(len(path) - 1, 0, -1):
        if chain[depth]:
            break
        del chain[depth - 1][path[depth - 1]]
    return value


def _has_path(data: Any, path: Sequence[str]) -> bool:
    node = data
    for part in path:
        if not isinstance(node, Mapping) or part not in node:
            return False
        node = node[part]
    return True


def rename_key(key: str, renames: Sequence[Renamed]) -> str:
    """The current dotted key for ``key`` (a kept old name, or a key below one)."""
    for r in renames:
        if r.keep and r.new is not None and (key == r.old or key.startswith(r.old + ".")):
            return r.new + key[len(r.old):]
    return key


def rename_fields(data: dict, renames: Sequence[Renamed], warnings: list[str]) -> list[str]:
    """Move the old fields of a raw mapping to their new places, in order.

    A kept field moves (one deprecation line per old table is appended to ``warnings``);
    a refused one, or one given together with its new name, gives a problem. Returns the
    problems.
    """
    problems = []
    moved: dict[str, list[str]] = {}
    for r in renames:
        old = r.old.split(".")
        if not _has_path(data, old):
            continue
        note = f" ({r.note})" if r.note else ""
        if r.new is None:
            problems.append(f"{r.old}: no longer a field{note}")
            continue
        if not r.keep:
            problems.append(f"{r.old}: renamed; write it as {r.new}{note}")
            continue
        new = r.new.split(".")
        if _has_path(data, new):
            problems.append(f"{r.old}: give only {r.new} (the new name of this field){note}")
            continue
        value = _pop_path(data, old)
        node = data
        for part in new[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                problems.append(f"{r.old}: cannot move to {r.new}: {part} is not a table")
                break
            node = nxt
        else:
            node[new[-1]] = value
            moved.setdefault(".".join(old[:-1]), []).append(f"{r.old} → {r.new}{note}")
    for table, lines in moved.items():
        names = "name" if len(lines) == 1 else "names"
        warnings.append(f"{table or 'top level'}: deprecated {names}, read as {', '.join(lines)}; write the new "
                        f"{names}")
    return problems


def renamer(renames: Sequence[Renamed], error: type[ProblemsError], warnings: list[str]) -> Callable[[dict, str], dict]:
    """A ``prepare`` for :func:`read_toml_extends`: :func:`rename_fields` on each file, its
    problems raised as ``error`` naming the file, its deprecations added to ``warnings``."""
    def prepare(data: dict, source: str) -> dict:
        problems = rename_fields(data, renames, warnings)
        if problems:
            raise error(problems, source)
        return data
    return prepare


def read_config(path: str | Path, overrides: Sequence[str], error: type[ProblemsError],
                renames: Sequence[Renamed] = (), extends: bool = False) -> tuple[dict, list[str], dict[str, str]]:
    """Read a configuration file, rename its old fields, apply ``--set`` overrides.

    Old names are renamed in each file (and in each ``extends`` parent) and in the
    override keys; a deprecation line per renamed table is returned. ``name`` defaults to
    the file's stem.

    Returns
    -------
    (dict, list of str, dict)
        The raw mapping (to validate), the warnings, and new key → old key of the
        overrides given by an old name (:func:`name_old_keys`).

    Raises
    ------
    ProblemsError
        As ``error``: unreadable file, TOML, a refused old name, a bad override.
    """
    path = Path(path)
    warnings: list[str] = []
    prepare = renamer(renames, error, warnings)
    if extends:
        data = read_toml_extends(path, error, prepare=prepare)
    else:
        data = prepare(read_toml_file(path, error), str(path))
    data.setdefault("name", path.stem)
    parsed, aliases = [], {}
    for keys, value in parse_overrides(overrides, error):
        key = ".".join(keys)
        new = rename_key(key, renames)
        if new != key:
            warnings.append(f"--set {key}: deprecated name, read as {new}; write {new}")
            aliases[new] = key
        parsed.append((new.split("."), value))
    data = apply_overrides(data, parsed, error)
    problems = rename_fields(data, renames, warnings)  # old names refused (the kept ones are gone)
    if problems:
        raise error(problems, "overrides")
    return data, warnings, aliases


def name_old_keys(exc: ProblemsError, aliases: Mapping[str, str]) -> ProblemsError:
    """``exc`` with each problem about a field set by an old ``--set`` name saying so."""
    if not aliases:
        return exc
    lines = []
    for line in exc.problems:
        old = next((o for n, o in aliases.items() if line.startswith((n + " ", n + ":", n + "."))), None)
        lines.append(line if old is None else f"{line} (set as {old}, its old name)")
    return type(exc)(lines, exc.source)
