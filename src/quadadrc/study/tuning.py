"""Gain tuning over a disturbance ensemble with Optuna.

Each trial sets the tuned gains (``--param KEY=LOW:HIGH``, log-uniform), checks the
design constraints a control engineer expects, and, when they hold, runs the ensemble
(``--robust`` runs of the ``--random`` draws, seeds 0 … N−1 of the study seed, one core
batch call) through the sweep machinery. The objective is the ensemble mean of an index.

Constraints (each a number, feasible when <= 0; given to Optuna with
``Trial.set_constraint`` for TPE; CMA-ES sees the penalty):

* observer faster than the controller: slowest observer pole >= margin × fastest
  controller pole (s² + k1 s + k0), per axis;
* poles inside the sample rate's reach: largest pole magnitude × period <= reach;
* no saturation: no run of the ensemble clamps thrust or angles;
* no divergence: every run validates, runs and stays finite.

An infeasible trial's value is 1000 × (1 + its violations), so it never ranks above a
feasible one. The study lives in ``OUT/tune.sqlite3``: a rerun resumes it. One driver
(this process, holding ``OUT/tune.lock``) asks Optuna for ``--batch`` trials at a time
and tells their results in trial order; the trials are evaluated by ``--workers`` local
processes or by the workers of a Dask cluster (``--scheduler``), which never touch the
study (so a remote worker needs no shared file system; this is the ask-and-tell pattern of
``optuna-distributed``, where ``optuna.integration.DaskStorage`` would instead keep the
study in the scheduler's memory or on its disk). The sampler proposing trial n is seeded
from (seed, n), so the trials depend on the seed and the batch size only: a Dask run equals
a local one, and a killed tune resumed (its RUNNING trials evaluated again with their
values) equals an uninterrupted one.
Trial 0 is the starting gains (clipped to the ranges), so the best trial is never worse
than the start on the tuning ensemble. The report compares the starting and the tuned gains on ``--held-out`` runs drawn from a
different seed (study seed + 1 000 003), never seen while tuning.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from quadadrc.scenario import ScenarioError, current_key, observer_gains
from quadadrc.study.spec import StudySpec, _key, _number

__all__ = ["TuneSetup", "tune", "evaluate", "constraints", "default_params", "HELD_OUT_OFFSET", "TUNE_EPILOG"]

HELD_OUT_OFFSET = 1_000_003
PENALTY = 1000.0

TUNE_EPILOG = """\
--param KEY=LOW:HIGH   a tuned value, log-uniform in [LOW, HIGH] (repeatable). Default:
  outer_loop.observer.{x,y,z}.wn and outer_loop.gains.{k0z,k1z,k0xy,k1xy} (paper model and flight)
The ensemble: --random KEY=DIST(...) draws (as in `quadadrc sweep`), --robust runs each.

outputs (in DIR, default out/tune-<scenario name>/):
  tune.sqlite3     the Optuna study (a rerun resumes it; one tune drives it at a time)
  trials.parquet   every trial: number, value, feasible, constraints, the gains
  heldout.parquet  the start and the tuned gains on the held-out runs (one row per run)
  tune.json        the tuned gains, their margins, the improvement on held-out runs
  figures/tuning_history.png

Parallel: --batch B trials are proposed together and evaluated by --workers K local
processes or, with --scheduler tcp://HOST:8786, by a Dask cluster's workers (the study
stays here, in DIR/tune.sqlite3: the workers need no shared file). The trials depend on
--seed and --batch only (default batch: the workers, or the cluster's threads): a Dask run
equals a local one with the same --batch, and a killed tune resumes to the same trials
(the trials it was running are evaluated again with their values).

examples:
  quadadrc tune scenarios/paper-sim.toml --objective position_error_rms_m --robust 8 --trials 60 \\
      --random plant.mass_kg=uniform(0.7,1.3) --set outer_loop.mass_kg=1 \\
      --random disturbances.x.sines.0.amp=uniform(0,1)
"""


def default_params(flight: bool) -> list[tuple[str, float, float]]:
    """The default tuned keys and ranges."""
    obs, gains = "outer_loop.observer", "outer_loop.gains"
    return ([(f"{obs}.{a}.wn", 3.0, 150.0) for a in "xyz"] +
            [(f"{gains}.k0z", 0.5, 100.0), (f"{gains}.k1z", 0.5, 30.0),
             (f"{gains}.k0xy", 0.5, 100.0), (f"{gains}.k1xy", 0.5, 30.0)])


def use_objective(base: StudySpec, objective: str) -> None:
    """Check the objective: a core summary index, or a log index (then ``base.indices`` is
    set to it: each run's log is reduced to it and dropped). ScenarioError otherwise."""
    from quadadrc.study.indices import check_indices, log_indices
    from quadadrc.study.runner import summary_columns

    flight = base.flight()
    if objective in summary_columns(flight):
        return
    if not log_indices([objective], flight):
        raise ScenarioError([f"--objective {objective}: not an index; allowed: {', '.join(summary_columns(flight))}, "
                             "or a log index of `quadadrc sweep --index` (circle_rms_m, tilt_max_deg, ...)"], "tune")
    check_indices([objective], base.base())
    base.indices = [objective]


def parse_param(item: str) -> tuple[str, float, float]:
    key, raw = _key(item, "--param")
    parts = raw.split(":")
    if len(parts) != 2:
        raise ScenarioError([f"--param {key}={raw}: expected LOW:HIGH"], "tune")
    lo, hi = (float(_number(p, f"--param {key}")) for p in parts)
    if not 0 < lo < hi:
        raise ScenarioError([f"--param {key}={raw}: needs 0 < LOW < HIGH (the range is log-uniform)"], "tune")
    return key, lo, hi


@dataclass
class TuneSetup:
    """What a tuning study is: the base study (scenario, --set, draws, seed, controller),
    the tuned keys and ranges, the objective, the ensemble size and the constraints."""

    base: StudySpec
    params: list
    objective: str = "position_error_rms_m"
    robust: int = 8
    margin: float = 3.0
    reach: float = 0.5

    def digest(self) -> str:
        text = json.dumps({"base": self.base.digest(), "params": self.params, "objective": self.objective,
                           "robust": self.robust, "margin": self.margin, "reach": self.reach}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def spec(self, gains: dict, held_out: int | None = None) -> StudySpec:
        """The ensemble of ``gains`` as a one-chunk study (``held_out``: that many runs of
        the held-out seed instead of the tuning ensemble)."""
        b = self.base
        n = self.robust if held_out is None else held_out
        seed = b.seed if held_out is None else b.seed + HELD_OUT_OFFSET
        fixed = list(b.fixed) + [f"{k}={float(v)!r}" for k, v in gains.items()]
        return StudySpec(scenario=b.scenario, source=b.source, fixed=fixed, draws=list(b.draws), n=n, seed=seed,
                         controller=b.controller, chunk=n, indices=list(b.indices))

    def start(self) -> dict:
        """The starting gains: the scenario's own values of the tuned keys (with --set)."""
        scn = self.base.base()
        return {k: float(_get(scn, k)) for k, _, _ in self.params}


def _get(model: Any, key: str) -> Any:
    node = model
    for part in current_key(key).split("."):
        node = node[int(part)] if part.isdigit() else getattr(node, part)
        if node is None:
            raise ScenarioError([f"{key}: not set in the scenario (give it with --set)"], "tune")
    return node


def _roots(coeffs_low_to_high: Sequence[float]) -> np.ndarray:
    return np.roots([1.0, *reversed(list(coeffs_low_to_high))])


def constraints(scn, margin: float, reach: float) -> dict:
    """The design constraints of a scenario's ADRC (feasible when every value <= 0).

    ``observer_margin_<axis>``: margin × fastest controller pole − slowest observer pole
    (rad/s, relative to the controller pole); ``pole_reach``: largest pole × period −
    reach.
    """
    obs, g, period = scn.outer_loop.observer, scn.outer_loop.gains, scn.outer_loop.period_s
    ctrl = {"x": (g.k0xy, g.k1xy), "y": (g.k0xy, g.k1xy), "z": (g.k0z, g.k1z)}
    out, largest = {}, 0.0
    for axis in "xyz":
        o = np.abs(_roots(observer_gains(getattr(obs, axis))))
        c = np.abs(_roots(ctrl[axis]))
        out[f"observer_margin_{axis}"] = (margin * c.max() - o.min()) / max(c.max(), 1e-9)
        largest = max(largest, o.max(), c.max())
    out["pole_reach"] = largest * period - reach
    return out


def evaluate(setup: TuneSetup, gains: dict, held_out: int | None = None):
    """Run the ensemble of ``gains``; the runs' DataFrame (rows as in a sweep)."""
    from quadadrc.study.runner import run_chunk

    spec = setup.spec(gains, held_out)
    return run_chunk(spec.as_dict(), 0).to_pandas()


def trial_result(setup: TuneSetup, gains: dict) -> dict:
    """One trial's evaluation, away from the study (a picklable task for a process or a
    Dask worker): ``value`` (the ensemble mean, or the penalty), ``constraints``,
    ``feasible`` and ``error``."""
    error = ""
    try:
        scn = setup.spec(gains).scenario_for({})
        cons = constraints(scn, setup.margin, setup.reach)
    except ScenarioError as exc:
        cons = {"invalid": 1.0}
        error = str(exc)
    design_ok = all(v <= 0 for v in cons.values())
    if design_ok:
        df = evaluate(setup, gains)
        cons["saturation"] = float(df["saturated"].fillna(True).mean())
        cons["divergence"] = float((~df["stable"]).mean())
        value = float(df[setup.objective].mean()) if cons["divergence"] == 0 else math.nan
    else:
        cons.update(saturation=0.0, divergence=0.0)
        value = math.nan
    violation = sum(max(v, 0.0) for v in cons.values())
    feasible = violation == 0 and math.isfinite(value)
    return {"value": value if feasible else PENALTY * (1.0 + violation), "feasible": bool(feasible),
            "constraints": {k: float(v) for k, v in cons.items()}, "error": error}


def _record(trial, result: dict) -> float:
    import warnings

    with warnings.catch_warnings():  # a trial re-evaluated after a kill has them already (same values)
        warnings.filterwarnings("ignore", message="The constraint value is ignored")
        for name, v in result["constraints"].items():
            trial.set_constraint(name, v)
    trial.set_user_attr("constraints", result["constraints"])
    trial.set_user_attr("feasible", result["feasible"])
    if result["error"]:
        trial.set_user_attr("error", result["error"])
    return result["value"]


def _sampler_seed(seed: int, number: int) -> int:
    """The sampler's seed when it proposes trial ``number``: a function of the study seed
    and the history's length only, so a resumed study proposes what an uninterrupted one
    would have."""
    return int(np.random.SeedSequence([int(seed), int(number)]).generate_state(1)[0])


_STORAGES: dict = {}


def _study(setup: TuneSetup, out: Path, sampler: str, seed: int):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if sampler == "cmaes":
        smp = optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    else:
        smp = optuna.samplers.TPESampler(seed=seed, n_startup_trials=8,
                                         multivariate=True)
    url = f"sqlite:///{(out / 'tune.sqlite3').resolve()}"
    storage = _STORAGES.get(url)
    if storage is None:  # one engine per file and process: a study object per proposal stays cheap
        storage = _STORAGES[url] = optuna.storages.RDBStorage(url)
    name = f"quadadrc-tune-{setup.digest()[:16]}"
    return optuna.create_study(study_name=name, storage=storage, sampler=smp, direction="minimize",
                               load_if_exists=True)


class TuneBusy(RuntimeError):
    """Another ``quadadrc tune`` drives the study in this directory."""


def _lock(out: Path):
    """An exclusive lock on ``OUT/tune.lock`` for the driver's lifetime (released by the
    OS if it dies): one driver per study, so a RUNNING trial found at start is a killed
    driver's and is evaluated again."""
    import fcntl

    fh = open(out / "tune.lock", "a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise TuneBusy(f"{out}: another quadadrc tune is running this study (tune.lock is held)") from None
    return fh


class _Executor:
    """Where trials are evaluated: this process, local processes, or a Dask cluster.
    ``map`` keeps the order of its inputs (results do not depend on who finishes first)."""

    def __init__(self, workers: int = 1, scheduler: Any = None):
        self.pool = self.client = self._own = None
        if scheduler is not None:
            try:
                from distributed import Client
            except ImportError:
                raise ImportError("--scheduler needs Dask distributed: pip install 'quadadrc[study]'") from None
            self.client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
            self._own = self.client is not scheduler
        elif workers > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        self.workers = workers

    def slots(self) -> int:
        """Trials worth evaluating at once (the cluster's threads, or the local workers)."""
        if self.client is not None:
            return max(1, sum(self.client.nthreads().values()))
        return max(1, self.workers)

    def map(self, fn, args: list) -> list:
        if self.client is not None:
            futures = [self.client.submit(fn, *a, pure=False) for a in args]
            return self.client.gather(futures)
        if self.pool is not None:
            return [f.result() for f in [self.pool.submit(fn, *a) for a in args]]
        return [fn(*a) for a in args]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
        if self.client is not None and self._own:
            self.client.close()


def _drive(setup: TuneSetup, out: Path, sampler: str, seed: int, trials: int, batch: int, ex: _Executor,
           progress=None) -> None:
    """Ask-and-tell until the study holds ``trials`` complete trials: ``batch`` trials are
    asked (each by a sampler seeded from the history's length), evaluated together by
    ``ex``, and told in trial order. Trials left RUNNING by a killed driver are evaluated
    again with their own values first. The sequence of trials depends on the study seed,
    ``batch`` and ``trials`` only: not on the executor, the workers or an interruption
    (raising ``trials`` later continues from the history there is: the same trials as one
    longer study when the earlier count was a multiple of ``batch``)."""
    from optuna.distributions import FloatDistribution
    from optuna.trial import Trial, TrialState

    dists = {k: FloatDistribution(lo, hi, log=True) for k, lo, hi in setup.params}
    study = _study(setup, out, sampler, seed)
    while True:
        done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if progress:
            progress(min(len(done), trials), trials)
        stale = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
        left = trials - len(done)
        if left <= 0 and not stale:
            return
        # batches are aligned on trial numbers (k·batch … (k+1)·batch − 1): a killed batch is
        # completed, not merged with the next one, so each trial sees the history it would have
        asked = []
        for t in stale[:batch]:  # a driver killed inside ask() may have left values unset: drawn now
            study = _study(setup, out, sampler, _sampler_seed(seed, t.number))
            tr = Trial(study, t._trial_id)
            for k, lo, hi in setup.params:
                tr.suggest_float(k, lo, hi, log=True)  # the stored value when there is one
            asked.append(tr)
        n = len([t for t in study.get_trials(deepcopy=False) if t.state != TrialState.WAITING])
        while len(asked) < batch and not (asked and n % batch == 0) and len(done) + len(asked) < trials:
            study = _study(setup, out, sampler, _sampler_seed(seed, n))
            asked.append(study.ask(dists))
            n += 1
        results = ex.map(trial_result, [(setup, {k: t.params[k] for k, _, _ in setup.params}) for t in asked])
        for t, r in zip(asked, results):
            study.tell(t, _record(t, r))


def trials_frame(study):
    """Every complete trial: number, value, feasible, the gains, the constraint values."""
    import pandas as pd
    from optuna.trial import TrialState

    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        row = {"number": t.number, "value": t.value, "feasible": bool(t.user_attrs.get("feasible", False)), **t.params}
        for k, v in t.user_attrs.get("constraints", {}).items():
            row[f"c_{k}"] = v
        rows.append(row)
    return pd.DataFrame(rows)


def tune(setup: TuneSetup, out: str | os.PathLike, trials: int = 40, held_out: int = 16, sampler: str = "tpe",
         workers: int = 1, seed: int = 0, scheduler: Any = None, batch: int | None = None,
         progress=None) -> dict:
    """Run (or resume) the tuning study in ``out`` and write its report.

    Parameters
    ----------
    workers : int
        Local processes evaluating trials (1: this process).
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (``tcp://HOST:8786``) or client: trials are evaluated on
        its workers; the study stays in ``OUT/tune.sqlite3`` on this machine.
    batch : int, optional
        Trials proposed and evaluated together (default: ``workers``, or the cluster's
        threads). The trials depend on the seed and ``batch`` only, so a Dask run equals
        a local one with the same ``batch``, and a resumed one an uninterrupted one.
    progress : callable(done, total), optional

    Returns
    -------
    dict
        ``start`` and ``tuned`` gains, held-out statistics of both (``mean``, ``p95``,
        ``max`` of the objective, ``stable`` fraction, saturated runs), the tuned gains'
        ``margins`` (the constraint values: negative is slack), ``improvement`` (relative
        drop of the held-out mean) and ``trials``; ``trials_frame`` and ``held_out_frame``
        as DataFrames.
    """
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadadrc.files import atomic_write
    from quadadrc.study import figures

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    ex = _Executor(workers, scheduler)
    try:
        batch = int(batch) if batch else ex.slots()
        if batch < 1:
            raise ValueError("batch must be >= 1")
        start = setup.start()
        first = _study(setup, out, sampler, seed)
        if not first.trials:  # trial 0 is the start (clipped to the ranges): tuning can only improve on it
            first.enqueue_trial({k: min(max(start[k], lo), hi) for k, lo, hi in setup.params})
        del first
        _drive(setup, out, sampler, seed, trials, batch, ex, progress)
        study = _study(setup, out, sampler, seed)
        frame = trials_frame(study)
        feasible = frame[frame["feasible"]]
        tuned = ({k: float(feasible.sort_values(["value", "number"]).iloc[0][k]) for k, _, _ in setup.params}
                 if len(feasible) else None)
        todo = [(label, g) for label, g in (("start", start), ("tuned", tuned)) if g is not None]
        frames = ex.map(evaluate, [(setup, g, held_out) for _, g in todo])
    finally:
        ex.close()
        lock.close()
    reports, held = {}, []
    for (label, gains), df in zip(todo, frames):
        df = df.assign(gains=label)
        held.append(df)
        vals = df[setup.objective].where(df["stable"])
        reports[label] = {"gains": gains, "mean": float(vals.mean()), "p95": float(vals.quantile(0.95)),
                          "max": float(vals.max()), "stable": float(df["stable"].mean()),
                          "saturated_runs": int(df["saturated"].fillna(False).sum()),
                          "margins": constraints(setup.spec(gains).scenario_for({}), setup.margin, setup.reach)}
    report = {"objective": setup.objective, "robust": setup.robust, "held_out": held_out, "trials": len(frame),
              "feasible_trials": int(len(feasible)), "sampler": sampler, "batch": batch,
              "best_value": float(feasible["value"].min()) if len(feasible) else None, **reports,
              "improvement": (1 - reports["tuned"]["mean"] / reports["start"]["mean"]) if tuned else None}
    held_df = pd.concat(held, ignore_index=True)
    atomic_write(out / "tune.json", lambda p: p.write_text(json.dumps(report, indent=1)))
    atomic_write(out / "trials.parquet", lambda p: pq.write_table(pa.Table.from_pandas(frame, preserve_index=False), p))
    atomic_write(out / "heldout.parquet",
                 lambda p: pq.write_table(pa.Table.from_pandas(held_df, preserve_index=False), p))
    if len(frame):
        figures.save(figures.tuning_history(frame, title=f"tuning {setup.objective} (mean over {setup.robust} runs)"),
                     out / "figures" / "tuning_history.png")
    return {**report, "trials_frame": frame, "held_out_frame": held_df}


def run_tune_command(args: argparse.Namespace) -> int:
    """``quadadrc tune``: build the setup (bad keys → exit 2, nothing written), tune, report."""
    from quadadrc import outputs
    from quadadrc.interrupts import Interrupted, abort_on_signals
    from quadadrc.study.cli import INSTALL_HINT, _err, build_spec

    try:
        import optuna  # noqa: F401
    except ImportError:
        _err(f"error: quadadrc tune needs Optuna: {INSTALL_HINT}")
        return 2
    try:
        if args.robust < 1 or args.trials < 1 or args.held_out < 1:
            raise ScenarioError(["--robust, --trials and --held-out must be >= 1"], "tune")
        if args.batch is not None and args.batch < 1:
            raise ScenarioError(["--batch must be >= 1"], "tune")
        base = build_spec(args)
        params = [parse_param(p) for p in args.param] or default_params(base.flight())
        use_objective(base, args.objective)
        setup = TuneSetup(base, params, args.objective, args.robust, args.margin, args.pole_reach)
        start_scn = setup.spec(setup.start()).scenario_for({})
        constraints(start_scn, setup.margin, setup.reach)
    except ScenarioError as exc:
        _err(f"error: {exc}")
        return 2
    name = base.scenario.get("name", Path(args.scenario).stem)
    out = args.out if args.out is not None else Path("out") / f"tune-{outputs.check_name(str(name), 'scenario name')}"
    if args.scheduler is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            _err(f"error: --scheduler needs Dask distributed: {INSTALL_HINT}")
            return 2
    from quadadrc.study.cli import _Bar

    try:
        with abort_on_signals(), _Bar(args.quiet, f"tune {name}") as bar:
            rep = tune(setup, out, args.trials, args.held_out, args.sampler, args.workers or 1, args.seed,
                       scheduler=args.scheduler, batch=args.batch, progress=bar)
    except TuneBusy as exc:
        _err(f"error: {exc}")
        return 2
    except Interrupted as exc:
        _err(f"interrupted by {exc.name}: the study in {out}/tune.sqlite3 keeps its finished trials; rerun to resume")
        return exc.exit_code
    except OSError as exc:
        _err(f"error: {args.scheduler or out}: {exc}")
        return 2
    if not args.quiet:
        _print_report(rep, out)
    return 0


def _print_report(rep: dict, out: Path) -> None:
    obj = rep["objective"]
    print(f"{rep['trials']} trials ({rep['feasible_trials']} feasible); {obj} on {rep['held_out']} held-out runs:")
    for label in ("start", "tuned"):
        if label in rep:
            r = rep[label]
            print(f"  {label:<6} mean {r['mean']:.4g}  p95 {r['p95']:.4g}  max {r['max']:.4g}  "
                  f"stable {r['stable']:.0%}  saturated runs {r['saturated_runs']}")
    if rep.get("tuned"):
        print(f"  improvement of the mean: {rep['improvement']:.1%}")
        for k, v in rep["tuned"]["gains"].items():
            print(f"  {k} = {v:.4g}   (start {rep['start']['gains'][k]:.4g})")
        m = rep["tuned"]["margins"]
        print("  margins (<= 0 holds): " + ", ".join(f"{k} {v:.3g}" for k, v in m.items()))
    else:
        print("  no feasible trial: widen the --param ranges or relax --margin / --pole-reach")
    print(f"report: {out / 'tune.json'}")
    sys.stdout.flush()
