"""Know the inner loop: identify the attitude loop (angle setpoint → angle) from a flight.

The outer ADRC loop sends θ*, φ* to the flight controller and sees the drone respond
through Betaflight's angle mode, the motors and the setpoint link. For designing the outer
loop (:mod:`quadadrc.margin`) that whole chain is reduced, per axis, to

    θ(s) / θ*(s) = K e^(−sT) / (τ s + 1)          (first order plus pure delay)

Why this structure. The angle-mode loop is a P loop on the angle around a much faster
rate PID loop, so its closed loop has one dominant real pole, 1/τ (Betaflight's default
``angle_p_gain`` 50 ≈ 5 °/s per ° puts it near 4–6 Hz on a small quad). Everything faster
(the rate loop, gyro and D-term filters, the 50 Hz attitude PT3, the motors' lag, the
link's transport and jitter) acts at the outer loop's frequencies (crossover 1–3 rad/s,
observers 5–40 rad/s) as phase lag only, which a pure delay T reproduces to first order
(Π 1/(1 + s τᵢ) ≈ e^(−s Σ τᵢ) for ω τᵢ ≪ 1). Two numbers are then all the margin
analysis needs, both identifiable from a short flight, and the fit's residual says when
they are not enough. The I term makes K ≈ 1; it is fitted and reported, not carried.

Fit: the input is the setpoint as sent (held between samples, exactly as the flight
controller sees it), the output the measured angle at its own timestamps. For a grid of τ
the exact response of the lag to the held input is computed once; a delay T is then a
shift of that response in time (the model is linear and time-invariant), and K and an
offset (trim angle, attitude bias of the motion-capture body) follow by linear least
squares. The best point of the grid is refined twice on finer grids. Fit quality: the
variance accounted for, VAF = 100 (1 − var(y − ŷ) / var(y)) %, and the residual's RMS.

Sources: a flight log of ``quadadrc fly`` (:func:`identify_flight_log`), an in-silico
flight (:func:`identify_flight_sim`), the core's Betaflight-like loop driven directly
(:func:`betaflight_like_response`, the known answer), or any arrays
(:func:`identify_signals`). :func:`excitation_reference` is a short flight that excites
the loop (stepped sines around hover; ``quadadrc identify --plan`` prints it). The
excitation goes through the position reference, so the flight is flown by the outer loop
as any other; the fit sees θ* as sent and θ as measured, so it is of the inner loop alone
whatever the outer loop does.

Examples
--------
>>> ident = identify_flight_log("logs/lab-paper-20260101T120000.qalog")   # doctest: +SKIP
>>> print(ident.toml())                                                   # doctest: +SKIP
[inner_loop_model]
tau_s = 0.052
delay_s = 0.024
latency_s = 0.011
jitter_s = 0.006
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from quadadrc.core import G_MPS2

__all__ = [
    "AxisFit", "InnerLoopIdentification", "first_order_delay_response", "fit_first_order_delay",
    "identify_signals", "identify_flight_log", "identify_flight_sim", "log_latency", "latency_jitter", "pure_delay",
    "betaflight_like_response", "excitation_reference", "excitation_toml", "EXCITATION_DEFAULTS", "run_identify",
]

#: Largest delay searched (s): Betaflight + a Bluetooth link + a slow pose source is
#: 30–100 ms; 0.3 s leaves room and still refuses nonsense.
DELAY_MAX_S = 0.3
#: τ range searched (s).
TAU_RANGE_S = (2e-3, 1.0)


@dataclass(frozen=True)
class AxisFit:
    """The fit of one axis: θ = K e^(−sT)/(τ s + 1) θ* + offset.

    Attributes
    ----------
    axis : str
        "pitch" or "roll" (or the caller's name).
    tau_s, delay_s : float
        τ and T (s).
    gain : float
        K (1 for an angle-mode loop with an I term).
    offset_rad : float
        Constant added to the model's output (trim, mounting bias).
    vaf_pct : float
        Variance accounted for (%), 100 for a perfect fit.
    residual_rms_rad : float
        RMS of y − ŷ (rad).
    input_rms_rad : float
        RMS of the input about its mean: how much the flight excited the loop.
    samples : int
        Output samples used.
    duration_s : float
        Time the samples span.
    """

    axis: str
    tau_s: float
    delay_s: float
    gain: float
    offset_rad: float
    vaf_pct: float
    residual_rms_rad: float
    input_rms_rad: float
    samples: int
    duration_s: float

    def describe(self) -> str:
        """One line: τ, T, K, VAF and residual."""
        return (f"{self.axis}: tau = {self.tau_s * 1e3:.1f} ms, delay = {self.delay_s * 1e3:.1f} ms, "
                f"gain = {self.gain:.3f}, VAF = {self.vaf_pct:.1f} %, residual = "
                f"{math.degrees(self.residual_rms_rad):.3f} deg RMS (input {math.degrees(self.input_rms_rad):.2f} deg "
                f"RMS, {self.samples} samples over {self.duration_s:.1f} s)")


@dataclass(frozen=True)
class InnerLoopIdentification:
    """Both axes' fits and the expected pose latency.

    Attributes
    ----------
    pitch, roll : AxisFit
    latency_s : float or None
        Expected pose latency (s): from the capture (or receipt, see ``notes``) of a pose to
        the setpoint computed from it being written; None when the source has none.
    latency_p95_s : float or None
        Its 95th percentile.
    source : str
        Where the data came from.
    notes : list of str
        How the time bases were aligned, what is included in which number.
    jitter_s : float or None
        The pose age's peak-to-peak spread about ``latency_s`` (:func:`latency_jitter`):
        ``[inner_loop_model] jitter_s``; None when not measured.
    latency_p1_s, latency_p99_s : float or None
        The 1st and 99th percentiles it comes from.
    """

    pitch: AxisFit
    roll: AxisFit
    latency_s: float | None = None
    latency_p95_s: float | None = None
    source: str = ""
    notes: list = field(default_factory=list)
    jitter_s: float | None = None
    latency_p1_s: float | None = None
    latency_p99_s: float | None = None

    @property
    def tau_s(self) -> float:
        """τ for the model: the slower axis (the margin is set by the worse one)."""
        return max(self.pitch.tau_s, self.roll.tau_s)

    @property
    def delay_s(self) -> float:
        """T for the model: the longer of the two axes."""
        return max(self.pitch.delay_s, self.roll.delay_s)

    def model(self) -> dict:
        """``{"tau_s", "delay_s"}``: the fields of
        :class:`quadadrc.config.inner.InnerLoopModelSpec`."""
        return {"tau_s": round(self.tau_s, 4), "delay_s": round(self.delay_s, 4)}

    def toml(self) -> str:
        """The snippet to paste into LAB.toml: ``[inner_loop_model]`` with ``tau_s``,
        ``delay_s`` and the measured ``latency_s``, each axis's fit as a comment."""
        lines = [f"# quadadrc identify ({self.source})" if self.source else "# quadadrc identify",
                 f"#   {self.pitch.describe()}", f"#   {self.roll.describe()}"]
        lines += [f"#   {n}" for n in self.notes]
        m = self.model()
        lines += ["[inner_loop_model]", f"tau_s = {m['tau_s']:.4f}       # the slower axis",
                  f"delay_s = {m['delay_s']:.4f}     # the longer axis: setpoint sent -> angle"]
        if self.latency_s is not None and math.isfinite(self.latency_s):
            p95 = (f", p95 {self.latency_p95_s * 1e3:.1f} ms" if self.latency_p95_s is not None
                   and math.isfinite(self.latency_p95_s) else "")
            lines.append(f"latency_s = {self.latency_s:.4f}   # pose -> setpoint written (median{p95})")
        if self.jitter_s is not None and math.isfinite(self.jitter_s):
            spread = (f": p1 {self.latency_p1_s * 1e3:.1f} ms, p99 {self.latency_p99_s * 1e3:.1f} ms"
                      if self.latency_p1_s is not None and self.latency_p99_s is not None else "")
            lines.append(f"jitter_s = {self.jitter_s:.4f}    # its spread, peak to peak about the median{spread}")
        lines.append(f"# and in [outer_loop]: inner_lag_s = {m['tau_s'] + m['delay_s']:.3f}  (tau + delay: the x-y law leads "
                     "by the attitude loop's lag; more margin, and fast paths tracked 2-4x closer)")
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict:
        """Everything as plain values (JSON)."""
        return {"pitch": asdict(self.pitch), "roll": asdict(self.roll), "latency_s": self.latency_s,
                "latency_p95_s": self.latency_p95_s, "jitter_s": self.jitter_s, "latency_p1_s": self.latency_p1_s,
                "latency_p99_s": self.latency_p99_s, "source": self.source, "notes": list(self.notes),
                "model": self.model()}


# --------------------------------------------------------------------------- the fit

def _held(t_u: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite, strictly increasing input times; a non-finite value holds the previous one."""
    t_u = np.asarray(t_u, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64).copy()
    if t_u.shape != u.shape or t_u.ndim != 1:
        raise ValueError("input times and values must be 1-D arrays of the same length")
    keep = np.isfinite(t_u)
    t_u, u = t_u[keep], u[keep]
    if t_u.size and np.any(np.diff(t_u) <= 0):
        order = np.argsort(t_u, kind="stable")
        t_u, u = t_u[order], u[order]
        keep = np.concatenate(([True], np.diff(t_u) > 0))
        t_u, u = t_u[keep], u[keep]
    good = np.isfinite(u)
    if not good.any():
        raise ValueError("the input has no finite value")
    idx = np.where(good, np.arange(u.size), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(good))
    u[:first] = u[first]
    u[first:] = u[idx[first:]]
    return t_u, u


def _boundary_states(t_u: np.ndarray, u: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """x(t_u[j]) of the lag x' = (u − x)/τ for every τ, the input held on [t_j, t_{j+1}),
    starting at rest at u[0]: shape (len(taus), len(t_u))."""
    n = t_u.size
    x = np.empty((taus.size, n))
    x[:, 0] = u[0]
    dt = np.diff(t_u)
    decay = np.exp(-dt[None, :] / taus[:, None])              # (ntau, n − 1)
    for j in range(n - 1):
        x[:, j + 1] = u[j] + (x[:, j] - u[j]) * decay[:, j]
    return x


def _eval_at(t_u: np.ndarray, u: np.ndarray, xb: np.ndarray, taus: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The lag's exact response at times ``t`` from its boundary states: (ntau, len(t))."""
    j = np.searchsorted(t_u, t, side="right") - 1
    before = j < 0
    j = np.clip(j, 0, t_u.size - 1)
    s = np.where(before, 0.0, t - t_u[j])
    uj = u[j]
    out = uj[None, :] + (xb[:, j] - uj[None, :]) * np.exp(-s[None, :] / taus[:, None])
    if before.any():
        out[:, before] = u[0]
    return out


def first_order_delay_response(t_u: Sequence[float], u: Sequence[float], tau_s: float, delay_s: float,
                               t_out: Sequence[float], gain: float = 1.0) -> np.ndarray:
    """Exact response of K e^(−sT)/(τ s + 1) to an input held between its samples.

    Parameters
    ----------
    t_u, u : array_like
        Input sample times (s) and values; u[j] holds on [t_u[j], t_u[j+1]) (and before
        t_u[0], where the lag starts at rest).
    tau_s, delay_s : float
        τ (> 0) and T (≥ 0), s.
    t_out : array_like
        Times of the output samples (s).
    gain : float
        K.

    Returns
    -------
    numpy.ndarray
        ŷ(t_out).
    """
    t_u, u = _held(np.asarray(t_u), np.asarray(u))
    taus = np.array([max(float(tau_s), 1e-9)])
    xb = _boundary_states(t_u, u, taus)
    return gain * _eval_at(t_u, u, xb, taus, np.asarray(t_out, dtype=np.float64) - float(delay_s))[0]


def _score(m: np.ndarray, y: np.ndarray, fit_gain: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares K, offset and SSE of y ≈ K m + b for each row of m."""
    ym = y.mean()
    mm = m.mean(axis=1)
    dm = m - mm[:, None]
    dy = y - ym
    if fit_gain:
        smm = np.einsum("ij,ij->i", dm, dm)
        smy = dm @ dy
        k = np.where(smm > 0, smy / np.where(smm > 0, smm, 1.0), 0.0)
        k = np.maximum(k, 0.0)                               # a loop that responds backwards is no fit
    else:
        k = np.ones(m.shape[0])
    b = ym - k * mm
    r = dy[None, :] - k[:, None] * dm
    return k, b, np.einsum("ij,ij->i", r, r)


def _search(t_u, u, t_y, y, taus, delays, fit_gain):
    """Best (sse, tau, delay, k, b) over the grid."""
    xb = _boundary_states(t_u, u, taus)
    best = (math.inf, taus[0], delays[0], 1.0, 0.0)
    for d in delays:
        m = _eval_at(t_u, u, xb, taus, t_y - d)
        k, b, sse = _score(m, y, fit_gain)
        i = int(np.argmin(sse))
        if sse[i] < best[0]:
            best = (float(sse[i]), float(taus[i]), float(d), float(k[i]), float(b[i]))
    return best


def fit_first_order_delay(t_u: Sequence[float], u: Sequence[float], t_y: Sequence[float], y: Sequence[float], *,
                          axis: str = "axis", delay_max_s: float = DELAY_MAX_S,
                          tau_range_s: tuple[float, float] = TAU_RANGE_S, fit_gain: bool = True,
                          skip_s: float = 0.0) -> AxisFit:
    """Fit y = K e^(−sT)/(τ s + 1) u + offset (see the module docstring).

    Parameters
    ----------
    t_u, u : array_like
        Input (setpoint) times and values, held between samples; non-finite values hold
        the previous one.
    t_y, y : array_like
        Output (measured angle) times and values; non-finite samples are dropped.
    axis : str
        Name for the report.
    delay_max_s : float
        Largest T searched.
    tau_range_s : (float, float)
        Range of τ searched.
    fit_gain : bool
        Fit K (default) or hold K = 1.
    skip_s : float
        Leave the first ``skip_s`` seconds of output out of the residual (start-up).

    Returns
    -------
    AxisFit

    Raises
    ------
    ValueError
        Too few samples, or an input that does not move (nothing to identify).

    Notes
    -----
    Resolution: T to 0.05 ms, τ to about 0.5 %; the grid search cannot fall into a local
    minimum of T coarser than its first grid (2 ms).
    """
    t_u, u = _held(np.asarray(t_u), np.asarray(u))
    t_y = np.asarray(t_y, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t_y.shape != y.shape or t_y.ndim != 1:
        raise ValueError("output times and values must be 1-D arrays of the same length")
    ok = np.isfinite(t_y) & np.isfinite(y) & (t_y >= t_u[0] + skip_s)
    t_y, y = t_y[ok], y[ok]
    if t_y.size < 20:
        raise ValueError(f"{axis}: {t_y.size} usable output samples; at least 20 are needed")
    urms = float(np.std(u[(t_u >= t_y[0] - delay_max_s) & (t_u <= t_y[-1])])) if t_u.size else 0.0
    if not urms > 1e-6:
        raise ValueError(f"{axis}: the setpoint does not move (RMS {urms:.2g} rad): nothing to identify; "
                         f"fly an excitation (quadadrc.identify.excitation_reference)")
    lo, hi = tau_range_s
    # coarse grids on at most ~1500 output samples, the last refinement on all of them
    stride = max(1, t_y.size // 1500)
    ty_c, y_c = t_y[::stride], y[::stride]
    taus = np.geomspace(lo, hi, 30)
    delays = np.arange(0.0, delay_max_s + 1e-12, 0.002)
    sse, tau, d, k, b = _search(t_u, u, ty_c, y_c, taus, delays, fit_gain)
    for span, nt, step, half, full in ((1.25, 15, 2.5e-4, 3e-3, False), (1.04, 9, 5e-5, 5e-4, True)):
        taus = np.geomspace(max(lo, tau / span), min(hi, tau * span), nt)
        delays = np.arange(max(0.0, d - half), min(delay_max_s, d + half) + 1e-12, step)
        sse, tau, d, k, b = _search(t_u, u, t_y if full else ty_c, y if full else y_c, taus, delays, fit_gain)
    yhat = first_order_delay_response(t_u, u, tau, d, t_y, gain=k) + b
    res = y - yhat
    var_y = float(np.var(y))
    vaf = 100.0 * (1.0 - float(np.var(res)) / var_y) if var_y > 0 else float("nan")
    return AxisFit(axis=axis, tau_s=tau, delay_s=d, gain=k, offset_rad=b, vaf_pct=vaf,
                   residual_rms_rad=float(np.sqrt(np.mean(res ** 2))), input_rms_rad=urms,
                   samples=int(t_y.size), duration_s=float(t_y[-1] - t_y[0]))


def identify_signals(t_u: Sequence[float], pitch_ref: Sequence[float], roll_ref: Sequence[float],
                     t_y: Sequence[float], pitch: Sequence[float], roll: Sequence[float], *,
                     latency_s: float | None = None, latency_p95_s: float | None = None, source: str = "",
                     notes: Sequence[str] = (), latency_samples_s: Sequence[float] | None = None,
                     **fit: Any) -> InnerLoopIdentification:
    """Fit both axes from arrays (θ*, φ* at ``t_u``; θ, φ at ``t_y``).

    ``latency_samples_s``: the pose ages, for the jitter (:func:`latency_jitter`).
    ``fit`` goes to :func:`fit_first_order_delay` (``delay_max_s``, ``fit_gain`` …).
    """
    jit = latency_jitter(latency_samples_s) if latency_samples_s is not None and len(latency_samples_s) else None
    return InnerLoopIdentification(
        pitch=fit_first_order_delay(t_u, pitch_ref, t_y, pitch, axis="pitch", **fit),
        roll=fit_first_order_delay(t_u, roll_ref, t_y, roll, axis="roll", **fit),
        latency_s=latency_s, latency_p95_s=latency_p95_s, source=source, notes=list(notes),
        jitter_s=jit[0] if jit else None, latency_p1_s=jit[1] if jit else None, latency_p99_s=jit[2] if jit else None)


# --------------------------------------------------------------------------- sources

def _col(rec: np.ndarray, name: str) -> np.ndarray | None:
    return np.asarray(rec[name], dtype=np.float64) if name in (rec.dtype.names or ()) else None


#: Largest believable capture → receipt time (s): beyond it the pose source's clock is
#: taken to be another clock than the loop's.
SAME_CLOCK_MAX_S = 0.5


def log_latency(records: np.ndarray) -> tuple[np.ndarray, bool]:
    """Pose latency of every accepted, fresh sample of a flight log (s), and whether it
    is counted from the capture (True: the source's timestamps are on the loop's clock)
    or from the receipt (False).

    From the receipt: the log's ``latency_s`` (pose received → setpoint written). From the
    capture: ``latency_s`` + (``pose_t_s`` − ``pose_source_t_s``), used when every such
    difference lies in [0, :data:`SAME_CLOCK_MAX_S`].
    """
    lat = _col(records, "latency_s")
    if lat is None:
        return np.array([]), False
    use = np.isfinite(lat)
    for name in ("pose_fresh", "pose_accepted"):
        c = _col(records, name)
        if c is not None:
            use &= c == 1
    recv, src = _col(records, "pose_t_s"), _col(records, "pose_source_t_s")
    if recv is not None and src is not None:
        transport = recv - src
        tr = transport[use & np.isfinite(transport)]
        if tr.size and tr.size >= 0.5 * use.sum() and np.all((tr >= 0) & (tr <= SAME_CLOCK_MAX_S)):
            ok = use & np.isfinite(transport)
            return lat[ok] + transport[ok], True
    return lat[use], False


def latency_jitter(ages_s: Sequence[float]) -> tuple[float, float, float]:
    """(jitter_s, p1, p99) of pose ages (s): jitter_s = 2 max(median − p1, p99 − median),
    the peak-to-peak width of the band ``median ± jitter_s/2`` that holds the 1st–99th
    percentiles — what ``[inner_loop_model]`` means by latency_s ± jitter_s/2 (the margin
    analysis takes the shortest age, latency_s − jitter_s/2, as its nominal loop)."""
    a = np.asarray(ages_s, dtype=np.float64)
    a = a[np.isfinite(a)]
    if a.size == 0:
        raise ValueError("no finite pose age")
    p1, med, p99 = (float(v) for v in np.percentile(a, [1.0, 50.0, 99.0]))
    return 2.0 * max(med - p1, p99 - med), p1, p99


def identify_flight_log(log: Any, *, airborne_only: bool = True, **fit: Any) -> InnerLoopIdentification:
    """Identify the attitude loop from a ``quadadrc fly`` flight log.

    Parameters
    ----------
    log : path or :class:`quadadrc.runtime.flightlog.FlightLog`
    airborne_only : bool
        Fit only the angles measured while airborne (states FLYING, HOLD, DESCEND): on the
        ground the angle does not follow its setpoint. The input is every setpoint sent
        (the outer loop's or the supervisor's: what the flight controller received).
    fit
        For :func:`fit_first_order_delay`.

    Notes
    -----
    Input: ``setpoint_pitch_rad`` / ``setpoint_roll_rad`` from the time they were written
    (``t_s + compute_s``). Output: ``pose_theta_rad`` / ``pose_phi_rad`` of fresh,
    accepted samples, at their capture time when the pose source's clock is the loop's
    (:func:`log_latency`), else at their receipt; ``delay_s`` then also holds the
    capture → receipt transport, which ``latency_s`` leaves out (their sum, what the
    margin uses, is the same). ``latency_s`` is the median pose latency of the samples used,
    ``jitter_s`` its spread (:func:`latency_jitter`).
    """
    from quadadrc.runtime.flightlog import FlightLog, read_flight_log
    from quadadrc.runtime.safety import STATE_CODES
    from quadadrc.runtime.types import FlightState

    source = ""
    if not isinstance(log, FlightLog):
        source = str(log)
        log = read_flight_log(log)
    rec = log.records
    need = ("t_s", "setpoint_pitch_rad", "setpoint_roll_rad", "pose_theta_rad", "pose_phi_rad", "pose_t_s")
    missing = [n for n in need if n not in (rec.dtype.names or ())]
    if missing:
        raise ValueError(f"the flight log has no {', '.join(missing)} column: not a quadadrc fly log")
    t = _col(rec, "t_s")
    comp = _col(rec, "compute_s")
    t_u = t + (np.where(np.isfinite(comp), comp, 0.0) if comp is not None else 0.0)
    sent = np.isfinite(t_u) & np.isfinite(_col(rec, "setpoint_pitch_rad")) & np.isfinite(_col(rec, "setpoint_roll_rad"))
    rows = np.isfinite(t)
    st = _col(rec, "state_code")
    if airborne_only and st is not None:
        codes = [STATE_CODES[s] for s in (FlightState.FLYING, FlightState.HOLD, FlightState.DESCEND)]
        rows &= np.isin(st, codes)
    for name in ("pose_fresh", "pose_accepted"):
        c = _col(rec, name)
        if c is not None:
            rows &= c == 1
    if rows.sum() < 20 or sent.sum() < 2:
        raise ValueError(f"the flight log has {int(rows.sum())} fresh poses measured in the air "
                         f"(and {int(sent.sum())} setpoints sent); at least 20 are needed")
    lat_all, from_capture = log_latency(rec[rows])
    recv = _col(rec, "pose_t_s")
    src = _col(rec, "pose_source_t_s")
    t_y = recv
    notes = []
    if from_capture and src is not None:
        t_y = np.where(np.isfinite(src), src, recv)
        notes.append("angles timed at capture (pose source timestamps on the loop's clock): delay_s is "
                     "setpoint written -> angle, latency_s capture -> setpoint written")
    else:
        notes.append("angles timed at receipt (the pose source's clock is not the loop's): delay_s includes "
                     "the capture -> receipt transport, latency_s is receipt -> setpoint written; "
                     "their sum is the loop's delay")
    lat = float(np.median(lat_all)) if lat_all.size else None
    p95 = float(np.percentile(lat_all, 95)) if lat_all.size else None
    return identify_signals(t_u[sent], _col(rec, "setpoint_pitch_rad")[sent], _col(rec, "setpoint_roll_rad")[sent],
                            t_y[rows], _col(rec, "pose_theta_rad")[rows], _col(rec, "pose_phi_rad")[rows],
                            latency_s=lat, latency_p95_s=p95, source=source or "flight log", notes=notes,
                            latency_samples_s=lat_all, **fit)


def identify_flight_sim(result: Any, *, t_from_s: float = 1.0, **fit: Any) -> InnerLoopIdentification:
    """Identify the attitude loop of an in-silico flight (:func:`quadadrc.flight.simulate_flight`).

    Input ``theta_ref_rad`` / ``phi_ref_rad`` (sent at the outer tick), output the true
    ``theta_rad`` / ``phi_rad`` at the same ticks: ``delay_s`` holds the link and the
    Betaflight-like loop. ``latency_s``: the pose latency, fitted as the pure delay from the
    true to the measured pitch (``theta_meas_rad``, the motion capture's held sample).
    Rows before ``t_from_s`` and on the ground (z below the start + 2 cm) are left out.
    """
    s = result.signals if hasattr(result, "signals") else result
    t = np.asarray(s["t_s"])
    z = np.asarray(s["z_m"])
    air = (t >= t_from_s) & (z > z[0] + 0.02)
    if air.sum() < 20:
        raise ValueError("the flight has fewer than 20 airborne samples")
    # the pose's age when the loop used it (logged by the core: tick − capture time of the
    # held frame), on the ticks a new frame arrived, as quadadrc fly's log has it
    ages = None
    if "pose_age_s" in s:
        fresh = np.asarray(s["mocap_fresh"])[air] == 1
        ages = np.asarray(s["pose_age_s"])[air][fresh]
        ages = ages[np.isfinite(ages)]
    if ages is not None and ages.size:
        lat, lat_note = float(np.median(ages)), "the median pose age (tick - capture)"
    else:   # the measured pitch is the true one delayed (held samples, no lag)
        lat, lat_note = pure_delay(t[air], s["theta_rad"][air], s["theta_meas_rad"][air]), \
            "true -> measured pose (motion capture), fitted as a pure delay"
    return identify_signals(t[air], s["theta_ref_rad"][air], s["phi_ref_rad"][air], t[air], s["theta_rad"][air],
                            s["phi_rad"][air], source="in-silico flight", latency_s=lat,
                            latency_samples_s=ages if ages is not None and ages.size else None,
                            notes=["delay_s: setpoint sent -> true angle (link + inner loop); latency_s: "
                                   + lat_note], **fit)


def pure_delay(t: Sequence[float], x: Sequence[float], x_delayed: Sequence[float], max_s: float = 0.1,
               step_s: float = 2.5e-4) -> float:
    """The delay d (s) minimising the RMS of x_delayed(t) − x(t − d), x linearly
    interpolated between its samples (for a sampled pose stream against the truth)."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    xd = np.asarray(x_delayed, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(xd)
    t, x, xd = t[ok], x[ok], xd[ok]
    best, arg = math.inf, 0.0
    for d in np.arange(0.0, max_s + 1e-12, step_s):
        m = t - d >= t[0]
        e = float(np.mean((xd[m] - np.interp(t[m] - d, t, x)) ** 2)) if m.sum() > 10 else math.inf
        if e < best:
            best, arg = e, float(d)
    return arg


def betaflight_like_response(reference: Callable[[float], tuple[float, float]], duration_s: float, *,
                             flight_config: Any = None, setpoint_period_s: float = 0.005,
                             sample_period_s: float = 0.001) -> dict:
    """Drive the core's Betaflight-like angle loop on the rigid body directly (no outer loop,
    no link, no motion capture): the known answer for the attitude loop alone.

    The drone starts hovering at 10 m (hover trim); every ``setpoint_period_s`` the angle
    setpoints (roll, pitch) = ``reference(t)`` go through the stick map at hover thrust
    (``qa_stick_map_to_rc``) into ``qa_bf_step`` at the loop rate, whose motors drive
    ``qa_rigid_step``; angles are the body's ZYX Euler angles.

    Parameters
    ----------
    reference : callable
        t (s) → (roll_rad, pitch_rad).
    duration_s : float
    flight_config : mapping or cffi ``qa_flight_config *``, optional
        Its ``body`` and ``bf`` are used (e.g. ``flight_config(load_scenario(
        "scenarios/paper-flight.toml"))``); default: the core's defaults.
    setpoint_period_s : float
        How often a new setpoint is sent (the outer loop's period); held in between.
    sample_period_s : float
        Output sampling.

    Returns
    -------
    dict
        ``t_ref_s``, ``roll_ref_rad``, ``pitch_ref_rad`` (per setpoint), ``t_s``,
        ``roll_rad``, ``pitch_rad`` (per sample), ``loop_hz``.
    """
    from quadadrc._core import ffi, lib
    from quadadrc.core import check
    from quadadrc.flight import new_flight_config

    cfg = flight_config if isinstance(flight_config, ffi.CData) else new_flight_config(flight_config)
    body = ffi.new("qa_rigid_params *", cfg.body)
    check(lib.qa_rigid_params_init(body), "rigid body")
    bf = ffi.new("qa_bf *")
    check(lib.qa_bf_init(bf, ffi.addressof(cfg, "bf")), "Betaflight-like loop")
    dt = float(lib.qa_bf_dt(bf))
    st = ffi.new("qa_rigid_state *")
    check(lib.qa_rigid_state_hover(body, st, ffi.new("qa_real[3]", [0.0, 0.0, 10.0]), 0.0), "hover state")
    sticks = ffi.addressof(cfg.bf, "sticks")
    sp = ffi.new("qa_stick_setpoint *")
    rc = ffi.new("qa_rc_channels *")
    meas = ffi.new("qa_bf_measurement *")
    out = ffi.new("qa_bf_output *")
    eta = ffi.new("qa_real[3]")
    air = ffi.new("qa_real[3]")
    hover_n = float(body.mass_kg) * G_MPS2
    n_total = int(round(duration_s / dt))
    every_sp = max(1, int(round(setpoint_period_s / dt)))
    every_out = max(1, int(round(sample_period_s / dt)))
    t_ref, r_ref, p_ref, t_out, r_out, p_out = [], [], [], [], [], []
    method = int(cfg.body_method)
    for j in range(n_total + 1):
        t = j * dt
        lib.qa_quat_to_eta(st.quat, eta)
        if j % every_out == 0:
            t_out.append(t); r_out.append(eta[2]); p_out.append(eta[1])
        if j == n_total:
            break
        if j % every_sp == 0:
            roll, pitch = reference(t)
            sp.roll_rad, sp.pitch_rad, sp.yaw_rate_rad_s = float(roll), float(pitch), 0.0
            sp.thrust_n = hover_n / max(math.cos(roll) * math.cos(pitch), 0.5)
            lib.qa_stick_map_to_rc(sticks, sp, rc)
            t_ref.append(t); r_ref.append(float(roll)); p_ref.append(float(pitch))
        meas.roll_rad, meas.pitch_rad = eta[2], eta[1]
        for i in range(3):
            meas.gyro_rad_s[i] = st.rates_rad_s[i]
        lib.qa_bf_step(bf, rc, meas, out)
        check(lib.qa_rigid_step(body, st, out.motor, air, dt, method), "rigid step")
    return {"t_ref_s": np.array(t_ref), "roll_ref_rad": np.array(r_ref), "pitch_ref_rad": np.array(p_ref),
            "t_s": np.array(t_out), "roll_rad": np.array(r_out), "pitch_rad": np.array(p_out),
            "loop_hz": 1.0 / dt}


# --------------------------------------------------------------------------- excitation

#: The excitation flight's defaults (:func:`excitation_reference`).
EXCITATION_DEFAULTS: dict[str, Any] = {
    "angle_amp_rad": math.radians(2.0),
    "max_amp_m": 0.15,
    "freqs_radps": (2.0, 3.5, 8.0, 14.0),
    "seconds_per_freq": 3.0,
}


def excitation_reference(hover_m: Sequence[float] = (0.0, 0.0, 1.0), *, start_m: Sequence[float] | None = None,
                         takeoff_s: float = 3.0, settle_s: float = 3.0, yaw_rad: float = 0.0,
                         angle_amp_rad: float = EXCITATION_DEFAULTS["angle_amp_rad"],
                         max_amp_m: float = EXCITATION_DEFAULTS["max_amp_m"],
                         freqs_radps: Sequence[float] = EXCITATION_DEFAULTS["freqs_radps"],
                         seconds_per_freq: float = EXCITATION_DEFAULTS["seconds_per_freq"],
                         land: bool = True, g: float = G_MPS2) -> list[dict]:
    """A short flight that excites the attitude loop: stepped sines around hover.

    Take-off (§8's smooth polynomial) to ``hover_m``, hold ``settle_s``, then for each
    frequency ω a small circle about the hover point, x = A sin ωτ, y = A cos ωτ − A
    (both axes at once, 90° apart, so pitch and roll are excited equally; it starts at the
    hover point), whole periods lasting about ``seconds_per_freq``; A = min(g θa / ω²,
    ``max_amp_m``) so that the feedforward tilt (a* = A ω²) is about ``angle_amp_rad``
    wherever the position allows; hold, then land. The closed loop amplifies its own
    resonance (near the crossover, 4–6 rad/s for the paper's gains, up to ≈ 4×), which the
    default frequencies straddle. The defaults (2–14 rad/s, i.e. 0.3–2.2 Hz, 2° of
    feedforward tilt) cover the band the margin depends on; flown in silico with the
    paper's gains the commanded tilt stays below 9° and the drone within 0.2 m of the hover
    point; ≈ 25 s with take-off and landing. Fly it with a tilt limit and a geofence; on a
    loop with less margin than the paper's, lower ``angle_amp_rad``.

    Parameters
    ----------
    hover_m : 3 floats
        Hover point (m).
    start_m : 3 floats, optional
        Take-off point (default below the hover point at 0.05 m).
    takeoff_s, settle_s : float
        Take-off duration; hold before the first and after the last frequency.
    yaw_rad : float
        Constant heading.
    angle_amp_rad, max_amp_m, freqs_radps, seconds_per_freq
        The excitation (see above); at most 4 frequencies (the core's 8 segments).
    land : bool
        End with a landing polynomial back to ``start_m`` (else hold at hover).
    g : float

    Returns
    -------
    list of dict
        ``qa_ref_segment`` fields for :class:`quadadrc.core.Reference` (kinds by name) —
        the object ``quadadrc fly`` flies (``build_fly_loop(..., reference=Reference(
        segments))``) — and, field for field, a scenario's ``[[reference.segments]]``.
    """
    freqs = [float(w) for w in freqs_radps]
    if not 1 <= len(freqs) <= 4 or any(not w > 0 for w in freqs):
        raise ValueError("freqs_radps: 1 to 4 positive frequencies")
    h = [float(v) for v in hover_m]
    s0 = [h[0], h[1], 0.05] if start_m is None else [float(v) for v in start_m]
    yaw = {"yaw0": float(yaw_rad)}
    segs = [{"kind": "poly", "t_begin": 0.0, "p0": s0, "p1": h, "duration": takeoff_s, **yaw},
            {"kind": "hold", "t_begin": takeoff_s, "p0": h, **yaw}]
    t = takeoff_s + settle_s
    for w in freqs:
        a = min(g * angle_amp_rad / (w * w), max_amp_m)
        periods = max(1, round(seconds_per_freq * w / (2 * math.pi)))
        segs.append({"kind": "lissajous", "t_begin": t, "amp": [a, a, 0.0], "freq": [w, w, 0.0],
                     "phase": [0.0, math.pi / 2, 0.0], "offset": [h[0], h[1] - a, h[2]], **yaw})
        t += periods * 2 * math.pi / w
    segs.append({"kind": "hold", "t_begin": t, "p0": h, **yaw})
    if land:
        segs.append({"kind": "poly", "t_begin": t + settle_s, "p0": h, "p1": s0, "duration": takeoff_s, **yaw})
    return segs


def excitation_toml(segments: Sequence[Mapping[str, Any]]) -> str:
    """The segments of :func:`excitation_reference` as a scenario's
    ``[[reference.segments]]`` tables (the field names of :mod:`quadadrc.config.reference`)."""
    names = {"t_begin": "t_begin_s", "yaw0": "yaw0_rad", "amp": "amp_m", "freq": "freq_radps",
             "phase": "phase_rad", "offset": "offset_m", "duration": "duration_s"}

    def num(v: Any) -> str:
        return "[" + ", ".join(f"{float(x):.6g}" for x in v) + "]" if isinstance(v, (list, tuple)) else f"{float(v):.6g}"

    out = []
    for seg in segments:
        kind = seg["kind"]
        lines = ["[[reference.segments]]", f'kind = "{kind}"']
        for key, val in seg.items():
            if key == "kind":
                continue
            if key == "p0":
                name = {"hold": "point_m", "poly": "start_m"}.get(kind, "centre_m")
            elif key == "p1":
                name = "end_m"
            else:
                name = names.get(key, key)
            lines.append(f"{name} = {num(val)}")
        out.append("\n".join(lines))
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- the command

def _margin_lines(params: Any, ident: InnerLoopIdentification, latency_s: float, required_s: float) -> list[str]:
    """Comment lines: the margin of ``params`` against the identified model, and a proposal
    when it falls short."""
    from quadadrc import margin

    model = ident.model()
    jitter = ident.jitter_s or 0.0
    lines = []
    try:
        problems, warnings = margin.margin_checks(params, model, latency_s, required_s, jitter_s=jitter)
        rep = margin.delay_margin(params, model=model, latency_s=latency_s)
    except Exception as exc:  # a logged table the core refuses: say so, the fit stands
        return [f"# margin: the outer loop could not be analysed: {exc}"]
    lines.append(f"# margin of the flown outer loop: {rep.describe()}")
    lines += [f"# PROBLEM: {p}" for p in problems] + [f"# warning: {w}" for w in warnings]
    if problems:
        try:
            prop = margin.propose_gains(params, model, latency_s, required_s, observer_ratio=None, jitter_s=jitter)
            lines += ["# gains meeting the margin with this observer (quadadrc.margin.propose_gains):"]
            lines += ["# " + ln for ln in prop.toml().splitlines()]
        except ValueError as exc:
            lines.append(f"# {exc}")
    return lines


def run_identify(source: str | None, *, plan: bool = False, betaflight_like: bool = False, as_json: bool = False,
                 required_margin_s: float = 0.025, hover_m: Sequence[float] = (0.0, 0.0, 1.0),
                 out: Any = None) -> int:
    """``quadadrc identify``: print the ``[inner_loop_model]`` snippet (exit 0), 2 when the
    source cannot be used. See :func:`quadadrc.cli_runtime.add_identify`."""
    import json
    import sys
    from pathlib import Path

    out = out or sys.stdout
    err = sys.stderr
    if plan:
        segs = excitation_reference(hover_m)
        out.write("# quadadrc identify --plan: stepped sines around hover (quadadrc.identify.excitation_reference)\n"
                  "# fly it, then run `quadadrc identify` on the log; as a scenario's reference:\n")
        out.write(excitation_toml(segs))
        return 0
    if source is None:
        err.write("quadadrc identify: give a flight log or a flight scenario (or --plan)\n")
        return 2
    path = Path(source)
    params = None
    latency = None
    try:
        if path.suffix == ".toml":
            from quadadrc.config.flight import flight_config
            from quadadrc.config.scenario import is_flight, load_scenario

            scn = load_scenario(path)
            if not is_flight(scn):
                err.write(f"quadadrc identify: {path} is not a flight scenario (plant.model = \"rigid\")\n")
                return 2
            cfg = flight_config(scn, wind=False)
            params = cfg["outer_loop"]
            if betaflight_like:
                amp = math.radians(3.0)

                def doublets(t: float) -> tuple[float, float]:
                    p = amp if 0.5 <= t < 1.5 else -amp if 1.5 <= t < 2.5 else 0.0
                    r = amp if 3.0 <= t < 4.0 else -amp if 4.0 <= t < 5.0 else 0.0
                    return r, p

                d = betaflight_like_response(doublets, 6.0, flight_config=cfg)
                ident = identify_signals(d["t_ref_s"], d["pitch_ref_rad"], d["roll_ref_rad"], d["t_s"], d["pitch_rad"],
                                         d["roll_rad"], source=f"{path}: the Betaflight-like loop alone, 3° doublets",
                                         notes=["no link, no motion capture: the flight controller's own loop"])
                params = None
            else:
                from quadadrc.flight import simulate_flight

                ident = identify_flight_sim(simulate_flight(cfg))
                ident = dataclasses.replace(ident, source=f"{path} flown in silico (still air)")
            latency = ident.latency_s
        else:
            from quadadrc.runtime.flightlog import FlightLogError, read_flight_log

            try:
                log = read_flight_log(path)
            except (FlightLogError, OSError) as exc:
                err.write(f"quadadrc identify: {exc}\n")
                return 2
            ident = identify_flight_log(log)
            ident = dataclasses.replace(ident, source=str(path))
            params = log.header.get("config", {}).get("outer_params") if isinstance(log.header, dict) else None
            latency = ident.latency_s
    except ValueError as exc:
        err.write(f"quadadrc identify: {exc}\n")
        return 2
    except Exception as exc:  # a scenario the loader refuses (its own one-line problems)
        if hasattr(exc, "problems"):
            err.write(f"{exc}\n")
            return 2
        raise
    if as_json:
        d = ident.to_dict()
        if params is not None:
            from quadadrc import margin

            try:
                rep = margin.delay_margin(params, model=ident.model(), latency_s=latency or 0.0)
                d["margin"] = {"stable": rep.stable, "margin_s": rep.margin_s, "critical_hz": rep.critical_hz,
                               "spectral_radius": rep.spectral_radius, "jitter_margin_s": rep.jitter_margin_s,
                               "jitter_hz": rep.jitter_hz, "describe": rep.describe()}
            except Exception as exc:
                d["margin"] = {"error": str(exc)}
        out.write(json.dumps(d, indent=2, default=lambda v: None if isinstance(v, float) and not math.isfinite(v)
                             else str(v)) + "\n")
        return 0
    out.write(ident.toml())
    for a in (ident.pitch, ident.roll):
        if a.vaf_pct < 90:
            out.write(f"# warning: the {a.axis} fit explains only {a.vaf_pct:.0f} % of the angle's variance: "
                      f"excite the loop more (quadadrc identify --plan) or check the columns\n")
    if params is not None:
        out.write("\n".join(_margin_lines(params, ident, latency or 0.0, required_margin_s)) + "\n")
    return 0
