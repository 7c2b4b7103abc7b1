"""The paper's figures 2–7 for simulation runs (matplotlib, Agg backend, no display needed).

Each function takes ``runs``, a mapping controller name → logged signals (the core's
names, units in the names), and returns a :class:`matplotlib.figure.Figure`; the RMS
figures also take the receding-horizon index series from
:func:`quadadrc.metrics.controller_indices`. One colour per controller everywhere.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")  # before pyplot: figures render without a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from quadadrc.metrics import ANGLES, ANGLES_REF, TORQUES, position_error  # noqa: E402

__all__ = [
    "CONTROLLER_COLOURS", "CONTROLLER_LABELS", "CONTROLLER_STYLES", "colour", "figure_paths_3d", "figure_controls",
    "figure_position_errors", "figure_orientation", "figure_rms_controls", "figure_rms_errors",
    "FIGURES", "write_figures",
]

Signals = Mapping[str, np.ndarray]

#: Fixed colour per controller, kept across every figure.
CONTROLLER_COLOURS = {"adrc": "#1f77b4", "ct": "#d62728", "pid": "#2ca02c"}
CONTROLLER_LABELS = {"adrc": "ADRC (GPIO)", "ct": "Continuous twisting", "pid": "PID"}
#: Line style per controller in overlaid panels (PID dashed: it often lies on top of ADRC).
CONTROLLER_STYLES = {"adrc": "-", "ct": "-", "pid": "--"}
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.0}
_EXTRA = ["#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]


def colour(name: str) -> str:
    """The colour of controller ``name`` (a stable fallback for names not listed)."""
    return CONTROLLER_COLOURS.get(name, _EXTRA[sum(map(ord, name)) % len(_EXTRA)])


def _label(name: str) -> str:
    return CONTROLLER_LABELS.get(name, name)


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
        if logy and key in logy:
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
                  outdir: str | Path, formats: tuple[str, ...] = ("png", "pdf"), dpi: int = 130) -> list[Path]:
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

    Returns
    -------
    list of pathlib.Path
        The written files.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, (build, needs_series) in FIGURES.items():
        fig = build(runs, series) if needs_series else build(runs)
        for fmt in formats:
            path = outdir / f"{stem}.{fmt}"
            fig.savefig(path, dpi=dpi)
            written.append(path)
        plt.close(fig)
    return written
