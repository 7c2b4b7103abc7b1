"""Robustness studies and gain tuning around the core's batch stepper.

* :func:`sweep` — a grid and seeded random draws over any scenario field, one row per
  run (:mod:`quadadrc.study.runner`: chunked, resumable, local processes or Dask);
* :func:`tune` — Optuna gain optimisation over a disturbance ensemble, with design
  constraints (:mod:`quadadrc.study.tuning`);
* :mod:`quadadrc.study.indices` — columns computed from each run's log (``--index``);
* :mod:`quadadrc.study.figures` — heatmaps, stability maps, Pareto fronts, tuning history.

Dask (``--scheduler``) and Optuna (``tune``) come with ``pip install 'quadadrc[study]'``.
"""
from quadadrc.study.api import load, sweep, tune

__all__ = ["sweep", "tune", "load"]
