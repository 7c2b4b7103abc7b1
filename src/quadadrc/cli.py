"""The ``quadadrc`` command line.

Subcommands register themselves in :data:`SUBCOMMANDS`: each entry is a function that
adds one sub-parser (``subparsers.add_parser(...)``) and sets ``func`` to the handler,
a callable taking the parsed arguments and returning the exit code. To add a command
(``compare``, ``fly``, ``plot``, ``replay``, ``betaflight-config`` …), write its
``add_<name>(subparsers)`` (here or in its own module) and append it to the list.

Exit codes: 0 success, 1 a run failed in the core, 2 bad usage, an invalid scenario or an
unusable output directory (nothing written), 130 / 143 interrupted by SIGINT / SIGTERM
(the output directory as it was, or wholly replaced if the signal came after the swap).
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

__all__ = ["main", "build_parser", "SUBCOMMANDS", "EXIT_OK", "EXIT_RUN_FAILED", "EXIT_USAGE"]

EXIT_OK, EXIT_RUN_FAILED, EXIT_USAGE = 0, 1, 2

_MAIN_EPILOG = """\
examples:
  quadadrc simulate scenarios/paper-sim.toml --controller all
  quadadrc simulate scenarios/paper-sim.toml --controller adrc --set run.duration_s=10
  quadadrc simulate scenarios/paper-flight-wind.toml
  quadadrc compare out/paper-flight-wind/wind out/paper-flight-wind/no_wind
  quadadrc simulate --help

Exit codes: 0 success, 1 a run failed in the core, 2 bad usage, invalid scenario or
unusable output directory, 130/143 interrupted (SIGINT/SIGTERM; outputs left as they were).
"""

_SIMULATE_EPILOG = """\
outputs (in DIR, default out/<scenario name>/):
  <run>/timeseries.parquet, timeseries.csv   every signal, units in column names
  <run>/summary.json                         indices, wall time, scenario echoed
  figures/…  .png and .pdf                   the paper's figures (see below)
  comparison.md                              the table printed at the end
  runset.json                                run id, every file and its size

DIR is replaced as a unit: everything is written into a hidden sibling
(.DIR.quadadrc-tmp-…), fsynced, then swapped in, so a re-run replaces every
controller's files and figures together, and a failure, Ctrl-C or SIGTERM leaves the
previous run set untouched. DIR must be empty or hold quadadrc outputs only; a file,
an unwritable place, the current directory or one holding it are refused before any
work. Runs whose logged signals would exceed run.memory_budget_gib (default 4) are
refused with the size they need (shorten run.duration_s or raise run.log_every).

paper-model scenarios (plant.model = "paper"): one <run> per controller (adrc, ct,
pid); figures fig2…fig7.
flight scenarios (plant.model = "rigid", e.g. scenarios/paper-flight.toml): the
flight experiment in silico; <run> is "wind" when the scenario has wind and
"no_wind" otherwise; with run.compare_without_wind = true a wind scenario also runs
its no-wind twin (same seeds, still air). Figures fig10-fig12 (no_wind: tracking,
errors, disturbance estimates), fig13-fig15 (wind: the same) and fig16-fig17 (RMS
indices of thrust, θ*/φ* and the disturbance estimates), runs overlaid.

--set takes a dotted key and a TOML value (a bare word is taken as a string); list
entries are addressed by index. Keys are checked like the file's.

--live [PORT] serves a Foxglove WebSocket on localhost:PORT (default 8765) and, once
the run set is written, streams its runs at real-time pace, 50 rows per second (the
core computes a run in one call); Ctrl-C ends the stream, the run set stays written.
`quadadrc export DIR --to mcap` writes the same channels to a file.

examples:
  quadadrc simulate scenarios/paper-sim.toml --controller all
  quadadrc simulate scenarios/paper-sim.toml --controller adrc \\
      --set outer_loop.observer.z.wn=40 --set run.duration_s=10 --out out/wn40
  quadadrc simulate scenarios/paper-sim-yaw.toml --quiet
  quadadrc simulate scenarios/paper-flight-wind.toml --set run.duration_s=30
  quadadrc simulate scenarios/paper-flight-wind.toml --set run.compare_without_wind=false
"""

_COMPARE_EPILOG = """\
DIR_A and DIR_B are run directories (holding summary.json and timeseries.parquet,
e.g. out/paper-flight-wind/wind) or output directories of `quadadrc simulate` (every
run inside is taken, e.g. out/paper-sim). Paper-model and flight runs may be mixed.

outputs (in --out, default out/compare/<A>_vs_<B>/):
  figures/tracking, errors, disturbances, rms_controls, rms_disturbances (.png, .pdf)
  comparison.md   the indices side by side (also printed)
  runset.json     run id, every file and its size

An existing --out is replaced (as a unit) only with --force; it may never be or lie
inside DIR_A or DIR_B. A summary.json or timeseries.parquet that cannot be read is a
one-line error naming the file (exit 2, nothing written). Hidden directories, such as
the temporaries of an interrupted `quadadrc simulate`, are never taken as runs.

examples:
  quadadrc compare out/paper-flight-wind/wind out/paper-flight-wind/no_wind
  quadadrc compare out/paper-flight out/wn40 --out out/compare/wn40
  quadadrc compare out/paper-sim/adrc out/paper-flight/no_wind --markdown
"""


def _err(msg: str) -> None:
    sys.stderr.write(msg.rstrip("\n") + "\n")


# --------------------------------------------------------------------------- simulate

def add_simulate(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc simulate``."""
    from quadadrc import CONTROLLERS

    p = subparsers.add_parser(
        "simulate", help="run a scenario through the C core; write time series, indices and figures",
        description="Run a scenario (TOML) through the C core for one or all of its controllers, "
                    "then write time series, summary indices, the paper's figures 2-7 and a "
                    "comparison table.",
        epilog=_SIMULATE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file, e.g. scenarios/paper-sim.toml")
    p.add_argument("--controller", "-c", choices=[*CONTROLLERS, "all"], default="all",
                   help="controller to run; 'all' runs the scenario's run.controllers (default: all)")
    p.add_argument("--out", "-o", metavar="DIR", type=Path, default=None,
                   help="output directory (default: out/<scenario name>/)")
    p.add_argument("--set", "-s", metavar="KEY=VALUE", dest="overrides", action="append", default=[],
                   help="override a scenario value, e.g. --set run.duration_s=3 (repeatable)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar, no table (for scripts)")
    from quadadrc.cli_runtime import add_live_option

    add_live_option(p, "of the finished runs, at real-time pace (50 rows/s),")
    p.set_defaults(func=run_simulate)


def run_simulate(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc simulate``: validate everything, then run and write the run set.

    The outputs go into a temporary sibling of the output directory and replace it as a
    unit at the end (:class:`quadadrc.outputs.RunSet`): a failed or interrupted run leaves
    the previous run set as it was.
    """
    from quadadrc import core, outputs
    from quadadrc.flight import FLIGHT_SIGNALS
    from quadadrc.scenario import (ScenarioError, check_with_core, core_config, flight_variants, is_flight,
                                   load_scenario)

    # 1. validate everything before anything is written
    try:
        scn = load_scenario(args.scenario, args.overrides, check=False)
        flight = is_flight(scn)
        if flight:
            if args.controller not in ("all", "adrc"):
                raise ScenarioError([f"--controller {args.controller}: a flight scenario (plant.model = 'rigid') "
                                     "runs the outer ADRC loop only; defined: adrc"], args.scenario)
            n_runs = 2 if scn.run.compare_without_wind else 1
            _check_memory(scn, n_runs, len(FLIGHT_SIGNALS), args.scenario)
            check_with_core(scn, source=args.scenario)
            configs = flight_variants(scn)
        else:
            if args.controller == "all":
                names = list(dict.fromkeys(scn.run.controllers))
            else:
                if getattr(scn.controller, args.controller) is None:
                    raise ScenarioError([f"--controller {args.controller}: no [controller.{args.controller}] "
                                         f"section; defined: {', '.join(scn.defined_controllers())}"],
                                        args.scenario)
                names = [args.controller]
            _check_memory(scn, len(names), len(core.SIGNALS), args.scenario)
            check_with_core(scn, names, source=args.scenario)
            configs = {n: core_config(scn, n) for n in names}
    except ScenarioError as exc:
        _err(f"error: {exc}")
        return EXIT_USAGE
    for line in scn.warnings:        # deprecated names, a design the checks question
        _err(f"warning: {line}")
    try:
        for name in configs:
            outputs.check_name(name, "run name")
        out = args.out if args.out is not None else Path("out") / outputs.check_name(scn.name, "scenario name")
        out = outputs.prepare_out_dir(out)
    except outputs.OutputError as exc:
        _err(f"error: {exc}")
        return EXIT_USAGE

    live = None
    if args.live is not None:
        try:
            from quadadrc.export.live import LiveServer

            live = LiveServer(args.live)
        except (ImportError, OSError) as exc:
            _err(f"error: {exc}")
            return EXIT_USAGE
    try:
        code = _simulate_and_write(args, scn, flight, configs, out)
        if code == EXIT_OK and live is not None:
            _stream_live(live, out, args.quiet)
        return code
    finally:
        if live is not None:
            live.close()


def _stream_live(live, out: Path, quiet: bool) -> None:
    """``simulate --live``: the run set just written, at real-time pace, to the live view."""
    from quadadrc.export.live import STREAM_RATE_HZ, stream_runs

    if not quiet:
        print(f"live view: {live.url} (Foxglove: Open connection → Foxglove WebSocket); streaming {out} "
              f"at real-time pace, {STREAM_RATE_HZ:g} rows/s; Ctrl-C stops (the run set is written)")
    sent = stream_runs(out, live)
    if not quiet:
        print(f"live view: {sent} rows streamed")


def _simulate_and_write(args: argparse.Namespace, scn, flight: bool, configs: dict, out: Path) -> int:
    """Run and write into a temporary run set, then swap it in (step 2 of :func:`run_simulate`)."""
    from quadadrc import outputs
    from quadadrc.outputs import Interrupted, abort_on_signals

    run_set = outputs.RunSet(out, "simulate", {"scenario_name": scn.name, "source": _source_note(args)})
    try:
        with abort_on_signals(), run_set:
            write = _write_flight if flight else _write_paper
            done = write(args, scn, configs, run_set)
            if done is None:
                return EXIT_RUN_FAILED
            run_set.commit()
    except Interrupted as exc:
        state = "now holds the new run set" if run_set.committed else "is as it was"
        _err(f"interrupted by {exc.name}: {out} {state}")
        return 128 + exc.signum
    except OSError as exc:
        _err(f"error: writing {out}: {exc.strerror or exc} ({exc.filename or out}); {out} is as it was")
        return EXIT_USAGE
    console, table, summaries, figures, t_start = done
    _print_outcome(console, table, summaries, out, figures, t_start)
    return EXIT_OK


def _check_memory(scn, n_runs: int, n_signals: int, source: str) -> None:
    """Refuse, before anything is allocated, a run the core cannot count or the budget cannot hold.

    Raises
    ------
    ScenarioError
        Naming ``run.duration_s`` and ``run.log_every`` and the GiB the run set would need.
    """
    from quadadrc import core, outputs
    from quadadrc.scenario import ScenarioError, is_flight

    run = scn.run
    if is_flight(scn):
        period, per_step, kind = scn.outer_loop.period_s, round(scn.outer_loop.period_s * scn.inner_loop.loop_hz), \
            "inner-loop"
    else:
        period, per_step, kind = scn.outer_loop.period_s, 1, "controller"
    steps = run.duration_s / period
    rows = math.floor(steps / run.log_every) + 1
    need = outputs.run_set_bytes(rows, n_signals, n_runs)
    budget = getattr(run, "memory_budget_gib", core.MEMORY_BUDGET_GIB)
    problems = []
    if not need <= budget * 2**30:
        problems.append(f"run.duration_s = {run.duration_s:g} s with run.log_every = {run.log_every} logs "
                        f"{rows:.4g} rows × {n_signals} signals for {n_runs} run(s): needs {need / 2**30:.3g} GiB, "
                        f"over run.memory_budget_gib = {budget:g} GiB; shorten run.duration_s or raise "
                        "run.log_every (or run.memory_budget_gib)")
    elif steps * per_step > core.MAX_STEPS:
        problems.append(f"run.duration_s = {run.duration_s:g} s takes {steps * per_step:.3g} {kind} steps; the core "
                        f"runs at most {core.MAX_STEPS:.3g} in one run; allowed: run.duration_s <= "
                        f"{core.MAX_STEPS / per_step * period:.6g} s")
    if problems:
        raise ScenarioError(problems, source)


def _write_paper(args: argparse.Namespace, scn, configs: dict, run_set) -> tuple | None:
    """Run the paper model for every controller into ``run_set.dir``; None when a run failed."""
    from rich.console import Console

    from quadadrc import core, metrics, outputs, plots, report

    out = run_set.dir
    console = Console(quiet=args.quiet, highlight=False)
    m = scn.metrics
    runs, series, summaries = {}, {}, {}
    meta = {outputs.RUN_ID_KEY: run_set.run_id}
    t_start = time.perf_counter()
    with _progress(console, args.quiet) as progress:
        task = progress.add_task("starting", total=3 * len(configs) + 2)
        for name, cfg in configs.items():
            progress.update(task, description=f"{name}: simulating {scn.run.duration_s:g} s")
            t0 = time.perf_counter()
            try:
                res = core.simulate(cfg, memory_budget_gib=scn.run.memory_budget_gib)
            except (core.CoreError, core.ConfigError) as exc:
                progress.stop()
                _err(f"error: controller {name}: {exc}")
                return None
            wall = time.perf_counter() - t0
            progress.advance(task)
            progress.update(task, description=f"{name}: indices")
            ser, scal = metrics.controller_indices(res.signals, m.rms_window_s, scn.run.transient_s,
                                                   m.hf_cutoff_hz, m.settle_fraction)
            runs[name], series[name] = res.signals, ser
            summaries[name] = {"controller": name, "scenario_name": scn.name, "run_id": run_set.run_id,
                               **res.summary, "wall_time_s": wall, **scal,
                               "rms_window_s": m.rms_window_s, "hf_cutoff_hz": m.hf_cutoff_hz,
                               "transient_s": scn.run.transient_s,
                               "scenario": scn.model_dump(mode="json")}
            progress.advance(task)
            progress.update(task, description=f"{name}: writing time series")
            outputs.write_timeseries(outputs.signals_table(res.signals, ser), out / name, meta)
            outputs.write_summary(summaries[name], out / name)
            progress.advance(task)
        progress.update(task, description="figures 2-7")
        figures = plots.write_figures(runs, series, out / "figures", run_id=run_set.run_id)
        progress.advance(task)
        progress.update(task, description="comparison")
        title = f"{scn.name}: controller comparison"
        notes = [_source_note(args),
                 f"steady-state rows use t ≥ transient_s = {scn.run.transient_s:g} s; "
                 f"RMS window T = {m.rms_window_s:g} s; high-frequency cut-off {m.hf_cutoff_hz:g} Hz "
                 f"(t ≥ transient_s); an RMS index settles when it stays below "
                 f"{m.settle_fraction:g} × its peak",
                 "the core's torque τ is an angular acceleration (rad/s²), eq. (4)",
                 *_index_notes(summaries), f"run id {run_set.run_id}"]
        outputs.write_text(out / "comparison.md", report.comparison_markdown(summaries, title, notes))
        progress.advance(task)
    return console, report.comparison_table(summaries, title), summaries, figures, t_start


def _write_flight(args: argparse.Namespace, scn, variants: dict, run_set) -> tuple | None:
    """Run a validated flight scenario's variants into ``run_set.dir``; None when a run failed."""
    from rich.console import Console

    from quadadrc import core, metrics, outputs, plots, report
    from quadadrc.core import ConfigError, CoreError
    from quadadrc.flight import new_flight_config, simulate_flight

    out = run_set.dir
    console = Console(quiet=args.quiet, highlight=False)
    m, run = scn.metrics, scn.run
    fan = scn.wind.fan
    budget = getattr(run, "memory_budget_gib", core.MEMORY_BUDGET_GIB)
    meta = {outputs.RUN_ID_KEY: run_set.run_id}
    runs, series, summaries = {}, {}, {}
    t_start = time.perf_counter()
    with _progress(console, args.quiet) as progress:
        task = progress.add_task("starting", total=2 * len(variants) + 2)
        for name, cfg in variants.items():
            progress.update(task, description=f"{name}: flying {run.duration_s:g} s")
            try:
                c = new_flight_config(cfg)
                t0 = time.perf_counter()
                res = simulate_flight(c, memory_budget_gib=budget)
                wall = time.perf_counter() - t0
            except (CoreError, ConfigError) as exc:
                progress.stop()
                _err(f"error: run {name}: {exc}")
                return None
            progress.advance(task)
            progress.update(task, description=f"{name}: indices, writing")
            sig = res.signals
            ser, scal = metrics.controller_indices(sig, m.rms_window_s, run.transient_s, m.hf_cutoff_hz,
                                                   m.settle_fraction)
            t = sig["t_s"]
            extra = {"orientation_error_rms_rad": metrics.rms(metrics.orientation_error(sig), t, run.transient_s)}
            if fan is not None:  # the twin is measured at the same place, so the two compare
                near, closest = metrics.near_point_mask(sig, fan.position_m, 0.1, run.transient_s)
                extra["fan_closest_m"] = closest
                extra["xi_x_hat_near_fan_mps2"] = float(sig["xi_x_hat_mps2"][near].mean()) if near.any() else None
            runs[name], series[name] = sig, ser
            summaries[name] = {"run": name, "controller": "adrc", "kind": "flight", "scenario_name": scn.name,
                               "run_id": run_set.run_id, "wind": name == "wind", **res.summary,
                               "wall_time_s": wall,
                               "real_time_factor": run.duration_s / wall if wall > 0 else None, **scal, **extra,
                               "rms_window_s": m.rms_window_s, "hf_cutoff_hz": m.hf_cutoff_hz,
                               "transient_s": run.transient_s, "scenario": scn.model_dump(mode="json")}
            outputs.write_timeseries(outputs.signals_table(sig, ser), out / name, meta)
            outputs.write_summary(summaries[name], out / name)
            progress.advance(task)
        progress.update(task, description="figures 10-17")
        figures = plots.write_flight_figures(runs, series, out / "figures", run_id=run_set.run_id)
        progress.advance(task)
        progress.update(task, description="comparison")
        title = f"{scn.name}: " + (" vs ".join(plots.RUN_LABELS.get(n, n) for n in runs))
        notes = [_source_note(args),
                 f"flight experiment in silico (flight_sim.h): inner loop {scn.inner_loop.loop_hz:g} Hz, outer loop "
                 f"{scn.outer_loop.period_s * 1e3:g} ms, mocap {scn.sensing.mocap.rate_hz:g} Hz",
                 f"steady-state rows use t ≥ transient_s = {run.transient_s:g} s; RMS window T = {m.rms_window_s:g} s",
                 "ξ̂ are the observers' lumped disturbance estimates; ξ̂z holds −g"]
        if fan is not None:
            notes.append(f"'nearest the fan': samples within 0.1 m of the closest approach to the fan at "
                         f"{fan.position_m} m (the same place for every run)")
        notes += [*_index_notes(summaries), f"run id {run_set.run_id}"]
        outputs.write_text(out / "comparison.md",
                           report.comparison_markdown(summaries, title, notes, rows=report.FLIGHT_ROWS))
        progress.advance(task)
    return (console, report.comparison_table(summaries, title, rows=report.FLIGHT_ROWS), summaries, figures,
            t_start)


def _index_notes(summaries: dict) -> list[str]:
    """The metrics' notes (a diverged run, an index without samples), one per run and note."""
    return [f"{name}: {note}" for name, s in summaries.items() for note in s.get("index_notes", ())]


def _source_note(args: argparse.Namespace) -> str:
    """The comparison table's first note: the scenario file and any ``--set``."""
    return f"scenario {args.scenario}" + (f" with --set {' '.join(args.overrides)}" if args.overrides else "")


def _print_outcome(console, table, summaries: dict, out: Path, figures: list, t_start: float) -> None:
    """The end of ``quadadrc simulate``: the table, the runs that diverged, where the outputs are."""
    console.print(table)
    diverged = [n + (f" (t = {s['diverged_at_s']:.4g} s)" if isinstance(s.get("diverged_at_s"), float) else "")
                for n, s in summaries.items() if s.get("diverged")]
    if diverged:
        console.print(f"[bold red]diverged:[/] {', '.join(diverged)}")
    console.print(f"outputs in {out}/ ({', '.join(n + '/' for n in summaries)}, comparison.md); "
                  f"figures in {out / 'figures'}/ ({len(figures)} files); "
                  f"total {time.perf_counter() - t_start:.1f} s")


# --------------------------------------------------------------------------- compare

def add_compare(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc compare``."""
    p = subparsers.add_parser(
        "compare", help="overlay two runs' outputs and print their indices side by side",
        description="Overlay the outputs of two runs (paper model or flight; run directories or whole "
                    "output directories of `quadadrc simulate`) and print their indices side by side.",
        epilog=_COMPARE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir_a", metavar="DIR_A", type=Path, help="first run (or output directory)")
    p.add_argument("dir_b", metavar="DIR_B", type=Path, help="second run (or output directory)")
    p.add_argument("--out", "-o", metavar="DIR", type=Path, default=None,
                   help="where figures and comparison.md go (default: out/compare/<A>_vs_<B>/)")
    p.add_argument("--force", "-f", action="store_true",
                   help="replace --out when it exists (it must hold quadadrc outputs only)")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown instead of a rich table")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing (files only)")
    p.set_defaults(func=run_compare)


#: Colours of the compared runs, in order (A's runs first).
_COMPARE_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")


def _run_label(root: Path, run: Path) -> str:
    return run.name if run == root else f"{root.name}/{run.name}"


def _compare_signals() -> tuple[str, ...]:
    """The signals ``compare`` reads from every run: its indices and its overlay figures."""
    from quadadrc.metrics import ANGLES, ANGLES_REF, DISTURBANCE_ESTIMATES, POSITION, POSITION_REF

    return ("t_s", *POSITION, *POSITION_REF, *ANGLES, *ANGLES_REF, "thrust_n", *DISTURBANCE_ESTIMATES)


def run_compare(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc compare``: read both sides (any unreadable file: exit 2, nothing
    written), then write figures and comparison.md as one run set."""
    from rich.console import Console

    from quadadrc import core, metrics, outputs, plots, report
    from quadadrc.outputs import Interrupted, abort_on_signals

    found = []
    for which, root in (("DIR_A", args.dir_a), ("DIR_B", args.dir_b)):
        try:
            found.append([(r, _run_label(root, r)) for r in outputs.find_runs(root)])
        except (FileNotFoundError, OSError) as exc:
            _err(f"error: {which}: {exc}")
            return EXIT_USAGE
    labels_a, labels_b = [lab for _, lab in found[0]], [lab for _, lab in found[1]]
    if set(labels_a) & set(labels_b):  # same names on both sides: say which side
        found = [[(r, f"{side}: {lab}") for r, lab in runs] for side, runs in zip("AB", found)]
    every = found[0] + found[1]
    stem = "_vs_".join(outputs.safe_stem(Path(d).resolve().name or "root") for d in (args.dir_a, args.dir_b))
    try:
        out = outputs.prepare_out_dir(args.out if args.out is not None else Path("out") / "compare" / stem,
                                      replace=args.force, inputs=[args.dir_a, args.dir_b, *(r for r, _ in every)])
    except outputs.OutputError as exc:
        _err(f"error: {exc}")
        return EXIT_USAGE
    per_run_bytes = core.MEMORY_BUDGET_GIB * 2**30 / len(every)
    runs, series, summaries = {}, {}, {}
    for r, label in every:
        try:
            summary = outputs.read_summary(r)
            sig = outputs.read_timeseries(r, _compare_signals(), per_run_bytes)
            ser, _ = metrics.controller_indices(sig, summary.get("rms_window_s") or 1.0,
                                                summary.get("transient_s") or 0.0,
                                                summary.get("hf_cutoff_hz") or 5.0, 0.05)
        except outputs.OutputError as exc:
            _err(f"error: {exc}")
            return EXIT_USAGE
        except ValueError as exc:  # time stamps not uniform
            _err(f"error: {r / 'timeseries.parquet'}: {exc}")
            return EXIT_USAGE
        runs[label], series[label], summaries[label] = sig, ser, summary
    colours = {lab: _COMPARE_COLOURS[i % len(_COMPARE_COLOURS)] for i, lab in enumerate(runs)}
    title = f"comparison: {args.dir_a} vs {args.dir_b}"
    rows = report.rows_for(summaries)
    run_set = outputs.RunSet(out, "compare", {"inputs": [str(args.dir_a), str(args.dir_b)]})
    notes = [f"{lab}: {r}" for r, lab in every] + [f"run id {run_set.run_id}"]
    text = report.comparison_markdown(summaries, title, notes, rows=rows)
    try:
        with abort_on_signals(), run_set:
            figures = plots.write_overlay_figures(runs, series, run_set.dir / "figures", colours=colours,
                                                  run_id=run_set.run_id)
            outputs.write_text(run_set.dir / "comparison.md", text)
            run_set.commit()
    except Interrupted as exc:
        _err(f"interrupted by {exc.name}: {out} {'replaced' if run_set.committed else 'is as it was'}")
        return 128 + exc.signum
    except OSError as exc:
        _err(f"error: writing {out}: {exc.strerror or exc} ({exc.filename or out}); {out} is as it was")
        return EXIT_USAGE
    if not args.quiet:
        console = Console(highlight=False)
        if args.markdown:
            sys.stdout.write(text)
        else:
            console.print(report.comparison_table(summaries, title, rows=rows))
        console.print(f"figures in {out / 'figures'}/ ({len(figures)} files); table in {out / 'comparison.md'}")
    return EXIT_OK


class _NoProgress:
    """Stand-in for rich's Progress when quiet."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def add_task(self, *a, **k):
        return 0

    def update(self, *a, **k):
        pass

    def advance(self, *a, **k):
        pass

    def stop(self):
        pass


def _progress(console, quiet: bool):
    if quiet:
        return _NoProgress()
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("{task.description:<32}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                    TimeElapsedColumn(), console=console, transient=True)


# --------------------------------------------------------------------------- entry point

#: Every subcommand's registration function, in the order ``--help`` lists them.
from quadadrc.cli_runtime import RUNTIME_SUBCOMMANDS  # noqa: E402
from quadadrc.study.cli import STUDY_SUBCOMMANDS  # noqa: E402

SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [add_simulate, add_compare, *RUNTIME_SUBCOMMANDS,
                                                                   *STUDY_SUBCOMMANDS]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    from quadadrc import __version__

    parser = argparse.ArgumentParser(
        prog="quadadrc",
        description="Linear ADRC with GPIO observers for quadrotor trajectory tracking: simulate the "
                    "paper's study (Ramírez-Neria et al., Actuators 2024, 13, 340), compare controllers.",
        epilog=_MAIN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for register in SUBCOMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns (and, as a console script, exits with) the exit code.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGINT/SIGTERM as outputs.Interrupted
        signum = getattr(exc, "signum", signal.SIGINT)
        _err(f"interrupted by {signal.Signals(signum).name}")
        return 128 + signum


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
