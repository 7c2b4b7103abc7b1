"""The Python face of the study commands: :func:`sweep` and :func:`tune` return pandas
DataFrames / dicts, with the same files and results as ``quadadrc sweep`` / ``tune``."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["sweep", "tune", "load"]


def _items(values: Mapping[str, Any] | Sequence[str] | None) -> list[str]:
    if values is None:
        return []
    if isinstance(values, Mapping):
        return [f"{k}={v}" for k, v in values.items()]
    return list(values)


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return v if isinstance(v, str) else repr(v)


def sweep(scenario: str | os.PathLike, grid: Mapping[str, Any] | Sequence[str] | None = None,
          random: Mapping[str, str] | Sequence[str] | None = None, n: int = 1, seed: int = 0,
          set: Mapping[str, Any] | Sequence[str] | None = None, out: str | os.PathLike | None = None,
          controller: str = "adrc", chunk: int = 256, workers: int | None = None, scheduler: Any = None,
          index: Sequence[str] | None = None):
    """Run (or resume) a study; one row per run.

    Parameters
    ----------
    scenario : path
        A scenario file (paper model or flight).
    grid : mapping or sequence of str
        ``{"plant.mass_kg": "0.7:1.3:7"}`` or ``{"key": [v1, v2]}`` or ``["key=START:STOP:N"]``.
    random : mapping or sequence of str
        ``{"disturbances.x.sines.0.amp": "uniform(0, 1)"}``.
    n, seed : int
        Runs per grid point; the study seed.
    set : mapping or sequence of str
        Values fixed for the whole study (``simulate --set``).
    out : path, optional
        The study directory (default: a temporary one, removed afterwards).
    controller, chunk, workers, scheduler
        As ``quadadrc sweep`` (``scheduler``: an address or a ``distributed.Client``).
    index : sequence of str, optional
        Indices from each run's logged signals, as ``--index`` (``["circle_rms_m",
        "tilt_max_deg"]``, ``["default"]``); see :mod:`quadadrc.study.indices`.

    Returns
    -------
    pandas.DataFrame

    Raises
    ------
    quadadrc.scenario.ScenarioError
        A bad key, value or distribution (nothing run or written).
    """
    from quadadrc.study.spec import StudySpec, parse_grid, parse_random
    from quadadrc.study.runner import run_study

    if isinstance(grid, Mapping):
        grid = [f"{k}={','.join(map(_text, v)) if isinstance(v, (list, tuple)) else v}" for k, v in grid.items()]
    spec = StudySpec.from_file(scenario, fixed=_items(set), axes=[parse_grid(g) for g in (grid or [])],
                               draws=[parse_random(r) for r in _items(random)], n=n, seed=seed,
                               controller=controller, chunk=chunk)
    if index:
        from quadadrc.study.indices import check_indices, expand, log_indices

        items = expand(index, spec.base())
        spec.indices = log_indices(items, spec.flight())
        check_indices(spec.indices, spec.base())
    spec.check()
    if out is None:
        with tempfile.TemporaryDirectory(prefix="quadadrc-sweep-") as tmp:
            return run_study(spec, Path(tmp) / "study", workers=workers, scheduler=scheduler).to_pandas()
    return run_study(spec, out, workers=workers, scheduler=scheduler).to_pandas()


def tune(scenario: str | os.PathLike, out: str | os.PathLike, params: Mapping[str, tuple] | None = None,
         objective: str = "position_error_rms_m", robust: int = 8, trials: int = 40, held_out: int = 16,
         random: Mapping[str, str] | Sequence[str] | None = None, set: Mapping[str, Any] | Sequence[str] | None = None,
         seed: int = 0, sampler: str = "tpe", margin: float = 3.0, pole_reach: float = 0.5, workers: int = 1,
         controller: str = "adrc", scheduler: Any = None, batch: int | None = None) -> dict:
    """Tune gains over an ensemble (see :mod:`quadadrc.study.tuning`); the report as a dict
    (``trials_frame`` and ``held_out_frame`` are DataFrames).

    ``params``: ``{"outer_loop.gains.k0xy": (0.5, 50), ...}`` (log-uniform ranges);
    default :func:`quadadrc.study.tuning.default_params`. ``objective``: a summary index or
    a log index (``circle_rms_m``). ``scheduler`` (an address or a ``distributed.Client``)
    evaluates the trials on Dask; ``batch``: trials proposed together (default: the workers).
    """
    from quadadrc.study.spec import StudySpec, parse_random
    from quadadrc.study.tuning import TuneSetup, default_params, use_objective
    from quadadrc.study.tuning import tune as run

    base = StudySpec.from_file(scenario, fixed=_items(set), draws=[parse_random(r) for r in _items(random)],
                               seed=seed, controller=controller)
    base.check()
    plist = ([(k, float(lo), float(hi)) for k, (lo, hi) in params.items()] if params
             else default_params(base.flight()))
    use_objective(base, objective)
    setup = TuneSetup(base, plist, objective, robust, margin, pole_reach)
    return run(setup, out, trials, held_out, sampler, workers, seed, scheduler=scheduler, batch=batch)


def load(out: str | os.PathLike):
    """A finished study's runs (``OUT/runs.parquet``) as a DataFrame."""
    from quadadrc.study.runner import read_results

    return read_results(out)
