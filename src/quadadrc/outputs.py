"""Writing run outputs: time series (Parquet and CSV) and ``summary.json``.

Column names carry their units (``t_s``, ``x_m``, ``thrust_n``, ``rms_position_error_m``),
so the files read the same in pandas, polars and MATLAB.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

__all__ = ["signals_table", "write_timeseries", "json_safe", "write_summary", "read_summary", "read_timeseries",
           "find_runs"]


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


def write_timeseries(table: pa.Table, directory: str | Path) -> tuple[Path, Path]:
    """Write ``timeseries.parquet`` and ``timeseries.csv`` in ``directory``.

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        The Parquet and CSV paths.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    pq_path, csv_path = d / "timeseries.parquet", d / "timeseries.csv"
    pq.write_table(table, pq_path, compression="zstd")
    pacsv.write_csv(table, csv_path)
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
    """Write ``summary.json`` (strict JSON: NaN and infinities become ``null``)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / "summary.json"
    path.write_text(json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path


def read_summary(directory: str | Path) -> dict:
    """Read a ``summary.json`` written by :func:`write_summary`."""
    return json.loads((Path(directory) / "summary.json").read_text(encoding="utf-8"))


def read_timeseries(directory: str | Path) -> dict[str, np.ndarray]:
    """Every column of ``timeseries.parquet`` in ``directory`` as float64 arrays."""
    table = pq.read_table(Path(directory) / "timeseries.parquet")
    return {name: table.column(name).to_numpy().astype(np.float64) for name in table.column_names}


def find_runs(path: str | Path) -> list[Path]:
    """The run directories at ``path``: itself if it holds ``summary.json`` and
    ``timeseries.parquet``, else its immediate subdirectories that do (sorted by name).

    Raises
    ------
    FileNotFoundError
        ``path`` is missing or holds no run.
    """
    p = Path(path)
    is_run = lambda d: (d / "summary.json").is_file() and (d / "timeseries.parquet").is_file()  # noqa: E731
    if not p.is_dir():
        raise FileNotFoundError(f"{p}: no such directory")
    if is_run(p):
        return [p]
    runs = sorted(d for d in p.iterdir() if d.is_dir() and is_run(d))
    if not runs:
        raise FileNotFoundError(f"{p}: no run here (a run directory holds summary.json and timeseries.parquet)")
    return runs
