"""Offline tools for flight logs: figures like the simulator's, poses for replay, and the
output rules every log reader follows.

Output rules (:func:`check_output_file`, :func:`check_output_dir`, :func:`quadadrc.files.atomic_file`):
output locations are checked before any work; a reader never writes over its input and
refuses an existing output unless forced; every file is written to a temporary file in the
same directory, fsynced and renamed over the target, so a signal at any moment leaves the
complete old file or the complete new one (never a half-written one, never a stray
temporary file); symbolic links at a target are replaced, not followed, so nothing is
written outside the output folder. SIGINT and SIGTERM are :mod:`quadadrc.interrupts`' (held back while a rename runs).

The figures reuse :mod:`quadadrc.plots` (3-D path, position errors, orientation) on the
log's columns renamed to the simulator's names (:func:`quadadrc.runtime.flightlog.flight_log_signals`);
the figures a simulation has no counterpart for (estimated disturbances, setpoints and
RC µs, timing and state) are drawn here.
"""
from __future__ import annotations

import math
import os
import stat
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from quadadrc.files import atomic_file, file_kind
from quadadrc.runtime.flightlog import FlightLog, flight_log_signals, read_flight_log
from quadadrc.runtime.types import Pose

__all__ = ["plot_flight_log", "load_replay_poses", "figure_disturbances", "figure_setpoints",
           "figure_timing", "OutputError", "check_output_file", "check_output_dir",
           "FIGURE_STEMS"]

_PATH_COLUMNS = ("x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", "psi_rad", "theta_rad", "phi_rad",
                 "psi_ref_rad", "theta_ref_rad", "phi_ref_rad")
#: The figures :func:`plot_flight_log` can write (file stems).
FIGURE_STEMS = ("trajectory_3d", "position_errors", "orientation", "disturbances", "setpoints", "timing")


class OutputError(ValueError):
    """An output location that cannot or must not be written (one line: the path and why)."""


def _same_file(a: Path, b: str | os.PathLike) -> bool:
    """Same file: one inode (hard link, symbolic link) or, if either is missing, one resolved path."""
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        try:
            return a.resolve() == Path(b).resolve()
        except (OSError, RuntimeError, ValueError):
            return False


def _check_target(path: Path, inputs: Iterable[str | os.PathLike], force: bool) -> None:
    for src in inputs:
        if _same_file(path, src):
            raise OutputError(f"{path}: is the input {src}; a reader never writes over its input")
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except (OSError, ValueError) as exc:
        raise OutputError(f"{path}: cannot be checked ({exc})") from None
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        raise OutputError(f"{path}: exists and is {file_kind(st.st_mode)}, not a file")
    if not force:
        raise OutputError(f"{path}: exists (pass --force to replace it)")


def _check_writable_dir(d: Path, what: str) -> None:
    if not d.is_dir():
        raise OutputError(f"{d}: {what} does not exist or is not a directory")
    if not os.access(d, os.W_OK | os.X_OK):
        raise OutputError(f"{d}: {what} is not writable")


def check_output_file(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (),
                      force: bool = False) -> Path:
    """Check, before any work, that ``path`` may be written.

    Raises
    ------
    OutputError
        ``path`` is one of ``inputs`` (same inode or same resolved path), is a directory,
        FIFO or device, exists and ``force`` is false, or its directory is missing or
        not writable.
    """
    out = Path(path)
    if out.name in ("", ".", ".."):
        raise OutputError(f"{path}: not a file name")
    _check_target(out, inputs, force)
    _check_writable_dir(out.parent, "the output's directory")
    return out


def check_output_dir(path: str | os.PathLike, names: Iterable[str], inputs: Iterable[str | os.PathLike] = (),
                     force: bool = False) -> Path:
    """Check, before any work, that the files ``names`` may be written in directory ``path``,
    and create it (with parents) if missing.

    Raises
    ------
    OutputError
        ``path`` exists and is not a directory, cannot be created or written, a name is
        not a plain file name, or a target is an input, special, or exists without ``force``.
    """
    out = Path(path)
    if os.path.lexists(out) and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    for name in names:
        if Path(name).name != name or name.startswith("."):
            raise OutputError(f"{name!r}: not a plain file name")
        if out.is_dir():
            _check_target(out / name, inputs, force)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output directory ({exc.strerror or exc})") from None
    _check_writable_dir(out, "the output directory")
    return out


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
                    formats: tuple[str, ...] = ("png",), dpi: int = 130, name: str = "flight",
                    force: bool = False, failures: list | None = None) -> list[Path]:
    """Draw a flight log's figures into ``out_dir``.

    Figures: ``trajectory_3d``, ``position_errors``, ``orientation`` (by
    :mod:`quadadrc.plots`, the run labelled ``name``), ``disturbances``, ``setpoints``,
    ``timing``. Rows without a pose yet (NaN) are left out of the path figures, which
    are drawn only when the log has the pose and reference columns. The output directory is checked (:func:`check_output_dir`) before the log is read, and
    each figure is written atomically (:func:`quadadrc.files.atomic_file`).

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
    force : bool
        Replace figures already in ``out_dir`` (else :class:`OutputError`).
    failures : list, optional
        Given: a figure that cannot be drawn (values matplotlib refuses) is skipped and
        ``(stem, message)`` appended here; None: the exception propagates.

    Returns
    -------
    list of pathlib.Path

    Raises
    ------
    OutputError
        ``out_dir`` cannot be used (nothing is written).
    quadadrc.runtime.flightlog.FlightLogError
        The log cannot be read (nothing is written).
    """
    from quadadrc import plots

    inputs = () if isinstance(path, FlightLog) else (path,)
    targets = [f"{stem}.{fmt}" for stem in FIGURE_STEMS for fmt in formats]
    out = check_output_dir(out_dir, targets, inputs, force)
    s = flight_log_signals(_log(path))
    if "t_s" not in s:
        raise ValueError("flight log has no t_s column")
    posed = np.isfinite(s.get("x_m", np.zeros(0)))
    sp = {k: v[posed] for k, v in s.items()} if len(posed) else s
    builders = []
    if len(sp["t_s"]) >= 2 and all(c in s for c in _PATH_COLUMNS):
        builders += [("trajectory_3d", lambda: plots.figure_paths_3d({name: sp})),
                     ("position_errors", lambda: plots.figure_position_errors({name: sp})),
                     ("orientation", lambda: plots.figure_orientation({name: sp}))]
    builders += [("disturbances", lambda: figure_disturbances(s)), ("setpoints", lambda: figure_setpoints(s)),
                 ("timing", lambda: figure_timing(s))]
    written = []
    for stem, build in builders:
        try:
            written += _save_figure_atomic(build(), out / stem, formats, dpi)
        except Exception as exc:  # noqa: BLE001 - matplotlib's refusals of hostile values are many
            if failures is None:
                raise
            failures.append((stem, f"{type(exc).__name__}: {exc}"))
    return written


def _save_figure_atomic(fig, path_stem: Path, formats: tuple[str, ...], dpi: int) -> list[Path]:
    import matplotlib.pyplot as plt

    out = []
    try:
        for fmt in formats:
            path = path_stem.with_name(f"{path_stem.name}.{fmt}")
            with atomic_file(path) as tmp:
                fig.savefig(tmp, format=fmt, dpi=dpi)
            out.append(path)
    finally:
        plt.close(fig)
    return out
