"""The outer ADRC loop's specification: one schema for the paper model, the flight
scenario and LAB.toml, one conversion to the core's ``qa_outer_params``, and the
acceptance checks of a design.

A scenario's ``[outer_loop]`` table pastes into a LAB.toml unchanged and means the same:
observers on x, y, z (eq. 10 or the bandwidth form), the gains of s² + k1 s + k0 for z
(12) and x–y (23), the mass the laws use, the saturations and guards, the heading loop,
the period, the observer discretization and the three choices beyond the paper
(``estimator_form``, ``observer_input``, ``inner_lag_s``, ``pose_latency_s``,
``input_latency_s``).

Fields a file leaves out take :data:`IMPROVED_DEFAULTS` (the one place the defaults of
new configurations live); the paper's scenarios state the paper's choices instead.

Examples
--------
>>> spec = OuterLoopSpec.model_validate({                               # doctest: +SKIP
...     "period_s": 0.005, "mass_kg": 0.45,
...     "observer": {a: {"zeta": 4.0, "wn": 35.0} for a in "xyz"},
...     "gains": {"k0z": 9.0, "k1z": 6.0, "k0xy": 2.25, "k1xy": 3.0}})
>>> core.OuterLoop(outer_params(spec, g=9.81, thrust_max_n=8.8))        # doctest: +SKIP
"""
from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Mapping, Sequence

import numpy as np
from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from quadadrc import core
from quadadrc._core import lib
from quadadrc.config.base import HurwitzGain, NonNegativeFloat, PositiveFloat, Renamed, Strict

__all__ = ["OuterLoopSpec", "ObserverSpec", "PositionObserversSpec", "PositionGainsSpec", "HeadingSpec",
           "IMPROVED_DEFAULTS", "PAPER_CHOICES", "OBSERVER_METHODS", "ESTIMATOR_FORMS", "OBSERVER_INPUTS",
           "HOLD_BIAS_POLICIES", "outer_params", "observer_gains", "observer_poles", "hold_bias_per_speed",
           "outer_checks", "observer_check", "outer_renames"]


def _core_enum(names: Sequence[str], prefix: str) -> dict[str, int]:
    """Name → value of a core enumeration ``<prefix><NAME>`` (``lib``), in the core's order."""
    return {name: int(getattr(lib, prefix + name.upper())) for name in names}


#: Observer discretizations (``qa_discretization``), from the core.
OBSERVER_METHODS: dict[str, int] = dict(core.DISCRETIZATIONS)
#: ``qa_outer_params.estimator_form``: "predictor" (the paper: the laws use the estimate
#: predicted from the previous sample, then the observers correct), "current" (correct with
#: the new measurement first, then compute the laws).
ESTIMATOR_FORMS: dict[str, int] = _core_enum(("predictor", "current"), "QA_FORM_")
#: ``qa_outer_params.observer_input``: "commanded" (the paper: the x–y observers are fed
#: (13) at the saturated angle references), "attitude" (fed the acceleration implied by the
#: measured attitude and the applied thrust).
OBSERVER_INPUTS: dict[str, int] = _core_enum(("commanded", "attitude"), "QA_OBS_INPUT_")
#: What loading does with a design whose measurement-hold bias exceeds the bound.
HOLD_BIAS_POLICIES = ("refuse", "warn", "off")
#: A latency given as this word is measured by ``quadadrc fly`` on the ground
#: (:mod:`quadadrc.runtime.latency`); these are the two latency fields.
MEASURED = "measured"
LATENCY_FIELDS = ("pose_latency_s", "input_latency_s")


def without_measured(params: Mapping[str, Any]) -> dict:
    """``qa_outer_params`` fields with a ``"measured"`` latency replaced by 0: what the outer
    loop is built with before the fly loop sets the measured value."""
    return {**params, **{k: 0.0 for k in LATENCY_FIELDS if params.get(k) == MEASURED}}

#: Defaults of every new configuration (fields a file leaves out). Measured on the paper's
#: flight circle (README, "Tracking beyond the paper"): ``sampled`` observers have no
#: measurement-hold bias; the current-estimator form uses the newest sample in the laws.
#: ``hold_bias``: a design whose held measurement biases ξ̂ beyond ``hold_bias_max_mps2``
#: at the reference's speed is refused (the paper's scenarios say "warn").
IMPROVED_DEFAULTS: dict[str, Any] = {
    "observer_method": "sampled",
    "estimator_form": "current",
    "observer_input": "commanded",
    "inner_lag_s": 0.0,
    "pose_latency_s": 0.0,
    "input_latency_s": 0.0,
    "hold_bias": "refuse",
}

#: The paper's choices (reproduction mode), written out by ``scenarios/paper-*.toml``;
#: the paper's discretization is per experiment: "euler" (§7 simulation), "rk4" (§8 flight).
PAPER_CHOICES: dict[str, Any] = {"estimator_form": "predictor", "observer_input": "commanded", "inner_lag_s": 0.0,
                                 "pose_latency_s": 0.0, "input_latency_s": 0.0}


def outer_renames(where: str = "outer_loop") -> tuple[Renamed, ...]:
    """Names the outer loop's fields have had elsewhere (the core's structs, LAB.toml's
    ``[gains]``), refused inside ``[outer_loop]`` with the current name in the message."""
    old = {"yaw_rate_max": "heading.yaw_rate_max_radps", "yaw_rate_max_rad_s": "heading.yaw_rate_max_radps",
           "yaw_rate_max_radps": "heading.yaw_rate_max_radps", "k_psi": "heading.k_psi_per_s",
           "k_psi_per_s": "heading.k_psi_per_s", "heading.yaw_rate_max": "heading.yaw_rate_max_radps",
           "heading.yaw_rate_max_rad_s": "heading.yaw_rate_max_radps", "heading.k_psi": "heading.k_psi_per_s",
           "observer.method": "observer_method", "outer_period_s": "period_s", "ts_s": "period_s",
           "nominal_mass_kg": "mass_kg", "observer.x.method": "observer_method",
           "observer.y.method": "observer_method", "observer.z.method": "observer_method"}
    return tuple(Renamed(f"{where}.{a}", f"{where}.{b}", keep=False) for a, b in old.items())


def _default(key: str):
    return Field(default_factory=lambda: IMPROVED_DEFAULTS[key])


# --------------------------------------------------------------------------- observers

class ObserverSpec(Strict):
    """One GPIO observer's gains (eq. 10): ``tuning = "hurwitz"`` matches
    (s + p)^r (s² + 2ζωn s + ωn²) (``p`` defaults to ωn); ``"bandwidth"`` places all poles
    at −ωo: (s + ωo)^(2 + r)."""

    tuning: Literal["hurwitz", "bandwidth"] = "hurwitz"
    r: Annotated[int, Field(ge=1, le=3)] = 1
    zeta: HurwitzGain | None = None
    wn: HurwitzGain | None = None
    p: HurwitzGain | None = None
    wo: HurwitzGain | None = None

    @model_validator(mode="after")
    def _tuning(self) -> "ObserverSpec":
        need, banned = (("zeta", "wn"), ("wo",)) if self.tuning == "hurwitz" else (("wo",), ("zeta", "wn", "p"))
        for key in need:
            if getattr(self, key) is None:
                raise PydanticCustomError("tuning_field", "required with tuning = {t}",
                                          {"field": key, "value": None, "t": repr(self.tuning)})
        for key in banned:
            if getattr(self, key) is not None:
                raise PydanticCustomError("tuning_field", "not a field of tuning = {t} (it takes {need})",
                                          {"field": key, "value": getattr(self, key), "t": repr(self.tuning),
                                           "need": ", ".join(need)})
        return self

    @classmethod
    def hurwitz(cls, zeta: float, wn: float, p: float | None = None, r: int = 1) -> "ObserverSpec":
        """Gains by eq. (10)."""
        return cls(tuning="hurwitz", r=r, zeta=zeta, wn=wn, p=p)

    @classmethod
    def bandwidth(cls, wo: float, r: int = 1) -> "ObserverSpec":
        """All poles at −ωo."""
        return cls(tuning="bandwidth", r=r, wo=wo)

    def gains(self) -> list[float]:
        """λ0 … λ(r+1), computed by the core (eq. 10 or the bandwidth form)."""
        if self.tuning == "bandwidth":
            return [float(v) for v in core.gpio_gains_bandwidth(self.r, self.wo)]
        return [float(v) for v in core.gpio_gains_hurwitz(self.r, self.zeta, self.wn, self.p)]

    def design(self) -> str:
        """The design in the file's words, for messages (``wn = 35`` or ``wo = 30``)."""
        return f"wo = {self.wo:g}" if self.tuning == "bandwidth" else f"wn = {self.wn:g}"


def observer_gains(obs: ObserverSpec) -> list[float]:
    """The observer's λ0 … λ(r+1), computed by the core (:meth:`ObserverSpec.gains`)."""
    return obs.gains()


class PositionObserversSpec(Strict):
    """One GPIO per position axis."""

    x: ObserverSpec
    y: ObserverSpec
    z: ObserverSpec


class PositionGainsSpec(Strict):
    """Gains of s² + k1 s + k0 for z, eq. (12), and for x and y, eq. (23)."""

    k0z: HurwitzGain
    k1z: HurwitzGain
    k0xy: HurwitzGain
    k1xy: HurwitzGain


class HeadingSpec(Strict):
    """Yaw for a flight controller whose yaw input is a rate:
    r* = clamp(ψ̇* + k_psi_per_s · wrap(ψ* − ψ), ±yaw_rate_max_radps).

    Defaults: k_psi_per_s = 1 (with Betaflight's default yaw PID and a 20 ms motor lag,
    k_psi = 3 already limit-cycles, scenarios/paper-flight.toml), |r*| ≤ 1 rad/s. The
    paper model's stepper flies ψ with the attitude ADRC and does not use them.
    """

    k_psi_per_s: NonNegativeFloat = 1.0
    yaw_rate_max_radps: PositiveFloat = 1.0


# --------------------------------------------------------------------------- the loop

class OuterLoopSpec(Strict):
    """The outer ADRC position loop (``qa_outer_params``): the same table in a paper
    scenario, a flight scenario and a LAB.toml.

    ``mass_kg``: the mass the laws use in F = m u_z / (cθcφ) (scenarios: default the
    plant's). ``thrust_min_n`` / ``thrust_max_n``: the controller's thrust saturation
    (defaults depend on the file: the flight scenario's stick map, LAB.toml's 0 and 2 m g).
    ``tilt_cos_min``: floor on cθcφ before dividing, eq. (12); ``angle_max_rad``: |θ*|, |φ*|
    limit of (24)–(25); ``u_z_min_mps2``: floor on u_z, eq. (14). ``pose_latency_s`` /
    ``input_latency_s``: the loop delay compensated by prediction (``qa_outer_params``;
    0: none, the paper), in s, or ``"measured"``: ``quadadrc fly`` measures it on the
    ground (:mod:`quadadrc.runtime.latency`), a flight scenario takes what that would
    measure there (the motion capture's latency; the link's latency + half its jitter),
    the paper model (no delays) refuses it. Set the input latency to the transport delay
    (link, serial task); the attitude loop's lag is ``inner_lag_s``'s (its model with a
    lead); ``[inner_loop_model]`` checks the margin of either. ``hold_bias`` /
    ``hold_bias_max_mps2``: what loading does with a design whose held measurement biases
    ξ̂ by more than the bound at the reference's speed (:func:`outer_checks`); 0.02 m/s²
    is a steady error of about 1 cm with k0xy = 2.25 (the error is bias / k0).
    """

    period_s: PositiveFloat
    mass_kg: PositiveFloat | None = None
    observer_method: Literal[tuple(OBSERVER_METHODS)] = _default("observer_method")  # type: ignore[valid-type]
    estimator_form: Literal[tuple(ESTIMATOR_FORMS)] = _default("estimator_form")  # type: ignore[valid-type]
    observer_input: Literal[tuple(OBSERVER_INPUTS)] = _default("observer_input")  # type: ignore[valid-type]
    inner_lag_s: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = _default("inner_lag_s")
    pose_latency_s: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] | Literal[MEASURED] = \
        _default("pose_latency_s")
    input_latency_s: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] | Literal[MEASURED] = \
        _default("input_latency_s")
    observer_init_from_state: bool = True
    observer: PositionObserversSpec
    gains: PositionGainsSpec
    heading: HeadingSpec = HeadingSpec()
    thrust_min_n: NonNegativeFloat | None = None
    thrust_max_n: PositiveFloat | None = None
    tilt_cos_min: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 0.5
    angle_max_rad: Annotated[float, Field(gt=0, lt=1.5, allow_inf_nan=False)] = 0.5
    u_z_min_mps2: PositiveFloat = 1.0
    hold_bias: Literal[HOLD_BIAS_POLICIES] = _default("hold_bias")  # type: ignore[valid-type]
    hold_bias_max_mps2: PositiveFloat = 0.02

    @model_validator(mode="after")
    def _thrust_range(self) -> "OuterLoopSpec":
        if self.thrust_max_n is not None and self.thrust_min_n is not None and self.thrust_max_n <= self.thrust_min_n:
            raise PydanticCustomError(
                "thrust_range", "must exceed thrust_min_n = {lo}",
                {"field": "thrust_max_n", "value": self.thrust_max_n, "lo": self.thrust_min_n})
        return self


def outer_params(spec: OuterLoopSpec, *, g: float, mass_kg: float | None = None,
                 thrust_min_n: float | None = None, thrust_max_n: float | None = None) -> dict:
    """The fields of ``qa_outer_params`` (for :func:`quadadrc.core.fill_struct`,
    :class:`quadadrc.core.OuterLoop`, and the sim and flight configs' ``outer``).

    Parameters
    ----------
    spec : OuterLoopSpec
    g : float
        Gravity (m/s²): the initial ẑ3 = −g.
    mass_kg, thrust_min_n, thrust_max_n : float, optional
        Used where ``spec`` leaves the field out (the plant's mass, LAB.toml's 0 and
        2 m g …). A thrust limit neither gives is left out of ``z``: the flight stepper
        then derives it from its stick map; :class:`quadadrc.core.OuterLoop` takes 0 for
        a missing ``thrust_min_n`` and refuses a missing ``thrust_max_n``.

    Raises
    ------
    ValueError
        Neither ``spec`` nor the arguments give the mass.
    """
    mass = spec.mass_kg if spec.mass_kg is not None else mass_kg
    tmin = spec.thrust_min_n if spec.thrust_min_n is not None else thrust_min_n
    tmax = spec.thrust_max_n if spec.thrust_max_n is not None else thrust_max_n
    if mass is None:
        raise ValueError("outer_loop.mass_kg: not given")
    obs = [{"r": o.r, "lambda": o.gains()} for o in (spec.observer.x, spec.observer.y, spec.observer.z)]
    k = spec.gains
    return {
        "period_s": spec.period_s,
        "observer_method": OBSERVER_METHODS[spec.observer_method],
        "estimator_form": ESTIMATOR_FORMS[spec.estimator_form],
        "observer_input": OBSERVER_INPUTS[spec.observer_input],
        "inner_lag_s": spec.inner_lag_s,
        "pose_latency_s": spec.pose_latency_s,
        "input_latency_s": spec.input_latency_s,
        "obs": obs,
        "z": {"mass_kg": mass, "k0z": k.k0z, "k1z": k.k1z, "tilt_cos_min": spec.tilt_cos_min,
              **({"thrust_min_n": tmin} if tmin is not None else {}),
              **({"thrust_max_n": tmax} if tmax is not None else {})},
        "xy": {"k0": [k.k0xy, k.k0xy], "k1": [k.k1xy, k.k1xy], "angle_max_rad": spec.angle_max_rad,
               "u_z_min": spec.u_z_min_mps2},
        "k_psi": spec.heading.k_psi_per_s,
        "yaw_rate_max": spec.heading.yaw_rate_max_radps,
        "g": g,
    }


# --------------------------------------------------------------------------- acceptance checks

#: The fastest observer error pole |s| may not exceed the Nyquist rate π/dt: beyond it the
#: discrete observer cannot realise the designed poles with any discretization.
OBSERVER_POLE_DT_MAX = math.pi
#: Real-axis stability limits of |s| dt for the explicit methods (Euler: |1 − x| < 1;
#: RK4: |1 − x + x²/2 − x³/6 + x⁴/24| < 1 up to x = 2.785); the core refuses beyond them,
#: and a warning is given above this fraction of the limit (poles visibly distorted).
STABILITY_LIMIT = {"euler": 2.0, "rk4": 2.785}
STABILITY_WARN_FRACTION = 0.75
#: Controller closed-loop poles (roots of s² + k1 s + k0) against the loop period: an
#: error above |s| dt = 1 (the one-sample hold alone costs half a radian of phase at that
#: frequency), a warning above 0.2 (sampling below ~30× the closed-loop pole).
CONTROL_POLE_DT_MAX = 1.0
CONTROL_POLE_DT_WARN = 0.2


def observer_poles(lambdas: Sequence[float]) -> np.ndarray:
    """Magnitudes |s_i| of the continuous observer error poles (rad/s), sorted, eq. (10)."""
    return np.sort(np.abs(np.roots([1.0, *list(lambdas)[::-1]])))


def hold_bias_per_speed(lambdas: Sequence[float], dt: float, method: str) -> float:
    """Steady bias of the disturbance estimate ξ̂ per unit speed (s⁻¹) of a GPIO
    discretization tracking a constant-speed ramp with no disturbance, computed by the
    core (``qa_gpio_hold_bias``): ``sampled`` (and ``euler``, which uses the new sample)
    give ≈ 0; a held measurement (``rk4``, ``zoh``) does not (README, Observer
    discretizations)."""
    return core.GPIO(lambdas, dt, method).hold_bias_per_speed


def _reason(exc: Exception) -> str:
    """The core's reason without the internal call description."""
    return getattr(exc, "reason", None) or str(exc)


def observer_check(obs: ObserverSpec, at: str, dt: float, method: str, problems: list, warnings: list, *,
                   period_name: str, method_name: str) -> float | None:
    """Design, Nyquist, discretization and stability margin of one observer; returns its
    slowest pole (rad/s), or None when refused.

    ``at`` names the observer's table; ``period_name`` and ``method_name`` the fields
    holding ``dt`` and ``method`` (e.g. ``outer_loop.period_s``), for the messages.
    """
    try:
        lam = obs.gains()
    except core.CoreError as exc:
        problems.append(f"{at}: the core cannot design the observer ({_reason(exc)}); use finite gains > 0")
        return None
    if not all(math.isfinite(v) for v in lam):
        problems.append(f"{at}: the observer gains overflow (λ = {', '.join(f'{v:.3g}' for v in lam)}); "
                        f"use physical gains")
        return None
    poles = observer_poles(lam)
    fast = float(poles[-1])
    if fast * dt > OBSERVER_POLE_DT_MAX:
        problems.append(f"{at}.{obs.design()}: the fastest observer pole {fast:.4g} rad/s is beyond the Nyquist "
                        f"rate π / {period_name} = {math.pi / dt:.4g} rad/s; lower the observer bandwidth or "
                        f"shorten the period")
        return None
    try:
        core.GPIO(lam, dt, method)
    except core.CoreError as exc:
        if exc.code != lib.QA_ERR_UNSTABLE:
            problems.append(f"{at}: refused by the core: {_reason(exc)}")
        else:
            problems.append(f"{at}.{obs.design()}: refused by the core: the discretized observer is unstable at "
                            f"{period_name} = {dt:g} with {method_name} = {method!r}; lower the observer "
                            f"bandwidth, shorten the period or use observer_method = 'sampled'")
        return None
    limit = STABILITY_LIMIT.get(method)
    if limit is not None and fast * dt > STABILITY_WARN_FRACTION * limit:
        warnings.append(f"{at}.{obs.design()}: the fastest observer pole {fast:.4g} rad/s × dt = {fast * dt:.3g} is "
                        f"near the {method} stability limit {limit:g}; the discrete poles differ from the design "
                        f"(observer_method = 'sampled' places them exactly)")
    return float(poles[0])


def _hold_bias_check(spec: OuterLoopSpec, where: str, speeds_mps: Sequence[float], problems: list,
                     warnings: list) -> None:
    """The measurement-hold bias at the reference's speed per axis, against the bound
    (axes with the same bias and speed on one line)."""
    method, dt = spec.observer_method, spec.period_s
    if spec.hold_bias == "off" or method == "sampled":
        return
    found: dict[tuple[float, float], list[str]] = {}
    for axis, speed in zip("xyz", speeds_mps):
        per = abs(hold_bias_per_speed(getattr(spec.observer, axis).gains(), dt, method))
        if per * speed > spec.hold_bias_max_mps2:
            found.setdefault((round(per, 12), float(speed)), []).append(axis)
    for (per, speed), axes in found.items():
        bias = per * speed
        k0 = min(spec.gains.k0z if a == "z" else spec.gains.k0xy for a in axes)
        line = (f"{where}.observer_method = {method!r}: at {where}.period_s = {dt:g} the held measurement biases "
                f"the {', '.join(axes)} disturbance estimate{'s' if len(axes) > 1 else ''} by {per:.3g} m/s² per "
                f"m/s, {bias:.3g} m/s² at the reference's {speed:.3g} m/s (a steady error of about "
                f"{100 * bias / k0:.2g} cm), above {where}.hold_bias_max_mps2 = {spec.hold_bias_max_mps2:g}; "
                f"observer_method = 'sampled' has no such bias")
        if spec.hold_bias == "refuse":
            problems.append(line + f" (or set {where}.hold_bias = 'warn')")
        else:
            warnings.append(line)


def _controller_check(spec: OuterLoopSpec, where: str, slowest_observer: float | None, problems: list,
                      warnings: list) -> None:
    g, dt = spec.gains, spec.period_s
    for axis, k1, k0 in (("z", g.k1z, g.k0z), ("xy", g.k1xy, g.k0xy)):
        # roots of s² + k1 s + k0 (both in the left half-plane for k0, k1 > 0); the larger magnitude
        disc = complex(k1 * k1 - 4.0 * k0) if math.isfinite(k1 * k1) else complex(math.inf)
        fast = abs((-k1 - disc ** 0.5) / 2.0) if math.isfinite(disc.real) else k1
        at = f"{where}.gains.k1{axis} = {k1:g}, {where}.gains.k0{axis} = {k0:g}"
        if fast * dt > CONTROL_POLE_DT_MAX:
            problems.append(f"{at}: the closed-loop pole {fast:.4g} rad/s × dt = {fast * dt:.3g} exceeds "
                            f"{CONTROL_POLE_DT_MAX:g} at {where}.period_s = {dt:g}; lower the gains or shorten "
                            f"the period")
        elif fast * dt > CONTROL_POLE_DT_WARN:
            warnings.append(f"{at}: the closed-loop pole {fast:.4g} rad/s is fast for {where}.period_s = {dt:g} "
                            f"(|s| dt = {fast * dt:.3g} > {CONTROL_POLE_DT_WARN:g})")
        if slowest_observer is not None and fast > slowest_observer:
            warnings.append(f"{at}: the closed-loop pole {fast:.4g} rad/s is faster than the slowest observer "
                            f"pole {slowest_observer:.4g} rad/s ({where}.observer); the estimates lag the loop "
                            f"they feed — raise the observer bandwidth or lower the gains")


def outer_checks(spec: OuterLoopSpec, params: Mapping[str, Any] | None = None, *, where: str = "outer_loop",
                 speeds_mps: Sequence[float] = (0.0, 0.0, 0.0),
                 mass_field: str | None = None) -> tuple[list[str], list[str]]:
    """The core acceptance checks of an outer-loop design: what loading refuses and what
    it warns about, one line each naming the field by ``where``.

    Observers (per axis): the core designs them; the fastest pole below the Nyquist rate;
    the core accepts the discretization at ``period_s`` (a warning near the explicit
    methods' stability limit); the measurement-hold bias (:func:`hold_bias_per_speed`)
    times the reference's largest speed on that axis against ``hold_bias_max_mps2``,
    refused, warned about or ignored by ``hold_bias``. Controller poles against the period
    (refused above |s| dt = 1, warned above 0.2) and against the slowest observer pole.
    With ``params`` (:func:`outer_params`): the thrust limit above the weight the laws
    assume, then the whole loop through the core (``qa_outer_init``).

    Parameters
    ----------
    spec : OuterLoopSpec
    params : mapping, optional
        The loop's ``qa_outer_params`` fields (with the defaults the file resolved).
    where : str
        The dotted name of the table in the file (``outer_loop``).
    speeds_mps : 3 floats
        Largest reference speed on x, y, z (m/s); 0 skips the hold-bias check there.
    mass_field : str, optional
        Where the mass the laws use comes from when ``spec`` leaves it out (``plant.mass_kg``).
    """
    problems: list[str] = []
    warnings: list[str] = []
    slowest = [observer_check(getattr(spec.observer, axis), f"{where}.observer.{axis}", spec.period_s,
                              spec.observer_method, problems, warnings, period_name=f"{where}.period_s",
                              method_name=f"{where}.observer_method") for axis in "xyz"]
    known = [s for s in slowest if s is not None]
    if len(known) == 3:
        _hold_bias_check(spec, where, speeds_mps, problems, warnings)
    _controller_check(spec, where, min(known) if len(known) == 3 else None, problems, warnings)
    if params is None or problems:
        return problems, warnings
    z = params["z"]
    weight = z["mass_kg"] * params["g"]
    if z.get("thrust_max_n", math.inf) <= weight:
        if spec.mass_kg is None and mass_field is not None:
            problems.append(f"{mass_field} = {z['mass_kg']:.6g}: m g = {weight:.4g} N (the mass the laws use × g) is "
                            f"at or above {where}.thrust_max_n = {z['thrust_max_n']:.6g}; the controller could not "
                            f"hold hover")
        else:
            problems.append(f"{where}.thrust_max_n = {z['thrust_max_n']:.6g}: at or below m g = {weight:.4g} N "
                            f"({where}.mass_kg × g); the controller could not hold hover; allowed: > {weight:.4g} N")
        return problems, warnings
    if "thrust_min_n" not in z or "thrust_max_n" not in z:  # the flight stepper derives them (its own check)
        return problems, warnings
    try:   # a "measured" latency is set by the fly loop after take-off checks: built with 0
        core.OuterLoop(without_measured(params))
    except (core.CoreError, core.ConfigError) as exc:
        problems.append(f"{where}: refused by the core: {_reason(exc)}")
    return problems, warnings
