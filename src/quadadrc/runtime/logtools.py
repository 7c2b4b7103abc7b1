"""Offline tools for flight logs: figures like the simulator's, and poses for replay.

The figures reuse :mod:`quadadrc.plots` (3-D path, position errors, orientation) on the
log's columns renamed to the simulator's names (:func:`quadadrc.runtime.flightlog.flight_log_signals`);
the figures a simulation has no counterpart for (estimated disturbances, setpoints and
RC µs, timing and state) are drawn here.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Mapping

import numpy as np

from quadadrc.runtime.flightlog import FlightLog, flight_log_signals, read_flight_log
from quadadrc.runtime.types import Pose

__all__ = ["plot_flight_log", "load_replay_poses", "figure_disturbances", "figure_setpoints",
           "figure_timing"]


def _log(log) -> FlightLog:
    return log if isinstance(log, FlightLog) else read_flight_log(log)


def load_replay_poses(log: FlightLog | str | os.PathLike, fresh_only: bool = True) -> list[Pose]:
    """The pose samples of a flight log, for the replay pose source.

    Parameters
    ----------
    log : FlightLog or path-like
    fresh_only : bool
        Keep only iterations where a new sample arrived (``pose_fresh`` = 1), once each.

    Returns
    -------
    list of Pose
        In log order; ``t_s`` is the logged receive time (``pose_t_s``, else ``t_s``),
        ``frame`` the sample's index; rows with non-finite poses are skipped.
    """
    rec = _log(log).records
    names = rec.dtype.names or ()
    need = ("pose_x_m", "pose_y_m", "pose_z_m", "pose_psi_rad", "pose_theta_rad", "pose_phi_rad")
    missing = [n for n in need if n not in names]
    if missing:
        raise ValueError(f"flight log has no pose columns {missing}")
    t = rec["pose_t_s"] if "pose_t_s" in names else rec["t_s"]
    if "pose_t_s" in names:
        t = np.where(np.isfinite(t), t, rec["t_s"])
    fresh = rec["pose_fresh"] if "pose_fresh" in names and fresh_only else np.ones(len(rec))
    cols = np.column_stack([rec[n] for n in need]) if len(rec) else np.zeros((0, 6))
    out, last_t = [], -math.inf
    for i in range(len(rec)):
        if fresh[i] != 1 or not np.all(np.isfinite(cols[i])):
            continue
        if fresh_only and t[i] == last_t:
            continue
        last_t = t[i]
        out.append(Pose(t_s=float(t[i]), position_m=tuple(float(v) for v in cols[i, :3]),
                        euler_rad=tuple(float(v) for v in cols[i, 3:]), frame=len(out)))
    return out


def _t(s: Mapping[str, np.ndarray]) -> np.ndarray:
    t = s["t_s"]
    return t - t[0] if len(t) else t


def figure_disturbances(s: Mapping[str, np.ndarray]):
    """Observer lumped-disturbance estimates ξ̂x, ξ̂y, ξ̂z (the paper's z estimate sits near −g)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8.0, 6.5), sharex=True)
    for ax, a in zip(axes, "xyz"):
        key = f"xi_{a}_hat_mps2"
        if key in s:
            ax.plot(_t(s), s[key], linewidth=0.8)
        ax.set_ylabel(f"ξ̂{a} (m/s²)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Estimated disturbances")
    fig.tight_layout()
    return fig


def figure_setpoints(s: Mapping[str, np.ndarray]):
    """Setpoints sent (φ*, θ*, r*, F) and the RC channels in µs."""
    import matplotlib.pyplot as plt

    rows = [("phi_ref_rad", "φ* (rad)"), ("theta_ref_rad", "θ* (rad)"),
            ("setpoint_yaw_rate_radps", "r* (rad/s)"), ("thrust_n", "F (N)")]
    fig, axes = plt.subplots(len(rows) + 1, 1, figsize=(8.0, 9.0), sharex=True)
    t = _t(s)
    for ax, (key, label) in zip(axes, rows):
        if key in s:
            ax.plot(t, s[key], linewidth=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    names = ("roll", "pitch", "throttle", "yaw")
    for i in range(8):
        key = f"rc_us_{i}"
        if key in s and np.any(np.isfinite(s[key])):
            axes[-1].plot(t, s[key], linewidth=0.8, label=names[i] if i < 4 else f"AUX{i - 3}")
    axes[-1].set_ylabel("RC (µs)")
    axes[-1].grid(alpha=0.3)
    axes[-1].legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Setpoints and RC channels")
    fig.tight_layout()
    return fig


def figure_timing(s: Mapping[str, np.ndarray]):
    """Loop period, pose-to-setpoint latency and the supervisor state."""
    import matplotlib.pyplot as plt

    from quadadrc.runtime.safety import STATE_CODES

    fig, axes = plt.subplots(3, 1, figsize=(8.0, 6.5), sharex=True)
    t = _t(s)
    for ax, key, label in ((axes[0], "period_s", "period (ms)"), (axes[1], "latency_s", "latency (ms)")):
        if key in s:
            ax.plot(t, 1e3 * s[key], linewidth=0.6)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if "state_code" in s:
        axes[2].step(t, s["state_code"], where="post")
    axes[2].set_yticks(list(STATE_CODES.values()), [st.value for st in STATE_CODES])
    axes[2].set_xlabel("t (s)")
    axes[2].grid(alpha=0.3)
    fig.suptitle("Timing and supervisor state")
    fig.tight_layout()
    return fig


def plot_flight_log(path: FlightLog | str | os.PathLike, out_dir: str | os.PathLike,
                    formats: tuple[str, ...] = ("png",), dpi: int = 130, name: str = "flight") -> list[Path]:
    """Draw a flight log's figures into ``out_dir``.

    Figures: ``trajectory_3d``, ``position_errors``, ``orientation`` (by
    :mod:`quadadrc.plots`, the run labelled ``name``), ``disturbances``, ``setpoints``,
    ``timing``. Rows without a pose yet (NaN) are left out of the path figures.

    Parameters
    ----------
    path : FlightLog or path-like
    out_dir : path-like
        Created if missing.
    formats : tuple of str
        matplotlib formats.
    dpi : int
    name : str
        Run label (colour and legend).

    Returns
    -------
    list of pathlib.Path
    """
    from quadadrc import plots

    s = flight_log_signals(_log(path))
    posed = np.isfinite(s.get("x_m", np.zeros(0)))
    sp = {k: v[posed] for k, v in s.items()} if len(posed) else s
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = []
    if len(sp.get("t_s", ())) >= 2:
        figures += [("trajectory_3d", plots.figure_paths_3d({name: sp})),
                    ("position_errors", plots.figure_position_errors({name: sp})),
                    ("orientation", plots.figure_orientation({name: sp}))]
    figures += [("disturbances", figure_disturbances(s)), ("setpoints", figure_setpoints(s)),
                ("timing", figure_timing(s))]
    written = []
    for stem, fig in figures:
        written += plots.save_figure(fig, out / stem, formats, dpi)
    return written
