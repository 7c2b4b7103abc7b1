"""``quadadrc sweep`` and ``quadadrc tune``: the study commands (registered in
:data:`quadadrc.cli.SUBCOMMANDS`)."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["add_sweep", "add_tune", "STUDY_SUBCOMMANDS"]

EXIT_OK, EXIT_USAGE = 0, 2
INSTALL_HINT = "pip install 'quadadrc[study]'"

_SWEEP_EPILOG = """\
KEY is a dotted scenario key, as in `simulate --set` (list entries by index).
  --grid KEY=START:STOP:N     N values, ends included (integers stay integers)
  --grid KEY=V1,V2,...        the values given: numbers, true/false, or words for a
                              string field (a categorical axis: observer_method=rk4,sampled)
  --random KEY=DIST(...)      drawn per run: normal(mu, sigma), uniform(a, b),
                              loguniform(a, b) (0 < a < b), choice(v1, v2, ...)
  --set KEY=VALUE             fixed for the whole study
  --index NAME                a column from the run's logged signals (repeatable; the
                              first one is the figures' index): max_rms_position_error_m,
                              final_rms_position_error_m, circle_rms_m, tilt_max_deg,
                              position_rms_m@T0:T1, thrust_hf_fraction, ... or `default`;
                              a core summary name (position_error_rms_m) needs no log.
                              Each run's log is reduced and dropped (memory stays bounded).
Runs = (product of the grid sizes) × --n. Run i draws from SeedSequence([--seed, i]), so
results do not depend on --chunk, --workers or --scheduler. Flight scenarios also give
each run its own sensing.mocap.seed, sensing.link.seed and wind.seed unless fixed.

outputs (in DIR, default out/sweep-<scenario name>/):
  study.json                 manifest: the spec, its digest, runs, chunks, columns
  parts/part-NNNNNN.parquet  one per chunk, written atomically
  runs.parquet               one row per run: run, point, rep, seed, the varied keys,
                             status (ok / invalid / refused) and error, stable, diverged,
                             saturated, every index of the core's summary, the --index
                             columns
  figures/                   with two grid axes: heatmap (of the first --index) and
                             stability map of the first two; with one: the index against
                             it (mean, 5-95 %); always: the Pareto front (index vs thrust RMS)

Resume: rerun the same command; the parts present are kept, the rest computed. A
different study in DIR is refused (exit 2).

examples:
  quadadrc sweep scenarios/paper-sim.toml --grid plant.mass_kg=0.7:1.3:7 \\
      --grid disturbances.x.sines.0.amp=0:1:5 --set outer_loop.mass_kg=1 --n 4 \\
      --random disturbances.y.sines.0.amp=uniform(0,0.4) --seed 1
  quadadrc sweep scenarios/paper-flight.toml --grid plant.mass_kg=0.35:0.55:5 --n 8
  quadadrc sweep scenarios/paper-sim.toml --grid outer_loop.observer.z.wn=10:60:11 \\
      --scheduler tcp://10.0.0.5:8786 --chunk 2000
"""


def _err(msg: str) -> None:
    sys.stderr.write(msg.rstrip("\n") + "\n")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file (paper model or flight)")
    p.add_argument("--set", "-s", metavar="KEY=VALUE", dest="overrides", action="append", default=[],
                   help="fix a scenario value for the whole study (repeatable)")
    p.add_argument("--random", metavar="KEY=DIST(...)", action="append", default=[],
                   help="a value drawn per run (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    p.add_argument("--controller", "-c", choices=["adrc", "ct", "pid"], default="adrc",
                   help="paper model: the controller (default adrc); flight scenarios run ADRC")
    p.add_argument("--out", "-o", metavar="DIR", type=Path, default=None, help="study directory")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: every core)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar, no summary")


def add_sweep(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc sweep``."""
    p = subparsers.add_parser(
        "sweep", help="robustness study: a grid and random draws over scenario fields; one Parquet row per run",
        description="Run a study over any scenario fields (grid axes × --n seeded random draws), in chunks "
                    "through the core's batch stepper, locally or on a Dask cluster; resumable.",
        epilog=_SWEEP_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p)
    p.add_argument("--grid", metavar="KEY=START:STOP:N", action="append", default=[], help="a grid axis (repeatable)")
    p.add_argument("--n", type=int, default=1, help="runs per grid point (default 1)")
    p.add_argument("--chunk", type=int, default=256, help="runs per task / core call (default 256)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None,
                   help="run on an existing Dask distributed scheduler")
    p.add_argument("--index", metavar="NAME", action="append", default=[],
                   help="an index from the logged signals as a column, or a summary index (repeatable; the first "
                        "is the figures' index, default position_error_rms_m); `default`: a set")
    p.set_defaults(func=run_sweep)


class _Bar:
    """A rich progress bar with runs/s and the time left (or nothing with --quiet)."""

    def __init__(self, quiet: bool, what: str):
        self.progress = None
        if quiet:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.progress = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[rate]}"), TextColumn("ETA"), TimeRemainingColumn(),
                                 transient=True)
        self.task = None
        self.t0 = time.perf_counter()
        self.start_done = 0

    def __enter__(self):
        if self.progress:
            self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        if self.progress:
            self.progress.__exit__(*exc)

    def __call__(self, done: int, total: int) -> None:
        if not self.progress:
            return
        if self.task is None:
            self.start_done, self.t0 = done, time.perf_counter()
            self.task = self.progress.add_task("", total=total, completed=done, rate="")
            return
        dt = time.perf_counter() - self.t0
        rate = (done - self.start_done) / dt if dt > 0 else 0.0
        self.progress.update(self.task, completed=done, rate=f"{rate:.1f} runs/s")


def build_spec(args: argparse.Namespace):
    """The :class:`~quadadrc.study.spec.StudySpec` of the command line, checked (ScenarioError)."""
    from quadadrc.study.spec import StudySpec, parse_grid, parse_random

    axes = [parse_grid(g) for g in getattr(args, "grid", [])]
    draws = [parse_random(r) for r in args.random]
    keys = [a.key for a in axes] + [d.key for d in draws]
    from quadadrc.scenario import ScenarioError

    if len(set(keys)) != len(keys):
        raise ScenarioError([f"a key is varied twice: {', '.join(sorted({k for k in keys if keys.count(k) > 1}))}"],
                            "study")
    n = getattr(args, "n", 1)
    chunk = getattr(args, "chunk", 256)
    if n < 1 or chunk < 1:
        raise ScenarioError(["--n and --chunk must be >= 1"], "study")
    spec = StudySpec.from_file(args.scenario, fixed=list(args.overrides), axes=axes, draws=draws, n=n,
                               seed=args.seed, controller=args.controller, chunk=chunk)
    wanted = getattr(args, "index", None) or []
    if wanted:
        from quadadrc.study.indices import expand, log_indices
        from quadadrc.study.runner import summary_columns

        base = spec.base()
        items = expand(wanted, base)
        flight = spec.flight()
        logged = log_indices(items, flight)
        summary = set(summary_columns(flight))
        from quadadrc.study.indices import check_indices

        check_indices([n for n in items if n not in summary and n not in logged] + logged, base)
        spec.indices = logged
        args.figure_index = items[0]
    spec.check()
    return spec


def run_sweep(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc sweep``."""
    from quadadrc import outputs
    from quadadrc.interrupts import Interrupted, abort_on_signals
    from quadadrc.scenario import ScenarioError
    from quadadrc.study.runner import StudyError, run_study

    try:
        spec = build_spec(args)
    except ScenarioError as exc:
        _err(f"error: {exc}")
        return EXIT_USAGE
    if args.scheduler is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            _err(f"error: --scheduler needs Dask distributed: {INSTALL_HINT}")
            return EXIT_USAGE
    name = spec.scenario.get("name", Path(args.scenario).stem)
    out = args.out if args.out is not None else Path("out") / f"sweep-{outputs.check_name(str(name), 'scenario name')}"
    t0 = time.perf_counter()
    try:
        with abort_on_signals(), _Bar(args.quiet, f"sweep {name}") as bar:
            table = run_study(spec, out, workers=args.workers, scheduler=args.scheduler, progress=bar)
            df = table.to_pandas()
            figures = _sweep_figures(spec, df, out, getattr(args, "figure_index", "position_error_rms_m"))
    except StudyError as exc:
        _err(f"error: {exc}")
        return EXIT_USAGE
    except Interrupted as exc:
        _err(f"interrupted by {exc.name}: the finished chunks are in {out}/parts; rerun to resume")
        return exc.exit_code
    except OSError as exc:
        _err(f"error: {args.scheduler or out}: {exc}")
        return EXIT_USAGE
    if not args.quiet:
        stable = int(df["stable"].sum())
        print(f"{len(df)} runs in {time.perf_counter() - t0:.1f} s: {stable} stable, "
              f"{int((df['status'] == 'ok').sum()) - stable} diverged, {int((df['status'] != 'ok').sum())} refused")
        print(f"results: {out / 'runs.parquet'}")
        for f in figures:
            print(f"figure:  {f}")
    return EXIT_OK


def _sweep_figures(spec, df, out: Path, index: str) -> list[Path]:
    from quadadrc.study import figures

    import re

    made = []
    if index not in df.columns:
        index = "position_error_rms_m"
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", index)
    if len(spec.axes) >= 2 and df["stable"].any():
        x, y = spec.axes[0].key, spec.axes[1].key
        made.append(figures.save(figures.heatmap(df, x, y, index), out / "figures" / f"heatmap_{stem}.png"))
        made.append(figures.save(figures.stability_map(df, x, y), out / "figures" / "stability.png"))
    elif len(spec.axes) == 1 and df["stable"].any():
        made.append(figures.save(figures.by_axis(df, spec.axes[0].key, index), out / "figures" / f"by_axis_{stem}.png"))
    cost = "thrust_rms_n"
    if df["stable"].any() and index in df and cost in df:
        made.append(figures.save(figures.pareto_front(df, index, cost, color=spec.keys[0] if spec.keys else None),
                                 out / "figures" / "pareto.png"))
    return made


def add_tune(subparsers: argparse._SubParsersAction) -> None:
    """Register ``quadadrc tune``."""
    from quadadrc.study.tuning import TUNE_EPILOG

    p = subparsers.add_parser(
        "tune", help="gain optimisation over a disturbance ensemble (Optuna; resumable SQLite study)",
        description="Tune ADRC gains to minimise an index over an ensemble of --robust seeded random "
                    "scenarios, under a controller engineer's constraints; report on held-out seeds.",
        epilog=TUNE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _common(p)
    p.add_argument("--objective", default="position_error_rms_m",
                   help="index to minimise (ensemble mean): a summary index, or a log index as in sweep --index "
                        "(e.g. circle_rms_m)")
    p.add_argument("--robust", type=int, default=8, help="ensemble size per trial (default 8)")
    p.add_argument("--trials", type=int, default=40, help="trials the study should hold (default 40)")
    p.add_argument("--held-out", type=int, default=16, help="held-out seeds for the report (default 16)")
    p.add_argument("--param", metavar="KEY=LOW:HIGH", action="append", default=[],
                   help="a tuned gain and its (log-uniform) range; default: the ADRC position observers' wn and "
                        "the position gains")
    p.add_argument("--sampler", choices=["tpe", "cmaes"], default="tpe", help="Optuna sampler (default tpe)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None,
                   help="evaluate the trials on an existing Dask distributed scheduler's workers")
    p.add_argument("--batch", type=int, default=None,
                   help="trials proposed and evaluated together (default: --workers, or the cluster's threads)")
    p.add_argument("--margin", type=float, default=3.0,
                   help="observer ωn >= margin × controller ωc = sqrt(k0) (default 3)")
    p.add_argument("--pole-reach", type=float, default=0.5,
                   help="largest pole magnitude × controller period must stay <= this (default 0.5)")
    p.set_defaults(func=run_tune_cli)


def run_tune_cli(args: argparse.Namespace) -> int:
    """Handler of ``quadadrc tune``."""
    from quadadrc.study.tuning import run_tune_command

    return run_tune_command(args)


STUDY_SUBCOMMANDS = [add_sweep, add_tune]
