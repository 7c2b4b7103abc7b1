"""The paper's figures 2–7 (simulation) and 10–17 (flight experiment), matplotlib, Agg.

Each function takes ``runs``, a mapping run name → logged signals (the core's names,
units in the names), and returns a :class:`matplotlib.figure.Figure`; the RMS figures
also take the receding-horizon index series from
:func:`quadadrc.metrics.controller_indices`. One colour per run name everywhere: per
controller (``adrc``, ``ct``, ``pid``) in figures 2–7, per variant (``no_wind``,
``wind``) in figures 10–17; ``quadadrc compare`` passes its own colours.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping

import matplotlib

matplotlib.use("Agg")  # before pyplot: figures render without a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from quadadrc.metrics import (ANGLES, ANGLES_REF, DISTURBANCE_ESTIMATES, TORQUES,  # noqa: E402
                              orientation_error, position_error)
from quadadrc.core import G_MPS2  # noqa: E402
from quadadrc.files import atomic_write  # noqa: E402

__all__ = [
    "CONTROLLER_COLOURS", "CONTROLLER_LABELS", "CONTROLLER_STYLES", "colour", "figure_paths_3d", "figure_controls",
    "figure_position_errors", "figure_orientation", "figure_rms_controls", "figure_rms_errors",
    "FIGURES", "write_figures", "RUN_COLOURS", "RUN_LABELS", "figure_tracking", "figure_errors",
    "figure_disturbances", "figure_rms_thrust_aux", "figure_rms_disturbances", "FLIGHT_FIGURES",
    "OVERLAY_FIGURES", "write_flight_figures", "write_overlay_figures", "save_figure",
]

Signals = Mapping[str, np.ndarray]

#: Fixed colour per controller, kept across every figure.
CONTROLLER_COLOURS = {"adrc": "#1f77b4", "ct": "#d62728", "pid": "#2ca02c"}
CONTROLLER_LABELS = {"adrc": "ADRC (GPIO)", "ct": "Continuous twisting", "pid": "PID"}
#: Line style per controller in overlaid panels (PID dashed: it often lies on top of ADRC).
CONTROLLER_STYLES = {"adrc": "-", "ct": "-", "pid": "--"}
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.0}
#: Fixed colour per flight variant (figures 10–17): still air blue, with the fan orange.
RUN_COLOURS = {"no_wind": "#1f77b4", "wind": "#ff7f0e"}
RUN_LABELS = {"no_wind": "without wind", "wind": "with the fan"}
_EXTRA = ["#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]


def colour(name: str) -> str:
    """The colour of controller or variant ``name`` (a stable fallback for names not listed)."""
    if name in CONTROLLER_COLOURS:
        return CONTROLLER_COLOURS[name]
    return RUN_COLOURS.get(name, _EXTRA[sum(map(ord, name)) % len(_EXTRA)])


def _label(name: str) -> str:
    return CONTROLLER_LABELS.get(name, RUN_LABELS.get(name, name))


def figure_paths_3d(runs: Mapping[str, Signals]) -> Figure:
    """Figure 2: reference and flown 3-D path, one panel per controller."""
    n = len(runs)
    fig = plt.figure(figsize=(5.0 * n, 4.8))
    for i, (name, s) in enumerate(runs.items()):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        ax.plot(s["x_ref_m"], s["y_ref_m"], s["z_ref_m"], label="reference q*", **REFERENCE_STYLE)
        ax.plot(s["x_m"], s["y_m"], s["z_m"], color=colour(name), linewidth=1.2, label=_label(name))
        ax.scatter([s["x_m"][0]], [s["y_m"][0]], [s["z_m"][0]], color=colour(name), marker="o", s=20,
                   label="start")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(_label(name))
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle("3-D trajectory tracking")
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig


def figure_controls(runs: Mapping[str, Signals]) -> Figure:
    """Figure 3: thrust F and torques τ (rows) for each controller (columns)."""
    rows = [("thrust_n", "F (N)")] + [(k, f"τ{g} (rad/s²)") for k, g in zip(TORQUES, ("ψ", "θ", "φ"))]
    n = len(runs)
    fig, axes = plt.subplots(len(rows), n, figsize=(4.6 * n, 8.0), sharex=True, squeeze=False)
    for j, (name, s) in enumerate(runs.items()):
        for i, (key, ylabel) in enumerate(rows):
            ax = axes[i, j]
            ax.plot(s["t_s"], s[key], color=colour(name), linewidth=0.6, label=_label(name))
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(_label(name))
                ax.legend(loc="upper right", fontsize=8)
        axes[-1, j].set_xlabel("t (s)")
    fig.suptitle("Control inputs: thrust and orientation inputs")
    fig.tight_layout()
    return fig


def figure_position_errors(runs: Mapping[str, Signals]) -> Figure:
    """Figure 4: position errors e = q − q* per axis, controllers overlaid."""
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 7.0), sharex=True)
    for name, s in runs.items():
        e = position_error(s)
        for i, ax in enumerate(axes):
            ax.plot(s["t_s"], e[:, i], color=colour(name), linestyle=CONTROLLER_STYLES.get(name, "-"),
                    linewidth=0.9, label=_label(name))
    for ax, axis in zip(axes, "xyz"):
        ax.set_ylabel(f"e_{axis} = {axis} − {axis}* (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Position tracking errors")
    fig.tight_layout()
    return fig


def figure_orientation(runs: Mapping[str, Signals]) -> Figure:
    """Figure 5: orientation angles and their references (rows ψ, θ, φ; one column per controller)."""
    greek = ("ψ", "θ", "φ")
    n = len(runs)
    fig, axes = plt.subplots(3, n, figsize=(4.6 * n, 7.0), sharex=True, squeeze=False)
    for j, (name, s) in enumerate(runs.items()):
        for i in range(3):
            ax = axes[i, j]
            ax.plot(s["t_s"], s[ANGLES[i]], color=colour(name), linewidth=0.6, label=f"{greek[i]} {_label(name)}")
            ax.plot(s["t_s"], s[ANGLES_REF[i]], label=f"{greek[i]}*", **REFERENCE_STYLE)
            ax.set_ylabel(f"{greek[i]} (rad)")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=7)
        axes[0, j].set_title(_label(name))
        axes[-1, j].set_xlabel("t (s)")
    fig.suptitle("Orientation angles and references")
    fig.tight_layout()
    return fig


def _rms_panels(runs, series, panels, title, logy) -> Figure:
    fig, axes = plt.subplots(len(panels), 1, figsize=(8.0, 2.3 * len(panels) + 0.6), sharex=True, squeeze=False)
    for name, s in runs.items():
        for ax, (key, _) in zip(axes[:, 0], panels):
            ax.plot(s["t_s"], series[name][key], color=colour(name), linestyle=CONTROLLER_STYLES.get(name, "-"),
                    linewidth=1.0, label=_label(name))
    for ax, (key, ylabel) in zip(axes[:, 0], panels):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, which="both")
        # a log axis needs a positive value (a diverged run's index is all NaN)
        if logy and key in logy and any(np.any(np.asarray(series[n][key]) > 0) for n in runs):
            ax.set_yscale("log")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure_rms_controls(runs: Mapping[str, Signals], series: Mapping[str, Mapping[str, np.ndarray]]) -> Figure:
    """Figure 6: receding-horizon RMS (33)–(34) of F, ‖τ‖, θ*, φ*."""
    panels = [("rms_thrust_n", "RMS[F] (N)"), ("rms_torque_radps2", "RMS[‖τ‖] (rad/s²)"),
              ("rms_theta_ref_rad", "RMS[θ*] (rad)"), ("rms_phi_ref_rad", "RMS[φ*] (rad)")]
    return _rms_panels(runs, series, panels, "RMS indices of the controls and angle references",
                       logy={"rms_torque_radps2"})


def figure_rms_errors(runs: Mapping[str, Signals], series: Mapping[str, Mapping[str, np.ndarray]]) -> Figure:
    """Figure 7: receding-horizon RMS (33)–(34) of the position and orientation errors."""
    panels = [("rms_position_error_m", "RMS[‖q − q*‖] (m)"), ("rms_orientation_error_rad", "RMS[‖η − η*‖] (rad)")]
    return _rms_panels(runs, series, panels, "RMS indices of the tracking errors",
                       logy={"rms_position_error_m", "rms_orientation_error_rad"})


# --------------------------------------------------------------------------- figures 10–17

Colours = Mapping[str, str] | None


def _styles(runs: Mapping[str, Signals], emphasis: str | None, colours: Colours):
    """(name, signals, line kwargs) in drawing order: the emphasised run last, on top."""
    names = [n for n in runs if n != emphasis] + ([emphasis] if emphasis in runs else [])
    out = []
    for n in names:
        c = (colours or {}).get(n, colour(n))
        faint = emphasis is not None and n != emphasis
        out.append((n, runs[n], {"color": c, "linewidth": 0.7 if faint else 1.1, "alpha": 0.55 if faint else 1.0,
                                 "label": (colours and n) or _label(n)}))
    return out


def figure_tracking(runs: Mapping[str, Signals], emphasis: str | None = None, colours: Colours = None,
                    title: str = "Trajectory tracking") -> Figure:
    """Figures 10 / 13: (a) reference and flown 3-D path, (b) z and z* against time, runs overlaid."""
    fig = plt.figure(figsize=(11.0, 4.8))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    axz = fig.add_subplot(1, 2, 2)
    ref = next(iter(runs.values()))
    ax3.plot(ref["x_ref_m"], ref["y_ref_m"], ref["z_ref_m"], label="reference q*", **REFERENCE_STYLE)
    axz.plot(ref["t_s"], ref["z_ref_m"], label="z*", **REFERENCE_STYLE)
    for _, s, kw in _styles(runs, emphasis, colours):
        ax3.plot(s["x_m"], s["y_m"], s["z_m"], **kw)
        axz.plot(s["t_s"], s["z_m"], **kw)
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("(a) 3-D trajectory")
    ax3.legend(loc="upper left", fontsize=8)
    axz.set_xlabel("t (s)")
    axz.set_ylabel("z (m)")
    axz.set_title("(b) z coordinate")
    axz.grid(alpha=0.3)
    axz.legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return fig


def figure_errors(runs: Mapping[str, Signals], emphasis: str | None = None, colours: Colours = None,
                  title: str = "Position and orientation errors") -> Figure:
    """Figures 11 / 14: (a) position errors q − q*, (b) orientation errors η − η* (ψ wrapped)."""
    fig, axes = plt.subplots(3, 2, figsize=(11.0, 7.0), sharex=True)
    for _, s, kw in _styles(runs, emphasis, colours):
        eq, eo = position_error(s), orientation_error(s)
        for i in range(3):
            axes[i, 0].plot(s["t_s"], eq[:, i], **kw)
            axes[i, 1].plot(s["t_s"], eo[:, i], **kw)
    for i, (axis, greek) in enumerate(zip("xyz", ("ψ", "θ", "φ"))):
        axes[i, 0].set_ylabel(f"{axis} − {axis}* (m)")
        axes[i, 1].set_ylabel(f"{greek} − {greek}* (rad)")
        for ax in axes[i]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("(a) position errors")
    axes[0, 1].set_title("(b) orientation errors")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure_disturbances(runs: Mapping[str, Signals], emphasis: str | None = None, colours: Colours = None,
                        title: str = "Estimated disturbances") -> Figure:
    """Figures 12 / 15: the observers' ξ̂x, ξ̂y, ξ̂z (z near −g at hover), runs overlaid."""
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 7.0), sharex=True)
    for _, s, kw in _styles(runs, emphasis, colours):
        for ax, key in zip(axes, DISTURBANCE_ESTIMATES):
            ax.plot(s["t_s"], s[key], **kw)
    axes[2].axhline(-G_MPS2, label="−g", **REFERENCE_STYLE)
    for ax, axis in zip(axes, "xyz"):
        ax.set_ylabel(f"ξ̂{axis} (m/s²)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[2].legend(loc="lower right", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _rms_overlay(runs, series, panels, title, colours) -> Figure:
    fig, axes = plt.subplots(len(panels), 1, figsize=(8.0, 2.3 * len(panels) + 0.6), sharex=True, squeeze=False)
    for name, s, kw in _styles(runs, None, colours):
        for ax, (key, _) in zip(axes[:, 0], panels):
            if key in series[name]:
                ax.plot(s["t_s"], series[name][key], **kw)
    for ax, (_, ylabel) in zip(axes[:, 0], panels):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure_rms_thrust_aux(runs: Mapping[str, Signals], series: Mapping[str, Mapping[str, np.ndarray]],
                          colours: Colours = None) -> Figure:
    """Figure 16: (a) RMS index of the thrust F, (b) of the auxiliary controls θ*, φ* (eqs. 33–34)."""
    panels = [("rms_thrust_n", "(a) RMS[F] (N)"), ("rms_theta_ref_rad", "(b) RMS[θ*] (rad)"),
              ("rms_phi_ref_rad", "(b) RMS[φ*] (rad)")]
    return _rms_overlay(runs, series, panels, "RMS indices of the thrust and the auxiliary controls", colours)


def figure_rms_disturbances(runs: Mapping[str, Signals], series: Mapping[str, Mapping[str, np.ndarray]],
                            colours: Colours = None) -> Figure:
    """Figure 17: RMS index of each disturbance estimate ξ̂x, ξ̂y, ξ̂z (eqs. 33–34)."""
    panels = [(f"rms_{k}", f"RMS[ξ̂{a}] (m/s²)") for k, a in zip(DISTURBANCE_ESTIMATES, "xyz")]
    return _rms_overlay(runs, series, panels, "RMS indices of the estimated disturbances", colours)


#: Flight figures: file stem → (builder, the run it is about or None for both, title).
#: 10–12 are the still-air experiment (§4.3), 13–15 the fan (§4.4), 16–17 compare them;
#: with both runs present every figure overlays both (the other run faint in 10–15).
FLIGHT_FIGURES: dict[str, tuple[Callable, str | None, str]] = {
    "fig10_tracking": (figure_tracking, "no_wind", "Fig. 10: trajectory tracking without wind"),
    "fig11_errors": (figure_errors, "no_wind", "Fig. 11: position and orientation errors without wind"),
    "fig12_disturbances": (figure_disturbances, "no_wind", "Fig. 12: estimated disturbances without wind"),
    "fig13_tracking_wind": (figure_tracking, "wind", "Fig. 13: trajectory tracking with the fan"),
    "fig14_errors_wind": (figure_errors, "wind", "Fig. 14: position and orientation errors with the fan"),
    "fig15_disturbances_wind": (figure_disturbances, "wind", "Fig. 15: estimated disturbances with the fan"),
    "fig16_rms_controls": (figure_rms_thrust_aux, None, ""),
    "fig17_rms_disturbances": (figure_rms_disturbances, None, ""),
}

#: Figures of ``quadadrc compare`` (any runs, paper model or flight): stem → builder.
OVERLAY_FIGURES: dict[str, tuple[Callable, bool]] = {
    "tracking": (figure_tracking, False),
    "errors": (figure_errors, False),
    "disturbances": (figure_disturbances, False),
    "rms_controls": (figure_rms_thrust_aux, True),
    "rms_disturbances": (figure_rms_disturbances, True),
}


#: Where a run set's id goes in each format's metadata (formats not listed carry none).
_RUN_ID_FIELD = {"png": "Description", "pdf": "Subject", "svg": "Description"}


def save_figure(fig: Figure, path_stem: Path, formats: tuple[str, ...], dpi: int,
                run_id: str | None = None) -> list[Path]:
    """Save ``fig`` as ``path_stem.<fmt>`` in every format (each file written atomically),
    close it; return the paths. ``run_id`` goes into the files' metadata (``quadadrc run
    <id>``: PNG and SVG Description, PDF Subject)."""
    out = []
    try:
        for fmt in formats:
            path = Path(path_stem).with_suffix(f".{fmt}")
            meta = {_RUN_ID_FIELD[fmt]: f"quadadrc run {run_id}"} if run_id and fmt in _RUN_ID_FIELD else None
            atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt, metadata=meta))
            out.append(path)
    finally:
        plt.close(fig)
    return out


def _plottable(data: Mapping[str, Mapping[str, np.ndarray]]) -> dict:
    """The signals with ±inf (a diverged run) turned into NaN, which matplotlib leaves out;
    only arrays that hold an infinity are copied."""
    out = {}
    for name, sig in data.items():
        out[name] = {k: (np.where(np.isinf(v), np.nan, v) if np.isinf(v).any() else v)
                     for k, v in ((k, np.asarray(v, dtype=float)) for k, v in sig.items())}
    return out


def write_flight_figures(runs: Mapping[str, Signals], series: Mapping[str, Mapping[str, np.ndarray]],
                         outdir: str | Path, formats: tuple[str, ...] = ("png", "pdf"), dpi: int = 130,
                         run_id: str | None = None) -> list[Path]:
    """Render the experiment's figures 10–17 for the runs ``no_wind`` and/or ``wind``.

    Figures 10–12 need the ``no_wind`` run, 13–15 the ``wind`` run; 16–17 are written for
    whatever is there. With both runs, every figure overlays both.

    Returns
    -------
    list of pathlib.Path
        The written files.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    runs, series = _plottable(runs), _plottable(series)
    written = []
    for stem, (build, about, title) in FLIGHT_FIGURES.items():
        if about is not None and about not in runs:
            continue
        fig = build(runs, emphasis=about, title=title) if about is not None else build(runs, series)
        written += save_figure(fig, outdir / stem, formats, dpi, run_id)
    return written


def write_overlay_figures(runs: Mapping[str, Signals], series: Mapping[str, Mapping[str, np.ndarray]],
                          outdir: str | Path, colours: Mapping[str, str] | None = None,
                          formats: tuple[str, ...] = ("png", "pdf"), dpi: int = 130,
                          run_id: str | None = None) -> list[Path]:
    """Overlay any runs (``quadadrc compare``): tracking, errors, disturbance estimates, RMS indices.

    Returns
    -------
    list of pathlib.Path
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    runs, series = _plottable(runs), _plottable(series)
    written = []
    for stem, (build, needs_series) in OVERLAY_FIGURES.items():
        fig = build(runs, series, colours=colours) if needs_series else build(runs, colours=colours)
        written += save_figure(fig, outdir / stem, formats, dpi, run_id)
    return written


#: File stem → (builder, needs the index series), in the paper's figure order 2–7.
FIGURES = {
    "fig2_trajectory_3d": (figure_paths_3d, False),
    "fig3_controls": (figure_controls, False),
    "fig4_position_errors": (figure_position_errors, False),
    "fig5_orientation": (figure_orientation, False),
    "fig6_rms_controls": (figure_rms_controls, True),
    "fig7_rms_errors": (figure_rms_errors, True),
}


def write_figures(runs: Mapping[str, Signals], series: Mapping[str, Mapping[str, np.ndarray]],
                  outdir: str | Path, formats: tuple[str, ...] = ("png", "pdf"), dpi: int = 130,
                  run_id: str | None = None) -> list[Path]:
    """Render figures 2–7 and save each in every format.

    Parameters
    ----------
    runs : mapping of str to signals
        Controller name → logged signals.
    series : mapping of str to mapping
        Controller name → index series (see :func:`quadadrc.metrics.controller_indices`).
    outdir : path-like
        Directory (created if missing).
    formats : tuple of str
        File formats understood by matplotlib.
    dpi : int
        Raster resolution.
    run_id : str, optional
        Written into every file's metadata (see :func:`save_figure`).

    Returns
    -------
    list of pathlib.Path
        The written files.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    runs, series = _plottable(runs), _plottable(series)
    written = []
    for stem, (build, needs_series) in FIGURES.items():
        fig = build(runs, series) if needs_series else build(runs)
        written += save_figure(fig, outdir / stem, formats, dpi, run_id)
    return written
