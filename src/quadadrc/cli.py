"""The ``quadadrc`` command line.

Subcommands register themselves in :data:`SUBCOMMANDS`: each entry is a function that
adds one sub-parser (``subparsers.add_parser(...)``) and sets ``func`` to the handler,
a callable taking the parsed arguments and returning the exit code. To add a command
(``compare``, ``fly``, ``plot``, ``replay``, ``betaflight-config`` …), write its
``add_<name>(subparsers)`` (here or in its own module) and append it to the list.

Exit codes: 0 success, 1 a run failed in the core, 2 bad usage or an invalid scenario
(nothing written).
"""
from __future__ import annotations

import argparse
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
  quadadrc simulate --help

Exit codes: 0 success, 1 a run failed in the core, 2 bad usage or invalid scenario.
"""

_SIMULATE_EPILOG = """\
outputs (in DIR, default out/<scenario name>/):
  <controller>/timeseries.parquet, timeseries.csv   every signal, units in column names
  <controller>/summary.json                         indices, wall time, scenario echoed
  figures/fig2…fig7 .png and .pdf                   the paper's figures 2-7
  comparison.md                                     the table printed at the end

--set takes a dotted key and a TOML value (a bare word is taken as a string); list
entries are addressed by index. Keys are checked like the file's.

examples:
  quadadrc simulate scenarios/paper-sim.toml --controller all
  quadadrc simulate scenarios/paper-sim.toml --controller adrc \\
      --set controller.adrc.observer.z.wn=40 --set run.duration_s=10 --out out/wn40
  quadadrc simulate scenarios/paper-sim-yaw.toml --quiet
"""


def _err(msg: str) -> None:
    sys.stderr.write(msg.rstrip("\n") + "\n")


# --------------------------------------------------------------------------- simulate

def add_simulate(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc simulate``."""
    from quadadrc.scenario import CONTROLLERS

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
    p.set_defaults(func=run_simulate)


def run_simulate(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc simulate``: validate everything, then run and write."""
    from quadadrc.scenario import ScenarioError, check_with_core, core_config, load_scenario

    # 1. validate everything before anything is written
    try:
        scn = load_scenario(args.scenario, args.overrides, check=False)
        if args.controller == "all":
            names = list(dict.fromkeys(scn.run.controllers))
        else:
            if getattr(scn.controller, args.controller) is None:
                raise ScenarioError([f"--controller {args.controller}: no [controller.{args.controller}] "
                                     f"section; defined: {', '.join(scn.defined_controllers())}"],
                                    args.scenario)
            names = [args.controller]
        check_with_core(scn, names, source=args.scenario)
        configs = {n: core_config(scn, n) for n in names}
    except ScenarioError as exc:
        _err(f"error: {exc}")
        return EXIT_USAGE

    # 2. run and write
    from rich.console import Console

    from quadadrc import core, metrics, outputs, report

    out = args.out if args.out is not None else Path("out") / scn.name
    console = Console(quiet=args.quiet, highlight=False)
    m = scn.metrics
    runs, series, summaries = {}, {}, {}
    t_start = time.perf_counter()
    with _progress(console, args.quiet) as progress:
        task = progress.add_task("starting", total=3 * len(names) + 2)
        for name in names:
            progress.update(task, description=f"{name}: simulating {scn.run.duration_s:g} s")
            t0 = time.perf_counter()
            try:
                res = core.simulate(configs[name])
            except (core.CoreError, core.ConfigError) as exc:
                progress.stop()
                _err(f"error: controller {name}: {exc}")
                return EXIT_RUN_FAILED
            wall = time.perf_counter() - t0
            progress.advance(task)
            progress.update(task, description=f"{name}: indices")
            ser, scal = metrics.controller_indices(res.signals, m.rms_window_s, scn.run.transient_s,
                                                   m.hf_cutoff_hz, m.settle_fraction)
            runs[name], series[name] = res.signals, ser
            summaries[name] = {"controller": name, "scenario_name": scn.name, **res.summary,
                               "wall_time_s": wall, **scal,
                               "rms_window_s": m.rms_window_s, "hf_cutoff_hz": m.hf_cutoff_hz,
                               "transient_s": scn.run.transient_s,
                               "scenario": scn.model_dump(mode="json")}
            progress.advance(task)
            progress.update(task, description=f"{name}: writing time series")
            outputs.write_timeseries(outputs.signals_table(res.signals, ser), out / name)
            outputs.write_summary(summaries[name], out / name)
            progress.advance(task)
        progress.update(task, description="figures 2-7")
        from quadadrc import plots

        figures = plots.write_figures(runs, series, out / "figures")
        progress.advance(task)
        progress.update(task, description="comparison")
        title = f"{scn.name}: controller comparison"
        notes = [f"scenario {args.scenario}" + (f" with --set {' '.join(args.overrides)}" if args.overrides else ""),
                 f"steady-state rows use t ≥ transient_s = {scn.run.transient_s:g} s; "
                 f"RMS window T = {m.rms_window_s:g} s; high-frequency cut-off {m.hf_cutoff_hz:g} Hz "
                 f"(t ≥ transient_s); an RMS index settles when it stays below "
                 f"{m.settle_fraction:g} × its peak",
                 "the core's torque τ is an angular acceleration (rad/s²), eq. (4)"]
        (out / "comparison.md").write_text(report.comparison_markdown(summaries, title, notes), encoding="utf-8")
        progress.advance(task)
    console.print(report.comparison_table(summaries, title))
    diverged = [n for n, s in summaries.items() if s.get("diverged")]
    if diverged:
        console.print(f"[bold red]diverged:[/] {', '.join(diverged)}")
    console.print(f"outputs in {out}/ ({', '.join(n + '/' for n in names)}, comparison.md); "
                  f"figures in {out / 'figures'}/ ({len(figures)} files); "
                  f"total {time.perf_counter() - t_start:.1f} s")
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
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [add_simulate]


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
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
