"""Performance indices of the paper (eqs. 33–34) and measures of high-frequency content.

Everything here is post-processing of logged, uniformly sampled signals; the control
maths stays in the C core.

A run that diverged (non-finite samples, or only a few rows logged before the core
stopped) still gets every index: :func:`controller_indices` uses the samples before the
first non-finite one, gives NaN where nothing is left (an empty steady window, a window
longer than the run, fewer than two finite samples) and says so in ``index_notes``.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

__all__ = [
    "squared_norm", "rms_window", "rms", "sample_time", "hf_power_fraction",
    "total_variation_rate", "settle_time", "controller_indices", "DISTURBANCE_ESTIMATES",
    "near_point_mask",
]


def squared_norm(s: np.ndarray) -> np.ndarray:
    """‖s(t_k)‖² per sample: ``s**2`` for a scalar signal, the row sum for (n, m) arrays.

    Parameters
    ----------
    s : numpy.ndarray
        Shape (n,) or (n, m), one row per sample.

    Returns
    -------
    numpy.ndarray
        Shape (n,).
    """
    s = np.asarray(s, dtype=float)
    if s.ndim == 1:
        return s * s
    if s.ndim == 2:
        return np.einsum("ij,ij->i", s, s)
    raise ValueError(f"signal must be 1-D or 2-D (samples × components), got shape {s.shape}")


def sample_time(t: np.ndarray) -> float:
    """The uniform sample time of ``t`` (s); raises if the samples are not uniform.

    Parameters
    ----------
    t : numpy.ndarray
        Sample times, increasing.

    Returns
    -------
    float
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        raise ValueError("need at least two samples to know the sample time")
    d = np.diff(t)
    h = float(np.mean(d))
    if h <= 0 or np.max(np.abs(d - h)) > 1e-6 * h + 1e-12:
        raise ValueError("samples are not uniformly spaced in time")
    return h


def rms_window(t: np.ndarray, s: np.ndarray, window_s: float) -> np.ndarray:
    """Receding-horizon RMS, eqs. (33)–(34): sqrt((1/T) ∫_{t−T}^{t} ‖s(σ)‖² dσ), t ≥ T.

    The integral is the rectangle rule over the N = round(T / h) samples ending at t_k
    (samples k − N + 1 … k), computed for every k at once from one cumulative sum, O(n).

    Parameters
    ----------
    t : numpy.ndarray
        Sample times (s), uniform, shape (n,).
    s : numpy.ndarray
        Signal, shape (n,) or (n, m) for a vector signal (its Euclidean norm is used).
    window_s : float
        Window width T (s), at least one sample.

    Returns
    -------
    numpy.ndarray
        Shape (n,); NaN where t_k − t_0 < T (the index is not defined yet).
    """
    t = np.asarray(t, dtype=float)
    e2 = squared_norm(s)
    if e2.shape[0] != t.shape[0]:
        raise ValueError(f"t has {t.shape[0]} samples but the signal has {e2.shape[0]}")
    h = sample_time(t)
    n_win = int(round(window_s / h))
    if n_win < 1:
        raise ValueError(f"window {window_s} s is shorter than one sample ({h} s)")
    out = np.full(e2.shape, np.nan)
    if n_win >= e2.size:
        return out
    c = np.concatenate(([0.0], np.cumsum(e2)))
    k = np.arange(n_win, e2.size)                      # t_k − t_0 = k h ≥ T
    mean = (c[k + 1] - c[k + 1 - n_win]) / n_win
    out[k] = np.sqrt(np.maximum(mean, 0.0))            # cumsum round-off can go below 0
    return out


def rms(s: np.ndarray, t: np.ndarray | None = None, t_from: float = -np.inf, t_to: float = np.inf) -> float:
    """Whole-run RMS sqrt(mean ‖s‖²), optionally over the samples with
    ``t_from`` ≤ t < ``t_to``.

    Parameters
    ----------
    s : numpy.ndarray
        Shape (n,) or (n, m).
    t : numpy.ndarray, optional
        Sample times, needed with ``t_from`` / ``t_to``.
    t_from, t_to : float
        First time included, first time excluded (s).

    Returns
    -------
    float
        NaN when no sample is in the window.
    """
    e2 = squared_norm(s)
    if t is not None:
        t = np.asarray(t)
        e2 = e2[(t >= t_from - 1e-9) & (t < t_to - 1e-9)]
    return float(np.sqrt(np.mean(e2))) if e2.size else float("nan")


def hf_power_fraction(s: np.ndarray, h: float, cutoff_hz: float) -> float:
    """Fraction of a signal's AC power above ``cutoff_hz``, from its FFT.

    The mean is removed first (so hover thrust does not count); for an (n, m) signal the
    power of all components is summed. 0 for a signal without fluctuation.

    Parameters
    ----------
    s : numpy.ndarray
        Shape (n,) or (n, m), uniformly sampled.
    h : float
        Sample time (s).
    cutoff_hz : float
        Cut-off frequency (Hz).

    Returns
    -------
    float
        In [0, 1]; NaN for fewer than two samples or a non-finite one.
    """
    x = np.asarray(s, dtype=float)
    if x.ndim == 0 or x.shape[0] < 2 or not np.isfinite(x).all():
        return float("nan")
    x = x.reshape(x.shape[0], -1)
    x = x - x.mean(axis=0)
    p = np.abs(np.fft.rfft(x, axis=0)) ** 2
    f = np.fft.rfftfreq(x.shape[0], d=h)
    p[0] = 0.0
    total = float(p.sum())
    return float(p[f > cutoff_hz].sum() / total) if total > 0 else 0.0


def total_variation_rate(s: np.ndarray, t: np.ndarray) -> float:
    """Total variation per second, Σ‖s_{k+1} − s_k‖ / (t_end − t_0).

    A smooth signal scores about its mean |ṡ|; chattering scores its switching amplitude
    times the switching rate. For (n, m) signals the Euclidean norm of each increment.

    Parameters
    ----------
    s : numpy.ndarray
        Shape (n,) or (n, m).
    t : numpy.ndarray
        Sample times (s).

    Returns
    -------
    float
        Units of ``s`` per second; NaN for fewer than two samples.
    """
    if len(t) < 2:
        return float("nan")
    d = np.diff(np.asarray(s, dtype=float), axis=0)
    span = float(t[-1] - t[0])
    return float(np.sqrt(squared_norm(d)).sum() / span) if span > 0 else float("nan")


def settle_time(t: np.ndarray, index: np.ndarray, fraction: float) -> float:
    """First time after which ``index`` stays below ``fraction`` × its peak.

    Parameters
    ----------
    t, index : numpy.ndarray
        Time (s) and an index such as :func:`rms_window`'s output (NaN where undefined).
    fraction : float
        In (0, 1).

    Returns
    -------
    float
        Time (s); NaN when the index never settles.
    """
    ok = np.isfinite(index)
    if not ok.any():
        return float("nan")
    peak = float(np.nanmax(index))
    above = np.flatnonzero(ok & (index >= fraction * peak))
    if above.size == 0:
        return float(t[np.flatnonzero(ok)[0]])
    last = above[-1]
    return float(t[last + 1]) if last + 1 < t.size else float("nan")


def _stack(sig: Mapping[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray:
    return np.column_stack([sig[n] for n in names])


POSITION = ("x_m", "y_m", "z_m")
POSITION_REF = ("x_ref_m", "y_ref_m", "z_ref_m")
ANGLES = ("psi_rad", "theta_rad", "phi_rad")
ANGLES_REF = ("psi_ref_rad", "theta_ref_rad", "phi_ref_rad")
TORQUES = ("tau_psi_radps2", "tau_theta_radps2", "tau_phi_radps2")
#: The position observers' disturbance estimates ξ̂x, ξ̂y, ξ̂z (m/s²), in both the paper
#: model's and the flight experiment's logs.
DISTURBANCE_ESTIMATES = ("xi_x_hat_mps2", "xi_y_hat_mps2", "xi_z_hat_mps2")
AUX_CONTROLS = ("theta_ref_rad", "phi_ref_rad")


def position_error(sig: Mapping[str, np.ndarray]) -> np.ndarray:
    """e = q − q* (m), shape (n, 3)."""
    return _stack(sig, POSITION) - _stack(sig, POSITION_REF)


def orientation_error(sig: Mapping[str, np.ndarray]) -> np.ndarray:
    """e_η = η − η* (rad), shape (n, 3); ψ error wrapped to (−π, π]."""
    e = _stack(sig, ANGLES) - _stack(sig, ANGLES_REF)
    e[:, 0] = np.angle(np.exp(1j * e[:, 0]))
    return e


def controller_indices(sig: Mapping[str, np.ndarray], window_s: float, transient_s: float,
                       cutoff_hz: float, settle_fraction: float) -> tuple[dict, dict]:
    """The indices reported for one run: receding-horizon series and scalar measures.

    Parameters
    ----------
    sig : mapping of str to numpy.ndarray
        Logged signals (the core's names).
    window_s : float
        RMS window T (s).
    transient_s : float
        High-frequency measures use t ≥ transient_s (steady tracking).
    cutoff_hz : float
        Cut-off of :func:`hf_power_fraction`.
    settle_fraction : float
        Threshold of :func:`settle_time`.

    Returns
    -------
    series : dict of str to numpy.ndarray
        ``rms_position_error_m``, ``rms_orientation_error_rad``, ``rms_thrust_n``,
        ``rms_torque_radps2`` (when τ is logged: the paper model), ``rms_theta_ref_rad``,
        ``rms_phi_ref_rad``, ``rms_aux_controls_rad`` (‖(θ*, φ*)‖) and, when logged,
        ``rms_xi_x_hat_mps2``, ``rms_xi_y_hat_mps2``, ``rms_xi_z_hat_mps2`` over time.
    scalars : dict of str to float
        High-frequency fractions and total-variation rates of thrust (and torques),
        settle times of the position and orientation indices, transient peaks, RMS of
        the auxiliary controls and of the disturbance estimates (t ≥ transient_s). When
        a signal turns non-finite, ``finite_until_s`` (the time of its first non-finite
        sample: the indices use the samples before it) and ``index_notes`` (a list of
        str) say what the indices cover; NaN marks an index with no samples.

    Raises
    ------
    ValueError
        Only when the time stamps are not uniformly spaced; a diverged run (NaN or
        infinite samples, one or no row), an empty steady window or a window longer than
        the run give NaN indices instead.
    """
    t_all = np.asarray(sig["t_s"], dtype=float)
    n = t_all.size
    # the state, reference and controls decide where the run stops being finite; the
    # disturbance estimates are NaN by design for controllers without an observer (CT, PID)
    state = [k for k in (*POSITION, *POSITION_REF, *ANGLES, *ANGLES_REF, *TORQUES, "thrust_n", "t_s") if k in sig]
    used = state + [k for k in DISTURBANCE_ESTIMATES if k in sig]
    bad = np.zeros(n, dtype=bool)
    for k in state:
        bad |= ~np.isfinite(np.asarray(sig[k], dtype=float))
    good = int(np.argmax(bad)) if bad.any() else n
    notes = []
    if good < n:
        at = t_all[good] if np.isfinite(t_all[good]) else float("nan")
        notes.append(f"non-finite samples from t = {at:g} s (the run diverged); the indices use the "
                     f"{good} samples before")
    ok = {k: np.asarray(sig[k], dtype=float)[:good] for k in used}
    if good < 2:  # no sample time: every index of this run is undefined
        notes.append(f"{good} finite sample(s): no index can be computed")
        dummy = {k: np.zeros(2) for k in used} | {"t_s": np.array([0.0, 1.0])}
        series, scalars = _indices(dummy, 1.0, 0.0, cutoff_hz, settle_fraction)
        series = {k: np.full(n, np.nan) for k in series}
        scalars = {k: float("nan") for k in scalars}
    else:
        series, scalars = _indices(ok, window_s, transient_s, cutoff_hz, settle_fraction)
        if window_s < 0.5 * sample_time(ok["t_s"]):
            notes.append(f"RMS window {window_s:g} s is shorter than one sample: no receding-horizon index")
        elif window_s >= ok["t_s"][-1] - ok["t_s"][0] + 0.5 * sample_time(ok["t_s"]):
            notes.append(f"RMS window {window_s:g} s is not shorter than the finite part of the run: "
                         "no receding-horizon index")
        series = {k: np.concatenate([v, np.full(n - good, np.nan)]) for k, v in series.items()}
    if good < n:
        scalars["finite_until_s"] = float(t_all[good]) if np.isfinite(t_all[good]) else float("nan")
    if notes:
        scalars["index_notes"] = notes
    return series, scalars


def _indices(sig: Mapping[str, np.ndarray], window_s: float, transient_s: float, cutoff_hz: float,
             settle_fraction: float) -> tuple[dict, dict]:
    """:func:`controller_indices` of finite signals with at least two samples."""
    t = np.asarray(sig["t_s"])
    h = sample_time(t)

    def rms_window_or_nan(x: np.ndarray) -> np.ndarray:  # a window under one sample: undefined
        return rms_window(t, x, window_s) if window_s >= 0.5 * h else np.full(t.shape, np.nan)

    eq, eo = position_error(sig), orientation_error(sig)
    has_tau = all(k in sig for k in TORQUES)
    tau = _stack(sig, TORQUES) if has_tau else None
    aux = _stack(sig, AUX_CONTROLS)
    series = {
        "rms_position_error_m": rms_window_or_nan(eq),
        "rms_orientation_error_rad": rms_window_or_nan(eo),
        "rms_thrust_n": rms_window_or_nan(sig["thrust_n"]),
        **({"rms_torque_radps2": rms_window_or_nan(tau)} if has_tau else {}),
        "rms_theta_ref_rad": rms_window_or_nan(sig["theta_ref_rad"]),
        "rms_phi_ref_rad": rms_window_or_nan(sig["phi_ref_rad"]),
        "rms_aux_controls_rad": rms_window_or_nan(aux),
    }
    for k in DISTURBANCE_ESTIMATES:
        if k in sig:
            series[f"rms_{k}"] = rms_window_or_nan(sig[k])
    steady = t >= transient_s - 1e-9
    early = ~steady
    scalars = {
        "thrust_hf_fraction": hf_power_fraction(sig["thrust_n"][steady], h, cutoff_hz),
        "thrust_tv_n_per_s": total_variation_rate(sig["thrust_n"][steady], t[steady]),
        "aux_controls_rms_rad": rms(aux[steady]),
        "position_index_settle_s": settle_time(t, series["rms_position_error_m"], settle_fraction),
        "orientation_index_settle_s": settle_time(t, series["rms_orientation_error_rad"], settle_fraction),
        "transient_max_position_error_m": float(np.sqrt(squared_norm(eq[early])).max()) if early.any() else 0.0,
        "transient_max_orientation_error_rad":
            float(np.sqrt(squared_norm(eo[early])).max()) if early.any() else 0.0,
        "transient_orientation_error_rms_rad": rms(eo[early]) if early.any() else 0.0,
        "thrust_energy_n2s": float(np.sum(sig["thrust_n"] ** 2) * h),
    }
    if has_tau:
        scalars.update({
            "torque_hf_fraction": hf_power_fraction(tau[steady], h, cutoff_hz),
            "torque_tv_radps2_per_s": total_variation_rate(tau[steady], t[steady]),
            "torque_energy": float(np.sum(squared_norm(tau)) * h),
        })
    for k in DISTURBANCE_ESTIMATES:
        if k in sig:
            base = k[: -len("_mps2")]
            scalars[f"{base}_rms_mps2"] = rms(sig[k][steady])
            scalars[f"{base}_mean_mps2"] = float(np.mean(sig[k][steady])) if steady.any() else float("nan")
    return series, scalars


def near_point_mask(sig: Mapping[str, np.ndarray], point: Sequence[float], margin_m: float,
                    t_from: float = -np.inf) -> tuple[np.ndarray, float]:
    """Samples where the vehicle is nearest a point (e.g. the fan), within ``margin_m`` of its closest.

    Parameters
    ----------
    sig : mapping
        Logged signals with ``x_m``, ``y_m``, ``z_m`` and ``t_s``.
    point : sequence of 3 floats
        The point (m).
    margin_m : float
        Samples whose distance is at most (closest distance + margin_m) are kept.
    t_from : float
        Only samples with t ≥ t_from count.

    Returns
    -------
    mask : numpy.ndarray of bool
    closest_m : float
        The closest distance (m) over the counted samples.
    """
    d = np.sqrt(sum((np.asarray(sig[f"{a}_m"]) - point[i]) ** 2 for i, a in enumerate("xyz")))
    ok = np.asarray(sig["t_s"]) >= t_from - 1e-9
    if not ok.any():
        return np.zeros_like(ok), float("nan")
    closest = float(d[ok].min())
    return ok & (d <= closest + margin_m), closest
