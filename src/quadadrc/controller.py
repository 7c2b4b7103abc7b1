"""The outer ADRC loop as a library: drop it into your own simulator or lab code.

:class:`Controller` wraps the C outer loop (:class:`quadadrc.core.OuterLoop`: GPIO
observers on x, y, z, the z law (12), the x–y law (23) with the angle references
(24)–(25) and a heading loop) behind named inputs and outputs:

- construction from the observer design, (ζ, ωn, p) by eq. (10) or one bandwidth, and the
  controller gains, (k0, k1) or one bandwidth, per axis, with the vehicle's mass and its
  thrust-to-weight ratio (or its thrust limit): nothing is inherited from another vehicle;
- :meth:`Controller.step` ``(t, pose, ref)`` once per ``period_s``, with a named
  :class:`Pose` and a typed :class:`ReferenceSample`; it returns a :class:`ControlOutput`
  (thrust, roll/pitch/yaw references, yaw-rate command, saturation flags) and leaves the
  observers' :class:`Estimates` on :attr:`Controller.estimates`.

The defaults are the project's best (:data:`quadadrc.config.outer.IMPROVED_DEFAULTS`:
``sampled`` observers, the current-estimator form, commanded observer input, no inner-lag
model, no latency compensation); :meth:`Controller.paper` gives the paper's choices
(``rk4`` or ``euler`` observers, the predictor form). The arguments become an
:class:`~quadadrc.config.outer.OuterLoopSpec`, converted to the core by the one
conversion :func:`~quadadrc.config.outer.outer_params` and checked by
:func:`~quadadrc.config.outer.outer_checks`, as scenarios and LAB.toml are.

Conventions (those of the core and the paper's model (1)–(3)): world frame with z up, in
metres; angles are Z-Y-X Euler angles in radians, the thrust axis being
R_z(yaw) R_y(pitch) R_x(roll) e3, so a positive pitch accelerates along +x and a positive
roll along −y at yaw 0.

Examples
--------
>>> ctrl = Controller(mass_kg=0.45, period_s=0.005, thrust_to_weight=2.0,
...                   observer_bandwidth_rad_s=40.0, control_bandwidth_rad_s={"z": 3.0, "xy": 1.5})
>>> out = ctrl.step(0.0, Pose(0.0, 0.0, 1.0), ReferenceSample.hold((0.0, 0.0, 1.0)))
>>> round(out.thrust_n, 4)                      # hover: m g
4.4145
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Mapping, Sequence

from pydantic import ValidationError

from quadadrc import core
from quadadrc.config.outer import (IMPROVED_DEFAULTS, PAPER_CHOICES, HeadingSpec, ObserverSpec, OuterLoopSpec,
                                   PositionGainsSpec, outer_checks, outer_params)

__all__ = ["Controller", "Pose", "ReferenceSample", "ControlOutput", "Estimates", "ControllerError", "RateError",
           "RateWarning", "ControllerWarning", "G_MPS2", "RATE_TOLERANCE", "POSITION_LIMIT_M"]

#: Gravity (m/s²) unless ``g_mps2`` says otherwise (the paper's, ``plant.g_mps2``): the core's.
G_MPS2 = core.G_MPS2
#: Default tolerance of the call-rate check: successive ``t`` may differ from ``period_s``
#: by 20 %. The observers and laws are discretized for ``period_s``: a sample 20 % late
#: moves the observer's discrete poles by about 20 % of |s| dt (≈ 0.04 at the design's
#: 0.2), which the designs here tolerate; a skipped sample (100 %) is a fault to be told.
RATE_TOLERANCE = 0.2

#: A measured position beyond this (m) is not a quadrotor's: it is treated as missing.
#: Fed to the observers, λ0 (up to 1e9 at 1000 rad/s) times it must stay far from the
#: largest double for the estimates to stay finite; 1000 km keeps a margin of 10^290.
POSITION_LIMIT_M = 1e6

AXES = ("x", "y", "z")
RATE_CHECKS = ("refuse", "warn", "off")
MODES = ("improved", "paper")
#: The paper's observer discretization by default in paper mode: "rk4" (§8, the flight);
#: its simulation (§7) used "euler".
PAPER_METHODS = ("rk4", "euler")


def _spec_default(name: str, model: Any = OuterLoopSpec) -> Any:
    """A field's default in the specification (one place for the defaults)."""
    return model.model_fields[name].default


class ControllerError(ValueError):
    """The controller cannot be built or stepped as asked; ``problems`` holds one line per
    problem, naming the argument and what to give instead."""

    def __init__(self, problems: Sequence[str] | str):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class RateError(ControllerError):
    """:meth:`Controller.step` was called at a time that does not follow the previous one
    by ``period_s`` (within the tolerance); nothing was stepped."""


class ControllerWarning(UserWarning):
    """A design the checks accept but would have you look at (the same warnings as a
    scenario or LAB.toml)."""


class RateWarning(RuntimeWarning):
    """:meth:`Controller.step` called off its period with ``rate_check="warn"``."""


# --------------------------------------------------------------------------- inputs

def _finite(value: Any, what: str) -> float:
    """``value`` as a finite Python float, or ControllerError naming ``what``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ControllerError(f"{what} = {value!r}: must be a number") from None
    if not math.isfinite(v):
        raise ControllerError(f"{what} = {v!r}: must be finite")
    return v


def _vec3(value: Any, what: str, broadcast: bool) -> tuple[float, float, float]:
    if broadcast and not isinstance(value, (Sequence, Mapping)) and not hasattr(value, "__len__"):
        v = _finite(value, what)
        return (v, v, v)
    try:
        items = list(value)
    except TypeError:
        raise ControllerError(f"{what} = {value!r}: must be 3 numbers (x, y, z)") from None
    if len(items) != 3:
        raise ControllerError(f"{what}: must be 3 numbers (x, y, z), got {len(items)}")
    return tuple(_finite(v, f"{what}[{i}]") for i, v in enumerate(items))  # type: ignore[return-value]


@dataclass(frozen=True)
class Pose:
    """A measured pose: position (m, z up) and Z-Y-X Euler angles (rad).

    The core's own array order is (x, y, z, yaw, pitch, roll); this class is the only way
    a pose enters :meth:`Controller.step`, so the order cannot be mixed up.
    """

    x: float
    y: float
    z: float
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)

    def is_finite(self) -> bool:
        """All six values are finite numbers."""
        try:
            return all(math.isfinite(float(v)) for v in (self.x, self.y, self.z, self.roll, self.pitch, self.yaw))
        except (TypeError, ValueError):
            return False

    @classmethod
    def from_sample(cls, sample: Any) -> "Pose":
        """From a sample of the runtime's pose sources (:class:`quadadrc.runtime.types.Pose`:
        ``position_m`` and ``euler_rad`` = (yaw, pitch, roll))."""
        (x, y, z), (yaw, pitch, roll) = sample.position_m, sample.euler_rad
        return cls(x, y, z, roll=roll, pitch=pitch, yaw=yaw)

    def _core(self) -> tuple[float, ...]:
        """The core's order (x, y, z, ψ, θ, φ) = (x, y, z, yaw, pitch, roll)."""
        return (float(self.x), float(self.y), float(self.z), float(self.yaw), float(self.pitch), float(self.roll))


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant: position (m), velocity (m/s), acceleration (m/s²),
    jerk (m/s³), yaw (rad), yaw rate (rad/s) and snap (m/s⁴). Jerk and snap are used only
    by the inner-lag model's lead (jerk) and the latency compensation's look-ahead.

    ``vel``, ``acc``, ``jerk`` and ``snap`` may be one number for all three axes (``jerk=0``).
    Values must be finite (a non-finite reference is refused here, not flown).
    """

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    acc: tuple[float, float, float]
    jerk: tuple[float, float, float] | float = 0.0
    yaw: float = 0.0
    yaw_rate: float = 0.0
    snap: tuple[float, float, float] | float = 0.0

    def __post_init__(self):
        for name in ("pos", "vel", "acc", "jerk", "snap"):
            object.__setattr__(self, name, _vec3(getattr(self, name), f"ReferenceSample.{name}", name != "pos"))
        for name in ("yaw", "yaw_rate"):
            object.__setattr__(self, name, _finite(getattr(self, name), f"ReferenceSample.{name}"))

    @classmethod
    def hold(cls, pos: Sequence[float], yaw: float = 0.0) -> "ReferenceSample":
        """Hold a point at rest with heading ``yaw``."""
        return cls(pos, 0.0, 0.0, 0.0, yaw, 0.0)

    @classmethod
    def from_core(cls, sample: Mapping[str, Any]) -> "ReferenceSample":
        """From a :class:`quadadrc.core.Reference` sample: ``Reference(t)`` or
        ``Reference.sample(t)``."""
        return cls(sample["pos"], sample["vel"], sample["acc"], sample.get("jerk", 0.0), sample.get("yaw", 0.0),
                   sample.get("yaw_rate", 0.0), sample.get("snap", 0.0))

    def _core(self) -> dict:
        return {"pos": self.pos, "vel": self.vel, "acc": self.acc, "jerk": self.jerk, "snap": self.snap,
                "yaw": self.yaw, "yaw_rate": self.yaw_rate}


# --------------------------------------------------------------------------- outputs

@dataclass(frozen=True)
class ControlOutput:
    """One controller sample: the setpoints for the attitude (inner) loop.

    Attributes
    ----------
    t : float
        The measurement time given to :meth:`Controller.step` (s).
    thrust_n : float
        Collective thrust (N), after saturation to [thrust_min_n, thrust_max_n].
    roll_ref, pitch_ref : float
        Angle references (rad), eqs. (24)–(25), limited to ±angle_max_rad.
    yaw_ref : float
        The reference's yaw (rad) as given, for an inner loop that takes a heading.
    yaw_rate_cmd : float
        The heading loop's rate (rad/s), for one that takes a rate (Betaflight's yaw stick).
    thrust_saturated, angle_saturated : bool
        The thrust or an angle reference was clipped (the observers were fed the clipped value).
    accel_applied_mps2 : tuple of 3 float
        (u_x, u_y, u_z): the accelerations the observers were fed (what the plant should get).
    pose_status : str
        "measured" (a new pose, the observers corrected), "repeated" (``fresh=False``),
        "missing" (``pose=None``), "non-finite" (a NaN/inf value) or "implausible" (a
        position beyond :data:`POSITION_LIMIT_M`); in the last four the observers predict
        only and the laws use the last measured pose.
    """

    t: float
    thrust_n: float
    roll_ref: float
    pitch_ref: float
    yaw_ref: float
    yaw_rate_cmd: float
    thrust_saturated: bool
    angle_saturated: bool
    accel_applied_mps2: tuple[float, float, float]
    pose_status: str

    @property
    def fresh(self) -> bool:
        """The observers were corrected with a new measurement in this sample."""
        return self.pose_status == "measured"


@dataclass(frozen=True)
class Estimates:
    """The observers' estimates at the instant of the last step (x, y, z each).

    With the current-estimator form (the default) they are corrected with that step's
    measurement, x̂[k|k]; with the paper's predictor form they are the prediction from the
    previous sample, x̂[k|k−1], which is what the paper's laws use.

    ``disturbance_mps2`` is the lumped disturbance ξ̂ of each axis; on z it includes
    gravity (≈ −g at hover when the mass is right: ξ̂z + g is the unmodelled part).
    """

    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    disturbance_mps2: tuple[float, float, float]


# --------------------------------------------------------------------------- construction helpers

def _per_axis(value: Any, what: str, axes: Sequence[str]) -> dict[str, Any]:
    """One value for every axis, or a mapping by axis ("xy" for both x and y)."""
    if not isinstance(value, Mapping):
        return {a: value for a in axes}
    allowed = set(axes) | ({"xy"} if "x" in axes else set())
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise ControllerError(f"{what}: unknown axis {', '.join(map(repr, unknown))}; allowed: "
                              f"{', '.join(sorted(allowed))}")
    out: dict[str, Any] = {}
    for key, v in value.items():
        for axis in ("x", "y") if key == "xy" else (key,):
            if axis in out:
                raise ControllerError(f"{what}: axis {axis!r} given twice (by 'xy' and {axis!r}); give one")
            out[axis] = v
    missing = [a for a in axes if a not in out]
    if missing:
        raise ControllerError(f"{what}: no value for axis {', '.join(map(repr, missing))}; give every axis "
                              f"({', '.join(axes)}; 'xy' for both x and y) or one value for all")
    return out


def _observer_specs(observer: Any, bandwidth: Any, order: int) -> dict[str, ObserverSpec]:
    if (observer is None) == (bandwidth is None):
        raise ControllerError("observer: give observer=(zeta, wn) or (zeta, wn, p) (eq. 10, p = wn by default) or "
                              "observer_bandwidth_rad_s=wo (all poles at −wo), e.g. observer_bandwidth_rad_s=40"
                              + ("; not both" if observer is not None else ""))
    specs = {}
    if bandwidth is not None:
        for axis, wo in _per_axis(bandwidth, "observer_bandwidth_rad_s", AXES).items():
            wo = _finite(wo, f"observer_bandwidth_rad_s[{axis!r}]")
            if wo <= 0:
                raise ControllerError(f"observer_bandwidth_rad_s[{axis!r}] = {wo:g}: must be > 0 (rad/s)")
            specs[axis] = _spec(lambda: ObserverSpec.bandwidth(wo, r=order), "observer_order")
        return specs
    for axis, design in _per_axis(observer, "observer", AXES).items():
        if isinstance(design, ObserverSpec):
            specs[axis] = design
            continue
        what = f"observer[{axis!r}]"
        if isinstance(design, (str, bytes)) or not isinstance(design, Sequence) or len(design) not in (2, 3):
            raise ControllerError(f"{what} = {design!r}: give (zeta, wn) or (zeta, wn, p), or an ObserverSpec")
        values = [_finite(v, f"{what}[{i}]") for i, v in enumerate(design)]
        if any(v <= 0 for v in values):
            raise ControllerError(f"{what} = {tuple(values)}: zeta, wn and p must be > 0 (a Hurwitz design)")
        specs[axis] = _spec(lambda: ObserverSpec.hurwitz(*values, r=order), "observer_order")
    return specs


def _gains(gains: Any, bandwidth: Any) -> PositionGainsSpec:
    if (gains is None) == (bandwidth is None):
        raise ControllerError("gains: give gains={'z': (k0, k1), 'xy': (k0, k1)} (s² + k1 s + k0) or "
                              "control_bandwidth_rad_s=wc (a double pole at −wc: k0 = wc², k1 = 2 wc), e.g. "
                              "control_bandwidth_rad_s={'z': 3.0, 'xy': 1.5}" + ("; not both" if gains is not None
                                                                                  else ""))
    if isinstance(gains, PositionGainsSpec):
        return gains
    pairs: dict[str, tuple[float, float]] = {}
    if bandwidth is not None:
        for axis, wc in _per_axis(bandwidth, "control_bandwidth_rad_s", AXES).items():
            wc = _finite(wc, f"control_bandwidth_rad_s[{axis!r}]")
            if wc <= 0:
                raise ControllerError(f"control_bandwidth_rad_s[{axis!r}] = {wc:g}: must be > 0 (rad/s)")
            pairs[axis] = (wc * wc, 2.0 * wc)
    else:
        for axis, pair in _per_axis(gains, "gains", AXES).items():
            what = f"gains[{axis!r}]"
            if isinstance(pair, (str, bytes)) or not isinstance(pair, Sequence) or len(pair) != 2:
                raise ControllerError(f"{what} = {pair!r}: give (k0, k1) of s² + k1 s + k0")
            k0, k1 = (_finite(v, f"{what}[{i}]") for i, v in enumerate(pair))
            if k0 <= 0 or k1 <= 0:
                raise ControllerError(f"{what} = ({k0:g}, {k1:g}): k0 and k1 must be > 0 (s² + k1 s + k0 Hurwitz)")
            pairs[axis] = (k0, k1)
    if pairs["x"] != pairs["y"]:
        raise ControllerError(f"gains: x {pairs['x']} and y {pairs['y']} differ; the x–y law (23) takes one pair "
                              f"for both: give 'xy'")
    return _spec(lambda: PositionGainsSpec(k0z=pairs["z"][0], k1z=pairs["z"][1], k0xy=pairs["x"][0],
                                           k1xy=pairs["x"][1]), "gains")


#: Specification fields under the name of the Controller argument that sets them.
_ARGUMENTS = {("heading", "k_psi_per_s"): "k_psi_per_s", ("heading", "yaw_rate_max_radps"): "yaw_rate_max_rad_s"}


def _spec(build, what: str):
    """Build a specification, its validation errors as one ControllerError line each:
    ``<field> = <value>: <why>``, the field by its Controller argument (``what`` = "") or
    by its dotted path below ``what`` (a table)."""
    from quadadrc.config.base import format_value

    try:
        return build()
    except ValidationError as exc:
        lines = []
        for e in exc.errors():
            loc, value, ctx = tuple(e["loc"]), e.get("input"), e.get("ctx") or {}
            if not loc and "field" in ctx:  # a model-level check names its field
                loc, value = (ctx["field"],), ctx.get("value")
            path = ".".join(str(p) for p in loc)
            name = _ARGUMENTS.get(loc, path) if not what else f"{what}.{path}" if path else what
            lines.append(f"{name} = {format_value(value)}: {e['msg']}" if loc else f"{name}: {e['msg']}")
        raise ControllerError(lines) from None


def _thrust_max(mass_kg: float, g: float, thrust_to_weight: Any, thrust_max_n: Any, given_by: str = "") -> float:
    """The controller's thrust limit: m g × thrust_to_weight, or thrust_max_n."""
    if thrust_to_weight is None and thrust_max_n is None:
        raise ControllerError(
            f"thrust_to_weight: not given{given_by}; give the vehicle's thrust-to-weight ratio (its full thrust "
            f"over m g, e.g. thrust_to_weight=2.0) or its thrust limit thrust_max_n (N); the controller never "
            f"assumes a thrust limit")
    if thrust_to_weight is not None and thrust_max_n is not None:
        raise ControllerError("thrust_to_weight and thrust_max_n: give one (thrust_max_n = thrust_to_weight × m g)")
    if thrust_max_n is not None:
        return _finite(thrust_max_n, "thrust_max_n")
    ratio = _finite(thrust_to_weight, "thrust_to_weight")
    if ratio <= 1.0:
        raise ControllerError(f"thrust_to_weight = {ratio:g}: must exceed 1 (at or below 1 the vehicle cannot "
                              f"hover); lab quadrotors have 2–4")
    return ratio * mass_kg * g


def _refuse_or_warn(spec: OuterLoopSpec, params: dict, speeds: Sequence[float]) -> None:
    """The acceptance checks of scenarios and LAB.toml (:func:`outer_checks`)."""
    problems, found = outer_checks(spec, params, where="Controller", speeds_mps=speeds)
    if problems:
        raise ControllerError(problems)
    for line in found:
        warnings.warn(line, ControllerWarning, stacklevel=_caller_level())


# --------------------------------------------------------------------------- the controller

class Controller:
    """The outer ADRC position loop for your own simulator or vehicle.

    Parameters
    ----------
    mass_kg : float
        The vehicle's mass as the laws use it, F = m u_z / (cos θ cos φ), eq. (12).
    period_s : float
        The sample time: :meth:`step` is to be called every ``period_s``.
    observer : (zeta, wn) or (zeta, wn, p), ObserverSpec, or a mapping by axis
        GPIO gains by eq. (10), (s + p)^r (s² + 2ζωn s + ωn²), p = ωn by default; one for
        every axis or ``{"xy": ..., "z": ...}`` / ``{"x": ..., "y": ..., "z": ...}``.
    observer_bandwidth_rad_s : float or mapping by axis
        Instead of ``observer``: every observer pole at −ωo.
    observer_order : int
        r, the observer's extended states (1, as the paper; 2 or 3 for ramps and curvature).
    gains : mapping {"z": (k0, k1), "xy": (k0, k1)}
        The control gains of s² + k1 s + k0, eq. (12) for z and (23) for x and y (one pair
        for both: ``"x"`` and ``"y"`` may be given if equal).
    control_bandwidth_rad_s : float or mapping {"z": wc, "xy": wc}
        Instead of ``gains``: a double pole at −ωc (k0 = ωc², k1 = 2ωc).
    thrust_to_weight : float
        The vehicle's thrust-to-weight ratio: thrust_max_n = thrust_to_weight × m g. This
        is the controller's saturation; give less than the motors' full ratio to keep a
        margin for attitude control (the project's flight scenario uses 0.8 of full thrust).
    thrust_max_n : float
        Instead of ``thrust_to_weight``: the thrust limit (N). One of the two is required.
    thrust_min_n : float
        Lowest thrust commanded (N); default 0.
    tilt_cos_min : float
        Tilt guard of eq. (12): cos θ cos φ is floored at this before dividing (default 0.5:
        the thrust stops growing with the tilt beyond 60°).
    angle_max_rad : float
        Limit on |roll_ref| and |pitch_ref|, eqs. (24)–(25) (default 0.5 rad ≈ 29°).
    u_z_min_mps2 : float
        Floor on u_z in the angle references, eq. (14) (default 1 m/s²).
    k_psi_per_s, yaw_rate_max_rad_s : float
        Heading loop: yaw_rate_cmd = clamp(ψ̇* + k_psi wrap(ψ* − ψ), ±yaw_rate_max)
        (defaults 1 1/s and 1 rad/s).
    g_mps2 : float
        Gravity (default 9.81).
    mode : "improved" or "paper"
        The choices beyond the paper (default, :data:`~quadadrc.config.outer.IMPROVED_DEFAULTS`)
        or the paper's (:meth:`paper`).
    observer_method, estimator_form, observer_input, inner_lag_s : optional
        Override the mode's choice: "sampled"/"zoh"/"rk4"/"euler", "current"/"predictor",
        "commanded"/"attitude", the inner loop's time constant (s; 0: no model).
    pose_latency_s, input_latency_s : float, optional
        The loop delay to compensate by prediction (s; default 0, none): the pose's age
        when it reaches :meth:`step`, and the time from the output to the vehicle
        (link, flight controller); ``qa_outer_params``.
    rate_check : "refuse", "warn" or "off"
        What :meth:`step` does when successive ``t`` differ from ``period_s`` by more than
        ``rate_tolerance`` × ``period_s`` (default 20 %, :data:`RATE_TOLERANCE`):
        raise :class:`RateError` (nothing stepped), warn (:class:`RateWarning`) or nothing.
    initial_pose : Pose, optional
        Start the observers here (at rest, ξ̂z = −g); default: at the first measured pose.
    max_speed_mps : float or 3 floats, optional
        The largest reference speed per axis you will fly: with ``rk4``/``zoh`` observers
        the measurement-hold bias at that speed is checked against 0.02 m/s²
        (:func:`~quadadrc.config.outer.outer_checks`).
    hold_bias : "refuse", "warn" or "off", optional
        What that check does (default: "refuse" in improved mode, "warn" in paper mode).

    Raises
    ------
    ControllerError
        One line per problem, naming the argument and what to give.
    """

    def __init__(self, *, mass_kg: float, period_s: float, observer: Any = None,
                 observer_bandwidth_rad_s: Any = None, observer_order: int = 1, gains: Any = None,
                 control_bandwidth_rad_s: Any = None, thrust_to_weight: float | None = None,
                 thrust_max_n: float | None = None, thrust_min_n: float = 0.0,
                 tilt_cos_min: float = _spec_default("tilt_cos_min"),
                 angle_max_rad: float = _spec_default("angle_max_rad"),
                 u_z_min_mps2: float = _spec_default("u_z_min_mps2"),
                 k_psi_per_s: float = _spec_default("k_psi_per_s", HeadingSpec),
                 yaw_rate_max_rad_s: float = _spec_default("yaw_rate_max_radps", HeadingSpec),
                 g_mps2: float = G_MPS2, mode: Literal["improved", "paper"] = "improved",
                 observer_method: str | None = None, estimator_form: str | None = None,
                 observer_input: str | None = None, inner_lag_s: float | None = None,
                 pose_latency_s: float | None = None, input_latency_s: float | None = None,
                 hold_bias: Literal["refuse", "warn", "off"] | None = None,
                 rate_check: Literal["refuse", "warn", "off"] = "refuse", rate_tolerance: float = RATE_TOLERANCE,
                 initial_pose: Pose | None = None, max_speed_mps: float | Sequence[float] | None = None):
        if mode not in MODES:
            raise ControllerError(f"mode = {mode!r}: must be one of {', '.join(map(repr, MODES))}")
        mass = _finite(mass_kg, "mass_kg")
        if mass <= 0:
            raise ControllerError(f"mass_kg = {mass:g}: must be > 0 (the vehicle's mass in kg)")
        g = _finite(g_mps2, "g_mps2")
        if g <= 0:
            raise ControllerError(f"g_mps2 = {g:g}: must be > 0")
        choices = _mode_choices(mode, hold_bias=hold_bias, observer_method=observer_method,
                                estimator_form=estimator_form, observer_input=observer_input, inner_lag_s=inner_lag_s,
                                pose_latency_s=pose_latency_s, input_latency_s=input_latency_s)
        if not isinstance(observer_order, int) or isinstance(observer_order, bool) or not 1 <= observer_order <= 3:
            raise ControllerError(f"observer_order = {observer_order!r}: must be 1, 2 or 3")
        fields = {
            "period_s": _finite(period_s, "period_s"), "mass_kg": mass, **choices,
            "observer": _observer_specs(observer, observer_bandwidth_rad_s, observer_order),
            "gains": _gains(gains, control_bandwidth_rad_s),
            "heading": {"k_psi_per_s": _finite(k_psi_per_s, "k_psi_per_s"),
                        "yaw_rate_max_radps": _finite(yaw_rate_max_rad_s, "yaw_rate_max_rad_s")},
            "thrust_min_n": _finite(thrust_min_n, "thrust_min_n"),
            "thrust_max_n": _thrust_max(mass, g, thrust_to_weight, thrust_max_n),
            "tilt_cos_min": _finite(tilt_cos_min, "tilt_cos_min"),
            "angle_max_rad": _finite(angle_max_rad, "angle_max_rad"),
            "u_z_min_mps2": _finite(u_z_min_mps2, "u_z_min_mps2"),
        }
        if fields["period_s"] <= 0:
            raise ControllerError(f"period_s = {fields['period_s']:g}: must be > 0 (s)")
        spec = _spec(lambda: OuterLoopSpec.model_validate(
            {**fields, "observer": {a: s.model_dump() for a, s in fields["observer"].items()},
             "gains": fields["gains"].model_dump()}), "")
        self._setup(spec, g, rate_check, rate_tolerance, initial_pose, max_speed_mps)

    # ----------------------------------------------------------------- alternative constructors

    @classmethod
    def paper(cls, *, method: Literal["rk4", "euler"] = "rk4", **kwargs) -> "Controller":
        """The paper's choices: ``method`` observers ("rk4", §8's flight, by default;
        "euler", §7's simulation), the predictor form (the laws use x̂[k|k−1]), commanded
        observer input, no inner-lag model, no latency compensation
        (:data:`~quadadrc.config.outer.PAPER_CHOICES`). Other arguments as :class:`Controller`.

        With ``rk4`` the held measurement biases the disturbance estimates in proportion
        to the speed (≈ 0.14 m/s² per m/s at 5 ms with the paper's gains; README,
        "Observer discretizations"); give ``max_speed_mps`` to be warned of it.
        """
        if method not in PAPER_METHODS:
            raise ControllerError(f"method = {method!r}: the paper's observers are {' or '.join(PAPER_METHODS)}")
        for key in ("mode", "observer_method"):
            if key in kwargs:
                raise ControllerError(f"Controller.paper: {key} is set by the paper mode (use method= or Controller())")
        return cls(mode="paper", observer_method=method, **kwargs)

    @classmethod
    def from_spec(cls, spec: OuterLoopSpec, *, mass_kg: float | None = None, thrust_to_weight: float | None = None,
                  thrust_max_n: float | None = None, g_mps2: float = G_MPS2, **options) -> "Controller":
        """From an :class:`~quadadrc.config.outer.OuterLoopSpec` (a scenario's or LAB.toml's
        ``[outer_loop]``). ``mass_kg`` and the thrust limit are taken where the spec leaves
        them out (a spec's own value wins; giving both is refused). ``options``:
        ``rate_check``, ``rate_tolerance``, ``initial_pose``, ``max_speed_mps``."""
        return cls._from_spec(spec, mass_kg=mass_kg, thrust_to_weight=thrust_to_weight, thrust_max_n=thrust_max_n,
                              g_mps2=g_mps2, where="the spec", **options)

    @classmethod
    def from_config(cls, source: str | Path | Mapping[str, Any], *, mass_kg: float | None = None,
                    thrust_to_weight: float | None = None, thrust_max_n: float | None = None,
                    g_mps2: float | None = None, **options) -> "Controller":
        """From a scenario file, a LAB.toml, or an ``[outer_loop]`` table (a mapping).

        A file is read and validated by the project's own loaders
        (:func:`quadadrc.scenario.load_scenario`, :func:`quadadrc.config.lab.load_lab_config`);
        a paper-model scenario's mass and gravity default to its plant's. A thrust limit the
        table leaves out (flight scenarios derive it from their stick map, LAB.toml from a
        rule of its own) must be given as ``thrust_to_weight`` or ``thrust_max_n``.
        """
        where = "[outer_loop]"
        if isinstance(source, Mapping):
            table = source.get("outer_loop", source)
            spec = _spec(lambda: OuterLoopSpec.model_validate(table), "outer_loop")
        else:
            spec, plant_mass, plant_g = _load_outer_loop(Path(source))
            where = f"{source} [outer_loop]"
            mass_kg = mass_kg if mass_kg is not None or spec.mass_kg is not None else plant_mass
            g_mps2 = g_mps2 if g_mps2 is not None else plant_g
        return cls._from_spec(spec, mass_kg=mass_kg, thrust_to_weight=thrust_to_weight, thrust_max_n=thrust_max_n,
                              g_mps2=G_MPS2 if g_mps2 is None else g_mps2, where=where, **options)

    @classmethod
    def _from_spec(cls, spec: OuterLoopSpec, *, mass_kg, thrust_to_weight, thrust_max_n, g_mps2, where: str,
                   rate_check: str = "refuse", rate_tolerance: float = RATE_TOLERANCE,
                   initial_pose: Pose | None = None, max_speed_mps: Any = None) -> "Controller":
        if not isinstance(spec, OuterLoopSpec):
            raise ControllerError(f"spec: expected an OuterLoopSpec, got {type(spec).__name__}")
        g = _finite(g_mps2, "g_mps2")
        if spec.mass_kg is not None and mass_kg is not None:
            raise ControllerError(f"mass_kg: {where} gives mass_kg = {spec.mass_kg:g}; do not give it again")
        mass = spec.mass_kg if spec.mass_kg is not None else mass_kg
        if mass is None:
            raise ControllerError(f"mass_kg: {where} leaves it out; give the vehicle's mass_kg")
        mass = _finite(mass, "mass_kg")
        update: dict[str, Any] = {"mass_kg": mass}
        if spec.thrust_max_n is not None:
            if thrust_to_weight is not None or thrust_max_n is not None:
                raise ControllerError(f"thrust_to_weight/thrust_max_n: {where} gives thrust_max_n = "
                                      f"{spec.thrust_max_n:g}; do not give a second limit")
        else:
            update["thrust_max_n"] = _thrust_max(mass, g, thrust_to_weight, thrust_max_n, f" and {where} leaves "
                                                 f"thrust_max_n out")
        if spec.thrust_min_n is None:
            update["thrust_min_n"] = 0.0
        full = _spec(lambda: OuterLoopSpec.model_validate({**spec.model_dump(), **update}), "")
        self = cls.__new__(cls)
        self._setup(full, g, rate_check, rate_tolerance, initial_pose, max_speed_mps)
        return self

    def _setup(self, spec: OuterLoopSpec, g: float, rate_check: str, rate_tolerance: float,
               initial_pose: Pose | None, max_speed_mps: Any) -> None:
        if rate_check not in RATE_CHECKS:
            raise ControllerError(f"rate_check = {rate_check!r}: must be one of {', '.join(map(repr, RATE_CHECKS))}")
        tol = _finite(rate_tolerance, "rate_tolerance")
        if not 0 < tol < 1:
            raise ControllerError(f"rate_tolerance = {tol:g}: must lie in (0, 1) (a fraction of period_s)")
        if initial_pose is not None and not (isinstance(initial_pose, Pose) and initial_pose.is_finite()):
            raise ControllerError(f"initial_pose = {initial_pose!r}: must be a finite Pose(x, y, z, roll, pitch, yaw)")
        speeds = (0.0, 0.0, 0.0) if max_speed_mps is None else _vec3(max_speed_mps, "max_speed_mps", True)
        params = outer_params(spec, g=g)
        _refuse_or_warn(spec, params, speeds)
        self._spec = spec
        self._params = params
        self._g = g
        self._rate_check = rate_check
        self._rate_tol = tol
        self._init_from_state = spec.observer_init_from_state
        self.reset(initial_pose)

    # ----------------------------------------------------------------- properties

    @property
    def spec(self) -> OuterLoopSpec:
        """The outer-loop specification built from the arguments (pastes into a scenario's
        or LAB.toml's ``[outer_loop]`` as ``spec.model_dump()``)."""
        return self._spec

    @property
    def params(self) -> dict:
        """The core's ``qa_outer_params`` fields (:func:`~quadadrc.config.outer.outer_params`)."""
        return _copy(self._params)

    @property
    def period_s(self) -> float:
        return self._spec.period_s

    @property
    def mass_kg(self) -> float:
        return self._params["z"]["mass_kg"]

    @property
    def thrust_limits_n(self) -> tuple[float, float]:
        """(thrust_min_n, thrust_max_n)."""
        z = self._params["z"]
        return (z["thrust_min_n"], z["thrust_max_n"])

    @property
    def estimates(self) -> Estimates | None:
        """The estimates of the last step (None before the first step and after :meth:`reset`)."""
        return self._estimates

    # ----------------------------------------------------------------- running

    def reset(self, pose: Pose | None = None) -> None:
        """Forget the observers' state and the last step's time.

        ``pose``: restart the observers there (at rest, ξ̂z = −g); None: at the next
        measured pose given to :meth:`step`.
        """
        if pose is not None and not (isinstance(pose, Pose) and pose.is_finite()):
            raise ControllerError(f"reset(pose = {pose!r}): must be a finite Pose(x, y, z, roll, pitch, yaw) or None")
        self._loop: core.OuterLoop | None = None
        self._held: tuple[float, ...] | None = None
        self._t_last: float | None = None
        self._estimates: Estimates | None = None
        if pose is not None:
            self._start(pose._core())
        elif not self._init_from_state:
            self._start((0.0,) * 6)

    def _start(self, pose6: tuple[float, ...]) -> None:
        """A new core loop with its observers at ``pose6``'s position (``observer_init_from_state``;
        else at the origin), the laws' held pose ``pose6``."""
        pos = pose6[:3] if self._init_from_state else (0.0, 0.0, 0.0)
        self._loop = core.OuterLoop(self._params, pos=pos)
        self._held = pose6

    def step(self, t: float, pose: Pose | None, ref: ReferenceSample | Mapping[str, Any], *,
             fresh: bool = True) -> ControlOutput:
        """One controller sample at measurement time ``t`` (s).

        Parameters
        ----------
        t : float
            When ``pose`` was measured (for a missing pose, when it was due). Successive
            calls must be ``period_s`` apart (``rate_check``).
        pose : Pose or None
            The measured pose; None when no new measurement arrived. A pose with a
            non-finite value, or a position beyond :data:`POSITION_LIMIT_M`, is treated as
            missing (``pose_status`` "non-finite", "implausible").
        ref : ReferenceSample (or a :class:`quadadrc.core.Reference` sample mapping)
        fresh : bool
            False when ``pose`` is a repeat of an earlier measurement (the laws use it, the
            observers predict only).

        Returns
        -------
        ControlOutput
            Never NaN: without a usable pose the observers predict, and the laws use the
            last measured pose (as the project's flight stepper and runtime do).

        Raises
        ------
        RateError
            ``rate_check="refuse"`` and ``t`` is not ``period_s`` after the previous step.
        ControllerError
            ``t`` is not finite, ``pose``/``ref`` are of the wrong type, or no pose has
            been measured yet (nothing to start the observers from).
        """
        t = _finite(t, "step: t")
        sample = ref if isinstance(ref, ReferenceSample) else _reference(ref)
        if pose is not None and not isinstance(pose, Pose):
            raise ControllerError(f"step: pose must be a Pose(x, y, z, roll, pitch, yaw) or None, got "
                                  f"{type(pose).__name__} (an unnamed array's angle order would be ambiguous)")
        self._check_rate(t)
        if pose is None:
            status = "missing"
        elif not pose.is_finite():
            status = "non-finite"
        elif not all(abs(float(v)) <= POSITION_LIMIT_M for v in pose.position):
            status = "implausible"
        else:
            status = "measured" if fresh else "repeated"
        if status in ("measured", "repeated"):
            pose6 = pose._core()  # type: ignore[union-attr]
            if self._loop is None:
                self._start(pose6)
            if status == "measured":
                self._held = pose6
        elif self._loop is None:
            raise ControllerError(f"step(t = {t:g}): pose is {status} and no pose has been measured yet; give a "
                                  f"measured Pose first or reset(pose)")
        else:
            pose6 = self._held  # type: ignore[assignment]
        out = self._core_step(pose6, sample, status == "measured")
        self._t_last = t
        return ControlOutput(t, out.thrust_n, out.phi_ref, out.theta_ref, sample.yaw, out.yaw_rate_cmd,
                             out.sat_thrust, out.sat_angle, tuple(out.u), status)

    def _core_step(self, pose6: tuple[float, ...], sample: ReferenceSample, fresh: bool) -> core.OuterOutput:
        loop = self._loop
        assert loop is not None
        out = loop.step(pose6, sample._core(), fresh)
        values = (out.thrust_n, out.theta_ref, out.phi_ref, out.psi_ref, out.yaw_rate_cmd, *out.u,
                  *out.pos_hat, *out.vel_hat, *out.xi_hat)
        if not all(math.isfinite(v) for v in values):  # the core guards every law (property-tested)
            raise FloatingPointError(f"the outer loop returned a non-finite value: {out}")
        self._estimates = Estimates(tuple(out.pos_hat), tuple(out.vel_hat), tuple(out.xi_hat))
        return out

    def _check_rate(self, t: float) -> None:
        if self._t_last is None or self._rate_check == "off":
            return
        dt, period = t - self._t_last, self._spec.period_s
        if abs(dt - period) <= self._rate_tol * period:
            return
        line = (f"step(t = {t:.6g}): {dt * 1e3:.4g} ms after the previous step (t = {self._t_last:.6g}); "
                f"period_s = {period * 1e3:.4g} ms ± {100 * self._rate_tol:g} %. Call step once per period_s "
                f"(pose=None for a missing measurement), reset() after a pause, or set rate_check='warn' or 'off'")
        if self._rate_check == "refuse":
            raise RateError(line)
        warnings.warn(line, RateWarning, stacklevel=_caller_level())

    def __repr__(self) -> str:
        s = self._spec
        return (f"Controller(mass_kg={self.mass_kg:g}, period_s={s.period_s:g}, observer_method={s.observer_method!r}, "
                f"estimator_form={s.estimator_form!r}, thrust_max_n={self.thrust_limits_n[1]:.4g})")


# --------------------------------------------------------------------------- helpers

def _mode_choices(mode: str, *, hold_bias: str | None, **given: Any) -> dict:
    """The discretization, estimator form, observer input, inner-lag and latency models and
    hold-bias policy of ``mode``, overridden by the arguments given (not None)."""
    if mode == "paper":
        base = {**PAPER_CHOICES, "observer_method": PAPER_METHODS[0], "hold_bias": "warn"}
    else:
        base = {key: IMPROVED_DEFAULTS[key] for key in (*given, "hold_bias") if key in IMPROVED_DEFAULTS}
    for key, value in given.items():
        if value is not None:
            base[key] = _finite(value, key) if key.endswith("_s") else value
    if hold_bias is not None:
        base["hold_bias"] = hold_bias
    return base


def _caller_level() -> int:
    """``stacklevel`` of the first frame outside this module (a warning points at the user's line)."""
    import sys

    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_code.co_filename == __file__:
        frame, level = frame.f_back, level + 1
    return level


def _reference(ref: Any) -> ReferenceSample:
    if isinstance(ref, Mapping):
        try:
            return ReferenceSample.from_core(ref)
        except KeyError as exc:
            raise ControllerError(f"step: ref has no {exc.args[0]!r}; give a ReferenceSample") from None
    raise ControllerError(f"step: ref must be a ReferenceSample, got {type(ref).__name__}")


def _copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


def _load_outer_loop(path: Path) -> tuple[OuterLoopSpec, float | None, float | None]:
    """The ``[outer_loop]`` of a scenario or LAB.toml, by the project's loaders, with the
    plant's mass and gravity when the file has a plant."""
    from quadadrc.config.base import ProblemsError, read_toml_file

    raw = read_toml_file(path, ProblemsError)
    try:
        if "pose" in raw or "fc" in raw:  # a LAB.toml
            from quadadrc.config.lab import load_lab_config

            cfg = load_lab_config(path, check_files=False)
            return cfg.outer_loop, None, None
        from quadadrc.scenario import load_scenario

        scn = load_scenario(path, check=False)
    except ProblemsError as exc:
        raise ControllerError([f"{path}: {p}" for p in exc.problems]) from None
    return scn.outer_loop, scn.plant.mass_kg, getattr(scn.plant, "g_mps2", None)
