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
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Iterable, Literal, Mapping, Sequence, Union

from pydantic import (AfterValidator, BaseModel, ConfigDict, Field, ValidationError,
                      model_validator)
from pydantic_core import PydanticCustomError

from quadadrc import core
from quadadrc._core import lib

__all__ = [
    "CONTROLLERS", "ScenarioError", "Scenario", "load_scenario", "parse_overrides",
    "apply_overrides", "validate_scenario", "core_config", "check_with_core",
    "observer_gains",
]

#: Controller names a scenario may define; each selects the same outer and attitude law.
CONTROLLERS: tuple[str, ...] = ("adrc", "ct", "pid")
#: Relative tolerance when checking that durations are integer multiples of steps.
_MULTIPLE_TOL = 1e-9


class ScenarioError(Exception):
    """A scenario cannot be used; ``problems`` holds one line per problem.

    Parameters
    ----------
    problems : sequence of str
        One human-readable line each: dotted field path, bad value, what is allowed.
    source : str, optional
        The file (or other origin) the scenario came from, for the heading.
    """

    def __init__(self, problems: Sequence[str], source: str = ""):
        self.problems = list(problems)
        self.source = source
        head = f"invalid scenario {source}" if source else "invalid scenario"
        super().__init__(head + ":\n" + "\n".join(f"  {p}" for p in self.problems))


# --------------------------------------------------------------------------- types

class _Strict(BaseModel):
    """Base of every scenario table: unknown keys are errors, no silent type coercion."""

    model_config = ConfigDict(extra="forbid", strict=True, validate_default=True)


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
    n = round(a / b)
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


#: Discriminated on ``model``; a rigid-body plant with rotors and its inner loop joins here.
Plant = Annotated[Union[PaperPlant], Field(discriminator="model")]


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
    log_every: Annotated[int, Field(ge=1)] = 1
    controllers: Annotated[list[ControllerName], Field(min_length=1)]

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


# --------------------------------------------------------------------------- loading

def _fmt_value(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def _path(loc: Iterable[Any]) -> str:
    return ".".join(str(p) for p in loc)


def _strip_tags(loc: tuple, data: Any) -> tuple:
    """Remove the discriminator tags pydantic inserts into error locations."""
    out, node = [], data
    for part in loc:
        if isinstance(node, Mapping) and isinstance(part, str) and part not in node and \
                part in {node.get(k) for k in ("model", "kind", "tuning")}:
            continue
        out.append(part)
        if isinstance(node, Mapping):
            node = node.get(part)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        else:
            node = None
    return tuple(out)


def _model_at(loc: tuple, data: Any) -> type[BaseModel] | None:
    """The scenario table class at ``loc`` (tags already stripped), for listing allowed keys."""
    ann: Any = Scenario
    node = data
    for part in loc:
        ann = _pick(ann, node)
        if isinstance(part, int):
            if typing.get_origin(ann) is list:
                ann = typing.get_args(ann)[0]
            node = node[part] if isinstance(node, list) and part < len(node) else None
            continue
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)) or part not in ann.model_fields:
            return None
        ann = ann.model_fields[part].annotation
        node = node.get(part) if isinstance(node, Mapping) else None
    ann = _pick(ann, node)
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


def _pick(ann: Any, node: Any) -> Any:
    """Unwrap Annotated/Optional and choose a union member by its discriminator value."""
    while True:
        origin = typing.get_origin(ann)
        if origin is Annotated:
            ann = typing.get_args(ann)[0]
        elif origin in (Union, types.UnionType):
            members = [a for a in typing.get_args(ann) if a is not type(None)]
            models = [a for a in members if isinstance(a, type) and issubclass(a, BaseModel)]
            if len(members) == 1:
                ann = members[0]
                continue
            chosen = None
            for m in models:
                for key in ("model", "kind", "tuning"):
                    f = m.model_fields.get(key)
                    if f is not None and isinstance(node, Mapping) and node.get(key) in typing.get_args(f.annotation):
                        chosen = m
            return chosen if chosen is not None else ann
        else:
            return ann


def _problems(err: ValidationError, data: Any) -> list[str]:
    lines = []
    for e in err.errors():
        loc = _strip_tags(tuple(e["loc"]), data)
        where = _path(loc)
        kind, val = e["type"], e.get("input")
        if kind == "extra_forbidden":
            parent = _model_at(loc[:-1], data)
            allowed = ", ".join(parent.model_fields) if parent else "see the scenario reference"
            lines.append(f"{where}: unknown key (value {_fmt_value(val)}); allowed keys here: {allowed}")
        elif kind == "missing":
            lines.append(f"{where}: required field missing")
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            disc = e.get("ctx", {}).get("discriminator", "").strip("'")
            tags = e.get("ctx", {}).get("expected_tags", "")
            got = val.get(disc) if isinstance(val, Mapping) else val
            lines.append(f"{where}.{disc} = {_fmt_value(got)}: must be one of {tags}")
        elif "field" in e.get("ctx", {}):  # a table-level check that concerns one field
            ctx = e["ctx"]
            where = f"{where}.{ctx['field']}" if where else ctx["field"]
            lines.append(f"{where} = {_fmt_value(ctx['value'])}: {e['msg']}")
        elif isinstance(val, Mapping):
            lines.append(f"{where}: {e['msg']}")
        else:
            msg = e["msg"]
            lines.append(f"{where} = {_fmt_value(val)}: {msg[0].lower() + msg[1:]}")
    return lines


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
        if not sep or not key or any(not p for p in key.split(".")):
            problems.append(f"--set {item!r}: expected KEY=VALUE with a dotted key, e.g. run.duration_s=3")
            continue
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        out.append((key.split("."), value))
    if problems:
        raise ScenarioError(problems, "overrides")
    return out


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
        for i, part in enumerate(path[:-1]):
            where = ".".join(path[:i + 1])
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    problems.append(f"--set {'.'.join(path)}: {where} must index the list of "
                                    f"{len(node)} entries (0 … {len(node) - 1})")
                    ok = False
                    break
                node = node[int(part)]
            elif isinstance(node, dict):
                node = node.setdefault(part, {})
            else:
                problems.append(f"--set {'.'.join(path)}: {'.'.join(path[:i])} = {_fmt_value(node)} is not a table")
                ok = False
                break
        if not ok:
            continue
        last = path[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                problems.append(f"--set {'.'.join(path)}: index must be 0 … {len(node) - 1}")
                continue
            node[int(last)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            problems.append(f"--set {'.'.join(path)}: {'.'.join(path[:-1])} = {_fmt_value(node)} is not a table")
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
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError([f"cannot read {path}: {exc.strerror or exc}"], str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"TOML syntax error: {exc}"], str(path)) from None
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ScenarioError([f"extends = {_fmt_value(parent)}: must be a file name (string)"], str(path))
    ppath = (path.parent / parent).resolve()
    if ppath in seen:
        raise ScenarioError([f"extends = {parent!r}: circular extension"], str(path))
    return _deep_merge(_read_toml(ppath, seen + (path.resolve(),)), data)


def validate_scenario(data: Mapping[str, Any], source: str = "") -> Scenario:
    """Validate a raw scenario mapping.

    Parameters
    ----------
    data : mapping
        The scenario as read from TOML (after ``extends`` and overrides).
    source : str
        Origin used in error messages.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        With one line per problem.
    """
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_problems(exc, data), source) from None


def load_scenario(path: str | Path, overrides: Sequence[str] = (), check: bool = True) -> Scenario:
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
    Scenario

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
        "dt_s": run.dt_s, "ts_s": run.controller_period_s, "duration_s": run.duration_s,
        "integrator": run.integrator, "transient_s": run.transient_s, "log_every": run.log_every,
        "outer": outer, "attitude": attitude,
        "z": {"mass_kg": mass, "k0z": kz[0], "k1z": kz[1], "thrust_min_n": ol.thrust_min_n,
              "thrust_max_n": ol.thrust_max_n, "tilt_cos_min": ol.tilt_cos_min},
        "xy": {"k0": [kxy[0]] * 2, "k1": [kxy[1]] * 2, "angle_max_rad": ol.angle_max_rad,
               "u_z_min": ol.u_z_min_mps2},
    }
    if adrc:
        o = adrc.observer
        obs = lambda m: {"r": m.r, "lambda": observer_gains(m)}  # noqa: E731
        cfg.update({
            "observer_method": adrc.observer_method,
            "obs_pos": [obs(o.x), obs(o.y), obs(o.z)],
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
                attempt(f"controller.adrc.observer.{axis}", core.GPIO, lam, ts, adrc.observer_method)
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
