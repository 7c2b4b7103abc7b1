"""LAB.toml: how a lab flies — pose source, flight-controller link, Betaflight mode, rates,
gains, safety limits, stick-mapping calibration, AUX channels, log directory.

Validated with pydantic (unknown keys are errors). Loading never shows a traceback: every
problem becomes one line of a :class:`LabConfigError` naming the dotted field (the path
``--set`` takes), the bad value and what is allowed — the same style as
:mod:`quadadrc.scenario`. Nothing is written anywhere by loading.

Relative paths in ``[pose]`` (``log``, ``scenario``) are resolved against the LAB.toml's
directory; ``log_dir`` is relative to the working directory of the run.

Examples
--------
>>> cfg = load_lab_config("examples/lab-paper.toml", ["rates.loop_hz=100"])   # doctest: +SKIP
>>> limits = safety_limits(cfg); smap = stick_map(cfg); params = outer_params(cfg)  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Sequence, Union

from pydantic import Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from quadadrc.runtime.safety import G_MPS2, SafetyLimits
from quadadrc.validation import ProblemsError, Strict, read_toml_file, strictly_increasing, validation_problems

__all__ = [
    "LabConfigError", "LabConfig", "load_lab_config", "validate_lab_config", "safety_limits",
    "stick_map", "stick_map_fields", "outer_params", "MOCAP_SYSTEMS", "ReferenceSpec",
]

#: System names of the PyPI ``motioncapture`` package's ``connect(type, …)``.
MOCAP_SYSTEMS = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "nokov", "vrpn",
                 "motionanalysis", "mock")


class LabConfigError(ProblemsError):
    """A LAB.toml cannot be used; ``problems`` holds one line per problem (CLI: exit code 2)."""

    what = "lab configuration"


_Strict = Strict


PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
Port = Annotated[int, Field(ge=1, le=65535)]
NonEmpty = Annotated[str, Field(min_length=1)]


# --------------------------------------------------------------------------- pose sources

class MocapPose(_Strict):
    """Motion capture through the PyPI ``motioncapture`` package (optional extra)."""

    kind: Literal["motioncapture"]
    system: Literal[MOCAP_SYSTEMS]  # type: ignore[valid-type]
    hostname: NonEmpty
    body: NonEmpty


class UdpPose(_Strict):
    """A custom stream on UDP. ``json``: {"t": s, "pos": [x, y, z], "euler": [ψ, θ, φ]};
    ``doubles``: 7 little-endian float64 (t, x, y, z, ψ, θ, φ)."""

    kind: Literal["udp"]
    port: Port
    bind: NonEmpty = "127.0.0.1"
    format: Literal["json", "doubles"] = "json"


class ReplayPose(_Strict):
    """Poses from one of our flight logs, with injected faults."""

    kind: Literal["replay"]
    log: NonEmpty
    speed: NonNegativeFloat = 1.0           # 1 = real time, 0 = as fast as possible
    dropout_prob: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0
    dropout_burst_s: NonNegativeFloat = 0.0  # each dropout lasts this long (0: one sample)
    latency_s: NonNegativeFloat = 0.0
    jitter_s: NonNegativeFloat = 0.0
    seed: int = 0


class SimPose(_Strict):
    """The simulator as the pose source (software in the loop)."""

    kind: Literal["sim"]
    scenario: NonEmpty


PoseSource = Annotated[Union[MocapPose, UdpPose, ReplayPose, SimPose], Field(discriminator="kind")]

# --------------------------------------------------------------------------- FC link

BetaflightVersion = Literal["4.3", "4.4", "4.5", "4.6"]


class SerialLink(_Strict):
    """A serial port (USB VCP, UART, or a Bluetooth-serial ESP32 bridge)."""

    kind: Literal["serial"]
    port: NonEmpty
    baud: Annotated[int, Field(gt=0)] = 115200
    betaflight_version: BetaflightVersion = "4.5"


class _NetLink(_Strict):
    address: Annotated[str, Field(min_length=3)]
    betaflight_version: BetaflightVersion = "4.5"

    @model_validator(mode="after")
    def _addr(self):
        host, sep, port = self.address.rpartition(":")
        if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise PydanticCustomError("host_port", "must be HOST:PORT with a port in 1…65535, e.g. '192.168.4.1:8888'",
                                      {"field": "address", "value": self.address})
        return self

    @property
    def host(self) -> str:
        return self.address.rpartition(":")[0]

    @property
    def port_number(self) -> int:
        return int(self.address.rpartition(":")[2])


class TcpLink(_NetLink):
    """TCP (Betaflight SITL's UARTs on 5761…, or a TCP bridge)."""

    kind: Literal["tcp"]


class UdpLink(_NetLink):
    """UDP (an ESP32 Wi-Fi ↔ UART transparent bridge)."""

    kind: Literal["udp"]
    local_port: Annotated[int, Field(ge=0, le=65535)] = 0


FcLink = Annotated[Union[SerialLink, TcpLink, UdpLink], Field(discriminator="kind")]

# --------------------------------------------------------------------------- rates, gains


class Rates(_Strict):
    """Loop and telemetry rates."""

    loop_hz: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = 200.0
    telemetry_hz: Annotated[float, Field(gt=0, le=200, allow_inf_nan=False)] = 10.0
    # the scheduler spins (instead of sleeping) this long before each deadline; 1 ms keeps
    # the p99 compute latency at 200 Hz under 0.2 ms on a VM whose idle vCPU wakes slowly
    # (benchmarks/bench_runtime.py: 0.25 ms with 0.3 ms, 0.196 ms with 1 ms), at the cost of
    # 20 % of a core at 200 Hz
    busy_wait_s: Annotated[float, Field(ge=0, le=0.01, allow_inf_nan=False)] = 1e-3

    @model_validator(mode="after")
    def _tele(self):
        if self.telemetry_hz > self.loop_hz:
            raise PydanticCustomError("rate", "must not exceed loop_hz = {hz}",
                                      {"field": "telemetry_hz", "value": self.telemetry_hz, "hz": self.loop_hz})
        if self.busy_wait_s >= 1.0 / self.loop_hz:
            raise PydanticCustomError("rate", "must be shorter than one loop period ({p} s)",
                                      {"field": "busy_wait_s", "value": self.busy_wait_s, "p": f"{1.0 / self.loop_hz:.4f}"})
        return self


class ObserverGains(_Strict):
    """GPIO gains by (s + p)^r (s² + 2ζωn s + ωn²), eq. (10); ``p`` defaults to ωn."""

    zeta: PositiveFloat
    wn: PositiveFloat
    p: PositiveFloat | None = None
    r: Annotated[int, Field(ge=1, le=3)] = 1
    method: Literal["euler", "rk4", "zoh", "sampled"] = "sampled"


class Gains(_Strict):
    """Outer-loop gains (s² + k1 s + k0 per axis), the mass the laws use, and saturations."""

    mass_kg: PositiveFloat
    observer: ObserverGains
    k1z: PositiveFloat
    k0z: PositiveFloat
    k1xy: PositiveFloat
    k0xy: PositiveFloat
    thrust_max_n: PositiveFloat | None = None    # default: 2 m g
    angle_max_rad: Annotated[float, Field(gt=0, lt=1.5, allow_inf_nan=False)] = 0.5
    tilt_cos_min: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 0.5
    u_z_min_mps2: PositiveFloat = 1.0
    k_psi: PositiveFloat = 2.0
    yaw_rate_max_radps: PositiveFloat = 1.0


# --------------------------------------------------------------------------- limits

_LIMIT_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SafetyLimits)}


class Limits(_Strict):
    """The fields of :class:`quadadrc.runtime.safety.SafetyLimits` (same names and units).

    ``hover_thrust_n`` defaults to ``gains.mass_kg`` × g.
    """

    geofence_min_m: Vec3 = list(_LIMIT_DEFAULTS["geofence_min_m"])
    geofence_max_m: Vec3 = list(_LIMIT_DEFAULTS["geofence_max_m"])
    tilt_limit_rad: Annotated[float, Field(gt=0, le=1.5, allow_inf_nan=False)] = _LIMIT_DEFAULTS["tilt_limit_rad"]
    pose_timeout_s: PositiveFloat = _LIMIT_DEFAULTS["pose_timeout_s"]
    hold_duration_s: NonNegativeFloat = _LIMIT_DEFAULTS["hold_duration_s"]
    descent_rate_mps: PositiveFloat = _LIMIT_DEFAULTS["descent_rate_mps"]
    descent_accel_mps2: PositiveFloat = _LIMIT_DEFAULTS["descent_accel_mps2"]
    landed_height_m: NonNegativeFloat = _LIMIT_DEFAULTS["landed_height_m"]
    spool_down_s: NonNegativeFloat = _LIMIT_DEFAULTS["spool_down_s"]
    max_descent_s: PositiveFloat = _LIMIT_DEFAULTS["max_descent_s"]
    descent_kp: PositiveFloat = _LIMIT_DEFAULTS["descent_kp"]
    descent_kd: PositiveFloat = _LIMIT_DEFAULTS["descent_kd"]
    max_jump_m: PositiveFloat = _LIMIT_DEFAULTS["max_jump_m"]
    max_jump_rad: PositiveFloat = _LIMIT_DEFAULTS["max_jump_rad"]
    jump_reanchor_samples: Annotated[int, Field(ge=1)] = _LIMIT_DEFAULTS["jump_reanchor_samples"]
    pose_rate_hz: PositiveFloat = _LIMIT_DEFAULTS["pose_rate_hz"]
    hover_thrust_n: PositiveFloat | None = None
    link_timeout_s: PositiveFloat = _LIMIT_DEFAULTS["link_timeout_s"]
    arm_timeout_s: PositiveFloat = _LIMIT_DEFAULTS["arm_timeout_s"]
    preflight_samples: Annotated[int, Field(ge=1)] = _LIMIT_DEFAULTS["preflight_samples"]
    throttle_low_us: Annotated[float, Field(ge=1000, le=1200, allow_inf_nan=False)] = _LIMIT_DEFAULTS["throttle_low_us"]
    breach_action: Literal["descend", "disarm"] = _LIMIT_DEFAULTS["breach_action"]
    resume_on_pose_back: bool = _LIMIT_DEFAULTS["resume_on_pose_back"]
    pose_back_samples: Annotated[int, Field(ge=1)] = _LIMIT_DEFAULTS["pose_back_samples"]
    fc_status_timeout_s: PositiveFloat = _LIMIT_DEFAULTS["fc_status_timeout_s"]

    @model_validator(mode="after")
    def _box(self):
        for i, axis in enumerate("xyz"):
            if not self.geofence_min_m[i] < self.geofence_max_m[i]:
                raise PydanticCustomError("geofence", "{axis} must exceed geofence_min_m's {lo}",
                                          {"field": "geofence_max_m", "value": self.geofence_max_m, "axis": axis,
                                           "lo": self.geofence_min_m[i]})
        return self


# --------------------------------------------------------------------------- stick map

class RateCurve(_Strict):
    """One axis of a Betaflight rate profile in the CLI's integer units (ACTUAL: centre
    sensitivity and max rate in 10 deg/s; BETAFLIGHT: rc_rate, super rate, expo × 0.01)."""

    rc_rate: Annotated[int, Field(ge=1, le=255)] = 67
    super_rate: Annotated[int, Field(ge=0, le=255)] = 67
    expo: Annotated[int, Field(ge=0, le=100)] = 0


class AxisRates(_Strict):
    roll: RateCurve = RateCurve()
    pitch: RateCurve = RateCurve()
    yaw: RateCurve = RateCurve()


class ThrustTable(_Strict):
    """Measured throttle → thrust, strictly increasing in both columns (2…16 points)."""

    us: Annotated[list[FiniteFloat], Field(min_length=2, max_length=16)]
    thrust_n: Annotated[list[FiniteFloat], Field(min_length=2, max_length=16)]

    @model_validator(mode="after")
    def _mono(self):
        if len(self.us) != len(self.thrust_n):
            raise PydanticCustomError("table", "must have as many entries as us ({n})",
                                      {"field": "thrust_n", "value": self.thrust_n, "n": len(self.us)})
        for name, col in (("us", self.us), ("thrust_n", self.thrust_n)):
            if not strictly_increasing(col):
                raise PydanticCustomError("table", "must be strictly increasing", {"field": name, "value": col})
        return self


class ThrustHover(_Strict):
    """Parametric F = Fmax (u0 + (1 − u0) t)^γ through a measured hover point."""

    us: Annotated[float, Field(gt=1000, lt=2000, allow_inf_nan=False)]
    thrust_n: PositiveFloat | None = None       # default: gains.mass_kg × g
    gamma: PositiveFloat = 2.0
    offset: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0


class StickMap(_Strict):
    """Fields of the C ``qa_stick_map`` (core/include/quadadrc/stick_map.h), in TOML form.

    Give at most one of ``thrust_table`` and ``thrust_hover``; with neither, the
    parametric curve (``thrust_max_n``, ``thrust_gamma``, ``thrust_offset``) is used.
    ``angle_from_rates`` defaults from ``fc.betaflight_version`` (4.5+: true).
    """

    angle_limit_deg: Annotated[float, Field(ge=10, le=85, allow_inf_nan=False)] = 60.0
    angle_from_rates: bool | None = None
    rates_type: Literal["actual", "betaflight"] = "actual"
    rates: AxisRates = AxisRates()
    rate_limit_dps: Annotated[list[Annotated[float, Field(ge=200, le=1998)]],
                              Field(min_length=3, max_length=3)] = [1998.0, 1998.0, 1998.0]
    deadband_us: Annotated[float, Field(ge=0, le=32, allow_inf_nan=False)] = 0.0
    yaw_deadband_us: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = 0.0
    min_check_us: Annotated[float, Field(ge=1000, le=1200, allow_inf_nan=False)] = 1050.0
    us_mid: Annotated[float, Field(ge=1200, le=1700, allow_inf_nan=False)] = 1500.0
    thrust_table: ThrustTable | None = None
    thrust_hover: ThrustHover | None = None
    thrust_max_n: PositiveFloat = 25.0
    thrust_gamma: PositiveFloat = 2.0
    thrust_offset: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0

    @model_validator(mode="after")
    def _one_thrust(self):
        if self.angle_limit_deg != int(self.angle_limit_deg):
            raise PydanticCustomError("integer", "must be a whole number of degrees (Betaflight's angle_limit is an integer)",
                                      {"field": "angle_limit_deg", "value": self.angle_limit_deg})
        if self.thrust_table is not None and self.thrust_hover is not None:
            raise PydanticCustomError("exclusive", "give thrust_table or thrust_hover, not both",
                                      {"field": "thrust_hover", "value": "(table)"})
        return self


# --------------------------------------------------------------------------- reference

class ReferenceSpec(_Strict):
    """``[reference]``: what ``quadadrc fly`` flies, timed from take-off (entry into FLYING).

    Without this section the reference is a smooth climb to 1 m in 3 s, then a hold until
    ``--duration`` or Ctrl-C. With it::

        take-off   poly (EQUATIONS.md §8 β) from the take-off pose to takeoff_height_m
                   over takeoff_s, then a hold for hover_s (omit: hold until
                   --duration / Ctrl-C; nothing below is flown)
        circle     (circle_radius_m > 0) x = x0 + r cos ωτ, y = y0 + r sin ωτ at the hover
                   height, ω = 2π / circle_period_s, for circle_laps laps; as in §8 the
                   reference jumps from the centre onto the circle and back, then holds
                   the centre for hover_after_s
        land       (land = true) poly down to land_height_m over land_s, then the
                   supervisor's LAND (controlled descent below landed_height_m, spool
                   down, disarm); the session ends DISARMED

    The paper's circle: ``circle_radius_m = 0.5``, ``circle_period_s = 10``.
    """

    takeoff_height_m: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 1.0
    takeoff_s: PositiveFloat = 3.0
    hover_s: NonNegativeFloat | None = None
    circle_radius_m: NonNegativeFloat = 0.0
    circle_period_s: PositiveFloat = 10.0
    circle_laps: PositiveFloat = 1.0
    hover_after_s: NonNegativeFloat = 2.0
    land: bool = False
    land_s: PositiveFloat = 3.0
    land_height_m: NonNegativeFloat = 0.05

    @model_validator(mode="after")
    def _timeline(self):
        if self.hover_s is None and (self.circle_radius_m > 0 or self.land):
            raise PydanticCustomError("timeline", "must be set when a circle or a landing follows the hover",
                                      {"field": "hover_s", "value": None})
        if self.land and self.land_height_m >= self.takeoff_height_m:
            raise PydanticCustomError("timeline", "must be below takeoff_height_m = {h}",
                                      {"field": "land_height_m", "value": self.land_height_m,
                                       "h": self.takeoff_height_m})
        return self

    def segments(self, start_m, yaw_rad: float = 0.0) -> list:
        """``Reference`` segments from a take-off position (x0, y0, z0) and heading."""
        x, y, z = (float(v) for v in start_m)
        h = self.takeoff_height_m
        top = [x, y, h]
        segs = [{"kind": "poly", "p0": [x, y, z], "p1": top, "duration": self.takeoff_s, "yaw0": yaw_rad},
                {"kind": "hold", "t_begin": self.takeoff_s, "p0": top, "yaw0": yaw_rad}]
        if self.hover_s is None:
            return segs
        t = self.takeoff_s + self.hover_s
        if self.circle_radius_m > 0:
            segs.append({"kind": "circle", "t_begin": t, "p0": top, "radius": self.circle_radius_m,
                         "omega": 2.0 * 3.141592653589793 / self.circle_period_s, "phase0": 0.0,
                         "yaw0": yaw_rad})
            t += self.circle_laps * self.circle_period_s
            segs.append({"kind": "hold", "t_begin": t, "p0": top, "yaw0": yaw_rad})
            t += self.hover_after_s
        if self.land:
            low = [x, y, self.land_height_m]
            segs.append({"kind": "poly", "t_begin": t, "p0": top, "p1": low, "duration": self.land_s,
                         "yaw0": yaw_rad})
            segs.append({"kind": "hold", "t_begin": t + self.land_s, "p0": low, "yaw0": yaw_rad})
        return segs

    def phases(self) -> dict:
        """Start times (s from take-off) of each phase: ``hover``, ``circle``, ``circle_end``,
        ``land``, ``end`` (the LAND command); None for phases not flown."""
        out = {"hover": self.takeoff_s, "circle": None, "circle_end": None, "land": None, "end": None}
        if self.hover_s is None:
            return out
        t = self.takeoff_s + self.hover_s
        if self.circle_radius_m > 0:
            out["circle"] = t
            t += self.circle_laps * self.circle_period_s
            out["circle_end"] = t
            t += self.hover_after_s
        if self.land:
            out["land"] = t
            out["end"] = t + self.land_s
        return out


# --------------------------------------------------------------------------- aux, root

class Aux(_Strict):
    """AUX channel numbers (AUX1 = RC channel 5) and the µs sent for on/off.

    In ``msp_override`` mode ``arm`` and ``override`` are switches on the pilot's radio
    (never overridden); ``angle`` is overridden by MSP when ``override_angle``.
    """

    arm: Annotated[int, Field(ge=1, le=14)] = 1
    angle: Annotated[int, Field(ge=1, le=14)] = 2
    override: Annotated[int, Field(ge=1, le=14)] = 3
    override_angle: bool = True
    on_us: Annotated[int, Field(ge=1700, le=2100)] = 2000
    off_us: Annotated[int, Field(ge=900, le=1300)] = 1000
    range_us: Annotated[list[Annotated[int, Field(ge=900, le=2100)]], Field(min_length=2, max_length=2)] = [1700, 2100]

    @model_validator(mode="after")
    def _distinct(self):
        if self.arm == self.angle:
            raise PydanticCustomError("aux", "must differ from arm = {arm}",
                                      {"field": "angle", "value": self.angle, "arm": self.arm})
        if self.override in (self.arm, self.angle):
            raise PydanticCustomError("aux", "must differ from arm and angle",
                                      {"field": "override", "value": self.override})
        lo, hi = self.range_us
        if not (lo < hi and (lo - 900) % 25 == 0 and (hi - 900) % 25 == 0):
            raise PydanticCustomError("aux", "must be [start, end] with start < end, both 900 + k·25 µs",
                                      {"field": "range_us", "value": self.range_us})
        if not lo <= self.on_us <= hi:
            raise PydanticCustomError("aux", "must lie inside range_us {r}",
                                      {"field": "on_us", "value": self.on_us, "r": self.range_us})
        if lo <= self.off_us <= hi:
            raise PydanticCustomError("aux", "must lie outside range_us {r}",
                                      {"field": "off_us", "value": self.off_us, "r": self.range_us})
        return self


class LabConfig(_Strict):
    """A whole LAB.toml."""

    name: NonEmpty = "lab"
    mode: Literal["rx_msp", "msp_override"]
    pose: PoseSource
    fc: FcLink
    rates: Rates = Rates()
    gains: Gains
    limits: Limits = Limits()
    stick_map: StickMap = StickMap()
    aux: Aux = Aux()
    reference: ReferenceSpec | None = None
    log_dir: NonEmpty = "logs"

    @model_validator(mode="after")
    def _cross(self):
        if self.limits.pose_timeout_s < 1.0 / self.rates.loop_hz:
            raise PydanticCustomError("timeout", "must be at least one loop period ({p} s)",
                                      {"field": "limits.pose_timeout_s", "value": self.limits.pose_timeout_s,
                                       "p": f"{1.0 / self.rates.loop_hz:.4f}"})
        return self

    @property
    def hover_thrust_n(self) -> float:
        """``limits.hover_thrust_n``, or m g."""
        return self.limits.hover_thrust_n or self.gains.mass_kg * G_MPS2


# --------------------------------------------------------------------------- errors

# --------------------------------------------------------------------------- loading

def validate_lab_config(data: Mapping[str, Any], source: str = "") -> LabConfig:
    """Validate a raw LAB mapping (as read from TOML, after overrides).

    Raises
    ------
    LabConfigError
        One line per problem.
    """
    try:
        cfg = LabConfig.model_validate(data)
    except ValidationError as exc:
        raise LabConfigError(validation_problems(exc, data, LabConfig, "the LAB.toml reference"), source) from None
    problems = []
    try:
        stick_map(cfg)
    except LabConfigError as exc:
        problems += exc.problems
    if problems:
        raise LabConfigError(problems, source)
    return cfg


def load_lab_config(path: str | Path, overrides: Sequence[str] = (), check_files: bool = True) -> LabConfig:
    """Read, override and validate a LAB.toml.

    Parameters
    ----------
    path : path-like
    overrides : sequence of str
        ``a.b.c=value`` items (values parsed as TOML), applied before validation, e.g.
        ``rates.loop_hz=100`` or ``limits.breach_action="disarm"``.
    check_files : bool
        Also require the replay log / sim scenario to exist.

    Returns
    -------
    LabConfig
        With ``pose.log`` / ``pose.scenario`` made absolute (relative to the file).

    Raises
    ------
    LabConfigError
        Unreadable file, TOML syntax, a bad override, a field that does not validate.
    """
    from quadadrc.scenario import ScenarioError, apply_overrides, parse_overrides

    path = Path(path)
    data = read_toml_file(path, LabConfigError)
    data.setdefault("name", path.stem)
    try:
        data = apply_overrides(data, parse_overrides(overrides))
    except ScenarioError as exc:
        raise LabConfigError(exc.problems, "overrides") from None
    cfg = validate_lab_config(data, str(path))
    pose = cfg.pose
    key = "log" if isinstance(pose, ReplayPose) else "scenario" if isinstance(pose, SimPose) else None
    if key is not None:
        p = Path(getattr(pose, key))
        if not p.is_absolute():
            p = (path.parent / p).resolve()
        if check_files and not p.is_file():
            raise LabConfigError([f"pose.{key} = {getattr(pose, key)!r}: file not found ({p})"], str(path))
        cfg = cfg.model_copy(update={"pose": pose.model_copy(update={key: str(p)})})
    return cfg


# --------------------------------------------------------------------------- conversions

def safety_limits(cfg: LabConfig) -> SafetyLimits:
    """The :class:`SafetyLimits` of a configuration (hover thrust m g unless given)."""
    d = cfg.limits.model_dump()
    d["hover_thrust_n"] = cfg.hover_thrust_n
    d["geofence_min_m"] = tuple(d["geofence_min_m"])
    d["geofence_max_m"] = tuple(d["geofence_max_m"])
    return SafetyLimits(**d)


def stick_map_fields(cfg: LabConfig) -> dict:
    """``qa_stick_map`` fields (for :func:`quadadrc.core.fill_struct`), thrust table included."""
    s = cfg.stick_map
    afr = s.angle_from_rates
    if afr is None:
        afr = cfg.fc.betaflight_version in ("4.5", "4.6")
    out = {
        "us_mid": s.us_mid, "deadband_us": s.deadband_us, "yaw_deadband_us": s.yaw_deadband_us,
        "min_check_us": s.min_check_us, "rates_type": 1 if s.rates_type == "actual" else 0,
        "rates": [{"rc_rate": float(c.rc_rate), "super_rate": float(c.super_rate), "expo": float(c.expo)}
                  for c in (s.rates.roll, s.rates.pitch, s.rates.yaw)],
        "rate_limit_dps": list(s.rate_limit_dps), "angle_limit_deg": s.angle_limit_deg,
        "angle_from_rates": int(afr), "thrust_max_n": s.thrust_max_n, "thrust_gamma": s.thrust_gamma,
        "thrust_offset": s.thrust_offset,
    }
    if s.thrust_table is not None:
        n = len(s.thrust_table.us)
        out["thrust_table_len"] = n
        out["thrust_table_us"] = list(s.thrust_table.us)
        out["thrust_table_n"] = list(s.thrust_table.thrust_n)
    return out


def stick_map(cfg: LabConfig):
    """A filled, validated cffi ``qa_stick_map *`` (the same map the simulator uses).

    Raises
    ------
    LabConfigError
        When the core refuses the map (e.g. a hover point it cannot fit).
    """
    from quadadrc._core import ffi, lib
    from quadadrc.core import ConfigError, fill_struct

    m = ffi.new("qa_stick_map *")
    lib.qa_stick_map_default(m)
    try:
        fill_struct(m, stick_map_fields(cfg), "stick_map")
    except ConfigError as exc:
        raise LabConfigError([str(exc)]) from None
    h = cfg.stick_map.thrust_hover
    if h is not None:
        thrust = h.thrust_n if h.thrust_n is not None else cfg.gains.mass_kg * G_MPS2
        rc = lib.qa_stick_map_set_thrust_hover(m, h.us, thrust, h.gamma, h.offset)
        if rc != lib.QA_OK:
            msg = ffi.string(lib.qa_status_message(rc)).decode()
            raise LabConfigError([f"stick_map.thrust_hover = {{us = {h.us}, thrust_n = {thrust:.3f}}}: "
                                  f"the core refuses it ({msg})"])
    rc = lib.qa_stick_map_validate(m)
    if rc != lib.QA_OK:
        msg = ffi.string(lib.qa_status_message(rc)).decode()
        raise LabConfigError([f"stick_map: the core refuses the map ({msg})"])
    return m


def outer_params(cfg: LabConfig) -> dict:
    """Fields of ``qa_outer_params`` for :class:`quadadrc.core.OuterLoop`."""
    from quadadrc import core

    g = cfg.gains
    o = g.observer
    lam = [float(v) for v in core.gpio_gains_hurwitz(o.r, o.zeta, o.wn, o.p)]
    obs = {"r": o.r, "lambda": lam}
    return {
        "period_s": 1.0 / cfg.rates.loop_hz,
        "observer_method": o.method,
        "obs": [obs, obs, obs],
        "z": {"mass_kg": g.mass_kg, "k0z": g.k0z, "k1z": g.k1z, "thrust_min_n": 0.0,
              "thrust_max_n": g.thrust_max_n or 2.0 * g.mass_kg * G_MPS2, "tilt_cos_min": g.tilt_cos_min},
        "xy": {"k0": [g.k0xy, g.k0xy], "k1": [g.k1xy, g.k1xy], "angle_max_rad": g.angle_max_rad,
               "u_z_min": g.u_z_min_mps2},
        "k_psi": g.k_psi, "yaw_rate_max": g.yaw_rate_max_radps, "g": G_MPS2,
    }

