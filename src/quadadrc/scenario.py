"""Scenarios as data: TOML files validated with pydantic, converted to core configurations.

A scenario names the plant (``plant.model``), the initial state, the reference, the
disturbances, the saturations shared by every outer law, one section per controller
(``controller.adrc``, ``controller.ct``, ``controller.pid``), the run settings and the
metric settings. Every number lives in the file; nothing here holds a default that the
paper's study depends on except where the file may leave a field out on purpose (zero
disturbance, zero initial velocity …).

Loading never raises a traceback at the user: every problem becomes one line of a
:class:`ScenarioError` naming the field by its dotted path (the same path ``--set``
takes), the bad value and what is allowed.

Examples
--------
>>> scn = load_scenario("scenarios/paper-sim.toml", ["run.duration_s=3"])  # doctest: +SKIP
>>> cfg = core_config(scn, "adrc")                                         # doctest: +SKIP
>>> quadadrc.core.simulate(cfg)                                            # doctest: +SKIP
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Annotated, Any, Iterable, Literal, Mapping, Sequence, Union

from pydantic import (AfterValidator, BaseModel, Field, ValidationError,
                      model_validator)
from pydantic_core import PydanticCustomError

from quadadrc import CONTROLLERS, core
from quadadrc._core import lib
from quadadrc.validation import (MAX_NESTING, ProblemsError, Strict, TomlSyntaxError, format_value, nesting_depth,
                                 parse_toml_text, read_toml_file, strictly_increasing, validation_problems)

__all__ = [
    "CONTROLLERS", "ScenarioError", "Scenario", "FlightScenario", "load_scenario", "parse_overrides",
    "apply_overrides", "validate_scenario", "core_config", "check_with_core",
    "observer_gains", "flight_config", "flight_variants", "check_flight_with_core",
    "is_flight",
]

#: Relative tolerance when checking that durations are integer multiples of steps.
_MULTIPLE_TOL = 1e-9

#: Most steps a run may take: the core counts them in a C ``long``, 32 bits on the
#: Cortex-M4 (``qa_sim_check`` / ``qa_flight_check`` refuse more than 2·10⁹).
MAX_STEPS = 2_000_000_000

#: Largest ``log_every`` (a C ``int``).
MAX_LOG_EVERY = 2**31 - 1

#: Longest chain of ``extends`` files.
MAX_EXTENDS = 16

#: A part of a ``--set`` key: a TOML bare key (every key of our schemas is one).
_BARE_PART = re.compile(r"^[A-Za-z0-9_-]+$")


class ScenarioError(ProblemsError):
    """A scenario cannot be used; ``problems`` holds one line per problem (CLI: exit code 2)."""

    what = "scenario"


# --------------------------------------------------------------------------- types

_Strict = Strict


def _hurwitz_positive(v: float) -> float:
    if not (v > 0 and math.isfinite(v)):
        raise PydanticCustomError(
            "not_hurwitz", "gives a non-Hurwitz polynomial; allowed: a finite number > 0")
    return v


#: A gain or pole parameter that must be positive for the polynomial to be Hurwitz.
HurwitzGain = Annotated[float, AfterValidator(_hurwitz_positive)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
ControllerName = Literal["adrc", "ct", "pid"]


def _multiple(a: float, b: float) -> bool:
    """Whether ``a`` is a positive integer multiple of ``b`` (within a relative tolerance)."""
    q = a / b
    if not math.isfinite(q):
        return False
    n = round(q)
    return n >= 1 and abs(a - n * b) <= _MULTIPLE_TOL * max(abs(a), abs(b))


# --------------------------------------------------------------------------- plant

class Inertia(_Strict):
    """Principal moments of inertia (kg·m²), used by the gyroscopic terms of ξη (§1)."""

    xx: PositiveFloat
    yy: PositiveFloat
    zz: PositiveFloat


class PaperPlant(_Strict):
    """The paper's model, eqs. (1)–(4): point mass with thrust and τ as angular accelerations."""

    model: Literal["paper"]
    mass_kg: PositiveFloat
    inertia_kgm2: Inertia
    g_mps2: PositiveFloat = 9.81
    gyroscopic: bool = True


class RigidInertia(_Strict):
    """Body-frame inertia about the centre of mass (kg·m²): principal moments and products."""

    xx: PositiveFloat
    yy: PositiveFloat
    zz: PositiveFloat
    xy: FiniteFloat = 0.0
    xz: FiniteFloat = 0.0
    yz: FiniteFloat = 0.0

    def matrix(self) -> list[list[float]]:
        """The symmetric 3 × 3 matrix."""
        return [[self.xx, self.xy, self.xz], [self.xy, self.yy, self.yz], [self.xz, self.yz, self.zz]]


NonNegativeVec3 = Annotated[list[NonNegativeFloat], Field(min_length=3, max_length=3)]


class RigidPlant(_Strict):
    """Rigid body with four rotors (``rigid_body.h``): the flight experiment's plant (§8).

    6-DoF Newton–Euler, rotors f_i = k ω_i² and yaw moments c ω_i², first-order motor lag
    between ω_min (command 0) and ω_max (command 1), linear and quadratic body drag on the
    air-relative velocity, rotational damping. Motor order and spin as in Betaflight
    QUADX / QUADP (``spin_dir``: +1 counter-clockwise seen from above, −1 clockwise).
    """

    model: Literal["rigid"]
    frame: Literal["x", "plus"] = "x"
    mass_kg: PositiveFloat
    inertia_kgm2: RigidInertia
    arm_m: PositiveFloat
    k_thrust: PositiveFloat
    c_yaw: PositiveFloat
    spin_dir: Annotated[list[Literal[-1, 1]], Field(min_length=4, max_length=4)] = [-1, 1, 1, -1]
    motor_tau_s: NonNegativeFloat
    omega_min_rad_s: NonNegativeFloat
    omega_max_rad_s: PositiveFloat
    drag_lin: NonNegativeVec3
    drag_quad: NonNegativeVec3
    drag_rot: NonNegativeVec3 = [0.0, 0.0, 0.0]
    integrator: Literal["euler", "rk4"] = "rk4"
    ground_z_m: FiniteFloat | None = Field(
        None, description="floor: lowest centre-of-mass height; None: no floor")

    @model_validator(mode="after")
    def _speeds(self) -> "RigidPlant":
        if self.omega_max_rad_s <= self.omega_min_rad_s:
            raise PydanticCustomError(
                "omega_range", "must exceed omega_min_rad_s = {lo}",
                {"field": "omega_max_rad_s", "value": self.omega_max_rad_s, "lo": self.omega_min_rad_s})
        return self


#: Discriminated on ``model``: "paper" (eqs. 1–4, :class:`Scenario`) or "rigid" (rigid
#: body with rotors behind a Betaflight-like inner loop, :class:`FlightScenario`).
Plant = Annotated[Union[PaperPlant, RigidPlant], Field(discriminator="model")]


class InitialState(_Strict):
    """Initial position, orientation (ψ, θ, φ) and their rates."""

    position_m: Vec3 = [0.0, 0.0, 0.0]
    angles_rad: Vec3 = [0.0, 0.0, 0.0]
    velocity_mps: Vec3 = [0.0, 0.0, 0.0]
    rates_radps: Vec3 = [0.0, 0.0, 0.0]


# --------------------------------------------------------------------------- disturbances

class Sine(_Strict):
    """One term ``amp sin(freq t + phase)`` of a disturbance."""

    amp: FiniteFloat
    freq_radps: NonNegativeFloat
    phase_rad: FiniteFloat = 0.0


class Disturbance(_Strict):
    """d(t, v) = constant + slope t − drag v + Σ sines, per unit mass (acceleration units).

    ``v`` is the rate of the channel's own coordinate. In z, −g is added by the plant.
    """

    constant: FiniteFloat = 0.0
    slope: FiniteFloat = 0.0
    drag: FiniteFloat = 0.0
    sines: Annotated[list[Sine], Field(max_length=lib.QA_DIST_SINES)] = []


class Disturbances(_Strict):
    """One disturbance per channel: x, y, z (m/s²) and ψ, θ, φ (rad/s²)."""

    x: Disturbance = Disturbance()
    y: Disturbance = Disturbance()
    z: Disturbance = Disturbance()
    psi: Disturbance = Disturbance()
    theta: Disturbance = Disturbance()
    phi: Disturbance = Disturbance()


# --------------------------------------------------------------------------- reference

class _Segment(_Strict):
    """Fields every reference segment has: its start time and the yaw reference.

    ψ* = yaw0 + yaw_rate τ + yaw_amp sin(yaw_freq τ + yaw_phase), τ the segment's local time.
    """

    t_begin_s: NonNegativeFloat = 0.0
    yaw0_rad: FiniteFloat = 0.0
    yaw_rate_radps: FiniteFloat = 0.0
    yaw_amp_rad: FiniteFloat = 0.0
    yaw_freq_radps: NonNegativeFloat = 0.0
    yaw_phase_rad: FiniteFloat = 0.0

    def _yaw(self) -> dict:
        return {"t_begin": self.t_begin_s, "yaw0": self.yaw0_rad, "yaw_rate": self.yaw_rate_radps,
                "yaw_amp": self.yaw_amp_rad, "yaw_freq": self.yaw_freq_radps, "yaw_phase": self.yaw_phase_rad}


class HoldSegment(_Segment):
    """Hold a point."""

    kind: Literal["hold"]
    point_m: Vec3

    def core(self) -> dict:
        """Fields of ``qa_ref_segment``."""
        return {"kind": "hold", "p0": self.point_m, **self._yaw()}


class LissajousSegment(_Segment):
    """p_i = offset_i + amp_i sin(freq_i τ + phase_i)."""

    kind: Literal["lissajous"]
    amp_m: Vec3
    freq_radps: Vec3
    phase_rad: Vec3 = [0.0, 0.0, 0.0]
    offset_m: Vec3 = [0.0, 0.0, 0.0]

    def core(self) -> dict:
        """Fields of ``qa_ref_segment``."""
        return {"kind": "lissajous", "amp": self.amp_m, "freq": self.freq_radps, "phase": self.phase_rad,
                "offset": self.offset_m, **self._yaw()}


class CircleSegment(_Segment):
    """x = cx + r cos(ωτ + φ0), y = cy + r sin(ωτ + φ0), z = cz."""

    kind: Literal["circle"]
    centre_m: Vec3
    radius_m: PositiveFloat
    omega_radps: FiniteFloat
    phase0_rad: FiniteFloat = 0.0

    def core(self) -> dict:
        """Fields of ``qa_ref_segment``."""
        return {"kind": "circle", "p0": self.centre_m, "radius": self.radius_m, "omega": self.omega_radps,
                "phase0": self.phase0_rad, **self._yaw()}


class PolySegment(_Segment):
    """Smooth polynomial transition p = p0 + (p1 − p0) β(τ / duration) of §8."""

    kind: Literal["poly"]
    start_m: Vec3
    end_m: Vec3
    duration_s: PositiveFloat

    def core(self) -> dict:
        """Fields of ``qa_ref_segment``."""
        return {"kind": "poly", "p0": self.start_m, "p1": self.end_m, "duration": self.duration_s, **self._yaw()}


Segment = Annotated[Union[HoldSegment, LissajousSegment, CircleSegment, PolySegment],
                    Field(discriminator="kind")]


class ReferenceSpec(_Strict):
    """A sequence of segments sorted by ``t_begin_s``; the first also covers t < t_begin."""

    segments: Annotated[list[Segment], Field(min_length=1, max_length=lib.QA_REF_MAX_SEGMENTS)]

    @model_validator(mode="after")
    def _sorted(self) -> "ReferenceSpec":
        starts = [s.t_begin_s for s in self.segments]
        if starts != sorted(starts):
            raise PydanticCustomError("unsorted", "segments must be sorted by t_begin_s",
                                      {"field": "segments", "value": starts})
        return self


# --------------------------------------------------------------------------- shared limits

class OuterLoop(_Strict):
    """Saturations and guards shared by every outer law (so comparisons are fair)."""

    nominal_mass_kg: PositiveFloat | None = Field(
        None, description="mass the laws use in F = m u_z / (cθcφ); default: the plant's mass")
    thrust_min_n: NonNegativeFloat = 0.0
    thrust_max_n: PositiveFloat
    tilt_cos_min: Annotated[float, Field(gt=0, lt=1)]
    angle_max_rad: Annotated[float, Field(gt=0, lt=1.5)]
    u_z_min_mps2: PositiveFloat

    @model_validator(mode="after")
    def _thrust_range(self) -> "OuterLoop":
        if self.thrust_max_n <= self.thrust_min_n:
            raise PydanticCustomError(
                "thrust_range", "must exceed thrust_min_n = {lo}",
                {"field": "thrust_max_n", "value": self.thrust_max_n, "lo": self.thrust_min_n})
        return self


# --------------------------------------------------------------------------- ADRC

class HurwitzObserver(_Strict):
    """GPIO gains by matching (s + p)^r (s² + 2ζωn s + ωn²), eq. (10); ``p`` defaults to ωn."""

    tuning: Literal["hurwitz"] = "hurwitz"
    r: Annotated[int, Field(ge=1, le=3)] = 1
    zeta: HurwitzGain
    wn: HurwitzGain
    p: HurwitzGain | None = None


class BandwidthObserver(_Strict):
    """All-pole GPIO gains (s + ωo)^(2 + r)."""

    tuning: Literal["bandwidth"]
    r: Annotated[int, Field(ge=1, le=3)] = 1
    wo: HurwitzGain


Observer = Annotated[Union[HurwitzObserver, BandwidthObserver], Field(discriminator="tuning")]


def observer_gains(obs: HurwitzObserver | BandwidthObserver) -> list[float]:
    """The observer's λ0 … λ(r+1), computed by the core (eq. 10 or the bandwidth form)."""
    if isinstance(obs, BandwidthObserver):
        return [float(v) for v in core.gpio_gains_bandwidth(obs.r, obs.wo)]
    return [float(v) for v in core.gpio_gains_hurwitz(obs.r, obs.zeta, obs.wn, obs.p)]


class Observers(_Strict):
    """One GPIO per position axis (x, y, z) and per orientation error (ψ, θ, φ)."""

    x: Observer
    y: Observer
    z: Observer
    psi: Observer
    theta: Observer
    phi: Observer


class AdrcPosition(_Strict):
    """Gains of s² + k1 s + k0 for z, eq. (12), and for x and y, eq. (23)."""

    k0z: HurwitzGain
    k1z: HurwitzGain
    k0xy: HurwitzGain
    k1xy: HurwitzGain


class AdrcAttitude(_Strict):
    """Gains K0η, K1η of eq. (32) (same for ψ, θ, φ) and the |τ| limit."""

    k0: HurwitzGain
    k1: HurwitzGain
    tau_max_radps2: PositiveFloat


class AdrcController(_Strict):
    """Linear ADRC with GPIO observers for position (§2–§3) and orientation (§4)."""

    observer_method: Literal["euler", "rk4", "zoh"] = "euler"
    observer_init_from_state: bool = True
    observer: Observers
    position: AdrcPosition
    attitude: AdrcAttitude


# --------------------------------------------------------------------------- CT

class CtChannel(_Strict):
    """Continuous-twisting gains (§5), either from ``L`` or explicit k1 … k4."""

    L: PositiveFloat | None = None
    k1: PositiveFloat | None = None
    k2: PositiveFloat | None = None
    k3: PositiveFloat | None = None
    k4: PositiveFloat | None = None
    nu_max: PositiveFloat
    out_max: PositiveFloat

    @model_validator(mode="after")
    def _gains_given(self) -> "CtChannel":
        ks = (self.k1, self.k2, self.k3, self.k4)
        if self.L is None and any(k is None for k in ks):
            raise PydanticCustomError("ct_gains", "missing gains; allowed: give L, or all of k1, k2, k3, k4",
                                      {"field": "L", "value": None})
        return self

    def gains(self) -> dict:
        """Fields of ``qa_ct_params``; gains from L by the core (7 L^(2/3), 5 L^(1/2), 2.3 L, 1.1 L)."""
        base = core.ContinuousTwisting(L=self.L).gains if self.L is not None else (None,) * 4
        ks = [k if k is not None else b for k, b in zip((self.k1, self.k2, self.k3, self.k4), base)]
        return {"k1": ks[0], "k2": ks[1], "k3": ks[2], "k4": ks[3], "nu_max": self.nu_max,
                "out_max": self.out_max}


class CtController(_Strict):
    """Continuous twisting on position and orientation, σ̇ from the true state or a RED."""

    rate_source: Literal["true_state", "red"] = "red"  # σ̇ from the true state, or from a RED
    red_L_pos: PositiveFloat
    red_L_att: PositiveFloat
    position: CtChannel
    attitude: CtChannel


# --------------------------------------------------------------------------- PID

class PidGains(_Strict):
    """PID with derivative on measurement, PT1-filtered D, clamped I and output."""

    kp: NonNegativeFloat
    ki: NonNegativeFloat = 0.0
    kd: NonNegativeFloat = 0.0
    i_limit: NonNegativeFloat
    out_limit: PositiveFloat
    d_cutoff_hz: NonNegativeFloat = 0.0


class PidAttitude(_Strict):
    """Cascaded angle P → rate PID (a Betaflight-like angle mode)."""

    kp_angle: PositiveFloat
    rate_max_radps: PositiveFloat
    rate: PidGains


class PidController(_Strict):
    """PID baseline: one gain set for x, y, z (output m/s²) and one for ψ, θ, φ."""

    position: PidGains
    attitude: PidAttitude


class ControllerSpecs(_Strict):
    """The controllers a scenario defines (``adrc``, ``ct``, ``pid``)."""

    adrc: AdrcController | None = None
    ct: CtController | None = None
    pid: PidController | None = None


# --------------------------------------------------------------------------- run settings

class RunSettings(_Strict):
    """Fixed-step settings: plant step, controller period, duration, statistics window."""

    dt_s: PositiveFloat
    controller_period_s: PositiveFloat
    duration_s: PositiveFloat
    integrator: Literal["euler", "rk4"] = "euler"
    transient_s: NonNegativeFloat = 0.0
    log_every: Annotated[int, Field(ge=1, le=MAX_LOG_EVERY)] = 1
    controllers: Annotated[list[ControllerName], Field(min_length=1)]
    # GiB the logged signals of all runs may take; `simulate` refuses a longer run before
    # allocating (rows = duration_s / controller_period_s / log_every + 1, 58 signals × 8 B)
    memory_budget_gib: PositiveFloat = core.MEMORY_BUDGET_GIB

    @model_validator(mode="after")
    def _steps(self) -> "RunSettings":
        if self.dt_s > self.controller_period_s * (1 + _MULTIPLE_TOL):
            raise PydanticCustomError(
                "dt_period", "exceeds controller_period_s = {ts}; allowed: dt_s <= controller_period_s",
                {"field": "dt_s", "value": self.dt_s, "ts": self.controller_period_s})
        if not _multiple(self.controller_period_s, self.dt_s):
            raise PydanticCustomError(
                "period_multiple", "not an integer multiple of dt_s = {dt}",
                {"field": "controller_period_s", "value": self.controller_period_s, "dt": self.dt_s})
        if self.duration_s / self.controller_period_s > MAX_STEPS:
            raise PydanticCustomError(
                "too_long", "is more than {n} controller periods of {ts} s; the core counts steps in 32 bits",
                {"field": "duration_s", "value": self.duration_s, "n": f"{MAX_STEPS:.0e}",
                 "ts": self.controller_period_s})
        if not _multiple(self.duration_s, self.dt_s):
            raise PydanticCustomError(
                "duration_multiple", "not an integer multiple of dt_s = {dt}",
                {"field": "duration_s", "value": self.duration_s, "dt": self.dt_s})
        if not _multiple(self.duration_s, self.controller_period_s):
            raise PydanticCustomError(
                "duration_multiple", "not an integer multiple of controller_period_s = {ts}",
                {"field": "duration_s", "value": self.duration_s, "ts": self.controller_period_s})
        if self.transient_s >= self.duration_s:
            raise PydanticCustomError(
                "transient", "must be below duration_s = {d}",
                {"field": "transient_s", "value": self.transient_s, "d": self.duration_s})
        return self


class MetricSettings(_Strict):
    """Settings of the indices: RMS window T of eqs. (33)–(34) and the high-frequency measures."""

    rms_window_s: PositiveFloat = 1.0
    hf_cutoff_hz: PositiveFloat = 5.0
    settle_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.05


class Scenario(_Strict):
    """A whole scenario file."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    plant: Plant
    initial_state: InitialState = InitialState()
    reference: ReferenceSpec
    disturbances: Disturbances = Disturbances()
    outer_loop: OuterLoop
    controller: ControllerSpecs
    run: RunSettings
    metrics: MetricSettings = MetricSettings()

    @model_validator(mode="after")
    def _controllers_defined(self) -> "Scenario":
        if not isinstance(self.plant, PaperPlant):  # a rigid plant is read by FlightScenario
            raise PydanticCustomError("plant_model", "this table layout is for model = 'paper'",
                                      {"field": "plant.model", "value": self.plant.model})
        missing = [c for c in self.run.controllers if getattr(self.controller, c) is None]
        if missing:
            raise PydanticCustomError(
                "controller_undefined", "names {missing} without a [controller.<name>] section; defined: {have}",
                {"field": "run.controllers", "value": self.run.controllers, "missing": missing,
                 "have": self.defined_controllers()})
        return self

    def defined_controllers(self) -> list[str]:
        """Names of the controller sections present, in the order of :data:`CONTROLLERS`."""
        return [c for c in CONTROLLERS if getattr(self.controller, c) is not None]


# --------------------------------------------------------------------------- flight (§8)
#
# A scenario with ``plant.model = "rigid"`` is the flight experiment in silico
# (``flight_sim.h``): rigid body with rotors, Betaflight-like inner loop, motion capture,
# setpoint link, wind, and the shared outer ADRC loop. Its tables differ from the paper
# model's: ``inner_loop``, ``sensing``, ``wind`` and a flight ``outer_loop``. Fields of the
# inner loop, the stick map and the seeds may be left out: the core's documented
# defaults (Betaflight 4.4, ``qa_bf_params_default`` / ``qa_stick_map_default``) apply.

OptNonNeg = NonNegativeFloat | None
OptPos = PositiveFloat | None
OptNonNegVec3 = NonNegativeVec3 | None
Fraction = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]
Seed = Annotated[int, Field(ge=0, le=2**31 - 1)]


class FlightInitialState(_Strict):
    """Start: at rest, level, rotors at idle, at ``position_m`` with heading ``yaw_rad``."""

    position_m: Vec3
    yaw_rad: FiniteFloat = 0.0


class RateCurve(_Strict):
    """One axis of a Betaflight rate profile in the CLI's integer units (``qa_rate_curve``)."""

    rc_rate: NonNegativeFloat
    super_rate: NonNegativeFloat
    expo: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 0.0


class AxisRates(_Strict):
    """Rates of roll, pitch and yaw."""

    roll: RateCurve
    pitch: RateCurve
    yaw: RateCurve


class ThrustFromPlant(_Strict):
    """Throttle → thrust identified from the plant and mixer (``qa_flight_thrust_map_from_plant``)."""

    source: Literal["from_plant"]


class ThrustTable(_Strict):
    """A measured throttle (µs) → thrust (N) table, piecewise-linear, strictly increasing."""

    source: Literal["table"]
    us: Annotated[list[FiniteFloat], Field(min_length=2, max_length=lib.QA_STICK_TABLE_MAX)]
    thrust_n: Annotated[list[NonNegativeFloat], Field(min_length=2, max_length=lib.QA_STICK_TABLE_MAX)]

    @model_validator(mode="after")
    def _table(self) -> "ThrustTable":
        if len(self.us) != len(self.thrust_n):
            raise PydanticCustomError("table_len", "has {n} entries but us has {m}",
                                      {"field": "thrust_n", "value": self.thrust_n, "n": len(self.thrust_n),
                                       "m": len(self.us)})
        for key in ("us", "thrust_n"):
            if not strictly_increasing(getattr(self, key)):
                raise PydanticCustomError("increasing", "must be strictly increasing",
                                          {"field": key, "value": getattr(self, key)})
        return self


class ThrustCurve(_Strict):
    """The parametric curve F(t) = max_n (offset + (1 − offset) t)^gamma on the throttle fraction t."""

    source: Literal["curve"]
    max_n: PositiveFloat
    gamma: PositiveFloat
    offset: Fraction = 0.0


ThrustMap = Annotated[Union[ThrustFromPlant, ThrustTable, ThrustCurve], Field(discriminator="source")]


class StickCalibration(_Strict):
    """The stick map (``stick_map.h``): setpoints ↔ RC µs, shared by the simulator and the sender."""

    us_min: FiniteFloat | None = None
    us_mid: FiniteFloat | None = None
    us_max: FiniteFloat | None = None
    deadband_us: OptNonNeg = None
    yaw_deadband_us: OptNonNeg = None
    min_check_us: FiniteFloat | None = None
    rates_type: Literal["actual", "betaflight"] | None = None
    rates: AxisRates | None = None
    rate_limit_dps: OptNonNegVec3 = None
    angle_limit_deg: Annotated[float, Field(gt=0, lt=90, allow_inf_nan=False)] | None = None
    angle_from_rates: bool | None = None
    thrust: ThrustMap


class InnerLoop(_Strict):
    """The Betaflight-like angle-mode loop (``betaflight_like.h``), Betaflight units."""

    loop_hz: Annotated[float, Field(ge=100, le=100000, allow_inf_nan=False)]
    pid_p: OptNonNegVec3 = None
    pid_i: OptNonNegVec3 = None
    pid_d: OptNonNegVec3 = None
    pid_f_yaw: OptNonNeg = None
    angle_strength: OptPos = None
    angle_feedforward: OptNonNeg = None
    angle_ff_lpf_hz: OptPos = None
    angle_earth_ref: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] | None = None
    attitude_lpf_hz: OptNonNeg = None
    iterm_limit: OptNonNeg = None
    iterm_windup: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] | None = None
    iterm_relax: bool | None = None
    iterm_relax_cutoff_hz: OptPos = None
    iterm_relax_threshold_dps: OptPos = None
    pidsum_limit: OptPos = None
    pidsum_limit_yaw: OptPos = None
    gyro_lpf1_hz: OptNonNeg = None
    gyro_lpf2_hz: OptNonNeg = None
    dterm_lpf1_hz: OptNonNeg = None
    dterm_lpf2_hz: OptNonNeg = None
    rc_smoothing_hz: OptNonNeg = None
    motor_idle: Fraction | None = None
    motor_max: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] | None = None
    airmode: bool | None = None
    sticks: StickCalibration


class MocapSpec(_Strict):
    """Motion capture (``qa_mocap_params``): rate, latency, white noise, dropped frames."""

    rate_hz: PositiveFloat
    latency_s: NonNegativeFloat
    pos_noise_m: NonNegativeFloat
    ang_noise_rad: NonNegativeFloat
    drop_prob: Fraction
    seed: Seed | None = None


class LinkSpec(_Strict):
    """The setpoint link (``qa_link_params``): delay latency + U[0, jitter), loss."""

    latency_s: NonNegativeFloat
    jitter_s: NonNegativeFloat
    loss_prob: Fraction
    seed: Seed | None = None


class Sensing(_Strict):
    """Pose measurement and the setpoint link."""

    mocap: MocapSpec
    link: LinkSpec


class FanTable(_Strict):
    """Air speed against distance along the fan's axis (Table 1 of the paper)."""

    distance_m: Annotated[list[PositiveFloat], Field(min_length=1, max_length=lib.QA_WIND_TABLE_MAX)]
    speed_mps: Annotated[list[NonNegativeFloat], Field(min_length=1, max_length=lib.QA_WIND_TABLE_MAX)]

    @model_validator(mode="after")
    def _table(self) -> "FanTable":
        if len(self.distance_m) != len(self.speed_mps):
            raise PydanticCustomError("table_len", "has {n} entries but distance_m has {m}",
                                      {"field": "speed_mps", "value": self.speed_mps, "n": len(self.speed_mps),
                                       "m": len(self.distance_m)})
        if not strictly_increasing(self.distance_m):
            raise PydanticCustomError("increasing", "must be strictly increasing",
                                      {"field": "distance_m", "value": self.distance_m})
        return self


class FanCone(_Strict):
    """The jet's widening cone: radius r(d) = radius_m + spread (d − ref_distance_m)."""

    radius_m: PositiveFloat
    ref_distance_m: NonNegativeFloat
    spread: NonNegativeFloat
    edge: Annotated[float, Field(gt=0, le=2, allow_inf_nan=False)]


class Fan(_Strict):
    """A fan at a fixed point blowing along ``axis`` (``wind.h``)."""

    enabled: bool = True
    position_m: Vec3
    axis: Vec3
    table: FanTable
    beyond: Literal["taper", "zero"] = "taper"
    taper_m: PositiveFloat
    cone: FanCone

    @model_validator(mode="after")
    def _axis(self) -> "Fan":
        if not any(abs(a) > 0 for a in self.axis):
            raise PydanticCustomError("axis_zero", "must not be the zero vector",
                                      {"field": "axis", "value": self.axis})
        return self


class Turbulence(_Strict):
    """First-order Gauss–Markov turbulence: std = sigma_mps + intensity · local fan speed."""

    sigma_mps: NonNegativeVec3 = [0.0, 0.0, 0.0]
    intensity: NonNegativeFloat = 0.0
    tau_s: PositiveFloat


class WindSpec(_Strict):
    """Air velocity field: optional fan, uniform wind, optional turbulence."""

    fan: Fan | None = None
    uniform_mps: Vec3 = [0.0, 0.0, 0.0]
    turbulence: Turbulence | None = None
    seed: Seed | None = None

    def active(self) -> bool:
        """Whether any wind blows (fan on, uniform wind or turbulence)."""
        fan = self.fan is not None and self.fan.enabled
        turb = self.turbulence is not None and (any(self.turbulence.sigma_mps) or self.turbulence.intensity > 0)
        return fan or any(self.uniform_mps) or bool(turb)


class PositionObservers(_Strict):
    """One GPIO per position axis (x, y, z); the attitude is Betaflight's."""

    x: Observer
    y: Observer
    z: Observer


class Heading(_Strict):
    """Yaw: r* = clamp(ψ̇* + k_psi_per_s · wrap(ψ* − ψ), ±yaw_rate_max_radps) (a body-rate stick)."""

    k_psi_per_s: NonNegativeFloat
    yaw_rate_max_radps: PositiveFloat


class FlightOuterLoop(_Strict):
    """The outer ADRC loop of the experiment (on the PC): period, observers, gains, limits."""

    period_s: PositiveFloat
    mass_kg: PositiveFloat = Field(description="the mass the controller uses (the plant's may differ)")
    observer_method: Literal["euler", "rk4", "zoh"]
    observer_init_from_state: bool = True
    observer: PositionObservers
    gains: AdrcPosition
    heading: Heading
    thrust_min_n: NonNegativeFloat | None = Field(
        None, description="default: F at throttle min_check, from the stick map")
    thrust_max_n: PositiveFloat | None = Field(
        None, description="default: 0.8 × F at full throttle, from the stick map")
    tilt_cos_min: Annotated[float, Field(gt=0, lt=1)]
    angle_max_rad: Annotated[float, Field(gt=0, lt=1.5)]
    u_z_min_mps2: PositiveFloat

    @model_validator(mode="after")
    def _thrust_range(self) -> "FlightOuterLoop":
        if self.thrust_max_n is not None and self.thrust_min_n is not None and self.thrust_max_n <= self.thrust_min_n:
            raise PydanticCustomError(
                "thrust_range", "must exceed thrust_min_n = {lo}",
                {"field": "thrust_max_n", "value": self.thrust_max_n, "lo": self.thrust_min_n})
        return self


class FlightRun(_Strict):
    """Duration and logging of a flight run; ``compare_without_wind`` also runs the no-wind twin."""

    duration_s: PositiveFloat
    transient_s: NonNegativeFloat = 0.0
    log_every: Annotated[int, Field(ge=1, le=MAX_LOG_EVERY)] = 1
    compare_without_wind: bool = False
    #: largest memory the run's logged signals may take (GiB); above it the run is refused
    memory_budget_gib: PositiveFloat = core.MEMORY_BUDGET_GIB


class FlightScenario(_Strict):
    """A whole flight scenario file (``plant.model = "rigid"``)."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    plant: Plant
    initial_state: FlightInitialState
    reference: ReferenceSpec
    inner_loop: InnerLoop
    sensing: Sensing
    wind: WindSpec = WindSpec()
    outer_loop: FlightOuterLoop
    run: FlightRun
    metrics: MetricSettings = MetricSettings()

    @model_validator(mode="after")
    def _consistent(self) -> "FlightScenario":
        if not isinstance(self.plant, RigidPlant):
            raise PydanticCustomError("plant_model", "this table layout is for model = 'rigid'",
                                      {"field": "plant.model", "value": self.plant.model})
        dt, ts, run = 1.0 / self.inner_loop.loop_hz, self.outer_loop.period_s, self.run
        if not _multiple(ts, dt):
            raise PydanticCustomError(
                "period_multiple", "not an integer multiple of the inner-loop step 1/loop_hz = {dt} s",
                {"field": "outer_loop.period_s", "value": ts, "dt": f"{dt:g}"})
        if run.duration_s / dt > MAX_STEPS:
            raise PydanticCustomError(
                "too_long", "is more than {n} inner-loop steps of {dt} s; the core counts steps in 32 bits",
                {"field": "run.duration_s", "value": run.duration_s, "n": f"{MAX_STEPS:.0e}", "dt": f"{dt:g}"})
        if not _multiple(run.duration_s, ts):
            raise PydanticCustomError(
                "duration_multiple", "not an integer multiple of outer_loop.period_s = {ts}",
                {"field": "run.duration_s", "value": run.duration_s, "ts": ts})
        if run.transient_s >= run.duration_s:
            raise PydanticCustomError(
                "transient", "must be below duration_s = {d}",
                {"field": "run.transient_s", "value": run.transient_s, "d": run.duration_s})
        if self.plant.ground_z_m is not None and self.initial_state.position_m[2] < self.plant.ground_z_m:
            raise PydanticCustomError(
                "below_floor", "starts below the floor plant.ground_z_m = {z}",
                {"field": "initial_state.position_m", "value": self.initial_state.position_m,
                 "z": self.plant.ground_z_m})
        if run.compare_without_wind and not self.wind.active():
            raise PydanticCustomError(
                "no_wind", "needs a wind to compare against (wind.fan enabled, uniform_mps or turbulence)",
                {"field": "run.compare_without_wind", "value": True})
        return self

    def defined_controllers(self) -> list[str]:
        """The flight chain runs the outer ADRC loop only."""
        return ["adrc"]


def is_flight(scn: Any) -> bool:
    """Whether ``scn`` is a flight scenario (rigid plant)."""
    return isinstance(scn, FlightScenario)


# --------------------------------------------------------------------------- loading

_fmt_value = format_value


def parse_overrides(items: Sequence[str]) -> list[tuple[list[str], Any]]:
    """Parse ``a.b.c=value`` strings; the value is read as TOML, else taken as a string.

    Parameters
    ----------
    items : sequence of str
        Override strings, e.g. ``run.duration_s=3`` or ``controller.adrc.observer.z.wn=40``.

    Returns
    -------
    list of (path, value)

    Raises
    ------
    ScenarioError
        An item without ``=`` or with an empty key.
    """
    out, problems = [], []
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        shown = format_value(item)
        if not sep or not key or any(not p for p in key.split(".")):
            problems.append(f"--set {shown}: expected KEY=VALUE with a dotted key, e.g. run.duration_s=3")
            continue
        if not all(_BARE_PART.match(p) for p in key.split(".")):
            problems.append(f"--set {shown}: each part of the key may use only letters, digits, '_' and '-'")
            continue
        if any(c in raw for c in "\n\r"):
            problems.append(f"--set {shown}: the value must be on one line")
            continue
        try:
            value = parse_toml_text(f"v = {raw.strip()}")["v"]
        except TomlSyntaxError:
            value = raw.strip()
        except ValueError as exc:  # nested too deeply, an integer beyond 4300 digits
            problems.append(f"--set {key[:80]}: {exc}")
            continue
        path = key.split(".")
        if len(path) + nesting_depth(value) > MAX_NESTING:
            problems.append(f"--set {key[:60]}: nested too deeply (more than {MAX_NESTING} levels of keys, "
                            f"tables and arrays)")
            continue
        out.append((path, value))
    if problems:
        raise ScenarioError(problems, "overrides")
    return out


def _shown_key(path: Sequence[str]) -> str:
    """A dotted key for a message, each part cut to 24 characters."""
    return ".".join(p if len(p) <= 24 else p[:21] + "..." for p in path)


def _index(part: str, n: int) -> int | None:
    """``part`` as an index into a list of ``n`` entries, or None."""
    if part.isascii() and part.isdigit() and len(part) <= 9 and int(part) < n:
        return int(part)
    return None


def apply_overrides(data: dict, overrides: Sequence[tuple[list[str], Any]]) -> dict:
    """Set each override in the raw scenario mapping (tables created as needed).

    Integer path parts index lists (``reference.segments.0.amp_m=[1, 1, 0.5]``).

    Raises
    ------
    ScenarioError
        A path that walks through a value that is neither a table nor a list.
    """
    problems = []
    for path, value in overrides:
        node: Any = data
        ok = True
        shown = _shown_key(path)
        for i, part in enumerate(path[:-1]):
            if isinstance(node, list):
                if _index(part, len(node)) is None:
                    problems.append(f"--set {shown}: {_shown_key(path[:i + 1])} must index the list of "
                                    f"{len(node)} entries (0 … {len(node) - 1})")
                    ok = False
                    break
                node = node[int(part)]
            elif isinstance(node, dict):
                node = node.setdefault(part, {})
            else:
                problems.append(f"--set {shown}: {_shown_key(path[:i])} = {_fmt_value(node)} is not a table")
                ok = False
                break
        if not ok:
            continue
        last = path[-1]
        if isinstance(node, list):
            if _index(last, len(node)) is None:
                problems.append(f"--set {shown}: index must be 0 … {len(node) - 1}" if node else
                                f"--set {shown}: {_shown_key(path[:-1])} is an empty list")
                continue
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            problems.append(f"--set {shown}: {_shown_key(path[:-1])} = {_fmt_value(node)} is not a table")
    if problems:
        raise ScenarioError(problems, "overrides")
    return data


def _deep_merge(base: dict, over: Mapping) -> dict:
    """Tables merge key by key; every other value (arrays included) replaces the base's."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def _read_toml(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """Read a scenario file, resolving ``extends = "other.toml"`` (relative to the file)."""
    data = read_toml_file(path, ScenarioError)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ScenarioError([f"extends = {_fmt_value(parent)}: must be a file name (string)"], str(path))
    ppath = (path.parent / parent).resolve()
    if ppath in seen:
        raise ScenarioError([f"extends = {_fmt_value(parent)}: circular extension"], str(path))
    if len(seen) >= MAX_EXTENDS:
        raise ScenarioError([f"extends = {_fmt_value(parent)}: more than {MAX_EXTENDS} files extend each other"],
                            str(path))
    return _deep_merge(_read_toml(ppath, seen + (path.resolve(),)), data)


def _scenario_class(data: Mapping[str, Any]) -> type[BaseModel]:
    """The top-level model for a raw scenario: :class:`FlightScenario` for a rigid plant."""
    plant = data.get("plant") if isinstance(data, Mapping) else None
    return FlightScenario if isinstance(plant, Mapping) and plant.get("model") == "rigid" else Scenario


def validate_scenario(data: Mapping[str, Any], source: str = "") -> Scenario | FlightScenario:
    """Validate a raw scenario mapping.

    ``plant.model`` selects the layout: "paper" → :class:`Scenario`, "rigid" →
    :class:`FlightScenario`.

    Parameters
    ----------
    data : mapping
        The scenario as read from TOML (after ``extends`` and overrides).
    source : str
        Origin used in error messages.

    Returns
    -------
    Scenario or FlightScenario

    Raises
    ------
    ScenarioError
        With one line per problem.
    """
    cls = _scenario_class(data)
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(validation_problems(exc, data, cls, "the scenario reference"), source) from None


def load_scenario(path: str | Path, overrides: Sequence[str] = (), check: bool = True) -> Scenario | FlightScenario:
    """Read, override, validate and (by default) check a scenario against the core.

    Parameters
    ----------
    path : str or path-like
        The TOML file.
    overrides : sequence of str
        ``a.b.c=value`` items applied before validation (values parsed as TOML).
    check : bool
        Also run :func:`check_with_core` for every defined controller.

    Returns
    -------
    Scenario or FlightScenario

    Raises
    ------
    ScenarioError
        Unreadable file, TOML syntax, a bad override, a field that does not validate, or
        a configuration the core refuses.
    """
    path = Path(path)
    data = _read_toml(path)
    data.setdefault("name", path.stem)
    data = apply_overrides(data, parse_overrides(overrides))
    scn = validate_scenario(data, str(path))
    if check:
        check_with_core(scn, source=str(path))
    return scn


# --------------------------------------------------------------------------- to the core

def _dist(d: Disturbance) -> dict:
    n = lib.QA_DIST_SINES
    pad = lambda xs: xs + [0.0] * (n - len(xs))  # noqa: E731
    return {"constant": d.constant, "slope": d.slope, "drag": d.drag,
            "amp": pad([s.amp for s in d.sines]), "freq": pad([s.freq_radps for s in d.sines]),
            "phase": pad([s.phase_rad for s in d.sines])}


def _plant(scn: Scenario) -> dict:
    p = scn.plant
    ds = scn.disturbances
    return {"mass_kg": p.mass_kg, "ixx": p.inertia_kgm2.xx, "iyy": p.inertia_kgm2.yy, "izz": p.inertia_kgm2.zz,
            "g": p.g_mps2, "gyroscopic": int(p.gyroscopic),
            "dist": [_dist(getattr(ds, c)) for c in ("x", "y", "z", "psi", "theta", "phi")]}


def _pid(g: PidGains) -> dict:
    return g.model_dump()


def core_config(scn: Scenario, outer: str, attitude: str | None = None) -> dict:
    """The core configuration dict (``qa_sim_config`` fields) for one controller.

    Every defined controller's parameters are filled; ``outer`` and ``attitude`` select
    the laws that run (a controller name selects both).

    Parameters
    ----------
    scn : Scenario
        A validated scenario.
    outer : {"adrc", "ct", "pid"}
        Outer (position) law.
    attitude : {"adrc", "ct", "pid"}, optional
        Attitude law; defaults to ``outer``.

    Returns
    -------
    dict
        Accepted by :func:`quadadrc.core.simulate`.
    """
    if isinstance(scn, FlightScenario):
        raise ScenarioError([f"plant.model = 'rigid': scenario {scn.name!r} is a flight scenario; "
                             "use flight_config()"])
    attitude = outer if attitude is None else attitude
    for which, name in (("outer", outer), ("attitude", attitude)):
        if name not in CONTROLLERS:
            raise ScenarioError([f"{which} = {name!r}: unknown controller; allowed: {', '.join(CONTROLLERS)}"])
        if getattr(scn.controller, name) is None:
            raise ScenarioError([f"controller.{name}: not defined in scenario {scn.name!r}; "
                                 f"defined: {', '.join(scn.defined_controllers())}"])
    ol, run, s0 = scn.outer_loop, scn.run, scn.initial_state
    mass = ol.nominal_mass_kg if ol.nominal_mass_kg is not None else scn.plant.mass_kg
    adrc, ct, pid = scn.controller.adrc, scn.controller.ct, scn.controller.pid
    # The core's z / xy parameter structs hold the shared limits and the ADRC gains; when
    # ADRC is not defined the gains are unused by the running laws and set to 1.
    kz = (adrc.position.k0z, adrc.position.k1z) if adrc else (1.0, 1.0)
    kxy = (adrc.position.k0xy, adrc.position.k1xy) if adrc else (1.0, 1.0)
    cfg: dict[str, Any] = {
        "plant": _plant(scn),
        "reference": [seg.core() for seg in scn.reference.segments],
        "x0": s0.position_m + s0.angles_rad + s0.velocity_mps + s0.rates_radps,
        "dt_s": run.dt_s, "duration_s": run.duration_s,
        "integrator": run.integrator, "transient_s": run.transient_s, "log_every": run.log_every,
        "outer": outer, "attitude": attitude,
        "outer_loop": {
            "period_s": run.controller_period_s, "g": scn.plant.g_mps2,
            "z": {"mass_kg": mass, "k0z": kz[0], "k1z": kz[1], "thrust_min_n": ol.thrust_min_n,
                  "thrust_max_n": ol.thrust_max_n, "tilt_cos_min": ol.tilt_cos_min},
            "xy": {"k0": [kxy[0]] * 2, "k1": [kxy[1]] * 2, "angle_max_rad": ol.angle_max_rad,
                   "u_z_min": ol.u_z_min_mps2},
        },
    }
    if adrc:
        o = adrc.observer
        obs = lambda m: {"r": m.r, "lambda": observer_gains(m)}  # noqa: E731
        cfg["outer_loop"].update({"observer_method": adrc.observer_method, "obs": [obs(o.x), obs(o.y), obs(o.z)]})
        cfg.update({
            "obs_att": [obs(o.psi), obs(o.theta), obs(o.phi)],
            "att": [{"k0": adrc.attitude.k0, "k1": adrc.attitude.k1,
                     "tau_max": adrc.attitude.tau_max_radps2}] * 3,
            "observer_init_from_state": int(adrc.observer_init_from_state),
        })
    if ct:
        cfg.update({"ct_pos": [ct.position.gains()] * 3, "ct_att": [ct.attitude.gains()] * 3,
                    "ct_rate_source": {"true_state": "true", "red": "red"}[ct.rate_source], "red_L_pos": ct.red_L_pos, "red_L_att": ct.red_L_att})
    if pid:
        a = pid.attitude
        cfg.update({"pid_pos": [_pid(pid.position)] * 3,
                    "pid_att": [{"kp_angle": a.kp_angle, "rate_max": a.rate_max_radps, "rate": _pid(a.rate)}] * 3})
    return cfg


def check_with_core(scn: Scenario, controllers: Sequence[str] | None = None, source: str = "") -> None:
    """Ask the core to accept every part of the scenario; report refusals with the field path.

    Checks the plant, the reference, each observer (gains and their discretization at the
    controller period), the CT and PID gains, then each controller's whole configuration.

    Raises
    ------
    ScenarioError
        One line per refusal, naming the scenario field and the core's reason.
    """
    if isinstance(scn, FlightScenario):
        check_flight_with_core(scn, source=source)
        return
    problems: list[str] = []

    def attempt(where: str, fn, *args, **kw):
        try:
            return fn(*args, **kw)
        except (core.CoreError, core.ConfigError) as exc:
            problems.append(f"{where}: refused by the core: {exc}")
            return None

    attempt("plant", core.PaperPlant, _plant(scn))
    attempt("reference", core.Reference, [s.core() for s in scn.reference.segments])
    ts = scn.run.controller_period_s
    adrc, ct, pid = scn.controller.adrc, scn.controller.ct, scn.controller.pid
    if adrc:
        for axis in ("x", "y", "z", "psi", "theta", "phi"):
            obs = getattr(adrc.observer, axis)
            lam = attempt(f"controller.adrc.observer.{axis}", observer_gains, obs)
            if lam is not None:
                try:
                    core.GPIO(lam, ts, adrc.observer_method)
                except core.CoreError as exc:
                    problems.append(_observer_refusal(f"controller.adrc.observer.{axis}", obs, exc,
                                                      f"run.controller_period_s = {ts:g}",
                                                      f"controller.adrc.observer_method = {adrc.observer_method!r}"))
    if ct:
        for part in ("position", "attitude"):
            ch = getattr(ct, part)
            g = attempt(f"controller.ct.{part}", ch.gains)
            if g is not None:
                attempt(f"controller.ct.{part}", core.ContinuousTwisting, None, **g)
    if pid:
        attempt("controller.pid.position", core.Pid, **_pid(pid.position))
        attempt("controller.pid.attitude.rate", core.Pid, **_pid(pid.attitude.rate))
    if not problems:
        for name in controllers if controllers is not None else scn.defined_controllers():
            try:
                core.check(lib.qa_sim_check(core.new_sim_config(core_config(scn, name))), "simulation configuration")
            except (core.CoreError, core.ConfigError) as exc:
                problems.append(f"controller.{name}: refused by the core: {exc}")
            except ScenarioError as exc:
                problems.extend(exc.problems)
    if problems:
        raise ScenarioError(problems, source)


def _observer_refusal(where: str, obs: Any, exc: core.CoreError, period: str, method: str) -> str:
    """One line for an observer the core refuses, naming the scenario's fields."""
    if isinstance(obs, BandwidthObserver):
        design = f"{where}.wo = {obs.wo:g}"
    else:
        design = f"{where}.wn = {obs.wn:g}"
    if exc.code == lib.QA_ERR_UNSTABLE:
        return (f"{design}: refused by the core: the discretized observer is unstable at {period} with {method}; "
                f"lower the observer "
                f"bandwidth, shorten the period or use a method that maps poles exactly (zoh)")
    return f"{where}: refused by the core: {exc.reason}"


# --------------------------------------------------------------------------- flight to the core

def _given(model: BaseModel, keys: Iterable[str]) -> dict:
    """Fields of ``model`` that are set (not None), bools as ints, by their own names."""
    out = {}
    for k in keys:
        v = getattr(model, k)
        if v is not None:
            out[k] = int(v) if isinstance(v, bool) else v
    return out


_BF_KEYS = ("loop_hz", "pid_p", "pid_i", "pid_d", "pid_f_yaw", "angle_strength", "angle_feedforward",
            "angle_ff_lpf_hz", "angle_earth_ref", "attitude_lpf_hz", "iterm_limit", "iterm_windup", "iterm_relax",
            "iterm_relax_cutoff_hz", "iterm_relax_threshold_dps", "pidsum_limit", "pidsum_limit_yaw",
            "gyro_lpf1_hz", "gyro_lpf2_hz", "dterm_lpf1_hz", "dterm_lpf2_hz", "rc_smoothing_hz", "motor_idle",
            "motor_max", "airmode")
_STICK_KEYS = ("us_min", "us_mid", "us_max", "deadband_us", "yaw_deadband_us", "min_check_us", "rate_limit_dps",
               "angle_limit_deg", "angle_from_rates")


def _sticks(st: StickCalibration) -> tuple[dict, str]:
    """``qa_stick_map`` fields and the binding's ``thrust_map`` mode."""
    d = _given(st, _STICK_KEYS)
    if st.rates_type is not None:
        d["rates_type"] = {"actual": lib.QA_RATES_ACTUAL, "betaflight": lib.QA_RATES_BETAFLIGHT}[st.rates_type]
    if st.rates is not None:
        d["rates"] = [st.rates.roll.model_dump(), st.rates.pitch.model_dump(), st.rates.yaw.model_dump()]
    th = st.thrust
    if isinstance(th, ThrustTable):
        d.update(thrust_table_len=len(th.us), thrust_table_us=th.us, thrust_table_n=th.thrust_n)
        return d, "as_given"
    if isinstance(th, ThrustCurve):
        d.update(thrust_table_len=0, thrust_max_n=th.max_n, thrust_gamma=th.gamma, thrust_offset=th.offset)
        return d, "as_given"
    return d, "from_plant"


def _wind(w: WindSpec, enabled: bool) -> dict:
    """``qa_wind_params`` fields; ``enabled=False`` gives still air (the no-wind twin)."""
    d: dict[str, Any] = {"fan_enabled": 0}
    if w.seed is not None:
        d["seed"] = w.seed
    if w.fan is not None:
        f = w.fan
        d.update(fan_enabled=int(f.enabled and enabled), fan_pos_m=f.position_m, fan_axis=f.axis,
                 table_len=len(f.table.distance_m), table_dist_m=f.table.distance_m,
                 table_speed_mps=f.table.speed_mps, beyond={"zero": 0, "taper": 1}[f.beyond],
                 taper_m=f.taper_m, cone_radius_m=f.cone.radius_m, cone_ref_dist_m=f.cone.ref_distance_m,
                 cone_spread=f.cone.spread, cone_edge=f.cone.edge)
    d["uniform_mps"] = list(w.uniform_mps) if enabled else [0.0, 0.0, 0.0]
    if w.turbulence is not None:
        t = w.turbulence
        d.update(turb_sigma_mps=list(t.sigma_mps) if enabled else [0.0] * 3,
                 turb_intensity=t.intensity if enabled else 0.0, turb_tau_s=t.tau_s)
    return d


def _stick_thrust(sticks_fields: Mapping[str, Any], us_key: str, fraction: float) -> float:
    """F (N) the stick map gives at ``min_check_us`` or ``us_max`` (an as-given thrust map)."""
    from quadadrc._core import ffi

    m = ffi.new("qa_stick_map *")
    lib.qa_stick_map_default(m)
    core.fill_struct(m, dict(sticks_fields), "inner_loop.sticks")
    return fraction * lib.qa_stick_us_to_thrust(m, getattr(m, us_key), ffi.NULL)


def flight_config(scn: FlightScenario, wind: bool = True) -> dict:
    """The flight configuration (fields of ``qa_flight_config``) for :func:`quadadrc.flight.new_flight_config`.

    Parameters
    ----------
    scn : FlightScenario
        A validated flight scenario.
    wind : bool
        False: the no-wind twin (fan off, no uniform wind, no turbulence; all else equal).

    Returns
    -------
    dict
    """
    if not isinstance(scn, FlightScenario):
        raise ScenarioError([f"plant.model = {scn.plant.model!r}: not a flight scenario; use core_config()"])
    p, il, ol, run = scn.plant, scn.inner_loop, scn.outer_loop, scn.run
    sticks, mode = _sticks(il.sticks)
    bf = _given(il, _BF_KEYS)
    bf["sticks"] = sticks
    obs = lambda m: {"r": m.r, "lambda": observer_gains(m)}  # noqa: E731
    z = {"mass_kg": ol.mass_kg, "k0z": ol.gains.k0z, "k1z": ol.gains.k1z, "tilt_cos_min": ol.tilt_cos_min}
    if ol.thrust_min_n is not None:
        z["thrust_min_n"] = ol.thrust_min_n
    elif mode == "as_given":
        z["thrust_min_n"] = _stick_thrust(sticks, "min_check_us", 1.0)
    if ol.thrust_max_n is not None:
        z["thrust_max_n"] = ol.thrust_max_n
    elif mode == "as_given":
        z["thrust_max_n"] = _stick_thrust(sticks, "us_max", 0.8)
    mocap = scn.sensing.mocap.model_dump(exclude_none=True)
    link = scn.sensing.link.model_dump(exclude_none=True)
    return {
        "thrust_map": mode,
        "body": {"mass_kg": p.mass_kg, "inertia_kgm2": p.inertia_kgm2.matrix(), "arm_m": p.arm_m,
                 "frame": p.frame, "k_thrust": p.k_thrust, "c_yaw": p.c_yaw, "spin_dir": list(p.spin_dir),
                 "motor_tau_s": p.motor_tau_s, "omega_min_rad_s": p.omega_min_rad_s,
                 "omega_max_rad_s": p.omega_max_rad_s, "drag_lin": p.drag_lin, "drag_quad": p.drag_quad,
                 "drag_rot": p.drag_rot},
        "body_method": p.integrator,
        "pos0_m": list(scn.initial_state.position_m), "yaw0_rad": scn.initial_state.yaw_rad,
        "ground_enabled": int(p.ground_z_m is not None),
        **({"ground_z_m": p.ground_z_m} if p.ground_z_m is not None else {}),
        "wind": _wind(scn.wind, wind),
        "bf": bf, "mocap": mocap, "link": link,
        "reference": [seg.core() for seg in scn.reference.segments],
        "duration_s": run.duration_s, "transient_s": run.transient_s, "log_every": run.log_every,
        "outer_loop": {
            "period_s": ol.period_s,
            "z": z,
            "xy": {"k0": [ol.gains.k0xy] * 2, "k1": [ol.gains.k1xy] * 2, "angle_max_rad": ol.angle_max_rad,
                   "u_z_min": ol.u_z_min_mps2},
            "observer_method": ol.observer_method,
            "obs": [obs(ol.observer.x), obs(ol.observer.y), obs(ol.observer.z)],
            "k_psi": ol.heading.k_psi_per_s, "yaw_rate_max": ol.heading.yaw_rate_max_radps,
        },
        "observer_init_from_state": int(ol.observer_init_from_state),
    }


#: Run names of a flight scenario's variants (also their output directories).
WIND_RUN, NO_WIND_RUN = "wind", "no_wind"


def flight_variants(scn: FlightScenario) -> dict[str, dict]:
    """The runs a flight scenario asks for: name → :func:`flight_config`.

    A scenario with wind runs ``"wind"`` and, with ``run.compare_without_wind = true``,
    also its no-wind twin ``"no_wind"`` (same everything, still air); one without wind
    runs ``"no_wind"``.
    """
    if not scn.wind.active():
        return {NO_WIND_RUN: flight_config(scn, wind=False)}
    runs = {WIND_RUN: flight_config(scn, wind=True)}
    if scn.run.compare_without_wind:
        runs[NO_WIND_RUN] = flight_config(scn, wind=False)
    return runs


#: Sections of ``qa_flight_config`` and the scenario tables whose fields they hold (same names).
_FLIGHT_SECTIONS = {"body": "plant", "bf": "inner_loop"}


#: ``qa_stick_map`` fields whose scenario names differ (``inner_loop.sticks.thrust.*``).
_STICK_NAMES = {"thrust_table_us": "thrust.us", "thrust_table_n": "thrust.thrust_n", "thrust_max_n": "thrust.max_n",
                "thrust_gamma": "thrust.gamma", "thrust_offset": "thrust.offset", "thrust_table_len": "thrust"}


def _culprits(fields: Mapping[str, Any], sections: Sequence[str], accepts) -> list[str]:
    """``field = value`` of the scenario fields that alone, on the core's defaults, make
    the core refuse.

    For a section the core refuses as a whole (the rigid body, the Betaflight-like
    loop, the thrust map identified from both), each given field (each field of the
    stick map, one level down) is tried by itself on ``qa_flight_config_default``; those
    refused are named, e.g. ``inner_loop.pid_p = [...]``. Empty when only a combination
    is refused.
    """
    from quadadrc.flight import new_flight_config

    def refused(section: str, table: Mapping[str, Any]) -> bool:
        try:
            return not accepts(new_flight_config({"thrust_map": fields.get("thrust_map", "from_plant"),
                                                  section: table}))
        except (core.CoreError, core.ConfigError):
            return True

    names = []
    for section in sections:
        for key, value in (fields.get(section) or {}).items():
            where = f"{_FLIGHT_SECTIONS[section]}.{key}"
            if key == "sticks" and isinstance(value, Mapping):
                inner = [k for k, v in value.items() if k != "thrust_table_len" and refused(section, {key: {
                    k: v, **({"thrust_table_len": value["thrust_table_len"]} if k.startswith("thrust_table") else {})}})]
                names += [f"{where}.{_STICK_NAMES.get(k, k)} = {format_value(value[k])}" for k in inner]
                if not inner and refused(section, {key: value}):
                    names.append(where)
            elif refused(section, {key: value}):
                names.append(f"{where} = {format_value(value)}")
    return names


def check_flight_with_core(scn: FlightScenario, source: str = "") -> None:
    """Ask the core to accept every part of a flight scenario; refusals name the field.

    Checks the rigid body, the reference, the inner loop and its stick map, motion
    capture, the link (and that its packets in flight fit the queue), the wind, each
    observer at the outer period, the z and x–y laws, the thrust limit against the stick
    map, then the whole ``qa_flight_check``.

    Raises
    ------
    ScenarioError
        One line per refusal, naming the scenario field and the core's reason.
    """
    from quadadrc._core import ffi
    from quadadrc.flight import new_flight_config

    problems: list[str] = []

    def refuse(where: str, exc: Exception) -> None:
        problems.append(f"{where}: refused by the core: {getattr(exc, 'reason', None) or exc}")

    fields = flight_config(scn)
    try:
        c = new_flight_config(fields)
    except (core.CoreError, core.ConfigError) as exc:
        # the thrust map from the plant needs a valid body and mixer
        blamed = _culprits(fields, ("body", "bf"), lambda cfg: True)
        if not blamed or not isinstance(exc, core.CoreError):
            refuse("plant" if "body" in str(exc) else "inner_loop", exc)
        for name in blamed:
            refuse(name, exc)
        raise ScenarioError(problems, source) from None

    def status(where: str, code: int, what: str, sections: tuple = (), accepts=None) -> None:
        try:
            core.check(code, what)
        except core.CoreError as exc:
            blamed = _culprits(fields, sections, accepts) if sections else []
            for name in blamed or [where]:
                refuse(name, exc)

    def body_ok(cfg) -> bool:
        return lib.qa_rigid_params_init(ffi.new("qa_rigid_params *", cfg.body)) == lib.QA_OK

    def bf_ok(cfg) -> bool:
        return lib.qa_bf_init(ffi.new("qa_bf *"), ffi.addressof(cfg, "bf")) == lib.QA_OK

    body = ffi.new("qa_rigid_params *", c.body)
    status("plant", lib.qa_rigid_params_init(body), "rigid body", ("body",), body_ok)
    try:
        core.Reference([s.core() for s in scn.reference.segments])
    except (core.CoreError, core.ConfigError) as exc:
        refuse("reference", exc)
    status("inner_loop.sticks", lib.qa_stick_map_validate(ffi.addressof(c.bf, "sticks")), "stick map")
    status("inner_loop", lib.qa_bf_init(ffi.new("qa_bf *"), ffi.addressof(c, "bf")), "Betaflight-like loop",
           ("bf",), bf_ok)
    mo = scn.sensing.mocap
    if mo.latency_s * mo.rate_hz > lib.QA_MOCAP_RING - 2:
        problems.append(f"sensing.mocap.latency_s = {mo.latency_s!r}: refused by the core: holds more than "
                        f"{lib.QA_MOCAP_RING - 2} frames (its ring) at rate_hz = {mo.rate_hz:g}; allowed: latency_s <= "
                        f"{(lib.QA_MOCAP_RING - 2) / mo.rate_hz:g} s")
    else:
        status("sensing.mocap", lib.qa_mocap_check(ffi.addressof(c, "mocap")), "motion capture")
    status("sensing.link", lib.qa_link_check(ffi.addressof(c, "link")), "link")
    ln = scn.sensing.link
    if (ln.latency_s + ln.jitter_s) / scn.outer_loop.period_s > lib.QA_LINK_QUEUE - 2:
        problems.append(f"sensing.link.latency_s = {ln.latency_s!r}: latency + jitter holds more than "
                        f"{lib.QA_LINK_QUEUE - 2} packets in flight at outer_loop.period_s; allowed: "
                        f"latency_s + jitter_s <= {(lib.QA_LINK_QUEUE - 2) * scn.outer_loop.period_s:g} s")
    status("wind", lib.qa_wind_check(ffi.addressof(c, "wind")), "wind")
    ol = scn.outer_loop
    for axis in ("x", "y", "z"):
        obs = getattr(ol.observer, axis)
        try:
            core.GPIO(observer_gains(obs), ol.period_s, ol.observer_method)
        except core.CoreError as exc:
            problems.append(_observer_refusal(f"outer_loop.observer.{axis}", obs, exc,
                                              f"outer_loop.period_s = {ol.period_s:g}",
                                              f"outer_loop.observer_method = {ol.observer_method!r}"))
        except core.ConfigError as exc:
            refuse(f"outer_loop.observer.{axis}", exc)
    status("outer_loop", lib.qa_adrc_z_check(ffi.addressof(c.outer_loop, "z")), "z law")
    status("outer_loop", lib.qa_adrc_xy_check(ffi.addressof(c.outer_loop, "xy")), "x-y law")
    f_full = lib.qa_stick_us_to_thrust(ffi.addressof(c.bf, "sticks"), c.bf.sticks.us_max, ffi.NULL)
    if c.outer_loop.z.thrust_max_n > f_full * (1 + 1e-6):
        problems.append(f"outer_loop.thrust_max_n = {c.outer_loop.z.thrust_max_n:.6g}: beyond what the stick map can send; "
                        f"allowed: <= {f_full:.6g} N (thrust at full throttle)")
    if not problems:
        status("scenario", lib.qa_flight_check(c), "flight configuration")
    if problems:
        raise ScenarioError(problems, source)
