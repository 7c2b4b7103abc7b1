"""Running a study: chunks of runs through the core, one Parquet part file per chunk,
resumable, locally in processes or on a Dask distributed cluster.

Layout of a study directory::

    study.json              the manifest: the spec, its digest, runs, chunks, columns
    parts/part-000042.parquet   chunk 42's rows (written atomically, complete or absent)
    runs.parquet            every part, in run order (written when the last part is in)

Columns: run, point, rep, seed, the varied keys (float64; string or bool for a
categorical axis or choice), status, error, the flags, the core summary, then the log
indices of ``spec.indices`` (:mod:`quadadrc.study.indices`).

A restarted study with the same spec skips the parts present; a different spec in the
same directory is refused. Rows depend on (spec, run index) only, so any chunking,
worker count or scheduler gives the same dataset.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import pyarrow as pa
import pyarrow.parquet as pq

from quadadrc import core
from quadadrc._core import ffi
from quadadrc.files import atomic_write, remove_stale_temporaries
from quadadrc.scenario import ScenarioError, core_config, flight_config, is_flight
from quadadrc.study.spec import StudySpec

__all__ = ["MANIFEST", "DATASET", "StudyError", "run_chunk", "open_study", "run_study", "read_results",
           "summary_columns"]

MANIFEST = "study.json"
DATASET = "runs.parquet"
PARTS = "parts"
#: Row status: the core ran it; the scenario validation refused it; the core refused it.
OK, INVALID, REFUSED = "ok", "invalid", "refused"


class StudyError(ValueError):
    """A study directory that cannot be used (another study's, unreadable); one line."""


def summary_columns(flight: bool) -> list[str]:
    """The core summary's fields (``qa_sim_summary`` or ``qa_flight_summary``), in order."""
    t = ffi.typeof("qa_flight_summary" if flight else "qa_sim_summary")
    return [name for name, _ in t.fields if name != "status"]


def _part_name(index: int) -> str:
    return f"part-{index:06d}.parquet"


def _schema(spec: StudySpec, flight: bool) -> pa.Schema:
    fields = [pa.field("run", pa.int64()), pa.field("point", pa.int64()), pa.field("rep", pa.int64()),
              pa.field("seed", pa.int64())]
    kinds = {"number": pa.float64(), "bool": pa.bool_(), "string": pa.string()}
    for var in [*spec.axes, *spec.draws]:
        fields.append(pa.field(var.key, kinds[var.kind]))
    fields += [pa.field("status", pa.string()), pa.field("error", pa.string()),
               pa.field("stable", pa.bool_()), pa.field("diverged", pa.bool_()), pa.field("saturated", pa.bool_())]
    for name in summary_columns(flight):
        if name == "diverged":
            continue
        ctype = dict(ffi.typeof("qa_flight_summary" if flight else "qa_sim_summary").fields)[name].type
        kind = pa.int64() if ctype.cname in ("int", "long") else pa.float64()
        fields.append(pa.field(name, kind))
    for name in spec.indices:  # from the logged signals (quadadrc.study.indices)
        fields.append(pa.field(name, pa.float64()))
    return pa.schema(fields)


def _one_line(exc: Exception) -> str:
    problems = getattr(exc, "problems", None)
    return "; ".join(problems) if problems else str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def run_chunk(spec_dict: Mapping[str, Any], index: int) -> pa.Table:
    """Compute chunk ``index`` of a study (a picklable task for processes or Dask).

    Paper-model runs go to :func:`quadadrc.core.simulate_batch` together (summary only);
    flight runs to :func:`quadadrc.flight.simulate_flight` one by one. With log indices
    (``spec.indices``) each run keeps its log only until its indices are computed (the
    paper model's batch split to :data:`quadadrc.study.indices.LOG_BUDGET_BYTES`). A run
    whose scenario does not validate, or that the core refuses, is a row with its status
    and the reason, and NaN indices.
    """
    spec = StudySpec.from_dict(spec_dict)
    flight = spec.flight()
    rows, configs, where, scns = [], [], [], []
    for run in spec.chunk_runs(index):
        values, seed = spec.run_values(run)
        row = {"run": run, "point": run // spec.n, "rep": run % spec.n, "seed": seed, **values,
               "status": OK, "error": ""}
        try:
            scn = spec.scenario_for(values, seed)
            cfg = flight_config(scn) if is_flight(scn) else core_config(scn, spec.controller)
        except (ScenarioError, core.ConfigError, core.CoreError) as exc:
            row.update(status=INVALID, error=_one_line(exc))
            cfg = None
        if cfg is not None and not flight:
            try:  # one refused vehicle must not sink the whole batch
                core.check(core.lib.qa_sim_check(core.new_sim_config(cfg)), "simulation configuration")
            except (core.ConfigError, core.CoreError) as exc:
                row.update(status=REFUSED, error=_one_line(exc))
                cfg = None
        rows.append(row)
        if cfg is not None:
            configs.append(cfg)
            where.append(len(rows) - 1)
            scns.append(scn)
    summaries = _simulate(configs, flight, rows, where, scns, spec.indices)
    for i, s in zip(where, summaries):
        if s is not None:
            rows[i].update({k: v for k, v in s.items() if k != "status"})
    return _table(spec, flight, rows)


def _reduce(result, scn, indices: list) -> dict:
    """A run's summary with its log indices; the log is not kept."""
    from quadadrc.study.indices import compute

    return {**result.summary, **(compute(indices, result.signals, scn) if indices else {})}


def _batch_size(configs: list, indices: list) -> int:
    """Vehicles per core call: every one without a log; with one, as many as fit the budget."""
    from quadadrc.study.indices import LOG_BUDGET_BYTES

    if not indices:
        return max(1, len(configs))
    rows = max(int(core.lib.qa_sim_rows(core.new_sim_config(c))) for c in configs)
    return max(1, min(len(configs), LOG_BUDGET_BYTES // max(1, rows * len(core.SIGNALS) * 8)))


def _simulate(configs: list, flight: bool, rows: list, where: list, scns: list, indices: list) -> list:
    if not configs:
        return []
    if not flight:
        out, step = [], _batch_size(configs, indices)
        for j in range(0, len(configs), step):
            results = core.simulate_batch(configs[j:j + step], log=bool(indices))
            out += [_reduce(r, scn, indices) for r, scn in zip(results, scns[j:j + step])]
            del results  # the logs go before the next batch
        return out
    from quadadrc.flight import simulate_flight

    out = []
    for cfg, i, scn in zip(configs, where, scns):
        try:
            out.append(_reduce(simulate_flight(cfg, log=bool(indices)), scn, indices))
        except (core.ConfigError, core.CoreError) as exc:
            rows[i].update(status=REFUSED, error=_one_line(exc))
            out.append(None)
    return out


def _table(spec: StudySpec, flight: bool, rows: list) -> pa.Table:
    schema = _schema(spec, flight)
    cols: dict[str, list] = {f.name: [] for f in schema}
    for row in rows:
        ran = row["status"] == OK
        diverged = bool(row.get("diverged", False)) if ran else None
        sat = (row.get("thrust_saturated_steps", 0) + row.get("angle_saturated_steps", 0)
               + row.get("torque_saturated_steps", 0) > 0) if ran else None
        row = {**row, "diverged": diverged, "saturated": sat, "stable": (not diverged) if ran else False}
        for f in schema:
            v = row.get(f.name)
            if v is None and pa.types.is_floating(f.type):
                v = float("nan")
            cols[f.name].append(v)
    return pa.table(cols, schema=schema)


# --------------------------------------------------------------------------- directory

def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise StudyError(f"{path}: cannot read the study manifest ({exc})") from None


def open_study(spec: StudySpec, out: Path) -> list[int]:
    """Create or reopen the study directory ``out``; return the chunks still to compute.

    Raises
    ------
    StudyError
        ``out`` is a file, holds other files, or holds a study with another spec.
    """
    out = Path(out)
    manifest = out / MANIFEST
    digest = spec.digest()
    if out.exists() and not out.is_dir():
        raise StudyError(f"--out {out}: is not a directory")
    if manifest.exists():
        old = _read_json(manifest)
        if old.get("digest") != digest:
            raise StudyError(f"--out {out}: holds another study (spec digest {str(old.get('digest'))[:12]}, "
                             f"this one {digest[:12]}); choose another --out or remove it")
    elif out.exists() and any(p.name not in (PARTS, DATASET) for p in out.iterdir()):
        raise StudyError(f"--out {out}: not empty and not a study directory")
    else:
        flight = spec.flight()
        schema = _schema(spec, flight)
        body = {"kind": "quadadrc.sweep", "digest": digest, "spec": spec.as_dict(), "source": spec.source,
                "runs": spec.runs, "chunks": spec.chunks, "flight": flight, "columns": schema.names,
                "column_types": {f.name: str(f.type) for f in schema},
                "varied": {v.key: v.kind for v in [*spec.axes, *spec.draws]}}  # number, bool or string
        atomic_write(manifest, lambda p: p.write_text(json.dumps(body, indent=1, default=str)))
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out / PARTS)      # a part a killed run was writing: recomputed
    return [i for i in range(spec.chunks) if not (out / PARTS / _part_name(i)).exists()]


def _write_part(out: Path, index: int, table: pa.Table) -> None:
    atomic_write(out / PARTS / _part_name(index), lambda p: pq.write_table(table, p))


def _finish(spec: StudySpec, out: Path) -> pa.Table:
    parts = [pq.read_table(out / PARTS / _part_name(i)) for i in range(spec.chunks)]
    table = pa.concat_tables(parts)
    atomic_write(out / DATASET, lambda p: pq.write_table(table, p))
    return table


def read_results(out: str | os.PathLike) -> "pandas.DataFrame":  # noqa: F821
    """The dataset of a finished study (``runs.parquet``) as a DataFrame."""
    path = Path(out) / DATASET
    if not path.exists():
        raise StudyError(f"{path}: missing (the study is not finished; rerun the sweep to resume it)")
    return pq.read_table(path).to_pandas()


# --------------------------------------------------------------------------- executors

def _local(spec_dict: dict, todo: list[int], workers: int) -> Iterable[tuple[int, pa.Table]]:
    if workers <= 1:
        for i in todo:
            yield i, run_chunk(spec_dict, i)
        return
    pool = ProcessPoolExecutor(max_workers=workers)
    try:
        pending = {pool.submit(run_chunk, spec_dict, i): i for i in todo[: 2 * workers]}
        queue = list(todo[2 * workers:])
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                if queue:
                    j = queue.pop(0)
                    pending[pool.submit(run_chunk, spec_dict, j)] = j
                yield i, fut.result()
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def _dask(spec_dict: dict, todo: list[int], scheduler: Any) -> Iterable[tuple[int, pa.Table]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ImportError("--scheduler needs Dask distributed: pip install 'quadadrc[study]'") from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        futures = [client.submit(run_chunk, spec_dict, i, key=f"quadadrc-chunk-{i}-{spec_dict['_digest']}",
                                 pure=False) for i in todo]
        index = {f.key: i for f, i in zip(futures, todo)}
        for fut in as_completed(futures):
            yield index[fut.key], fut.result()
            fut.release()
    finally:
        if client is not scheduler:
            client.close()


def run_study(spec: StudySpec, out: str | os.PathLike, *, workers: int | None = None, scheduler: Any = None,
              progress: Callable[[int, int], None] | None = None) -> pa.Table:
    """Run (or resume) a study into ``out``; return the whole dataset.

    Parameters
    ----------
    spec : StudySpec
    out : path
        The study directory.
    workers : int, optional
        Local processes (default: every core); 1 runs in this process.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (``tcp://HOST:8786``) or client: the chunks run there.
    progress : callable(done_runs, total_runs), optional
        Called once at the start (parts already present) and after each chunk.
    """
    out = Path(out)
    todo = open_study(spec, out)
    done = spec.runs - sum(len(spec.chunk_runs(i)) for i in todo)
    if progress:
        progress(done, spec.runs)
    spec_dict = {**spec.as_dict(), "_digest": spec.digest()[:16]}
    if scheduler is not None:
        results = _dask(spec_dict, todo, scheduler)
    else:
        results = _local(spec_dict, todo, workers if workers is not None else (os.cpu_count() or 1))
    for i, table in results:
        _write_part(out, i, table)
        done += table.num_rows
        if progress:
            progress(done, spec.runs)
    return _finish(spec, out)
