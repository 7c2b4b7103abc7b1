"""LAB.toml: how a lab flies — pose source, flight-controller link, Betaflight mode, rates,
gains, safety limits, stick-mapping calibration, AUX channels, log directory.

Validated with pydantic (unknown keys are errors). Loading never shows a traceback: every
problem becomes one line of a :class:`LabConfigError` naming the dotted field (the path
``--set`` takes), the bad value and what is allowed — the same style as
:mod:`quadadrc.scenario`. Nothing is written anywhere by loading.

Loading also builds what ``quadadrc fly`` builds before and after arming (stick map,
outer loop through the core, safety limits, reference) and checks plausibility
(:func:`lab_checks`): what ``fly`` would refuse is refused here; what flies but deserves
a look (a held-measurement observer bias, little hover margin …) is kept, one line each,
on :attr:`LabConfig.warnings` for the CLI to print.

Relative paths in ``[pose]`` (``log``, ``scenario``) are resolved against the LAB.toml's
directory; ``log_dir`` is relative to the working directory of the run.

Examples
--------
>>> cfg = load_lab_config("examples/lab-paper.toml", ["rates.loop_hz=100"])   # doctest: +SKIP
>>> limits = safety_limits(cfg); smap = stick_map(cfg); params = outer_params(cfg)  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import ipaddress
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Sequence, Union

import numpy as np
from pydantic import Field, PrivateAttr, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from quadadrc.msp.codec import DEFAULT_MAX_PAYLOAD_BYTES
from quadadrc.runtime.safety import G_MPS2, SafetyLimits
from quadadrc.validation import (ProblemsError, Strict, format_value, read_toml_file, strictly_increasing,
                                 validation_problems)

__all__ = [
    "LabConfigError", "LabConfig", "load_lab_config", "validate_lab_config", "safety_limits",
    "stick_map", "stick_map_fields", "outer_params", "MOCAP_SYSTEMS", "ReferenceSpec", "lab_checks",
    "hold_bias_per_speed", "observer_poles", "HOVER_FRACTION_MAX", "HOVER_FRACTION_WARN",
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


# --------------------------------------------------------------------------- addresses

_HOSTNAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9_](?:[A-Za-z0-9_.-]*[A-Za-z0-9_])?$")


def _host_problem(host: str, ipv6: bool) -> str | None:
    """Why ``host`` (brackets removed) is not a usable host name or address, or None."""
    if ipv6:
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            return f"[{host}] is not an IPv6 address"
        return None
    if re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return f"{host} is not an IPv4 address"
        return None
    if not _HOSTNAME.match(host):
        return f"{host!r} is not a host name (letters, digits, '-', '_', '.')"
    return None


def split_host_port(address: str) -> tuple[str, int, bool]:
    """``HOST:PORT`` or ``[IPv6]:PORT`` → (host without brackets, port, is IPv6).

    Raises
    ------
    ValueError
        One line saying what is wrong and the allowed forms.
    """
    forms = "HOST:PORT with a port in 1…65535, e.g. '192.168.4.1:8888' or '[::1]:5761'"
    if address.startswith("["):
        host, close, rest = address[1:].partition("]")
        if not close or not rest.startswith(":"):
            raise ValueError(f"must be {forms}")
        port, ipv6 = rest[1:], True
    else:
        host, sep, port = address.rpartition(":")
        if ":" in host:
            raise ValueError("an IPv6 address needs brackets, e.g. '[::1]:5761'")
        if not sep:
            raise ValueError(f"must be {forms}")
        ipv6 = False
    if not (host and port.isascii() and port.isdigit() and len(port) <= 5 and 1 <= int(port) <= 65535):
        raise ValueError(f"must be {forms}")
    bad = _host_problem(host, ipv6)
    if bad:
        raise ValueError(f"{bad}; must be {forms}")
    return host, int(port), ipv6


# --------------------------------------------------------------------------- pose sources

class MocapPose(_Strict):
    """Motion capture through the PyPI ``motioncapture`` package (optional extra)."""

    kind: Literal["motioncapture"]
    system: Literal[MOCAP_SYSTEMS]  # type: ignore[valid-type]
    hostname: NonEmpty
    body: NonEmpty


class UdpPose(_Strict):
    """A stream of pose datagrams on UDP (layouts in :mod:`quadadrc.runtime.pose`).

    ``format``: ``json`` {"t": s, "pos": [x, y, z], "euler": [ψ, θ, φ]} (or "quat");
    ``doubles`` 7 little-endian float64 (t, x, y, z, ψ, θ, φ); ``qap1`` the 72-byte
    binary datagram (magic b"QAP1", frame, t, position, quaternion) that
    ``quadadrc.sitl.bridge`` sends. ``bind`` is a local IPv4 address, a host name, or an
    IPv6 literal (``::1``, brackets optional), which opens an ``AF_INET6`` socket.
    """

    kind: Literal["udp"]
    port: Port
    bind: NonEmpty = "127.0.0.1"
    format: Literal["json", "doubles", "qap1"] = "json"

    @model_validator(mode="after")
    def _bind(self):
        host = self.bind_host
        bad = _host_problem(host, ":" in host)
        if bad:
            raise PydanticCustomError("host", "{why}; allowed: an IPv4 address, a host name or an IPv6 literal",
                                      {"field": "bind", "value": self.bind, "why": bad})
        return self

    @property
    def bind_host(self) -> str:
        """``bind`` without IPv6 brackets (what the socket binds)."""
        b = self.bind
        return b[1:-1] if b.startswith("[") and b.endswith("]") else b


class ReplayPose(_Strict):
    """Poses from one of our flight logs, with injected faults."""

    kind: Literal["replay"]
    log: NonEmpty
    speed: NonNegativeFloat = 1.0           # 1 = real time, 0 = as fast as possible
    dropout_prob: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0
    dropout_burst_s: NonNegativeFloat = 0.0  # each dropout lasts this long (0: one sample)
    latency_s: NonNegativeFloat = 0.0
    jitter_s: NonNegativeFloat = 0.0
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0


class SimPose(_Strict):
    """The simulator as the pose source (software in the loop)."""

    kind: Literal["sim"]
    scenario: NonEmpty


PoseSource = Annotated[Union[MocapPose, UdpPose, ReplayPose, SimPose], Field(discriminator="kind")]

# --------------------------------------------------------------------------- FC link

BetaflightVersion = Literal["4.3", "4.4", "4.5", "4.6"]


#: ``fc.max_payload_bytes`` bounds. 64: the largest reply the loop reads (MSP_STATUS_EX,
#: MSP_RC with 18 channels = 36 bytes) fits with room; 4096: MSP v2's u16 size allows
#: 65535, but no command we use comes near 4 kB and a bounded decoder buffer keeps a
#: corrupted size field from holding the link while 64 kB of noise arrive.
MAX_PAYLOAD_RANGE = (64, 4096)


class _Link(_Strict):
    betaflight_version: BetaflightVersion = "4.5"
    #: largest MSP payload the link's decoder accepts (MspSetpointSink's max_payload_bytes;
    #: default the codec's: Betaflight's 320-byte reply buffer)
    max_payload_bytes: Annotated[int, Field(ge=MAX_PAYLOAD_RANGE[0], le=MAX_PAYLOAD_RANGE[1])] = \
        DEFAULT_MAX_PAYLOAD_BYTES


class SerialLink(_Link):
    """A serial port (USB VCP, UART, or a Bluetooth-serial ESP32 bridge)."""

    kind: Literal["serial"]
    port: NonEmpty
    baud: Annotated[int, Field(gt=0, le=12_000_000)] = 115200


class _NetLink(_Link):
    address: Annotated[str, Field(min_length=3, max_length=300)]

    @model_validator(mode="after")
    def _addr(self):
        try:
            split_host_port(self.address)
        except ValueError as exc:
            raise PydanticCustomError("host_port", "{why}", {"field": "address", "value": self.address,
                                                             "why": str(exc)}) from None
        return self

    @property
    def host(self) -> str:
        """The host without IPv6 brackets (what ``getaddrinfo`` takes)."""
        return split_host_port(self.address)[0]

    @property
    def port_number(self) -> int:
        return split_host_port(self.address)[1]

    @property
    def is_ipv6(self) -> bool:
        """Whether ``address`` is a bracketed IPv6 literal."""
        return split_host_port(self.address)[2]


class TcpLink(_NetLink):
    """TCP (Betaflight SITL's UARTs on 5761…, or a TCP bridge). IPv6 literals are accepted
    as ``[::1]:5761``: the TCP transport connects through ``getaddrinfo`` (AF_INET6)."""

    kind: Literal["tcp"]


class UdpLink(_NetLink):
    """UDP (an ESP32 Wi-Fi ↔ UART transparent bridge); IPv4 only (the UDP transport opens
    an ``AF_INET`` socket)."""

    kind: Literal["udp"]
    local_port: Annotated[int, Field(ge=0, le=65535)] = 0

    @model_validator(mode="after")
    def _ipv4(self):
        if self.is_ipv6:
            raise PydanticCustomError("ipv4_only", "IPv6 is not supported by the UDP link (an IPv4 socket); "
                                      "give an IPv4 address or host name, or use kind = 'tcp'",
                                      {"field": "address", "value": self.address})
        return self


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
    jump_reanchor_samples: Annotated[int, Field(ge=1, le=1_000_000)] = _LIMIT_DEFAULTS["jump_reanchor_samples"]
    pose_rate_hz: PositiveFloat = _LIMIT_DEFAULTS["pose_rate_hz"]
    max_speed_mps: PositiveFloat = _LIMIT_DEFAULTS["max_speed_mps"]
    brake_accel_mps2: PositiveFloat = _LIMIT_DEFAULTS["brake_accel_mps2"]
    max_rate_rad_s: PositiveFloat = _LIMIT_DEFAULTS["max_rate_rad_s"]
    reacquire_accel_mps2: PositiveFloat = _LIMIT_DEFAULTS["reacquire_accel_mps2"]
    reacquire_max_m: PositiveFloat = _LIMIT_DEFAULTS["reacquire_max_m"]
    pose_max_lag_s: PositiveFloat = _LIMIT_DEFAULTS["pose_max_lag_s"]
    frozen_samples: Annotated[int, Field(ge=1, le=1_000_000)] = _LIMIT_DEFAULTS["frozen_samples"]
    hover_thrust_n: PositiveFloat | None = None
    link_timeout_s: PositiveFloat = _LIMIT_DEFAULTS["link_timeout_s"]
    arm_timeout_s: PositiveFloat = _LIMIT_DEFAULTS["arm_timeout_s"]
    preflight_samples: Annotated[int, Field(ge=1, le=1_000_000)] = _LIMIT_DEFAULTS["preflight_samples"]
    throttle_low_us: Annotated[float, Field(ge=1000, le=1200, allow_inf_nan=False)] = _LIMIT_DEFAULTS["throttle_low_us"]
    breach_action: Literal["descend", "disarm"] = _LIMIT_DEFAULTS["breach_action"]
    resume_on_pose_back: bool = _LIMIT_DEFAULTS["resume_on_pose_back"]
    pose_back_samples: Annotated[int, Field(ge=1, le=1_000_000)] = _LIMIT_DEFAULTS["pose_back_samples"]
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

    _warnings: list = PrivateAttr(default_factory=list)

    @property
    def warnings(self) -> tuple[str, ...]:
        """Plausibility warnings found at load (one line each, dotted field first); the
        configuration flies, but a user would want to know. Empty when built directly
        with ``LabConfig.model_validate`` (see :func:`lab_checks`)."""
        return tuple(self._warnings)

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

    Beyond the schema, everything ``quadadrc fly`` builds before and after arming is
    built here — the stick map, the outer loop (observers and laws, through the core),
    the safety limits, the reference — and the plausibility checks of :func:`lab_checks`
    run; their warnings are kept on :attr:`LabConfig.warnings`.

    Raises
    ------
    LabConfigError
        One line per problem.
    """
    if not isinstance(data, Mapping):
        raise LabConfigError([f"the LAB.toml must be a table of sections, got {format_value(data)}"], source)
    try:
        cfg = LabConfig.model_validate(data)
    except ValidationError as exc:
        raise LabConfigError(validation_problems(exc, data, LabConfig, "the LAB.toml reference"), source) from None
    except RecursionError:
        raise LabConfigError(["nested too deeply to validate"], source) from None
    problems, warnings = lab_checks(cfg)
    if problems:
        raise LabConfigError(problems, source)
    cfg._warnings = warnings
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
        if check_files and not p.exists():
            raise LabConfigError([f"pose.{key} = {format_value(getattr(pose, key))}: file not found ({p})"],
                                 str(path))
        if check_files and not p.is_file():
            raise LabConfigError([f"pose.{key} = {format_value(getattr(pose, key))}: not a regular file ({p})"],
                                 str(path))
        warnings = cfg._warnings
        cfg = cfg.model_copy(update={"pose": pose.model_copy(update={key: str(p)})})
        cfg._warnings = list(warnings)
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
            raise LabConfigError([f"stick_map.thrust_hover = {{us = {h.us:g}, thrust_n = {thrust:.4g}, gamma = "
                                  f"{h.gamma:g}, offset = {h.offset:g}}}: the core cannot fit the thrust curve "
                                  f"through this hover point ({msg})"])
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



# --------------------------------------------------------------------------- checks at load

#: Hover thrust above this fraction of the stick map's full-throttle thrust is an error:
#: the controller would keep less than 1/0.8 − 1 = 25 % of hover thrust to climb, brake a
#: descent and hold height while tilted (F cos θ cos φ), and a battery sagging under load
#: takes the rest. Lab quadrotors hover at 25–50 % (the SITL plant: 24 %).
HOVER_FRACTION_MAX = 0.8
#: Above this fraction (50 % margin) the configuration loads with a warning.
HOVER_FRACTION_WARN = 0.65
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
#: Warn when a held-measurement discretization biases ξ̂ by more than this per unit speed
#: ((m/s²) per (m/s)); the paper's gains with rk4 at 5 ms give 0.14.
HOLD_BIAS_WARN = 0.01


def observer_poles(cfg: LabConfig) -> np.ndarray:
    """Magnitudes |s_i| of the designed continuous observer error poles (rad/s), eq. (10)."""
    from quadadrc import core

    o = cfg.gains.observer
    lam = [float(v) for v in core.gpio_gains_hurwitz(o.r, o.zeta, o.wn, o.p)]
    return np.sort(np.abs(np.roots([1.0, *lam[::-1]])))


def hold_bias_per_speed(lambdas: Sequence[float], dt: float, method: str) -> float:
    """Steady bias of the disturbance estimate ξ̂ per unit speed (s⁻¹) of a GPIO
    discretization tracking a constant-speed ramp with no disturbance.

    The observer is linear: its one-step map x̂⁺ = F x̂ + b y is read from the core (one
    step from each unit state, one from the unit measurement), and the constant error of
    the ramp x_k = (k dt, 1, 0, …) solves e = F e + (F x_0 + b dt − x_1). ``sampled``
    (and ``euler``, which uses the new sample) give ≈ 0; a held measurement (``rk4``,
    ``zoh``) does not (README, Observer discretizations).
    """
    from quadadrc import core

    gpio = core.GPIO(lambdas, dt, method)
    n = gpio.n

    def step(x, y):
        gpio.state = x
        return gpio.step(y, 0.0)

    eye = np.eye(n)
    b = step(np.zeros(n), 1.0)
    F = np.column_stack([step(eye[i], 0.0) for i in range(n)])
    x0 = np.zeros(n)
    x0[1] = 1.0
    x1 = x0.copy()
    x1[0] = dt
    err = np.linalg.solve(eye - F, F @ x0 + b * dt - x1)
    return float(err[2])


def _core_refusal(exc: Exception) -> str:
    """The core's reason without the internal call description."""
    return getattr(exc, "reason", None) or str(exc)


def _observer_checks(cfg: LabConfig, problems: list, warnings: list) -> list | None:
    """Observer design and discretization at the loop rate; returns the gains (or None)."""
    from quadadrc import core
    from quadadrc._core import lib

    o, dt, hz = cfg.gains.observer, 1.0 / cfg.rates.loop_hz, cfg.rates.loop_hz
    try:
        lam = [float(v) for v in core.gpio_gains_hurwitz(o.r, o.zeta, o.wn, o.p)]
    except core.CoreError as exc:
        problems.append(f"gains.observer = {{zeta = {o.zeta:g}, wn = {o.wn:g}, p = {o.p}}}: the core cannot design "
                        f"the observer ({_core_refusal(exc)}); use finite zeta, wn, p > 0")
        return None
    if not all(math.isfinite(v) for v in lam):
        problems.append(f"gains.observer = {{zeta = {o.zeta:g}, wn = {o.wn:g}, p = {o.p}}}: the observer gains "
                        f"overflow (λ = {', '.join(f'{v:.3g}' for v in lam)}); use physical zeta, wn and p")
        return None
    poles = observer_poles(cfg)
    fast = float(poles[-1])
    where = f"gains.observer.wn = {o.wn:g}"
    if fast * dt > OBSERVER_POLE_DT_MAX:
        problems.append(f"{where}: the fastest observer pole {fast:.4g} rad/s is beyond the Nyquist rate "
                        f"π × rates.loop_hz = {math.pi * hz:.4g} rad/s; lower wn (or zeta, p) or raise rates.loop_hz")
        return None
    try:
        core.GPIO(lam, dt, o.method)
    except core.CoreError as exc:
        if exc.code != lib.QA_ERR_UNSTABLE:
            problems.append(f"gains.observer = {{zeta = {o.zeta:g}, wn = {o.wn:g}, p = {o.p}}}: the core refuses the "
                            f"observer: {_core_refusal(exc)}; use physical zeta, wn and p")
            return None
        problems.append(f"{where}: the core refuses the observer at rates.loop_hz = {hz:g} with method = "
                        f"{o.method!r}: {_core_refusal(exc)}; lower wn, raise rates.loop_hz or use "
                        f"method = 'sampled'")
        return None
    limit = STABILITY_LIMIT.get(o.method)
    if limit is not None and fast * dt > STABILITY_WARN_FRACTION * limit:
        warnings.append(f"{where}: the fastest observer pole {fast:.4g} rad/s × dt = {fast * dt:.3g} is near the "
                        f"{o.method} stability limit {limit:g}; the discrete poles differ from the design "
                        f"(method = 'sampled' places them exactly)")
    if o.method != "sampled":
        bias = hold_bias_per_speed(lam, dt, o.method)
        if abs(bias) > HOLD_BIAS_WARN:
            speed = _reference_speed(cfg)
            at = f" ({abs(bias) * speed:.3g} m/s² at the reference's {speed:.3g} m/s)" if speed > 0 else ""
            warnings.append(f"gains.observer.method = {o.method!r}: at rates.loop_hz = {hz:g} the held measurement "
                            f"biases the disturbance estimate by {abs(bias):.3g} m/s² per m/s of speed{at}; "
                            f"method = 'sampled' has no such bias")
    return lam


def _reference_speed(cfg: LabConfig) -> float:
    """Largest speed of the configured reference's circle (m/s), 0 without one."""
    spec = cfg.reference
    if spec is None or spec.circle_radius_m <= 0:
        return 0.0
    return 2.0 * math.pi * spec.circle_radius_m / spec.circle_period_s


def _controller_checks(cfg: LabConfig, slowest_observer: float | None, problems: list, warnings: list) -> None:
    g, dt = cfg.gains, 1.0 / cfg.rates.loop_hz
    for axis, k1, k0 in (("z", g.k1z, g.k0z), ("xy", g.k1xy, g.k0xy)):
        # roots of s² + k1 s + k0 (both in the left half-plane for k0, k1 > 0); the larger magnitude
        disc = complex(k1 * k1 - 4.0 * k0) if math.isfinite(k1 * k1) else complex(math.inf)
        fast = abs((-k1 - disc ** 0.5) / 2.0) if math.isfinite(disc.real) else k1
        where = f"gains.k1{axis} = {k1:g}, gains.k0{axis} = {k0:g}"
        if fast * dt > CONTROL_POLE_DT_MAX:
            problems.append(f"{where}: the closed-loop pole {fast:.4g} rad/s × dt = {fast * dt:.3g} exceeds "
                            f"{CONTROL_POLE_DT_MAX:g} at rates.loop_hz = {cfg.rates.loop_hz:g}; lower the gains or "
                            f"raise rates.loop_hz")
        elif fast * dt > CONTROL_POLE_DT_WARN:
            warnings.append(f"{where}: the closed-loop pole {fast:.4g} rad/s is fast for rates.loop_hz = "
                            f"{cfg.rates.loop_hz:g} (|s| dt = {fast * dt:.3g} > {CONTROL_POLE_DT_WARN:g})")
        if slowest_observer is not None and fast > slowest_observer:
            warnings.append(f"{where}: the closed-loop pole {fast:.4g} rad/s is faster than the slowest observer "
                            f"pole {slowest_observer:.4g} rad/s (gains.observer); the estimates lag the loop they "
                            f"feed — raise gains.observer.wn or lower the gains")


def _thrust_checks(cfg: LabConfig, m: Any, problems: list, warnings: list) -> None:
    """Hover thrust and the controller's saturation against what the stick map can send."""
    from quadadrc._core import ffi, lib

    full = lib.qa_stick_us_to_thrust(m, m.us_max, ffi.NULL)
    idle = lib.qa_stick_us_to_thrust(m, m.min_check_us, ffi.NULL)
    hover = cfg.hover_thrust_n
    if cfg.limits.hover_thrust_n is not None:
        where = f"limits.hover_thrust_n = {hover:g}"
    else:
        where = f"gains.mass_kg = {cfg.gains.mass_kg:g}"
    fix = "check gains.mass_kg and the stick map's thrust (thrust_max_n, thrust_hover, thrust_table)"
    if not full > 0:
        problems.append(f"stick_map: full throttle ({m.us_max:g} µs) gives {full:.4g} N; the thrust map must "
                        f"deliver thrust")
        return
    if hover > HOVER_FRACTION_MAX * full:
        problems.append(f"{where}: hover thrust {hover:.4g} N is {100 * hover / full:.0f} % of the stick map's "
                        f"full-throttle {full:.4g} N; allowed: at most {100 * HOVER_FRACTION_MAX:.0f} % so the "
                        f"controller keeps authority; {fix}")
    elif hover > HOVER_FRACTION_WARN * full:
        warnings.append(f"{where}: hover thrust {hover:.4g} N is {100 * hover / full:.0f} % of the stick map's "
                        f"full-throttle {full:.4g} N (above {100 * HOVER_FRACTION_WARN:.0f} %): little margin to "
                        f"climb or reject gusts")
    if hover <= idle:
        problems.append(f"{where}: hover thrust {hover:.4g} N is at or below the thrust at min_check_us "
                        f"({idle:.4g} N): the drone could not descend; {fix}")
    tmax = cfg.gains.thrust_max_n
    weight = cfg.gains.mass_kg * G_MPS2
    if tmax is not None and tmax <= weight:
        problems.append(f"gains.thrust_max_n = {tmax:g}: at or below m g = {weight:.4g} N (gains.mass_kg × g); the "
                        f"controller could not hold hover; allowed: > {weight:.4g} N, e.g. 2 m g")
    elif tmax is not None and tmax > full * (1 + 1e-6):
        problems.append(f"gains.thrust_max_n = {tmax:g}: beyond what the stick map can send; allowed: "
                        f"<= {full:.6g} N (thrust at full throttle)")
    elif tmax is None and 2.0 * cfg.gains.mass_kg * G_MPS2 > full * (1 + 1e-6):
        warnings.append(f"gains.thrust_max_n: the default 2 m g = {2.0 * cfg.gains.mass_kg * G_MPS2:.4g} N exceeds "
                        f"the stick map's full-throttle {full:.4g} N; the stick map clamps — set "
                        f"gains.thrust_max_n <= {full:.4g}")


def _angle_checks(cfg: LabConfig, warnings: list) -> None:
    """The controller's tilt command against the supervisor's breach tilt and the stick's range."""
    g = cfg.gains
    if g.angle_max_rad >= cfg.limits.tilt_limit_rad:
        warnings.append(f"gains.angle_max_rad = {g.angle_max_rad:g}: the controller may command a tilt at or beyond "
                        f"limits.tilt_limit_rad = {cfg.limits.tilt_limit_rad:g}, which the supervisor treats as a "
                        f"breach ({cfg.limits.breach_action}); keep angle_max_rad below it")
    stick = math.radians(cfg.stick_map.angle_limit_deg)
    if g.angle_max_rad > stick:
        warnings.append(f"gains.angle_max_rad = {g.angle_max_rad:g}: beyond stick_map.angle_limit_deg = "
                        f"{cfg.stick_map.angle_limit_deg:g}° ({stick:.3g} rad); the stick map clips the command")


def _limits_problems(cfg: LabConfig) -> list[str]:
    try:
        safety_limits(cfg)
    except (ValueError, TypeError) as exc:
        text = str(exc).removeprefix("invalid SafetyLimits: ")
        return [f"limits.{part.strip()}" for part in text.split("; ")]
    return []


def lab_checks(cfg: LabConfig) -> tuple[list[str], list[str]]:
    """Everything ``quadadrc fly`` would refuse, and what a user would want to be told.

    Builds what :func:`quadadrc.runtime.loop.build_fly_loop` builds — the stick map
    (:class:`quadadrc.sticks.StickMap`), the :class:`quadadrc.core.OuterLoop` (built only
    on entering FLYING, after arming), the :class:`SafetyLimits`, the reference — and
    checks plausibility against the thresholds of this module: hover thrust inside the
    stick map with margin, the controller's thrust limit between m g and full throttle,
    its tilt command against the breach tilt and the stick's range, observer poles
    against the Nyquist rate and the method's stability limit, controller poles against
    the loop period and the observer, and the measurement-hold bias.

    Returns
    -------
    (problems, warnings) : (list of str, list of str)
        One line each, naming the LAB.toml field. Problems make the file unusable.
    """
    from quadadrc import core
    from quadadrc.sticks import StickMap as CoreStickMap

    problems: list[str] = []
    warnings: list[str] = []
    try:
        m = stick_map(cfg)
        CoreStickMap(m)
    except LabConfigError as exc:
        problems += exc.problems
        m = None
    except (core.CoreError, core.ConfigError) as exc:
        problems.append(f"stick_map: the core refuses the map ({_core_refusal(exc)})")
        m = None
    if m is not None:
        _thrust_checks(cfg, m, problems, warnings)
    _angle_checks(cfg, warnings)
    lam = _observer_checks(cfg, problems, warnings)
    _controller_checks(cfg, None if lam is None else float(observer_poles(cfg)[0]), problems, warnings)
    if lam is not None:
        try:
            core.OuterLoop(outer_params(cfg))
        except (core.CoreError, core.ConfigError) as exc:
            problems.append(f"gains: the core refuses the outer loop ({_core_refusal(exc)}); check the gains, "
                            f"thrust_max_n, angle_max_rad and tilt_cos_min")
    problems += _limits_problems(cfg)
    spec = cfg.reference
    try:
        core.Reference(spec.segments((0.0, 0.0, 0.0)) if spec is not None else
                       [{"kind": "hold", "p0": [0.0, 0.0, 1.0]}])
    except (core.CoreError, core.ConfigError) as exc:
        problems.append(f"reference: the core refuses the reference ({_core_refusal(exc)})")
    return problems, warnings
