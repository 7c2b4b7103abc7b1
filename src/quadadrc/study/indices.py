"""Indices of a study row computed from a run's logged signals (``--index NAME``).

The core's summary (``qa_sim_summary`` / ``qa_flight_summary``) is always in a row.
These indices need the run's log: a study that asks for one runs each vehicle with its
log, reduces the log to the asked numbers (:func:`compute`) and drops it before the next
batch, so memory stays bounded by :data:`LOG_BUDGET_BYTES` per worker whatever the
number of runs.

Names
-----
``max_<series>`` / ``final_<series>``
    The largest value for t >= ``run.transient_s`` / the last finite value of a
    receding-horizon RMS index of :func:`quadadrc.metrics.controller_indices` (the
    paper's eqs. 33–34, window ``metrics.rms_window_s``): ``rms_position_error_m``,
    ``rms_orientation_error_rad``, ``rms_thrust_n``, ``rms_aux_controls_rad``,
    ``rms_theta_ref_rad``, ``rms_phi_ref_rad``, ``rms_xi_{x,y,z}_hat_mps2`` and, for the
    paper model, ``rms_torque_radps2``.
``thrust_hf_fraction``, ``thrust_tv_n_per_s``, ``position_index_settle_s``, …
    The scalar measures of :func:`quadadrc.metrics.controller_indices` by their names.
``circle_rms_m``
    RMS of the true 3-D position error over the scenario's circle segment, from 3 s
    after it starts (after the jump onto the circle) to its end: 23–30 s in
    ``paper-flight.toml``, the index of ``benchmarks/bench_tracking.py`` and issue 9.
``position_rms_m@T0:T1``
    RMS of the 3-D position error over T0 <= t < T1 (s).
``tilt_max_deg``
    The largest tilt hypot(θ, φ) for t >= ``run.transient_s``, degrees.
``default``
    A set: ``max_rms_position_error_m``, ``max_rms_orientation_error_rad``,
    ``tilt_max_deg``, ``thrust_hf_fraction``, and ``circle_rms_m`` when the reference has
    a circle.
"""
from __future__ import annotations

import math
import re
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from quadadrc import metrics
from quadadrc.scenario import ScenarioError, is_flight

__all__ = ["names", "expand", "check_indices", "compute", "circle_window", "LOG_BUDGET_BYTES", "DEFAULT"]

#: Bytes of logged signals a worker holds at once (the paper model's batch is split to fit).
LOG_BUDGET_BYTES = 256 * 2**20
#: Seconds after the circle segment starts that ``circle_rms_m`` begins.
CIRCLE_SETTLE_S = 3.0
DEFAULT = ("max_rms_position_error_m", "max_rms_orientation_error_rad", "tilt_max_deg", "thrust_hf_fraction")

_SERIES = ("rms_position_error_m", "rms_orientation_error_rad", "rms_thrust_n", "rms_theta_ref_rad",
           "rms_phi_ref_rad", "rms_aux_controls_rad", "rms_xi_x_hat_mps2", "rms_xi_y_hat_mps2",
           "rms_xi_z_hat_mps2")
_SCALARS = ("thrust_hf_fraction", "thrust_tv_n_per_s", "aux_controls_rms_rad", "position_index_settle_s",
            "orientation_index_settle_s", "transient_max_position_error_m", "transient_max_orientation_error_rad",
            "transient_orientation_error_rms_rad", "thrust_energy_n2s", "xi_x_hat_rms_mps2", "xi_x_hat_mean_mps2",
            "xi_y_hat_rms_mps2", "xi_y_hat_mean_mps2", "xi_z_hat_rms_mps2", "xi_z_hat_mean_mps2")
_PAPER_SERIES = ("rms_torque_radps2",)
_PAPER_SCALARS = ("torque_hf_fraction", "torque_tv_radps2_per_s", "torque_energy")
_EXTRA = ("circle_rms_m", "tilt_max_deg")
_WINDOW = re.compile(r"^position_rms_m@(?P<t0>[0-9.eE+-]+):(?P<t1>[0-9.eE+-]+)$")


def names(flight: bool) -> list[str]:
    """Every fixed index name of a flight or paper-model scenario (``position_rms_m@T0:T1``
    besides)."""
    series = _SERIES + (() if flight else _PAPER_SERIES)
    scalars = _SCALARS + (() if flight else _PAPER_SCALARS)
    return [f"{w}_{s}" for s in series for w in ("max", "final")] + list(scalars) + list(_EXTRA)


def circle_window(scn: Any) -> tuple[float, float] | None:
    """(t0, t1) of ``circle_rms_m``: the first circle segment from 3 s after its start to
    the next segment (or the end of the run); None without a circle."""
    segs = list(getattr(getattr(scn, "reference", None), "segments", None) or [])
    for i, seg in enumerate(segs):
        if getattr(seg, "kind", None) == "circle":
            t1 = segs[i + 1].t_begin_s if i + 1 < len(segs) else scn.run.duration_s
            return float(seg.t_begin_s) + CIRCLE_SETTLE_S, float(t1)
    return None


def _window(name: str) -> tuple[float, float] | None:
    m = _WINDOW.match(name)
    if not m:
        return None
    try:
        t0, t1 = float(m["t0"]), float(m["t1"])
    except ValueError:
        return None
    return (t0, t1) if math.isfinite(t0) and math.isfinite(t1) else None


def expand(items: Iterable[str], scn: Any) -> list[str]:
    """The names of ``--index`` items, ``default`` expanded for the scenario, each once, in
    order (summary columns kept as given: they need no log)."""
    out: list[str] = []
    for item in items:
        for name in ([*DEFAULT, *(["circle_rms_m"] if circle_window(scn) else [])] if item == "default" else [item]):
            if name not in out:
                out.append(name)
    return out


def check_indices(items: Sequence[str], scn: Any) -> None:
    """Refuse an unknown log index, or one the scenario cannot give (ScenarioError, naming
    the allowed ones)."""
    flight = is_flight(scn)
    known = set(names(flight))
    problems = []
    for name in items:
        win = _window(name)
        if name.startswith("position_rms_m@"):
            if win is None or not win[0] < win[1]:
                problems.append(f"--index {name}: expected position_rms_m@T0:T1 with T0 < T1 (s)")
            elif win[0] >= scn.run.duration_s:
                problems.append(f"--index {name}: starts after the run ends ({scn.run.duration_s:g} s)")
        elif name not in known:
            problems.append(f"--index {name}: not an index; log indices: {', '.join(names(flight))}, "
                            "position_rms_m@T0:T1, default")
        elif name == "circle_rms_m" and circle_window(scn) is None:
            problems.append("--index circle_rms_m: the scenario's reference has no circle segment")
    if problems:
        raise ScenarioError(problems, "study")


def log_indices(items: Sequence[str], flight: bool) -> list[str]:
    """The items that need the log (the others are summary columns)."""
    known = set(names(flight))
    return [n for n in items if n in known or n.startswith("position_rms_m@")]


def _rms_between(sig: Mapping[str, np.ndarray], t0: float, t1: float) -> float:
    return metrics.rms(metrics.position_error(sig), sig["t_s"], t0, t1)


def compute(items: Sequence[str], sig: Mapping[str, np.ndarray], scn: Any) -> dict[str, float]:
    """The asked log indices of one run's signals (NaN where undefined, e.g. after divergence)."""
    out: dict[str, float] = {}
    t = np.asarray(sig["t_s"])
    transient = float(scn.run.transient_s)
    need_ci = any(not (n in _EXTRA or n.startswith("position_rms_m@")) for n in items)
    series, scalars = {}, {}
    if need_ci:
        m = scn.metrics
        series, scalars = metrics.controller_indices(sig, m.rms_window_s, transient, m.hf_cutoff_hz,
                                                     m.settle_fraction)
    steady = t >= transient - 1e-9
    for name in items:
        value = float("nan")
        if name == "circle_rms_m":
            value = _rms_between(sig, *circle_window(scn))
        elif name == "tilt_max_deg":
            tilt = np.hypot(np.asarray(sig["theta_rad"]), np.asarray(sig["phi_rad"]))[steady]
            value = float(np.degrees(tilt.max())) if tilt.size and np.isfinite(tilt).all() else float("nan")
        elif name.startswith("position_rms_m@"):
            value = _rms_between(sig, *_window(name))
        elif name.startswith(("max_", "final_")) and name.split("_", 1)[1] in series:
            # a receding-horizon index is undefined before one window has passed; a run that
            # diverged (finite_until_s) has no final or largest value
            s = np.asarray(series[name.split("_", 1)[1]], dtype=float)
            s = s[steady] if name.startswith("max_") else s
            finite = s[np.isfinite(s)]
            if "finite_until_s" in scalars or not finite.size:
                value = float("nan")
            else:
                value = float(finite.max()) if name.startswith("max_") else float(finite[-1])
        elif name in scalars and isinstance(scalars[name], (int, float)):
            value = float(scalars[name])
        out[name] = value
    return out
