"""``quadadrc export``: a flight log or simulation runs to one MCAP file for Foxglove.

The file is written by the Foxglove SDK's own MCAP writer (``foxglove.open_mcap``) on
the channels of :mod:`quadadrc.export.channels`; message times are the source's own
``t_s`` (a flight log: monotonic seconds; a simulation: seconds from its start) in
nanoseconds. The output is written to a temporary file beside it, fsynced and renamed
(:func:`quadadrc.files.atomic_file`): after any failure or signal it is complete or absent.

Sources:

* a flight log (``.qalog``): every record the reader recovers; damaged chunks, a
  truncated tail and gaps are skipped by :func:`~quadadrc.runtime.flightlog.read_flight_log`
  and listed in :attr:`ExportReport.problems`, so are records and events without a
  usable time;
* a run directory (``summary.json`` + ``timeseries.parquet``), paper model or rigid body;
* an output directory of ``quadadrc simulate`` holding several runs: each run's topics
  and frames under ``/<run>`` (``/adrc/drone/pose``, frame ``adrc/base_link``); a run
  that cannot be read is listed as a problem and the others are exported.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
import numpy as np

from quadadrc.export.channels import GROUPS, POSE, REF, Publisher, flight_names, require_sdk

__all__ = ["ExportError", "ExportReport", "Source", "load_sources", "export_mcap", "default_out", "PATH_POINTS"]

#: Most points of the reference path drawn in the 3-D panel.
PATH_POINTS = 2000


class ExportError(ValueError):
    """The input or the output cannot be used (one line naming the path; nothing written)."""


@dataclass
class Source:
    """One flight or run to export: columns under flight-log names, events, what was wrong."""

    name: str
    columns: dict[str, np.ndarray]
    events: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    fan: dict | None = None


@dataclass
class ExportReport:
    """What :func:`export_mcap` wrote.

    Attributes
    ----------
    path : Path
    counts : dict
        Messages per topic.
    rows : int
        Rows exported (of every source).
    problems : list of str
        What could not be exported (damaged chunks, unreadable runs, rows without a time).
    """

    path: Path
    counts: dict
    rows: int
    problems: list

    @property
    def complete(self) -> bool:
        return not self.problems


def _flight_log_source(path: Path) -> Source:
    from quadadrc.runtime.flightlog import FlightLogError, read_flight_log

    try:
        log = read_flight_log(path)
    except FlightLogError as exc:
        raise ExportError(str(exc)) from None
    rec = log.records
    columns = {n: np.asarray(rec[n], dtype=np.float64) for n in rec.dtype.names}
    problems = [f"{path}: {p}" for p in log.header["reader"]["problems"]]
    meta = {"source": str(path), "kind": "flight log", "created_utc": str(log.header.get("created_utc", "")),
            "config": json.dumps(log.header.get("config", {}), default=str)}
    return Source("", columns, list(log.events), problems, meta)


def _run_source(run: Path, name: str) -> Source:
    from quadadrc.outputs import read_summary, read_timeseries

    summary = read_summary(run)
    table = read_timeseries(run, required=("t_s",))
    names = flight_names(list(table))
    columns = {names[c]: v for c, v in table.items()}
    scenario = summary.get("scenario") or {}
    fan = None
    if summary.get("wind") and isinstance(scenario.get("wind"), dict):
        fan = scenario["wind"].get("fan")
    meta = {"source": str(run), "kind": f"simulation ({summary.get('kind', 'paper')})",
            "summary": json.dumps(summary, default=str)}
    return Source(name, columns, [], [], meta, fan if isinstance(fan, dict) else None)


def load_sources(path: str | os.PathLike) -> list[Source]:
    """The flights or runs at ``path`` (a flight log file, a run or an output directory).

    Raises
    ------
    ExportError
        Nothing at ``path`` can be read (the message says why).
    """
    from quadadrc.outputs import OutputError, find_runs

    p = Path(path)
    if not p.exists():
        raise ExportError(f"{p}: no such file or directory")
    if not p.is_dir():
        return [_flight_log_source(p)]
    try:
        runs = find_runs(p)
    except FileNotFoundError as exc:
        raise ExportError(str(exc)) from None
    sources, problems = [], []
    for run in runs:
        try:
            sources.append(_run_source(run, "" if run == p else run.name))
        except OutputError as exc:
            problems.append(f"{exc} (run not exported)")
    if not sources:
        raise ExportError("; ".join(problems) or f"{p}: no readable run")
    sources[0].problems.extend(problems)
    return sources


def default_out(path: str | os.PathLike) -> Path:
    """``LOG.mcap`` beside a flight log, ``DIR.mcap`` beside a run directory."""
    p = Path(path)
    return p.with_suffix(".mcap") if p.is_file() else p.parent / f"{p.resolve().name}.mcap"


def _selected_rows(t: np.ndarray, rate_hz: float | None) -> tuple[np.ndarray, int]:
    """Indices of the rows to export (finite, non-negative times; at most ``rate_hz``) and
    how many rows had no usable time."""
    ok = np.isfinite(t) & (t >= 0)
    idx = np.flatnonzero(ok)
    if rate_hz is not None and idx.size:
        bins = np.floor(t[idx] * rate_hz + 1e-6)   # 1e-6: a grid time 0.03 s is in bin 3, not 2.999…
        keep = np.concatenate(([True], bins[1:] != bins[:-1]))
        idx = idx[keep]
    return idx, int((~ok).sum())


def _path_points(cols: dict[str, np.ndarray]) -> list[tuple[float, float, float, float]]:
    ref = np.column_stack([cols[c] for c in REF])
    ref = ref[np.all(np.isfinite(ref), axis=1)]
    if len(ref) > PATH_POINTS:
        ref = ref[np.linspace(0, len(ref) - 1, PATH_POINTS).round().astype(int)]
    return [tuple(map(float, r)) for r in ref]


def publish_source(pub: Publisher, src: Source, rate_hz: float | None = None) -> tuple[int, list[str]]:
    """Every message of ``src`` on ``pub`` in time order; returns (rows, problems)."""
    cols = src.columns
    t = cols["t_s"]
    idx, bad_t = _selected_rows(t, rate_hz)
    problems = []
    if bad_t:
        problems.append(f"{src.metadata.get('source', src.name)}: {bad_t} rows without a finite time (not exported)")
    wanted = [c for c in dict.fromkeys([*POSE, *REF, *(c for f in GROUPS.values() for _, c in f)]) if c in cols]
    if idx.size:
        t0 = float(t[idx[0]])
        if pub.has_ref:
            pub.path(t0, _path_points(cols))
        pub.scene_update(t0, src.fan)
    events = sorted((e for e in src.events if isinstance(e, dict)), key=lambda e: _event_time(e))
    bad_events = 0
    k = 0
    lists = {c: cols[c][idx].tolist() for c in wanted}
    times = t[idx].tolist()
    for i, t_s in enumerate(times):
        while k < len(events) and _event_time(events[k]) <= t_s:
            bad_events += not _publish_event(pub, events[k])
            k += 1
        pub.row(t_s, {c: lists[c][i] for c in wanted})
    for ev in events[k:]:
        bad_events += not _publish_event(pub, ev)
    if bad_events:
        problems.append(f"{src.metadata.get('source', src.name)}: {bad_events} events without a usable time "
                        "(not exported)")
    return len(times), problems


def _event_time(ev: dict) -> float:
    t = ev.get("t_s")
    return float(t) if isinstance(t, (int, float)) and math.isfinite(t) else math.inf


def _publish_event(pub: Publisher, ev: dict) -> bool:
    t = _event_time(ev)
    return math.isfinite(t) and pub.event(t, str(ev.get("kind", "")), str(ev.get("message", "")), ev)


def _check_out(src: Path, out: Path, force: bool) -> None:
    if out.exists() or out.is_symlink():
        if not out.is_file():
            raise ExportError(f"{out}: exists and is not a regular file")
        try:
            same = out.samefile(src)
        except OSError:
            same = False
        if same:
            raise ExportError(f"{out}: is the input; choose another --out")
        if not force:
            raise ExportError(f"{out}: exists (pass --force to replace it)")
    if src.is_dir() and out.resolve().is_relative_to(src.resolve()):
        raise ExportError(f"{out}: lies inside the input {src}; choose another --out")
    parent = out.resolve().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise ExportError(f"{out}: cannot write in {parent}")


def export_mcap(path: str | os.PathLike, out: str | os.PathLike | None = None, *, force: bool = False,
                rate_hz: float | None = None) -> ExportReport:
    """Export a flight log or simulation runs (see the module docstring) to MCAP.

    Parameters
    ----------
    path : path-like
        A flight log, a run directory or an output directory of ``quadadrc simulate``.
    out : path-like, optional
        The MCAP file (default :func:`default_out`); replaced only with ``force``.
    rate_hz : float, optional
        Export at most this many rows per second of log time (default: every row).

    Raises
    ------
    ExportError
        Unusable input or output (nothing written).
    ImportError
        The ``foxglove`` extra is not installed.
    """
    from quadadrc.files import atomic_file

    fg = require_sdk()
    src_path = Path(path)
    out_path = Path(out) if out is not None else default_out(src_path)
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ExportError(f"--rate {rate_hz}: must be a positive number of rows per second")
    sources = load_sources(src_path)
    _check_out(src_path, out_path, force)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}
    problems = [p for s in sources for p in s.problems]
    rows = 0
    with atomic_file(out_path) as tmp:
        ctx = fg.Context()
        writer = fg.open_mcap(tmp, context=ctx)
        try:
            for src in sources:
                pub = Publisher(ctx, list(src.columns), prefix=f"/{src.name}" if src.name else "")
                n, more = publish_source(pub, src, rate_hz)
                rows += n
                problems.extend(more)
                counts.update(pub.counts)
                writer.write_metadata(f"quadadrc{'.' + src.name if src.name else ''}", src.metadata)
                pub.close()
            writer.write_metadata("quadadrc.export", {"problems": json.dumps(problems), "rows": str(rows),
                                                      "complete": "true" if not problems else "false"})
        finally:
            writer.close()
    return ExportReport(out_path, counts, rows, problems)


def describe(report: ExportReport) -> list[str]:
    """The lines ``quadadrc export`` prints."""
    total = sum(report.counts.values())
    lines = [f"wrote {report.path}: {report.rows} rows, {total} messages on {len(report.counts)} topics"]
    lines += [f"  {topic:28s} {n}" for topic, n in sorted(report.counts.items())]
    lines += [f"warning: {p}" for p in report.problems]
    return lines


__all__.append("describe")

