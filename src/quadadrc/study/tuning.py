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
feasible one. The study lives in ``OUT/tune.sqlite3``: a rerun resumes it, and several
``quadadrc tune`` processes (``--workers``) share it until it holds ``--trials`` trials.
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
  tune.sqlite3     the Optuna study (a rerun resumes it; --workers K share it)
  trials.parquet   every trial: number, value, feasible, constraints, the gains
  heldout.parquet  the start and the tuned gains on the held-out runs (one row per run)
  tune.json        the tuned gains, their margins, the improvement on held-out runs
  figures/tuning_history.png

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
                         controller=b.controller, chunk=n)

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


def _objective(setup: TuneSetup, trial) -> float:
    gains = {k: trial.suggest_float(k, lo, hi, log=True) for k, lo, hi in setup.params}
    try:
        scn = setup.spec(gains).scenario_for({})
        cons = constraints(scn, setup.margin, setup.reach)
    except ScenarioError as exc:
        cons = {"invalid": 1.0}
        trial.set_user_attr("error", str(exc))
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
    for name, v in cons.items():
        trial.set_constraint(name, float(v))
    trial.set_user_attr("constraints", {k: float(v) for k, v in cons.items()})
    trial.set_user_attr("feasible", bool(feasible))
    return value if feasible else PENALTY * (1.0 + violation)


def _study(setup: TuneSetup, out: Path, sampler: str, seed: int):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if sampler == "cmaes":
        smp = optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    else:
        smp = optuna.samplers.TPESampler(seed=seed, n_startup_trials=8,
                                         multivariate=True)
    storage = f"sqlite:///{(out / 'tune.sqlite3').resolve()}"
    name = f"quadadrc-tune-{setup.digest()[:16]}"
    return optuna.create_study(study_name=name, storage=storage, sampler=smp, direction="minimize",
                               load_if_exists=True)


def _work(setup: TuneSetup, out: Path, sampler: str, seed: int, trials: int) -> None:
    import optuna
    from optuna.study import MaxTrialsCallback
    from optuna.trial import TrialState

    study = _study(setup, out, sampler, seed)
    left = trials - len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    if left > 0:
        study.optimize(lambda t: _objective(setup, t), n_trials=left,
                       callbacks=[MaxTrialsCallback(trials, states=(TrialState.COMPLETE,))],
                       catch=(optuna.exceptions.OptunaError,))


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
         workers: int = 1, seed: int = 0) -> dict:
    """Run (or resume) the tuning study in ``out`` and write its report.

    Returns
    -------
    dict
        ``start`` and ``tuned`` gains, held-out statistics of both (``mean``, ``p95``,
        ``max`` of the objective, ``stable`` fraction, saturated runs), the tuned gains'
        ``margins`` (the constraint values: negative is slack), ``improvement`` (relative
        drop of the held-out mean) and ``trials``; ``trials_frame`` and ``held_out_frame``
        as DataFrames.
    """
    from concurrent.futures import ProcessPoolExecutor

    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadadrc.files import atomic_write
    from quadadrc.study import figures

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = setup.start()
    first = _study(setup, out, sampler, seed)
    if not first.trials:  # trial 0 is the start (clipped to the ranges): tuning can only improve on it
        first.enqueue_trial({k: min(max(start[k], lo), hi) for k, lo, hi in setup.params})
    if workers > 1:  # spawned, not forked: each worker opens its own connection to the SQLite study
        import multiprocessing

        del first
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            for f in [pool.submit(_work, setup, out, sampler, seed + i, trials) for i in range(workers)]:
                f.result()
    else:
        _work(setup, out, sampler, seed, trials)
    study = _study(setup, out, sampler, seed)
    frame = trials_frame(study)
    feasible = frame[frame["feasible"]]
    tuned = ({k: float(feasible.sort_values(["value", "number"]).iloc[0][k]) for k, _, _ in setup.params}
             if len(feasible) else None)
    reports, held = {}, []
    for label, gains in (("start", start), ("tuned", tuned)):
        if gains is None:
            continue
        df = evaluate(setup, gains, held_out).assign(gains=label)
        held.append(df)
        vals = df[setup.objective].where(df["stable"])
        reports[label] = {"gains": gains, "mean": float(vals.mean()), "p95": float(vals.quantile(0.95)),
                          "max": float(vals.max()), "stable": float(df["stable"].mean()),
                          "saturated_runs": int(df["saturated"].fillna(False).sum()),
                          "margins": constraints(setup.spec(gains).scenario_for({}), setup.margin, setup.reach)}
    report = {"objective": setup.objective, "robust": setup.robust, "held_out": held_out, "trials": len(frame),
              "feasible_trials": int(len(feasible)), "sampler": sampler,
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
        base = build_spec(args)
        params = [parse_param(p) for p in args.param] or default_params(base.flight())
        setup = TuneSetup(base, params, args.objective, args.robust, args.margin, args.pole_reach)
        from quadadrc.study.runner import summary_columns

        if args.objective not in summary_columns(base.flight()):
            raise ScenarioError([f"--objective {args.objective}: not an index; allowed: "
                                 f"{', '.join(summary_columns(base.flight()))}"], "tune")
        start_scn = setup.spec(setup.start()).scenario_for({})
        constraints(start_scn, setup.margin, setup.reach)
    except ScenarioError as exc:
        _err(f"error: {exc}")
        return 2
    name = base.scenario.get("name", Path(args.scenario).stem)
    out = args.out if args.out is not None else Path("out") / f"tune-{outputs.check_name(str(name), 'scenario name')}"
    try:
        with abort_on_signals():
            rep = tune(setup, out, args.trials, args.held_out, args.sampler, args.workers or 1, args.seed)
    except Interrupted as exc:
        _err(f"interrupted by {exc.name}: the study in {out}/tune.sqlite3 keeps its finished trials; rerun to resume")
        return exc.exit_code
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
