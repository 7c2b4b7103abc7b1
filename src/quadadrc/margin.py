"""Design with margin: stability and delay margin of the outer x–y loop against the
identified inner loop, the loop period and the pose latency.

The model (one horizontal axis, linearized about hover)
-------------------------------------------------------
Everything the x–y loop of ``core/src/outer_loop.c`` does, as a linear discrete system at
the loop period Ts, closed over the plant it meets:

* **Plant**: ẍ = K a, a double integrator driven by the tilt's acceleration a = g tan θ ≈
  g θ, where the inner loop (:mod:`quadadrc.identify`) makes θ follow θ* = u/g as
  K e^(−sT)/(τ s + 1): a' = (u(t − D) − a)/τ. The plant is sampled at the pose capture
  instants t_k = k Ts − L (L the pose latency), so the measured position is x(t_k) and
  u[k], computed from it, acts from t_k + L + T: the whole delay D = T + L sits at the
  input. D = n Ts + δ is discretized exactly: u[k−n−1] acts over the first δ of a sample,
  u[k−n] over the rest (the modified z-transform; ``n + 1`` past inputs in a shift
  register). Drag and the z loop are left out (both only add damping or decouple).
* **Observer**: the core's own discrete GPIO of the axis (``core.GPIO(lambdas, Ts,
  method)``: ``transition`` A_d and the input, measurement and current-estimator gains
  b_d, l_d, m_d that ``qa_gpio_step`` / ``qa_gpio_current`` use), fed as
  ``observer_input`` says: the commanded u (the paper), the inner model's response when
  ``inner_lag_s`` > 0 (mean over the period, as the core), or the measured attitude's
  acceleration K a(t_k) (``attitude``).
* **Law** (23) with the reference at zero: u = −ξ̂ − k1 v̂ − k0 y, the estimates x̂[k|k−1]
  (``predictor``) or x̂[k|k] = x̂ + m_d (y − x̂1) (``current``); with ``inner_lag_s`` = τm > 0
  the core's lead: u += τm (−k1 (â − 0) − k0 v̂), â = u_model (or the attitude) + ξ̂.

Saturation (of θ* and of the motors) is what the flights show when this loop is unstable;
the linear model says when that will happen, not how large the limit cycle is.

The criterion: the delay margin
-------------------------------
The delay margin ΔT is the extra pure delay added to D before an eigenvalue of the closed
loop leaves the unit circle, found on the exact discrete closed loop (the eigenvalues for
an increasing extra delay, fractional delays included, then bisection). It is the
criterion here because (i) delay is what the lab does not know well: pose latency and its
jitter, link latency, a firmware scheduling setpoints late, an inner loop slower than
identified — all add delay, and the issue's failures were exactly those; (ii) it is in
seconds, comparable to what the log measures; (iii) computed from the eigenvalues it is
exact for the sampled loop and sees every crossover, where a phase margin read at one
crossover frequency can miss a second crossing (the observer's fast loop) and mixes
seconds with degrees. For reference :func:`loop_margins` also gives the classical phase
and gain margins of the loop broken at the plant input (the controller keeps feeding its
own u to its observer, the plant gets the test signal); PM/ωc approximates ΔT when there
is one crossover.

A negative margin means the loop is unstable as it is, and says how much delay it would
have to lose to become stable (or −inf when no reduction helps).

The second criterion: the jitter margin
---------------------------------------
A *constant* extra delay is not the worst a late pose does: its age varies from sample to
sample (issue 10: 30 ± 5 ms on SITL, the fast observers flew worse than (s + 10)³ although
their delay margin is larger). The jitter margin J is the largest δ for which the loop is
guaranteed stable for *any* time-varying extra pose delay δ_k ∈ [0, δ] (Kao & Lincoln,
"Simple stability criteria for systems with time-varying delays", Automatica 40, 2004;
Cervin, Lincoln, Eker, Årzén, Buttazzo, "The jitter margin and its application in the
design of real-time control systems", RTCSA 2004). The argument, for our sampled loop:

* The pose is the continuous output y(t) (position, and K a when the observers take the
  measured attitude) sampled late: y_m[k] = y(t_k − δ_k) = y(t_k) + e[k] with
  e[k] = −∫₀^δk ẏ(t_k − s) ds. By Minkowski's inequality ‖e‖ ≤ δ sup_s ‖ẏ(t_· − s)‖ (ℓ2;
  s + Ts is the same sequence one sample later, so s ∈ [0, Ts) suffices): the operator
  "delay minus nominal", composed with 1/s, has gain ≤ δ — Kao & Lincoln's bound on
  Δ∘(1/s), here for a sampled output.
* Broken at the pose measurement, the loop maps e to the sampled velocity ẏ(t_k − s) by
  G_s = P_v,s K / (1 − K P): K the controller (pose → u, its observers, law, Smith
  predictor), P the plant at the nominal delay, P_v,s the plant's velocity outputs sampled
  s earlier (the plant with delay D + s). G_s is jω T at low frequencies, T the
  complementary sensitivity at the pose; exact for the sampled loop at all of them
  (aliasing included), which neither |T(e^{jωTs})|·ω nor |T|·|e^{jωTs} − 1|/Ts is.
* Small gain: stable if δ · sup_{ω ≤ π/Ts, s ∈ [0, Ts)} σ̄(G_s(e^{jωTs})) < 1, so
  J = 1 / that supremum (σ̄ of the rank-one G_s is |P_v,s| |K| / |1 − K P|), from a dense
  log grid of ω up to Nyquist, refined around its peak.

With ``whole_samples=True`` the delay is assumed to take whole periods only (0 … N Ts):
then e[k] = y[k − n_k] − y[k] and the discrete theorem of Cervin et al. applies,
|T(e^{jωTs})| < 1 / (N |e^{jωTs} − 1|), i.e. the factor |e^{jωTs} − 1|/Ts instead of ω;
a pose source asynchronous to the loop does not quantize its age, so the default is the
continuous form. Both are sufficient conditions; J is also at most the delay margin (a
constant δ is one of the delays allowed), which the tests check. The peak's frequency
(``jitter_hz``) says what the jitter excites. For every x–y design analysed here (the
paper's observers and (s + 10)³, 5–60 ms, compensated or not) it is the position loop's
crossover resonance, 0.5–1 Hz, not the observers' band, and J comes out at 85–95 % of the
delay margin: this criterion ranks designs as the delay margin does
(benchmarks/bench_jitter_margin.py compares it with in-silico flights).

Examples
--------
>>> p = flight_config(load_scenario("scenarios/paper-flight.toml"))["outer_loop"]   # doctest: +SKIP
>>> rep = delay_margin(p, tau_s=0.171, delay_s=0.0315, latency_s=0.005)            # doctest: +SKIP
>>> round(rep.margin_s, 4), round(rep.critical_hz, 2)                              # doctest: +SKIP
(0.0312, 0.77)
>>> margin_checks(p, {"tau_s": 0.171, "delay_s": 0.0315}, 0.005, 0.025)            # doctest: +SKIP
([], ["outer_loop: the x-y loop's delay margin 31.2 ms is below 50 ms ..."])
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from quadadrc import core
from quadadrc.config.outer import LATENCY_FIELDS, MEASURED

__all__ = ["InnerModel", "AxisDesign", "MarginReport", "LoopMargins", "axis_design", "closed_loop",
           "spectral_radius", "delay_margin", "delay_margin_lti", "jitter_margin", "jitter_margin_lti", "controller_lti", "loop_margins", "margin_checks", "propose_gains",
           "ProposedGains", "WARN_FACTOR", "DEFAULT_REQUIRED_MARGIN_S", "expm", "resolve_measured", "MEASURED"]

#: A margin below ``WARN_FACTOR`` × the required one is a warning (:func:`margin_checks`).
WARN_FACTOR = 2.0
#: A default requirement: 25 ms, about the jitter plus one late setpoint of a Bluetooth
#: link, or a 15 % error in an identified 170 ms lag; 5 pose samples at 200 Hz.
DEFAULT_REQUIRED_MARGIN_S = 0.025
#: Longest extra delay searched (s): a margin beyond it is reported as inf ("> 300 ms").
MAX_EXTRA_S = 0.3
#: Smallest τ modelled (s): τ = 0 (no lag) is taken as this, so the attitude is a state.
TAU_FLOOR_S = 1e-4


# --------------------------------------------------------------------------- linear algebra

def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a degree-16 Taylor sum (small
    matrices; the same method as the core's ``mat_expm``)."""
    a = np.asarray(a, dtype=np.float64)
    norm = np.abs(a).sum(axis=1).max() if a.size else 0.0
    sq = 0
    while norm > 0.25 and sq < 64:
        norm *= 0.5
        sq += 1
    s = a * (0.5 ** sq)
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 17):
        term = term @ s / k
        out = out + term
    for _ in range(sq):
        out = out @ out
    return out


# --------------------------------------------------------------------------- inputs

@dataclass(frozen=True)
class InnerModel:
    """The attitude loop as the margin sees it: K e^(−sT)/(τ s + 1)."""

    tau_s: float
    delay_s: float
    gain: float = 1.0

    @classmethod
    def of(cls, model: Any) -> "InnerModel":
        """From an :class:`InnerModel`, an ``InnerLoopModelSpec``, a mapping with
        ``tau_s`` / ``delay_s`` (``gain`` optional) or a (τ, T) pair."""
        if isinstance(model, InnerModel):
            return model
        if isinstance(model, Mapping):
            return cls(float(model["tau_s"]), float(model["delay_s"]), float(model.get("gain", 1.0)))
        if hasattr(model, "tau_s") and hasattr(model, "delay_s"):
            return cls(float(model.tau_s), float(model.delay_s), float(getattr(model, "gain", 1.0) or 1.0))
        tau, delay = model
        return cls(float(tau), float(delay))


@dataclass(frozen=True)
class AxisDesign:
    """One axis of the outer loop, as :func:`closed_loop` needs it."""

    period_s: float
    lambdas: tuple
    method: int
    k0: float
    k1: float
    estimator_form: int = 0
    observer_input: int = 0
    inner_lag_s: float = 0.0
    delay_samples: int = 0


def _params_dict(params: Any) -> dict:
    if isinstance(params, core.OuterLoop):
        return core.struct_to_dict(params._p)
    if hasattr(params, "model_dump") and hasattr(params, "period_s") and hasattr(params, "gains"):
        from quadadrc.config.outer import outer_params

        return outer_params(params, g=core.G_MPS2, mass_kg=params.mass_kg or 1.0)
    p = dict(params)
    words = {k: p.pop(k) for k in LATENCY_FIELDS if p.get(k) == MEASURED}
    return {**core.outer_loop_fields(p, "outer_loop"), **words}   # "measured": resolve_measured


def axis_design(params: Any, axis: int = 0) -> AxisDesign:
    """The x (0) or y (1) axis of ``qa_outer_params`` fields (a mapping as produced by
    :func:`quadadrc.config.outer.outer_params`, enumerations by name or number), a
    :class:`quadadrc.core.OuterLoop` or an ``OuterLoopSpec``."""
    p = _params_dict(params)
    obs = p["obs"][axis]
    r = int(obs.get("r", 1))
    lam = tuple(float(v) for v in list(obs["lambda"])[: r + 2])
    xy = p["xy"]
    return AxisDesign(period_s=float(p["period_s"]), lambdas=lam, method=int(p.get("observer_method", 0)),
                      k0=float(xy["k0"][axis]), k1=float(xy["k1"][axis]),
                      estimator_form=int(p.get("estimator_form", 0)), observer_input=int(p.get("observer_input", 0)),
                      inner_lag_s=float(p.get("inner_lag_s", 0.0)),
                      delay_samples=_compensated_samples(p))




def resolve_measured(params: Any, latency_s: float) -> tuple[dict, list[str]]:
    """``qa_outer_params`` fields with ``"measured"`` latencies replaced by what the fly
    loop would measure: the pose latency by ``latency_s`` (its median pose age), the input
    latency by 0 (the link's one-way time, measured at setup, is not known at load; a few
    ms). Returns the fields and a note per replacement."""
    p = dict(_params_dict(params))
    notes = []
    if p.get("pose_latency_s") == MEASURED:
        p["pose_latency_s"] = float(latency_s)
        notes.append(f"pose_latency_s = \"measured\" analysed as the expected pose latency, {latency_s * 1e3:.1f} ms")
    if p.get("input_latency_s") == MEASURED:
        p["input_latency_s"] = 0.0
        notes.append("input_latency_s = \"measured\" analysed as 0 ms (the link's one-way time is measured at setup)")
    return p, notes


def _compensated_samples(p: Mapping[str, Any]) -> int:
    """d = round((pose_latency_s + input_latency_s) / Ts), as ``qa_outer_init`` (0: none)."""
    d = (float(p.get("pose_latency_s", 0.0)) + float(p.get("input_latency_s", 0.0))) / float(p["period_s"])
    return int(d + 0.5)


# --------------------------------------------------------------------------- the loop

def _observer(design: AxisDesign) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A_d, b_d, l_d, m_d of the core's GPIO (``qa_gpio``)."""
    g = core.GPIO(list(design.lambdas), design.period_s, int(design.method))
    n = g.n
    o = g._o
    return (g.transition, np.array([o.bd[i] for i in range(n)]), np.array([o.ld[i] for i in range(n)]),
            np.array([o.md[i] for i in range(n)]))


def _controller(design: AxisDesign, obs=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The outer loop of one axis (``qa_outer_step`` linearized, reference zero) as a
    discrete LTI system from the measurements (y = position, a = attitude acceleration K a)
    to u: (Ac, Bc, Cc, Dc) with Bc nc×2, Cc 1×nc, Dc 1×2.

    State: the observer x̂, the inner-lag model u_model (``inner_lag_s`` > 0) and, with a
    compensated delay of d samples, the d last inputs sent (u_hist). Each signal is built
    as a row over the basis (state, y, a).
    """
    ad, bd, ld, md = obs if obs is not None else _observer(design)
    no = ad.shape[0]
    current = design.estimator_form == core.ESTIMATOR_FORMS["current"]
    attitude = design.observer_input == core.OBSERVER_INPUTS["attitude"]
    tau_m = design.inner_lag_s
    d = design.delay_samples
    k0, k1 = design.k0, design.k1
    i_um = no
    i_h = no + (1 if tau_m > 0 else 0)
    nc = i_h + d
    nb = nc + 2

    def unit(i: int) -> np.ndarray:
        e = np.zeros(nb)
        e[i] = 1.0
        return e

    X = np.zeros((no, nb))
    X[:, :no] = np.eye(no)
    Y, A = unit(nc), unit(nc + 1)
    H = [unit(i_h + j) for j in range(d)]            # H[j] = u_cmd[k − 1 − j], the inputs sent
    UM = unit(i_um) if tau_m > 0 else None
    # the estimate the laws use: x̂[k|k−1] or x̂[k|k] (qa_gpio_current) ...
    est = X - np.outer(md, X[0]) + np.outer(md, Y) if current else X.copy()
    q = Y
    if d > 0:
        # ... predicted over d samples by the exactly sampled plant (qa_gpio_predict:
        # x̂ <- Φ x̂ + Γ u) with the inputs sent since, u_cmd[k−d] … u_cmd[k−1]
        phi, gam = core.GPIO(list(design.lambdas), design.period_s, int(design.method)).plant
        for j in range(d, 0, -1):
            est = phi @ est + np.outer(gam, H[j - 1])
        q = est[0]                                   # the law compares the predicted position
    v, xi = est[1], est[2]
    u = -xi - k1 * v - k0 * q
    if tau_m > 0:
        a_hat = (A if attitude else UM) + xi
        u = u + tau_m * (-k1 * a_hat - k0 * v)
        alpha = 1.0 - math.exp(-design.period_s / tau_m)
        um_next = (1.0 - alpha) * UM + alpha * u
    u_cmd = 0.5 * (UM + um_next) if tau_m > 0 else u   # what is sent (the model's with a lag)
    # the observers' input at the pose's instant: the attitude's acceleration (already at
    # that instant), or what was sent d samples ago
    obs_in = A if attitude else (H[d - 1] if d > 0 else u_cmd)
    rows = [ad @ X + np.outer(ld, Y) + np.outer(bd, obs_in)]
    if tau_m > 0:
        rows.append(um_next[None, :])
    if d > 0:
        rows.append(np.vstack([u_cmd] + H[:-1]))
    nxt = np.vstack(rows)
    return nxt[:, :nc], nxt[:, nc:], u[None, :nc], u[None, nc:]


def _plant(model: InnerModel, period_s: float, total_delay_s: float) -> tuple[np.ndarray, ...]:
    """The plant sampled at the capture instants, with the input delay D as a shift
    register: (Ap, Bp, Cp), outputs (position, K a)."""
    ts = period_s
    tau = max(model.tau_s, TAU_FLOOR_S)
    d = max(total_delay_s, 0.0)
    n = int(math.floor(d / ts + 1e-9))
    delta = d - n * ts
    if delta < 1e-12:
        delta = 0.0
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, model.gain], [0.0, 0.0, -1.0 / tau]])
    b = np.array([0.0, 0.0, 1.0 / tau])

    def phi_gamma(h: float) -> tuple[np.ndarray, np.ndarray]:
        m = np.zeros((4, 4))
        m[:3, :3] = a * h
        m[:3, 3] = b * h
        e = expm(m)
        return e[:3, :3], e[:3, 3]

    phi, _ = phi_gamma(ts)
    phi_rest, gam_rest = phi_gamma(ts - delta)        # u[k−n] over [δ, Ts)
    _, gam_first = phi_gamma(delta)                   # u[k−n−1] over [0, δ), then carried
    gam_first = phi_rest @ gam_first
    m = n + 1                                         # register: u[k−1] … u[k−n−1]
    size = 3 + m
    ap = np.zeros((size, size))
    bp = np.zeros(size)
    ap[:3, :3] = phi
    # u[k−n−1] is register entry n (0-based: entry i holds u[k−1−i])
    ap[:3, 3 + n] += gam_first
    if n == 0:
        bp[:3] += gam_rest
    else:
        ap[:3, 3 + n - 1] += gam_rest
    bp[3] = 1.0
    for i in range(1, m):
        ap[3 + i, 3 + i - 1] = 1.0
    cp = np.zeros((2, size))
    cp[0, 0] = 1.0
    cp[1, 2] = model.gain
    return ap, bp, cp


def _closed(ctrl: tuple, model: InnerModel, period_s: float, total_delay_s: float) -> np.ndarray:
    ap, bp, cp = _plant(model, period_s, total_delay_s)
    ac, bc, cc, dc = ctrl
    top = np.hstack([ap + np.outer(bp, dc @ cp), np.outer(bp, cc)])
    bot = np.hstack([bc @ cp, ac])
    return np.vstack([top, bot])


def closed_loop(design: AxisDesign, model: Any, latency_s: float = 0.0, extra_delay_s: float = 0.0) -> np.ndarray:
    """The closed-loop transition matrix of one axis (plant states, input register,
    controller states), for an inner-loop model, a pose latency and an extra delay."""
    model = InnerModel.of(model)
    return _closed(_controller(design), model, design.period_s, model.delay_s + latency_s + extra_delay_s)


def controller_lti(design: AxisDesign) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The outer loop of one axis as (Ac, Bc, Cc, Dc): x_c' = Ac x_c + Bc [y; a],
    u = Cc x_c + Dc [y; a] (y the measured position, a the measured attitude's
    acceleration; the linearized ``qa_outer_step``)."""
    return _controller(design)


def _dominant(m: np.ndarray) -> complex:
    ev = np.linalg.eigvals(m)
    return complex(ev[int(np.argmax(np.abs(ev)))])


def spectral_radius(design: AxisDesign, model: Any, latency_s: float = 0.0,
                    extra_delay_s: float = 0.0) -> tuple[float, complex]:
    """(largest |eigenvalue|, that eigenvalue) of :func:`closed_loop`."""
    e = _dominant(closed_loop(design, model, latency_s, extra_delay_s))
    return abs(e), e


@dataclass(frozen=True)
class MarginReport:
    """Stability and delay margin of one axis.

    Attributes
    ----------
    stable : bool
        Every closed-loop eigenvalue inside the unit circle.
    spectral_radius : float
        Largest |eigenvalue| as configured.
    dominant : complex
        That eigenvalue.
    margin_s : float
        Delay margin (s): extra delay before instability (inf: none found up to
        :data:`MAX_EXTRA_S`); negative when unstable (−(delay to remove), −inf when no
        reduction stabilises the loop).
    critical : complex or None
        The eigenvalue on the unit circle at the margin.
    critical_hz : float or None
        Its frequency, arg(z) / (2π Ts): the oscillation the flights would show.
    total_delay_s : float
        D = T + latency the loop was analysed with.
    period_s, tau_s, delay_s, latency_s : float
        The inputs.
    jitter_margin_s : float or None
        Jitter margin (s, :func:`jitter_margin`): any time-varying extra pose delay in
        [0, J] keeps the loop stable; 0 when unstable, None when not computed.
    jitter_hz : float or None
        Where |G_s| (≈ |T|·ω) peaks: what the jitter excites.
    """

    stable: bool
    spectral_radius: float
    dominant: complex
    margin_s: float
    critical: complex | None
    critical_hz: float | None
    total_delay_s: float
    period_s: float
    tau_s: float
    delay_s: float
    latency_s: float
    jitter_margin_s: float | None = None
    jitter_hz: float | None = None

    @property
    def margin_ms(self) -> float:
        """The delay margin in ms."""
        return self.margin_s * 1e3

    def describe(self) -> str:
        """One line with the numbers."""
        where = (f"an eigenvalue {self.critical.real:.4f}{self.critical.imag:+.4f}j reaches the unit circle "
                 f"({self.critical_hz:.2f} Hz)" if self.critical is not None else "no crossing found")
        if self.stable:
            m = f"> {MAX_EXTRA_S * 1e3:g} ms" if math.isinf(self.margin_s) else f"{self.margin_ms:.1f} ms"
            head = f"stable, spectral radius {self.spectral_radius:.4f}; delay margin {m}"
            if not math.isinf(self.margin_s):
                head += f" ({where} with that much more delay)"
            if self.jitter_margin_s is not None:
                head += f"; jitter margin {self.jitter_margin_s * 1e3:.1f} ms" + (
                    f" (|T|·ω peaks at {self.jitter_hz:.1f} Hz)" if self.jitter_hz is not None else "")
        else:
            fix = ("no smaller delay stabilises it" if math.isinf(self.margin_s)
                   else "not searched how much less delay it needs" if math.isnan(self.margin_s)
                   else f"it would need {-self.margin_ms:.1f} ms less delay")
            head = (f"UNSTABLE: eigenvalue {self.dominant.real:.4f}{self.dominant.imag:+.4f}j, "
                    f"|z| = {self.spectral_radius:.4f} ({_hz(self.dominant, self.period_s):.2f} Hz); {fix}")
        return (f"{head} [Ts = {self.period_s * 1e3:g} ms, inner tau = {self.tau_s * 1e3:.1f} ms, "
                f"delay = {self.delay_s * 1e3:.1f} ms, pose latency = {self.latency_s * 1e3:.1f} ms]")


def _crossing(rep: MarginReport) -> str:
    """Where a stable loop would lose stability, and the inputs, for a message."""
    z = rep.critical
    where = (f"with that much more delay it oscillates at {rep.critical_hz:.2f} Hz, eigenvalue "
             f"{z.real:.4f}{z.imag:+.4f}j" if z is not None else "no crossing found")
    return (f"{where}; Ts = {rep.period_s * 1e3:g} ms, inner tau = {rep.tau_s * 1e3:.1f} ms, delay = "
            f"{rep.delay_s * 1e3:.1f} ms, pose latency = {rep.latency_s * 1e3:.1f} ms")


def _hz(z: complex, ts: float) -> float:
    return abs(cmath.phase(z)) / (2 * math.pi * ts)


def delay_margin(params: Any, tau_s: float | None = None, delay_s: float | None = None, latency_s: float = 0.0,
                 *, model: Any = None, axis: int = 0, max_extra_s: float = MAX_EXTRA_S,
                 resolution_s: float = 5e-5, search_unstable: bool = True, jitter: bool = True) -> MarginReport:
    """Stability, delay margin and jitter margin of one horizontal axis of the outer loop.

    Parameters
    ----------
    params : mapping, :class:`quadadrc.core.OuterLoop`, ``OuterLoopSpec`` or :class:`AxisDesign`
        The outer loop (``qa_outer_params`` fields as :func:`quadadrc.config.outer.outer_params`
        gives them; its ``period_s`` is the loop period).
    tau_s, delay_s : float
        The inner-loop model (or give ``model``).
    latency_s : float
        Pose latency: capture → the setpoint computed from it is sent.
    model : InnerModel, InnerLoopModelSpec, mapping or (τ, T), optional
    axis : int
        0 (x) or 1 (y).
    max_extra_s : float
        Longest extra delay searched.
    resolution_s : float
        Bisection resolution of the margin.
    search_unstable : bool
        For an unstable loop, search how much less delay would stabilise it (else its
        ``margin_s`` is NaN).
    jitter : bool
        Also compute the jitter margin (:func:`jitter_margin`) at this latency.

    Returns
    -------
    MarginReport
    """
    design = params if isinstance(params, AxisDesign) else axis_design(resolve_measured(params, latency_s)[0], axis)
    return delay_margin_lti(_controller(design), design.period_s, model if model is not None else (tau_s, delay_s),
                            latency_s, max_extra_s=max_extra_s, resolution_s=resolution_s,
                            search_unstable=search_unstable, jitter=jitter)


def delay_margin_lti(controller: tuple, period_s: float, model: Any, latency_s: float = 0.0, *,
                     max_extra_s: float = MAX_EXTRA_S, resolution_s: float = 5e-5,
                     search_unstable: bool = True, jitter: bool = True) -> MarginReport:
    """:func:`delay_margin` of any discrete controller (Ac, Bc, Cc, Dc) from [y; a] to u at
    ``period_s`` (:func:`controller_lti` gives the outer loop's) on the same plant."""
    m = InnerModel.of(model)
    ctrl = tuple(np.atleast_2d(np.asarray(c, dtype=np.float64)) for c in controller)
    ts = float(period_s)
    base = m.delay_s + latency_s
    jm = _jitter(ctrl, m, ts, base) if jitter else (None, None)

    def rho(extra: float) -> tuple[float, complex]:
        e = _dominant(_closed(ctrl, m, ts, base + extra))
        return abs(e), e

    r0, e0 = rho(0.0)
    step = 0.0025   # scan step; a stability window narrower than this is not physical here

    def bisect(lo: float, hi: float, lo_stable: bool) -> tuple[float, complex]:
        """lo has stability lo_stable, hi the other; returns (boundary, eigenvalue at it)."""
        e_hi = rho(hi)[1]
        while abs(hi - lo) > resolution_s:
            mid = 0.5 * (lo + hi)
            r, e = rho(mid)
            if (r < 1.0) == lo_stable:
                lo = mid
            else:
                hi, e_hi = mid, e
        return (lo if lo_stable else hi), e_hi

    if r0 < 1.0:
        prev = 0.0
        grid = np.append(np.arange(step, max_extra_s, step), max_extra_s)   # the end itself included
        for x in grid:
            x = float(x)
            if rho(x)[0] >= 1.0:
                b, e = bisect(prev, x, True)
                return MarginReport(True, r0, e0, b, e, _hz(e, ts), base, ts, m.tau_s, m.delay_s, latency_s, *jm)
            prev = x
        return MarginReport(True, r0, e0, math.inf, None, None, base, ts, m.tau_s, m.delay_s, latency_s, *jm)
    if not search_unstable:
        return MarginReport(False, r0, e0, math.nan, None, None, base, ts, m.tau_s, m.delay_s, latency_s, *jm)
    # unstable: how much delay would have to go
    prev = 0.0
    x = -step
    while x >= -base - 1e-12:
        if rho(x)[0] < 1.0:
            b, e = bisect(prev, x, False)
            return MarginReport(False, r0, e0, b, e, _hz(e, ts), base, ts, m.tau_s, m.delay_s, latency_s, *jm)
        prev = x
        x -= step
    if rho(-base)[0] < 1.0:
        b, e = bisect(prev, -base, False)
        return MarginReport(False, r0, e0, b, e, _hz(e, ts), base, ts, m.tau_s, m.delay_s, latency_s, *jm)
    return MarginReport(False, r0, e0, -math.inf, None, None, base, ts, m.tau_s, m.delay_s, latency_s, *jm)


# --------------------------------------------------------------------------- the jitter margin

#: Frequencies of the log grid (1e-2 rad/s … Nyquist) and capture-instant offsets s over
#: one period on which the jitter margin's supremum is searched (then refined at its peak).
JITTER_POINTS = 1200
JITTER_OFFSETS = 5


def _freq(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, z: np.ndarray) -> np.ndarray:
    """c (zI − a)⁻¹ b + d at every z: shape (len(z), rows of c, columns of b)."""
    n = a.shape[0]
    m = z[:, None, None] * np.eye(n) - a[None, :, :]
    x = np.linalg.solve(m, np.broadcast_to(b.astype(complex), (z.size,) + b.shape))
    return c[None, :, :] @ x + d[None, :, :]


def _plant_rates(model: InnerModel, period_s: float, total_delay_s: float) -> tuple[np.ndarray, ...]:
    """:func:`_plant` with the outputs' time derivatives at the capture instant (just
    after it) as outputs, (ẏ, K ȧ) with ȧ = (u(t − D) − a)/τ: (Ap, Bp, Cd, Dd)."""
    ap, bp, _ = _plant(model, period_s, total_delay_s)
    tau = max(model.tau_s, TAU_FLOOR_S)
    d = max(total_delay_s, 0.0)
    n = int(math.floor(d / period_s + 1e-9))
    frac = d - n * period_s
    cd = np.zeros((2, ap.shape[0]))
    dd = np.zeros((2, 1))
    cd[0, 1] = 1.0
    cd[1, 2] = -model.gain / tau
    # the input acting at t_k+ (the register of _plant: entry i holds u[k−1−i])
    if frac >= 1e-12:
        cd[1, 3 + n] += model.gain / tau          # u[k−n−1] for the first δ of the sample
    elif n > 0:
        cd[1, 3 + n - 1] += model.gain / tau      # u[k−n]
    else:
        dd[1, 0] = model.gain / tau               # no delay: u[k] itself
    return ap, bp[:, None], cd, dd


def _jitter_gain(ctrl: tuple, model: InnerModel, ts: float, delay_s: float, w: np.ndarray,
                 whole_samples: bool) -> np.ndarray:
    """sup over s of σ̄(G_s(e^{jωTs})) at each ω (module docstring), or with
    ``whole_samples`` |e^{jωTs} − 1|/Ts · σ̄(T(e^{jωTs}))."""
    z = np.exp(1j * w * ts)
    ap, bp, cp = _plant(model, ts, delay_s)
    ac, bc, cc, dc = ctrl
    p = _freq(ap, bp[:, None], cp, np.zeros((cp.shape[0], 1)), z)[:, :, 0]     # (nz, 2): u → pose
    k = _freq(ac, bc, cc, dc, z)[:, 0, :]                                       # (nz, 2): pose → u
    ret = np.abs(1.0 - np.einsum("ij,ij->i", k, p))                            # |1 − K P|
    # only the pose channels the controller reads close the loop through the jitter (the
    # attitude: observer_input = "attitude"); an unread one's error goes nowhere
    used = np.any(bc != 0, axis=0) | np.any(dc != 0, axis=0)
    kn = np.linalg.norm(k[:, used], axis=1)
    if whole_samples:   # Cervin et al.: T = P K / (1 − K P), rank one
        return np.abs(z - 1.0) / ts * np.linalg.norm(p[:, used], axis=1) * kn / ret
    g = np.zeros(w.size)
    for s in np.linspace(0.0, ts, JITTER_OFFSETS, endpoint=False):
        pv = _freq(*_plant_rates(model, ts, delay_s + s), z)[:, :, 0]          # u → pose rates, s earlier
        g = np.maximum(g, np.linalg.norm(pv[:, used], axis=1) * kn / ret)
    return g


def _jitter(ctrl: tuple, model: InnerModel, ts: float, delay_s: float, *, points: int = JITTER_POINTS,
            whole_samples: bool = False) -> tuple[float, float | None]:
    """(jitter margin in s, frequency of the peak in Hz) of a controller on the plant with
    nominal delay ``delay_s``; (0, None) when that loop is unstable."""
    if abs(_dominant(_closed(ctrl, model, ts, delay_s))) >= 1.0:
        return 0.0, None
    nyq = math.pi / ts
    w = np.geomspace(1e-2, nyq, points)
    g = _jitter_gain(ctrl, model, ts, delay_s, w, whole_samples)
    i = int(np.argmax(g))
    fine = np.linspace(w[max(i - 1, 0)], w[min(i + 1, w.size - 1)], 41)      # refine around the peak
    gf = _jitter_gain(ctrl, model, ts, delay_s, fine, whole_samples)
    j = int(np.argmax(gf))
    peak, wp = (gf[j], fine[j]) if gf[j] > g[i] else (g[i], w[i])
    return (math.inf if peak <= 0 else 1.0 / float(peak)), float(wp) / (2 * math.pi)


def jitter_margin(params: Any, model: Any, latency_s: float = 0.0, *, axis: int = 0, points: int = JITTER_POINTS,
                  whole_samples: bool = False) -> float:
    """Jitter margin (s) of one horizontal axis: the largest δ for which the criterion of
    Kao & Lincoln (2004) / Cervin et al. (2004) guarantees stability for any time-varying
    extra pose delay in [0, δ] above ``latency_s`` (see the module docstring).

    Parameters
    ----------
    params : mapping, :class:`quadadrc.core.OuterLoop`, ``OuterLoopSpec`` or :class:`AxisDesign`
        The outer loop, as :func:`delay_margin` takes it (its compensation included).
    model : InnerModel, InnerLoopModelSpec, mapping or (τ, T)
        The inner-loop model.
    latency_s : float
        The nominal (shortest) pose latency.
    axis : int
    points : int
        Frequencies of the grid (log-spaced up to Nyquist; the peak is refined).
    whole_samples : bool
        The delay varies by whole periods only: Cervin et al.'s discrete criterion, with
        |e^{jωTs} − 1|/Ts in place of ω (less conservative; not for an asynchronous pose).

    Returns
    -------
    float
        J (s); 0 when the loop is unstable at ``latency_s``.
    """
    design = params if isinstance(params, AxisDesign) else axis_design(resolve_measured(params, latency_s)[0], axis)
    m = InnerModel.of(model)
    return _jitter(_controller(design), m, design.period_s, m.delay_s + latency_s, points=points,
                   whole_samples=whole_samples)[0]


def jitter_margin_lti(controller: tuple, period_s: float, model: Any, latency_s: float = 0.0, *,
                      points: int = JITTER_POINTS, whole_samples: bool = False) -> tuple[float, float | None]:
    """:func:`jitter_margin` of any discrete controller (Ac, Bc, Cc, Dc) from [y; a] to u
    (as :func:`delay_margin_lti`): (J in s, frequency of the peak in Hz)."""
    m = InnerModel.of(model)
    ctrl = tuple(np.atleast_2d(np.asarray(c, dtype=np.float64)) for c in controller)
    return _jitter(ctrl, m, float(period_s), m.delay_s + latency_s, points=points, whole_samples=whole_samples)


@dataclass(frozen=True)
class LoopMargins:
    """Classical margins of the loop broken at the plant input.

    Attributes
    ----------
    crossovers_radps : list of float
        Frequencies where |L| = 1.
    phase_margins_deg : list of float
        180° + arg L at each (wrapped to (−180, 180]).
    delay_margin_s : float
        min PM_i / ω_i over the crossovers with a positive phase margin (inf: none).
    gain_margin_db : float or None
        −20 log|L| where arg L = −180° (the smallest), None without a phase crossover.
    jitter_margin_s : float or None
        :func:`jitter_margin` of the same loop (the loop broken at the pose instead), at
        this latency; 0 when it is unstable.
    jitter_hz : float or None
        Where its |G_s| ≈ |T|·ω peaks.
    """

    crossovers_radps: list = field(default_factory=list)
    phase_margins_deg: list = field(default_factory=list)
    delay_margin_s: float = math.inf
    gain_margin_db: float | None = None
    jitter_margin_s: float | None = None
    jitter_hz: float | None = None


def loop_margins(params: Any, tau_s: float | None = None, delay_s: float | None = None, latency_s: float = 0.0,
                 *, model: Any = None, axis: int = 0, points: int = 4000) -> LoopMargins:
    """Phase and gain margins of L(z) = −K(z) P(z), the loop broken at the plant input
    (see the module docstring): the controller K (measurements → u, its observer fed its
    own u) and the plant P (u → measurements, with the delay), on a log grid of
    frequencies up to Nyquist."""
    design = params if isinstance(params, AxisDesign) else axis_design(resolve_measured(params, latency_s)[0], axis)
    m = InnerModel.of(model if model is not None else (tau_s, delay_s))
    ap, bp, cp = _plant(m, design.period_s, m.delay_s + latency_s)
    ac, bc, cc, dc = _controller(design)
    ts = design.period_s
    w = np.geomspace(1e-2, math.pi / ts * 0.999, points)
    z = np.exp(1j * w * ts)
    ip, ic = np.eye(ap.shape[0]), np.eye(ac.shape[0])
    lvals = np.empty(points, dtype=complex)
    for i, zi in enumerate(z):
        p = cp @ np.linalg.solve(zi * ip - ap, bp)          # (2,)
        k = cc @ np.linalg.solve(zi * ic - ac, bc) + dc      # (1, 2)
        lvals[i] = -(k @ p)[0]
    mag = np.abs(lvals)
    ph = np.angle(lvals)
    out_w, out_pm = [], []
    for i in range(points - 1):
        if (mag[i] - 1.0) * (mag[i + 1] - 1.0) < 0:
            f = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
            wc = w[i] + f * (w[i + 1] - w[i])
            phase = ph[i] + f * _wrap(ph[i + 1] - ph[i])
            pm = math.degrees(_wrap(phase + math.pi))
            out_w.append(float(wc))
            out_pm.append(pm)
    dm = [math.radians(pm) / wc for wc, pm in zip(out_w, out_pm) if pm > 0]
    gm = None
    for i in range(points - 1):
        a, b = _wrap(ph[i] + math.pi), _wrap(ph[i + 1] + math.pi)
        if a * b < 0 and abs(a - b) < math.pi:
            f = a / (a - b)
            g = mag[i] + f * (mag[i + 1] - mag[i])
            val = -20 * math.log10(g)
            gm = val if gm is None else min(gm, val)
    jm, jhz = _jitter((ac, bc, cc, dc), m, ts, m.delay_s + latency_s)
    return LoopMargins(out_w, out_pm, min(dm) if dm else math.inf, gm, jm, jhz)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


# --------------------------------------------------------------------------- load-time check

def _model_jitter(model: Any, jitter_s: float | None) -> float:
    """The expected peak-to-peak pose jitter: ``jitter_s``, else the model's (an
    ``InnerLoopModelSpec`` or a mapping with ``jitter_s``), else 0."""
    if jitter_s is not None:
        return float(jitter_s)
    if isinstance(model, Mapping):
        return float(model.get("jitter_s", 0.0) or 0.0)
    return float(getattr(model, "jitter_s", 0.0) or 0.0)


def _jitter_at(design: AxisDesign, model: Any, latency_s: float, jitter_s: float) -> tuple[float, float | None, float]:
    """(jitter margin, peak Hz, shortest age) for a pose age in latency_s ± jitter_s/2: the
    criterion's nominal loop is the shortest age, its extra delay in [0, jitter_s]."""
    m = InnerModel.of(model)
    shortest = max(latency_s - 0.5 * jitter_s, 0.0)
    jm, hz = _jitter(_controller(design), m, design.period_s, m.delay_s + shortest)
    return jm, hz, shortest


def _observer_text(design: AxisDesign) -> str:
    return "observer lambda = (" + ", ".join(f"{v:g}" for v in design.lambdas) + ")"


def margin_checks(params: Any, model: Any, latency_s: float, required_margin_s: float = DEFAULT_REQUIRED_MARGIN_S,
                  *, warn_margin_s: float | None = None, jitter_s: float | None = None,
                  where: str = "outer_loop") -> tuple[list[str], list[str]]:
    """Check the x and y axes of an outer loop against the inner-loop model: (problems,
    warnings), one line each with the numbers.

    Parameters
    ----------
    params : mapping, :class:`quadadrc.core.OuterLoop` or ``OuterLoopSpec``
        ``qa_outer_params`` fields (:func:`quadadrc.config.outer.outer_params`).
    model : InnerLoopModelSpec, mapping, InnerModel or (τ, T)
        The identified attitude loop (LAB.toml ``[inner_loop_model]``).
    latency_s : float
        Expected pose latency (``[inner_loop_model] latency_s``).
    required_margin_s : float
        Delay margin below which the configuration is refused (a problem), unstable
        loops included.
    warn_margin_s : float, optional
        Below this (default :data:`WARN_FACTOR` × required) a warning.
    jitter_s : float, optional
        Expected pose jitter, peak to peak (``[inner_loop_model] jitter_s``; default the
        model's, else 0: not checked). The pose age is taken to lie in ``latency_s ±
        jitter_s/2``; a jitter margin (:func:`jitter_margin`, at the shortest age) below
        ``jitter_s`` is a problem, below :data:`WARN_FACTOR` × ``jitter_s`` a warning.
    where : str
        Dotted prefix of the messages (the table checked).

    Returns
    -------
    (list of str, list of str)
    """
    warn = WARN_FACTOR * required_margin_s if warn_margin_s is None else warn_margin_s
    jit = _model_jitter(model, jitter_s)
    problems: list[str] = []
    warnings: list[str] = []
    p, notes = resolve_measured(params, latency_s)
    dx, dy = axis_design(p, 0), axis_design(p, 1)
    axes = [("x-y", dx)] if dx == dy else [("x", dx), ("y", dy)]
    for name, design in axes:
        try:
            rep = delay_margin(design, model=model, latency_s=latency_s, jitter=False)
        except core.CoreError as exc:
            problems.append(f"{where}: the {name} axis cannot be analysed: {exc}")
            continue
        gains = f"k0xy = {design.k0:g}, k1xy = {design.k1:g}"
        if not rep.stable:
            problems.append(f"{where}: the {name} loop is unstable against the inner-loop model ({gains}): "
                            f"{rep.describe()}; slower gains meet the margin (quadadrc.margin.propose_gains)")
        elif rep.margin_s < required_margin_s:
            problems.append(f"{where}: the {name} loop's delay margin {rep.margin_ms:.1f} ms is below the "
                            f"required {required_margin_s * 1e3:g} ms ({gains}; {_crossing(rep)}); slower gains "
                            f"meet it (quadadrc.margin.propose_gains)")
        elif rep.margin_s < warn:
            warnings.append(f"{where}: the {name} loop's delay margin {rep.margin_ms:.1f} ms is below "
                            f"{warn * 1e3:g} ms ({gains}; {_crossing(rep)})")
        if jit > 0 and rep.stable:   # Kao & Lincoln / Cervin et al.: the age varying in [shortest, + jitter_s]
            jm, hz, shortest = _jitter_at(design, model, latency_s, jit)
            what = (f"{gains}, {_observer_text(design)}; pose age {shortest * 1e3:.1f}-{(shortest + jit) * 1e3:.1f} ms"
                    + (f", |T|·ω peaks at {hz:.2f} Hz" if hz is not None else "") + ")")
            if jm < jit:
                problems.append(f"{where}: the {name} loop's jitter margin {jm * 1e3:.1f} ms is below the expected "
                                f"pose jitter [inner_loop_model] jitter_s = {jit * 1e3:g} ms ({what}; slower gains "
                                f"or observers meet it (quadadrc.margin.propose_gains)")
            elif jm < WARN_FACTOR * jit:
                warnings.append(f"{where}: the {name} loop's jitter margin {jm * 1e3:.1f} ms is below "
                                f"{WARN_FACTOR:g} x [inner_loop_model] jitter_s = {WARN_FACTOR * jit * 1e3:g} ms ({what}")
    if notes and (problems or warnings):
        (problems or warnings)[-1] += "; " + "; ".join(notes)
    return problems, warnings


# --------------------------------------------------------------------------- gains

@dataclass(frozen=True)
class ProposedGains:
    """What :func:`propose_gains` found.

    Attributes
    ----------
    wc_radps : float
        Controller bandwidth: s² + k1 s + k0 = (s + ωc)².
    k0xy, k1xy : float
    observer : dict
        ``[outer_loop.observer.x]`` / ``.y`` fields (``tuning``, ``r``, ``wo`` for the
        bandwidth form; the given observer when ``observer_ratio`` is None).
    report : MarginReport
        The x axis at these gains.
    params : dict
        The ``qa_outer_params`` fields with the new gains.
    jitter_margin_s : float or None
        The x axis's jitter margin at the shortest pose age (None: no jitter required).
    """

    wc_radps: float
    k0xy: float
    k1xy: float
    observer: dict
    report: MarginReport
    params: dict
    jitter_margin_s: float | None = None

    def toml(self) -> str:
        """``[outer_loop.gains]`` and observer tables to paste (z untouched)."""
        jm = ("" if self.jitter_margin_s is None else
              f"; jitter margin at the shortest pose age {self.jitter_margin_s * 1e3:.1f} ms")
        lines = [f"# quadadrc.margin.propose_gains: wc = {self.wc_radps:.3f} rad/s; {self.report.describe()}{jm}",
                 "[outer_loop.gains]  # k0z, k1z unchanged",
                 f"k0xy = {self.k0xy:.4f}", f"k1xy = {self.k1xy:.4f}"]
        if self.observer.get("tuning") == "bandwidth":
            for ax in "xy":
                lines += [f"[outer_loop.observer.{ax}]", 'tuning = "bandwidth"', f"r = {self.observer['r']}",
                          f"wo = {self.observer['wo']:.3f}"]
        return "\n".join(lines) + "\n"


def _with_gains(p: dict, wc: float, observer: dict | None) -> dict:
    q = {**p, "xy": {**p["xy"], "k0": [wc * wc, wc * wc], "k1": [2 * wc, 2 * wc]}}
    if observer is not None:
        lam = [float(v) for v in core.gpio_gains_bandwidth(observer["r"], observer["wo"])]
        obs = list(q["obs"])
        obs[0] = {"r": observer["r"], "lambda": lam}
        obs[1] = {"r": observer["r"], "lambda": lam}
        q["obs"] = obs
    return q


def propose_gains(params: Any, model: Any, latency_s: float, required_margin_s: float = DEFAULT_REQUIRED_MARGIN_S,
                  *, observer_ratio: float | None = 4.0, r: int = 1, wc_range_radps: tuple[float, float] = (0.2, 10.0),
                  tolerance_radps: float = 0.01, jitter_s: float | None = None) -> ProposedGains:
    """The fastest x–y design meeting a delay margin (and a jitter margin), along one line
    of designs.

    The controller is critically damped, s² + k1 s + k0 = (s + ωc)² (k1 = 2ωc, k0 = ωc²,
    the paper's k1xy = 3, k0xy = 2.25 is ωc = 1.5); the observer is the bandwidth form
    (s + ωo)^(2+r) with ωo = ``observer_ratio`` · ωc (the usual 3–10× separation; None keeps
    the given observer). Everything else (period, discretization, estimator form, observer
    input, ``inner_lag_s``) is ``params``'s. The margin falls as ωc grows; the largest ωc
    in ``wc_range_radps`` whose margin is at least ``required_margin_s`` (and, with a
    jitter, whose jitter margin at the shortest pose age is at least ``jitter_s``, as
    :func:`margin_checks` requires) is found by a scan and bisection.

    Parameters
    ----------
    params, model, latency_s, required_margin_s
        As :func:`margin_checks`.
    observer_ratio : float or None
        ωo / ωc.
    r : int
        Extended states of the proposed observer.
    wc_range_radps : (float, float)
    tolerance_radps : float
    jitter_s : float, optional
        Expected pose jitter, peak to peak (default the model's, else 0).

    Returns
    -------
    ProposedGains

    Raises
    ------
    ValueError
        Not even the slowest design of the range meets the margin.
    """
    p, _ = resolve_measured(params, latency_s)
    jit = _model_jitter(model, jitter_s)

    def design_at(wc: float) -> tuple[dict, dict | None, MarginReport | None]:
        obs = {"tuning": "bandwidth", "r": r, "wo": observer_ratio * wc} if observer_ratio is not None else None
        q = _with_gains(p, wc, obs)
        try:   # only whether the margin reaches the requirement: search no further
            rep = delay_margin(q, model=model, latency_s=latency_s, max_extra_s=1.02 * required_margin_s,
                               search_unstable=False, jitter=False)
        except core.CoreError:
            return q, obs, None
        return q, obs, rep

    def jitter_ok(q: dict) -> bool:
        return jit <= 0 or _jitter_at(axis_design(q, 0), model, latency_s, jit)[0] >= jit

    def ok(rep: MarginReport | None, q: dict) -> bool:
        return rep is not None and rep.stable and rep.margin_s >= required_margin_s and jitter_ok(q)

    lo_wc, hi_wc = wc_range_radps
    grid = np.geomspace(lo_wc, hi_wc, 24)
    best = None
    for wc in grid:
        q, obs, rep = design_at(float(wc))
        if ok(rep, q):
            best = (float(wc), q, obs, rep)
        elif best is not None:
            break
    if best is None:
        q, _, rep = design_at(lo_wc)
        if rep is not None:
            rep = delay_margin(q, model=model, latency_s=latency_s)
        jtxt = f" and a jitter margin of {jit * 1e3:g} ms (jitter_s)" if jit > 0 else ""
        raise ValueError(f"no design with wc >= {lo_wc:g} rad/s meets a delay margin of "
                         f"{required_margin_s * 1e3:g} ms{jtxt}; at wc = {lo_wc:g}: "
                         f"{rep.describe() if rep else 'the observer cannot be discretized'}")
    lo = best[0]
    hi = float(grid[min(int(np.searchsorted(grid, lo)) + 1, grid.size - 1)])
    if hi > lo:
        while hi - lo > tolerance_radps:
            mid = 0.5 * (lo + hi)
            q, obs, rep = design_at(mid)
            if ok(rep, q):
                lo, best = mid, (mid, q, obs, rep)
            else:
                hi = mid
    wc, q, obs, _ = best
    rep = delay_margin(q, model=model, latency_s=latency_s)
    observer = obs if obs is not None else {"lambda": list(q["obs"][0]["lambda"]), "r": q["obs"][0].get("r", 1)}
    jm = _jitter_at(axis_design(q, 0), model, latency_s, jit)[0] if jit > 0 else None
    return ProposedGains(wc, wc * wc, 2 * wc, observer, rep, q, jm)
