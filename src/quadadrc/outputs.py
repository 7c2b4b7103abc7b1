"""Writing and reading run outputs: time series (Parquet and CSV), ``summary.json`` and
the run set they form, written atomically.

Column names carry their units (``t_s``, ``x_m``, ``thrust_n``, ``rms_position_error_m``),
so the files read the same in pandas, polars and MATLAB.

A *run set* is one output directory of ``quadadrc simulate`` or ``quadadrc compare``
(``<run>/``, ``figures/``, ``comparison.md``) with its manifest ``runset.json`` (run id,
every file and its size). :class:`RunSet` writes it into a hidden sibling directory,
fsyncs it and swaps it into place as a unit (``renameat2(RENAME_EXCHANGE)`` where the
kernel has it, else two renames with SIGINT/SIGTERM blocked), so readers and an
interrupted writer only ever leave the complete old set or the complete new one.
Hidden siblings left by a killed writer (``.<name>.quadadrc-*``) are never read as runs
and are removed by the next writer once their process is gone.
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import re
import shutil
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from quadadrc.files import atomic_write, fsync_path, pid_alive
from quadadrc.interrupts import Interrupted, abort_on_signals, uninterruptible

__all__ = ["signals_table", "write_timeseries", "json_safe", "write_summary", "read_summary", "read_timeseries",
           "find_runs", "OutputError", "check_name", "prepare_out_dir", "RunSet", "MANIFEST", "read_manifest",
           "RUN_ID_KEY", "write_text", "run_set_bytes", "is_leftover", "safe_stem", "clean_leftovers", "atomic_write",
           "Interrupted", "abort_on_signals"]

#: The manifest that marks a complete run set.
MANIFEST = "runset.json"
#: Parquet schema metadata key (and summary.json key) holding the run set's id.
RUN_ID_KEY = "quadadrc.run_id"
#: Hidden siblings of an output directory ``d``: ``.d.quadadrc-tmp-<pid>-…`` (being
#: written, or the old set after an exchange) and ``.d.quadadrc-old-<pid>-…`` (the old set
#: during a two-rename swap).
_SIBLING = re.compile(r"^\.(?P<name>.+)\.quadadrc-(?:tmp|old)-(?P<pid>\d+)-")
#: A run, variant or scenario name used as a file or directory name.
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]*$")
NAME_MAX = 64
#: summary.json files larger than this are refused unread (ours are a few kB).
SUMMARY_MAX_BYTES = 16 * 2**20
#: Memory of a run set while it is computed and written (peak RSS measured on paper-sim,
#: 2 001 to 600 001 rows, one and three controllers, and paper-flight-wind, 2 × 200 001
#: rows): a fixed part (matplotlib rendering the figures, the PDF backend) and, per logged
#: row of every run, the core's buffer (its signals), the index series (at most 10) and up
#: to 200 columns of working copies (the metrics' error arrays, the Arrow/Parquet/CSV
#: writers, the plotted lines; the flight figures overlay both runs, hence the most).
FIXED_BYTES = 128 * 2**20
INDEX_SERIES_COLUMNS = 10
WORKING_COLUMNS = 200


class OutputError(ValueError):
    """An output location or a run's files cannot be used; the message is one line that
    names the path (CLI: exit code 2, nothing written)."""


# --------------------------------------------------------------------------- names and places

def check_name(name: Any, what: str) -> str:
    """Return ``name`` if it is safe as one file or directory name, else raise.

    Safe: 1 to :data:`NAME_MAX` characters of letters, digits, ``_ . + -``, not starting
    with ``. + -`` (so never ``.``, ``..``, a hidden file or an option), hence no path
    separator, NUL or control character.

    Raises
    ------
    OutputError
        Naming ``what`` and the offending name.
    """
    if not isinstance(name, str):
        raise OutputError(f"{what} {name!r}: must be a string")
    shown = repr(name if len(name) <= NAME_MAX else name[:NAME_MAX] + "…")
    if not name or len(name) > NAME_MAX or not _NAME.match(name):
        raise OutputError(f"{what} {shown} cannot be a file name; allowed: 1 to {NAME_MAX} letters, digits, "
                          f"_ . + - (not starting with . + -)")
    return name


def safe_stem(text: str) -> str:
    """``text`` with every character :func:`check_name` refuses replaced by ``_`` (and
    cut to :data:`NAME_MAX`): for names derived from paths, e.g. ``compare``'s default."""
    s = re.sub(r"[^A-Za-z0-9_.+-]", "_", text)[:NAME_MAX]
    return "_" + s[1:] if s and s[0] in ".+-" else (s or "_")


def is_leftover(path: Path) -> bool:
    """Whether ``path`` is a hidden sibling a writer of run sets leaves while working."""
    return _SIBLING.match(path.name) is not None


def _replaceable(d: Path) -> str | None:
    """None when directory ``d`` may be replaced by a run set, else why not."""
    try:
        entries = list(d.iterdir())
    except OSError as exc:
        return f"cannot be listed ({exc.strerror})"
    known = {MANIFEST, "comparison.md", "figures"}
    manifest = d / MANIFEST
    if manifest.is_file():
        with contextlib.suppress(OSError, ValueError, AttributeError, TypeError):
            known |= {f.split("/")[0] for f in json.loads(manifest.read_text(encoding="utf-8"))["files"]}
    for e in entries:
        if e.name in known or is_leftover(e) or (e.is_dir() and (e / "summary.json").is_file()):
            continue
        return f"holds {e.name!r}, which is not part of a quadadrc run set"
    return None


def prepare_out_dir(path: str | Path, *, replace: bool = True, inputs: Sequence[Path] = ()) -> Path:
    """Check, before any work, that ``path`` can receive a run set; return it absolute.

    ``path`` must not be a file, the file-system root, the home directory, the current
    directory or one holding it; its nearest existing ancestor must be a writable
    directory (missing parents are created when the set is written). An existing
    directory is replaced only if ``replace`` and it holds nothing but quadadrc outputs
    (a manifest, run directories, ``figures/``, ``comparison.md``). It must not be, hold
    or lie inside one of ``inputs`` (readers never overwrite what they read).

    Raises
    ------
    OutputError
        One line naming the path and the reason; nothing has been written.
    """
    raw = str(path)
    if "\0" in raw or not raw:
        raise OutputError(f"output directory {raw!r}: not a usable path")
    try:
        p = Path(raw).expanduser().resolve()
        cwd = Path.cwd().resolve()
        home = Path.home().resolve()
    except (OSError, RuntimeError, KeyError) as exc:
        raise OutputError(f"output directory {raw}: cannot be resolved ({exc})") from None
    if p == Path(p.anchor) or p == home or p == cwd or p in cwd.parents:
        raise OutputError(f"output directory {raw}: is {p}, which holds the current directory or is the root "
                          "or home directory; a run set replaces its directory, choose one of its own")
    if len(("." + p.name + ".quadadrc-old-4294967296-12345678").encode()) > 255:
        raise OutputError(f"output directory {raw}: name too long")
    for inp in inputs:
        i = Path(inp).resolve()
        if p == i or i in p.parents or p in i.parents:
            raise OutputError(f"output directory {raw}: overlaps the input {inp}; choose another --out")
    if p.exists() or p.is_symlink():
        if not p.is_dir():
            raise OutputError(f"output directory {raw}: exists and is not a directory")
        if not replace:
            raise OutputError(f"output directory {raw}: exists; use --force to replace it")
        why = _replaceable(p)
        if why:
            raise OutputError(f"output directory {raw}: {why}; choose another --out or empty it")
    parent = p.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"output directory {raw}: {parent} is not a directory")
    try:  # a real probe: access() says yes to root on read-only or special file systems
        os.rmdir(tempfile.mkdtemp(prefix=f".{p.name}.quadadrc-tmp-{os.getpid()}-probe-", dir=parent))
    except OSError as exc:
        raise OutputError(f"output directory {raw}: {parent} is not writable ({exc.strerror})") from None
    return p


def run_set_bytes(rows: int | float, n_signals: int, n_runs: int) -> float:
    """Memory a run set needs while it is computed and written (bytes, an upper estimate).

    :data:`FIXED_BYTES` plus, for each of ``n_runs`` runs of ``rows`` logged rows,
    ``n_signals`` + :data:`INDEX_SERIES_COLUMNS` + :data:`WORKING_COLUMNS` float64
    columns. Float, so an absurd duration gives a large number instead of an overflow.
    """
    return FIXED_BYTES + 8.0 * float(rows) * n_runs * (n_signals + INDEX_SERIES_COLUMNS + WORKING_COLUMNS)


# --------------------------------------------------------------------------- atomic files

def write_text(path: str | Path, text: str) -> Path:
    """Write a UTF-8 text file atomically (temporary file, fsync, rename)."""
    return atomic_write(Path(path), lambda tmp: tmp.write_text(text, encoding="utf-8"), sync_dir=False)


def signals_table(signals: Mapping[str, np.ndarray], extra: Mapping[str, np.ndarray] | None = None) -> pa.Table:
    """One Arrow table of every signal (float64 columns, in the given order).

    Parameters
    ----------
    signals : mapping of str to numpy.ndarray
        Logged signals of one run.
    extra : mapping of str to numpy.ndarray, optional
        More columns of the same length (e.g. the receding-horizon indices).

    Returns
    -------
    pyarrow.Table
    """
    cols = dict(signals)
    for k, v in (extra or {}).items():
        if k in cols:
            raise ValueError(f"column {k!r} would be written twice")
        cols[k] = v
    n = {len(v) for v in cols.values()}
    if len(n) > 1:
        raise ValueError(f"columns differ in length: {sorted(n)}")
    return pa.table({k: pa.array(np.asarray(v, dtype=np.float64)) for k, v in cols.items()})


def write_timeseries(table: pa.Table, directory: str | Path,
                     metadata: Mapping[str, str] | None = None) -> tuple[Path, Path]:
    """Write ``timeseries.parquet`` and ``timeseries.csv`` in ``directory``, each atomically.

    Parameters
    ----------
    table : pyarrow.Table
    directory : path-like
        Created if missing.
    metadata : mapping of str to str, optional
        Added to the Parquet schema metadata (e.g. :data:`RUN_ID_KEY`).

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        The Parquet and CSV paths.
    """
    d = Path(directory)
    if metadata:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                               **{k.encode(): str(v).encode() for k, v in metadata.items()}})
    pq_path = atomic_write(d / "timeseries.parquet", lambda tmp: pq.write_table(table, tmp, compression="zstd"),
                           sync_dir=False)
    csv_path = atomic_write(d / "timeseries.csv", lambda tmp: pacsv.write_csv(table, tmp), sync_dir=False)
    return pq_path, csv_path


def json_safe(value: Any) -> Any:
    """Convert NumPy scalars and arrays to Python, and non-finite floats to ``None``."""
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_summary(summary: Mapping[str, Any], directory: str | Path) -> Path:
    """Write ``summary.json`` atomically (strict JSON: NaN and infinities become ``null``)."""
    text = json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"
    return write_text(Path(directory) / "summary.json", text)


# --------------------------------------------------------------------------- the run set

_RENAME_EXCHANGE = 2  # linux/fs.h


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one system call (Linux ``renameat2``); False where unsupported."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd = -100
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: this file system cannot; rename instead
        return False
    raise OSError(err, os.strerror(err), str(b))


def clean_leftovers(final: Path) -> list[Path]:
    """Remove the hidden siblings of ``final`` whose writing process is gone; return them."""
    removed = []
    with contextlib.suppress(OSError):
        for e in final.parent.iterdir():
            m = _SIBLING.match(e.name)
            if m and m["name"] == final.name and not pid_alive(int(m["pid"])):
                shutil.rmtree(e, ignore_errors=True)
                removed.append(e)
    return removed


class RunSet:
    """An output directory written as a unit.

    Use as a context manager: :attr:`dir` is a hidden temporary sibling of ``final`` to
    write into; :meth:`commit` writes the manifest, fsyncs every file and directory and
    swaps the set into place. Leaving the block without committing (an error, a signal
    turned into an exception, a failed run) removes the temporary directory, and
    ``final`` is as it was.

    Parameters
    ----------
    final : pathlib.Path
        The output directory (checked with :func:`prepare_out_dir` first).
    command : str
        Recorded in the manifest.
    info : mapping, optional
        More manifest fields (scenario name, sources).
    """

    def __init__(self, final: Path, command: str, info: Mapping[str, Any] | None = None):
        self.final = Path(final)
        self.command = command
        self.info = dict(info or {})
        self.run_id = f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{uuid.uuid4().hex[:12]}"
        self.dir: Path | None = None
        self.committed = False
        self.swap_s = float("nan")

    def __enter__(self) -> "RunSet":
        self.final.parent.mkdir(parents=True, exist_ok=True)
        clean_leftovers(self.final)
        with uninterruptible():  # the directory exists only once it is known for removal
            self.dir = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.quadadrc-tmp-{os.getpid()}-",
                                             dir=self.final.parent))
        return self

    def __exit__(self, *exc) -> bool:
        if not self.committed and self.dir is not None:
            with uninterruptible():
                shutil.rmtree(self.dir, ignore_errors=True)
        return False

    def _manifest(self) -> dict:
        files = {}
        for root, dirs, names in os.walk(self.dir):
            dirs.sort()
            for n in sorted(names):
                p = Path(root) / n
                files[p.relative_to(self.dir).as_posix()] = p.stat().st_size
        return {"format": "quadadrc run set", "version": 1, "run_id": self.run_id, "command": self.command,
                "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **json_safe(self.info),
                "files": files}

    def commit(self) -> None:
        """Write the manifest, fsync the set, swap it into place, remove the old set."""
        write_text(self.dir / MANIFEST, json.dumps(self._manifest(), indent=2) + "\n")
        for root, dirs, _ in os.walk(self.dir):
            for d in dirs:
                fsync_path(Path(root) / d, directory=True)
        fsync_path(self.dir, directory=True)
        t0 = time.perf_counter()
        with uninterruptible():
            old = self._swap()
            self.committed = True
            fsync_path(self.final.parent, directory=True)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        self.swap_s = time.perf_counter() - t0

    def _swap(self) -> Path | None:
        """Put :attr:`dir` at :attr:`final`; return where the old set now is, if any."""
        new, final = self.dir, self.final
        if not (final.exists() or final.is_symlink()):
            os.rename(new, final)
            return None
        if _exchange(new, final):
            return new  # the old set now has the temporary name
        old = final.with_name(f".{final.name}.quadadrc-old-{os.getpid()}-{uuid.uuid4().hex[:8]}")
        os.rename(final, old)
        try:
            os.rename(new, final)
        except BaseException:
            os.rename(old, final)
            raise
        return old


def read_manifest(directory: str | Path) -> dict | None:
    """The manifest of a run set, or None when there is none (or it does not parse)."""
    try:
        value = _read_json(Path(directory) / MANIFEST)
    except OutputError:
        return None
    return value if isinstance(value.get("files"), dict) else None


# --------------------------------------------------------------------------- reading

class _Constant(ValueError):
    pass


def _refuse_constant(token: str):
    raise _Constant(token)


def _read_json(path: Path) -> dict:
    """A JSON object from ``path``; every failure is an :class:`OutputError` naming it."""
    try:
        with open(path, "rb") as f:
            data = f.read(SUMMARY_MAX_BYTES + 1)
    except FileNotFoundError:
        raise OutputError(f"{path}: missing") from None
    except OSError as exc:
        raise OutputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(data) > SUMMARY_MAX_BYTES:
        raise OutputError(f"{path}: larger than {SUMMARY_MAX_BYTES // 2**20} MiB, not a summary")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise OutputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        value = json.loads(text, parse_constant=_refuse_constant)
    except _Constant as exc:
        raise OutputError(f"{path}: not strict JSON ({exc.args[0]} is not a JSON value)") from None
    except json.JSONDecodeError as exc:
        raise OutputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except RecursionError:
        raise OutputError(f"{path}: not valid JSON (nested too deeply)") from None
    except ValueError as exc:  # e.g. an integer beyond Python's digit limit
        raise OutputError(f"{path}: not valid JSON ({str(exc)[:80]})") from None
    if not isinstance(value, dict):
        raise OutputError(f"{path}: expected a JSON object, got {type(value).__name__}")
    return value


#: Fields of summary.json that ``compare`` computes with: (key, lower bound, bound allowed).
SUMMARY_NUMBERS = (("rms_window_s", 0.0, False), ("hf_cutoff_hz", 0.0, False), ("transient_s", 0.0, True))


def _finite_number(v: Any) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond every float
        return False


def read_summary(directory: str | Path) -> dict:
    """Read a ``summary.json`` written by :func:`write_summary`.

    Raises
    ------
    OutputError
        One line naming the file: missing, unreadable, over :data:`SUMMARY_MAX_BYTES`,
        not UTF-8, not strict JSON, not an object, or one of :data:`SUMMARY_NUMBERS`
        present but not a finite number above its bound (``null`` is allowed).
    """
    path = Path(directory) / "summary.json"
    value = _read_json(path)
    for key, bound, inclusive in SUMMARY_NUMBERS:
        v = value.get(key)
        if v is None:
            continue
        if not _finite_number(v) or not (v >= bound if inclusive else v > bound):
            shown = repr(v) if len(repr(v)) <= 40 else repr(v)[:40] + "…"
            raise OutputError(f"{path}: {key} must be a finite number {'≥' if inclusive else '>'} {bound:g}, "
                              f"got {shown}")
    return value


def read_timeseries(directory: str | Path, required: Sequence[str] = (),
                    max_bytes: float = math.inf) -> dict[str, np.ndarray]:
    """Every column of ``timeseries.parquet`` in ``directory`` as float64 arrays.

    Parameters
    ----------
    directory : path-like
    required : sequence of str
        Columns that must be present.
    max_bytes : float
        Refuse (from the file's metadata, before reading) a table larger than this in memory.

    Raises
    ------
    OutputError
        One line naming the file: missing, not Parquet, too large, a required column
        missing, or a column that is not numeric.
    """
    path = Path(directory) / "timeseries.parquet"
    try:
        meta = pq.read_metadata(path)
        if 8.0 * meta.num_rows * meta.num_columns > max_bytes:
            raise OutputError(f"{path}: {meta.num_rows} rows × {meta.num_columns} columns would need "
                              f"{8.0 * meta.num_rows * meta.num_columns / 2**30:.3g} GiB, over the memory budget")
        table = pq.read_table(path)
    except OutputError:
        raise
    except FileNotFoundError:
        raise OutputError(f"{path}: missing") from None
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise OutputError(f"{path}: not a readable Parquet file ({str(exc).splitlines()[0][:120]})") from None
    missing = [c for c in required if c not in table.column_names]
    if missing:
        raise OutputError(f"{path}: missing the signals {', '.join(missing)}")
    out = {}
    for name in table.column_names:
        col = table.column(name)
        if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
            raise OutputError(f"{path}: column {name!r} is {col.type}, not numbers")
        out[name] = col.to_numpy(zero_copy_only=False).astype(np.float64)
    return out


def find_runs(path: str | Path) -> list[Path]:
    """The run directories at ``path``: itself if it holds ``summary.json`` and
    ``timeseries.parquet``, else its immediate subdirectories that do (sorted by name).
    Hidden directories (a writer's temporaries among them) are never runs.

    Raises
    ------
    FileNotFoundError
        ``path`` is missing, is a writer's temporary directory or holds no run.
    """
    p = Path(path)
    is_run = lambda d: (d / "summary.json").is_file() and (d / "timeseries.parquet").is_file()  # noqa: E731
    if not p.is_dir():
        raise FileNotFoundError(f"{p}: no such directory")
    if is_leftover(p.resolve()):
        raise FileNotFoundError(f"{p}: an unfinished temporary directory of quadadrc, not a run")
    if is_run(p):
        return [p]
    runs = sorted(d for d in p.iterdir() if not d.name.startswith(".") and d.is_dir() and is_run(d))
    if not runs:
        raise FileNotFoundError(f"{p}: no run here (a run directory holds summary.json and timeseries.parquet)")
    return runs
