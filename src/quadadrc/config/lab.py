"""LAB.toml: how a lab flies — pose source, flight-controller link, Betaflight mode, rates,
the outer loop, safety limits, stick-mapping calibration, AUX channels, flight plan, log
directory.

``[outer_loop]`` is the same :class:`~quadadrc.config.outer.OuterLoopSpec` as a scenario's:
a scenario's table pastes here unchanged and means the same (``period_s`` may be left out:
1 / ``rates.loop_hz``; given, ``rates.loop_hz`` defaults to 1 / ``period_s`` and both must
agree). The old ``[gains]`` table and LAB.toml's old stick-map thrust fields are read with
a deprecation warning (:data:`RENAMED`, README "Configuration").

Validated with pydantic (unknown keys are errors). Loading never shows a traceback: every
problem becomes one line of a :class:`LabConfigError` naming the dotted field (the path
``--set`` takes), the bad value and what is allowed — the same style as
:mod:`quadadrc.scenario`. Nothing is written anywhere by loading.

Loading also builds what ``quadadrc fly`` builds before and after arming (stick map,
outer loop through the core, safety limits, reference) and checks plausibility
(:func:`lab_checks`): what ``fly`` would refuse is refused here; what flies but deserves
a look (a held-measurement observer bias, little hover margin …) is kept, one line each,
on :attr:`LabConfigSpec.warnings` for the CLI to print.

Relative paths in ``[pose]`` (``log``, ``scenario``) are resolved against the LAB.toml's
directory; ``log_dir`` is relative to the working directory of the run.

Examples
--------
>>> cfg = load_lab_config("examples/lab-paper.toml", ["limits.tilt_limit_rad=0.6"])  # doctest: +SKIP
>>> limits = safety_limits(cfg); smap = stick_map(cfg); params = outer_params(cfg)  # doctest: +SKIP
"""
from __future__ import annotations

import copy
import dataclasses
import ipaddress
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Sequence, Union

from pydantic import Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from quadadrc.config.base import (FileSpec, NonNegativeFloat, PositiveFloat, ProblemsError, Renamed,
                                  Strict, Vec3, format_value, name_old_keys, read_config, rename_fields,
                                  validation_problems)
from quadadrc.config.inner import InnerLoopModelSpec
from quadadrc.config.outer import OuterLoopSpec, outer_checks, outer_renames
from quadadrc.config.outer import outer_params as spec_outer_params
from quadadrc.config.plant import G_MPS2
from quadadrc.config.reference import FlightPlanSpec, max_speeds
from quadadrc.config.sticks import StickMapSpec, ThrustFromPlantSpec
from quadadrc.config.sticks import stick_map_fields as spec_stick_map_fields
from quadadrc.msp.codec import DEFAULT_MAX_PAYLOAD_BYTES
from quadadrc.runtime.safety import SafetyLimits

__all__ = [
    "LabConfigError", "LabConfigSpec", "load_lab_config", "validate_lab_config", "safety_limits",
    "stick_map", "stick_map_fields", "outer_params", "MOCAP_SYSTEMS", "lab_checks", "RENAMED",
    "HOVER_FRACTION_MAX", "HOVER_FRACTION_WARN", "split_host_port",
]

#: System names of the PyPI ``motioncapture`` package's ``connect(type, …)``.
MOCAP_SYSTEMS = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "nokov", "vrpn",
                 "motionanalysis", "mock")


class LabConfigError(ProblemsError):
    """A LAB.toml cannot be used; ``problems`` holds one line per problem (CLI: exit code 2)."""

    what = "lab configuration"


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

class MocapPoseSpec(Strict):
    """Motion capture through the PyPI ``motioncapture`` package (optional extra)."""

    kind: Literal["motioncapture"]
    system: Literal[MOCAP_SYSTEMS]  # type: ignore[valid-type]
    hostname: NonEmpty
    body: NonEmpty


class UdpPoseSpec(Strict):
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


class ReplayPoseSpec(Strict):
    """Poses from one of our flight logs, with injected faults."""

    kind: Literal["replay"]
    log: NonEmpty
    speed: NonNegativeFloat = 1.0           # 1 = real time, 0 = as fast as possible
    dropout_prob: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0
    dropout_burst_s: NonNegativeFloat = 0.0  # each dropout lasts this long (0: one sample)
    latency_s: NonNegativeFloat = 0.0
    jitter_s: NonNegativeFloat = 0.0
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0


class SimPoseSpec(Strict):
    """The simulator as the pose source (software in the loop)."""

    kind: Literal["sim"]
    scenario: NonEmpty


PoseSourceSpec = Annotated[Union[MocapPoseSpec, UdpPoseSpec, ReplayPoseSpec, SimPoseSpec], Field(discriminator="kind")]

# --------------------------------------------------------------------------- FC link

BetaflightVersion = Literal["4.3", "4.4", "4.5", "4.6"]


#: ``fc.max_payload_bytes`` bounds. 64: the largest reply the loop reads (MSP_STATUS_EX,
#: MSP_RC with 18 channels = 36 bytes) fits with room; 4096: MSP v2's u16 size allows
#: 65535, but no command we use comes near 4 kB and a bounded decoder buffer keeps a
#: corrupted size field from holding the link while 64 kB of noise arrive.
MAX_PAYLOAD_RANGE = (64, 4096)


class _LinkSpec(Strict):
    betaflight_version: BetaflightVersion = "4.5"
    #: largest MSP payload the link's decoder accepts (MspSetpointSink's max_payload_bytes;
    #: default the codec's: Betaflight's 320-byte reply buffer)
    max_payload_bytes: Annotated[int, Field(ge=MAX_PAYLOAD_RANGE[0], le=MAX_PAYLOAD_RANGE[1])] = \
        DEFAULT_MAX_PAYLOAD_BYTES


class SerialLinkSpec(_LinkSpec):
    """A serial port (USB VCP, UART, or a Bluetooth-serial ESP32 bridge)."""

    kind: Literal["serial"]
    port: NonEmpty
    baud: Annotated[int, Field(gt=0, le=12_000_000)] = 115200


class _NetLinkSpec(_LinkSpec):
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


class TcpLinkSpec(_NetLinkSpec):
    """TCP (Betaflight SITL's UARTs on 5761…, or a TCP bridge). IPv6 literals are accepted
    as ``[::1]:5761``: the TCP transport connects through ``getaddrinfo`` (AF_INET6)."""

    kind: Literal["tcp"]


class UdpLinkSpec(_NetLinkSpec):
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


FcLinkSpec = Annotated[Union[SerialLinkSpec, TcpLinkSpec, UdpLinkSpec], Field(discriminator="kind")]

# --------------------------------------------------------------------------- rates


class RatesSpec(Strict):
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



# --------------------------------------------------------------------------- limits

_LIMIT_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SafetyLimits)}


class LimitsSpec(Strict):
    """The fields of :class:`quadadrc.runtime.safety.SafetyLimits` (same names and units).

    ``hover_thrust_n`` defaults to ``outer_loop.mass_kg`` × g.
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
    setpoint_rate_rad_s: PositiveFloat = _LIMIT_DEFAULTS["setpoint_rate_rad_s"]
    prediction_horizon_s: NonNegativeFloat = _LIMIT_DEFAULTS["prediction_horizon_s"]
    hold_fence_margin_m: NonNegativeFloat = _LIMIT_DEFAULTS["hold_fence_margin_m"]
    hold_tilt_max_rad: Annotated[float, Field(gt=0, le=1.5, allow_inf_nan=False)] = \
        _LIMIT_DEFAULTS["hold_tilt_max_rad"]
    attitude_lag_s: Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)] = _LIMIT_DEFAULTS["attitude_lag_s"]

    @model_validator(mode="after")
    def _box(self):
        for i, axis in enumerate("xyz"):
            if not self.geofence_min_m[i] < self.geofence_max_m[i]:
                raise PydanticCustomError("geofence", "{axis} must exceed geofence_min_m's {lo}",
                                          {"field": "geofence_max_m", "value": self.geofence_max_m, "axis": axis,
                                           "lo": self.geofence_min_m[i]})
        return self


# --------------------------------------------------------------------------- aux, root

class AuxSpec(Strict):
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



# --------------------------------------------------------------------------- the file

class LabConfigSpec(FileSpec):
    """A whole LAB.toml."""

    name: NonEmpty = "lab"
    mode: Literal["rx_msp", "msp_override"]
    pose: PoseSourceSpec
    fc: FcLinkSpec
    rates: RatesSpec = RatesSpec()
    outer_loop: OuterLoopSpec
    limits: LimitsSpec = LimitsSpec()
    stick_map: StickMapSpec = StickMapSpec()
    aux: AuxSpec = AuxSpec()
    reference: FlightPlanSpec | None = None
    inner_loop_model: InnerLoopModelSpec | None = None
    log_dir: NonEmpty = "logs"

    @model_validator(mode="after")
    def _cross(self):
        if self.outer_loop.mass_kg is None:
            raise PydanticCustomError("mass", "required in a LAB.toml (the mass the laws use, kg)",
                                      {"field": "outer_loop.mass_kg", "value": None})
        if isinstance(self.stick_map.thrust, ThrustFromPlantSpec):
            raise PydanticCustomError("thrust_map", "a LAB.toml has no plant to identify it from (no plant); "
                                      "give source = 'table', 'curve' or 'hover'",
                                      {"field": "stick_map.thrust.source", "value": "from_plant"})
        period, hz = self.outer_loop.period_s, self.rates.loop_hz
        if abs(period * hz - 1.0) > 1e-9:
            raise PydanticCustomError("period", "must be 1 / rates.loop_hz = {p} s (give one of the two)",
                                      {"field": "outer_loop.period_s", "value": period, "p": f"{1.0 / hz:g}"})
        if self.limits.pose_timeout_s < 1.0 / self.rates.loop_hz:
            raise PydanticCustomError("timeout", "must be at least one loop period ({p} s)",
                                      {"field": "limits.pose_timeout_s", "value": self.limits.pose_timeout_s,
                                       "p": f"{1.0 / self.rates.loop_hz:.4f}"})
        return self

    @property
    def hover_thrust_n(self) -> float:
        """``limits.hover_thrust_n``, or m g."""
        return self.limits.hover_thrust_n or self.outer_loop.mass_kg * G_MPS2


# --------------------------------------------------------------------------- old names

#: LAB.toml's fields that moved into ``[outer_loop]`` (kept: read at the new place with a
#: deprecation warning). ``[gains.observer]`` (one design for x, y, z) becomes
#: ``[outer_loop.observer.x]``, ``.y`` and ``.z``; the stick map's thrust fields become
#: ``stick_map.thrust`` (:func:`_old_tables`).
RENAMED = (
    Renamed("gains.mass_kg", "outer_loop.mass_kg"),
    Renamed("gains.k1z", "outer_loop.gains.k1z"),
    Renamed("gains.k0z", "outer_loop.gains.k0z"),
    Renamed("gains.k1xy", "outer_loop.gains.k1xy"),
    Renamed("gains.k0xy", "outer_loop.gains.k0xy"),
    Renamed("gains.thrust_max_n", "outer_loop.thrust_max_n"),
    Renamed("gains.angle_max_rad", "outer_loop.angle_max_rad"),
    Renamed("gains.tilt_cos_min", "outer_loop.tilt_cos_min"),
    Renamed("gains.u_z_min_mps2", "outer_loop.u_z_min_mps2"),
    Renamed("gains.k_psi", "outer_loop.heading.k_psi_per_s"),
    Renamed("gains.yaw_rate_max_radps", "outer_loop.heading.yaw_rate_max_radps"),
    Renamed("gains.observer.method", "outer_loop.observer_method"),
    Renamed("gains.yaw_rate_max", "outer_loop.heading.yaw_rate_max_radps", keep=False),
    Renamed("gains.yaw_rate_max_rad_s", "outer_loop.heading.yaw_rate_max_radps", keep=False),
) + outer_renames()

#: Old ``[stick_map]`` thrust fields → ``stick_map.thrust = {source = ...}`` keys.
_OLD_THRUST = {"thrust_table": "table", "thrust_hover": "hover"}
_OLD_CURVE = {"thrust_max_n": "max_n", "thrust_gamma": "gamma", "thrust_offset": "offset"}


def _old_tables(data: dict, warnings: list[str]) -> list[str]:
    """``[gains.observer]`` → ``outer_loop.observer.{x,y,z}``; the old stick-map thrust
    fields → ``stick_map.thrust``. Returns the problems (old and new given together)."""
    problems = []
    gains = data.get("gains")
    if isinstance(gains, dict) and isinstance(gains.get("observer"), dict):
        ol = data.setdefault("outer_loop", {})
        if isinstance(ol, dict) and "observer" in ol:
            problems.append("gains.observer: give only outer_loop.observer (the new place of this table)")
        elif isinstance(ol, dict):
            obs = gains.pop("observer")
            ol["observer"] = {axis: {"tuning": "hurwitz", **obs} for axis in "xyz"}
            warnings.append("gains.observer: deprecated table, read as outer_loop.observer.x, .y and .z "
                            "(tuning = 'hurwitz'); write those")
        if not gains:
            del data["gains"]
    sm = data.get("stick_map")
    if not isinstance(sm, dict):
        return problems
    old = [k for k in (*_OLD_THRUST, *_OLD_CURVE) if k in sm]
    if not old:
        return problems
    if "thrust" in sm:
        return problems + [f"stick_map.{old[0]}: give only stick_map.thrust (the new form of the thrust map)"]
    tables = [k for k in _OLD_THRUST if k in sm]
    if len(tables) > 1:
        return problems + ["stick_map.thrust_hover: give thrust_table or thrust_hover, not both"]
    if tables and isinstance(sm[tables[0]], dict):
        thrust = {"source": _OLD_THRUST[tables[0]], **sm.pop(tables[0])}
    else:
        thrust = {"source": "curve", "max_n": 25.0}  # the core's default curve
    for key, new in _OLD_CURVE.items():
        if key in sm:
            value = sm.pop(key)
            if thrust["source"] == "curve":
                thrust[new] = value
    sm["thrust"] = thrust
    warnings.append(f"stick_map.{', stick_map.'.join(old)}: deprecated, read as stick_map.thrust = "
                    f"{{source = {thrust['source']!r}, ...}}; write that")
    return problems


def _rename(data: dict, warnings: list[str]) -> list[str]:
    problems = rename_fields(data, RENAMED, warnings)
    return problems + _old_tables(data, warnings)


def _period(data: dict) -> None:
    """``outer_loop.period_s`` from ``rates.loop_hz`` or the other way round, where one is left out."""
    ol, rates = data.get("outer_loop"), data.get("rates", {})
    if not isinstance(ol, dict) or not isinstance(rates, dict):
        return
    hz, period = rates.get("loop_hz", 200.0), ol.get("period_s")
    number = (int, float)
    if period is None and isinstance(hz, number) and not isinstance(hz, bool) and hz > 0:
        ol["period_s"] = 1.0 / hz
    elif "loop_hz" not in rates and isinstance(period, number) and not isinstance(period, bool) and period > 0:
        data["rates"] = dict(rates, loop_hz=1.0 / period)


# --------------------------------------------------------------------------- loading

def validate_lab_config(data: Mapping[str, Any], source: str = "", warnings: Sequence[str] = ()) -> LabConfigSpec:
    """Validate a raw LAB mapping (as read from TOML, after overrides).

    Old names (:data:`RENAMED`, ``[gains]``) are read at their new place with a
    deprecation warning. Beyond the schema, everything ``quadadrc fly`` builds before and
    after arming is built here — the stick map, the outer loop (observers and laws,
    through the core), the safety limits, the reference — and the plausibility checks of
    :func:`lab_checks` run; their warnings are kept on :attr:`LabConfigSpec.warnings`.

    Raises
    ------
    LabConfigError
        One line per problem.
    """
    if not isinstance(data, Mapping):
        raise LabConfigError([f"the LAB.toml must be a table of sections, got {format_value(data)}"], source)
    found = list(warnings)
    try:
        data = copy.deepcopy(dict(data))
    except RecursionError:
        raise LabConfigError(["nested too deeply to validate"], source) from None
    problems = _rename(data, found)
    if problems:
        raise LabConfigError(problems, source)
    _period(data)
    try:
        cfg = LabConfigSpec.model_validate(data)
    except ValidationError as exc:
        raise LabConfigError(validation_problems(exc, data, LabConfigSpec, "the LAB.toml reference"),
                             source) from None
    except RecursionError:
        raise LabConfigError(["nested too deeply to validate"], source) from None
    problems, checked = lab_checks(cfg)
    if problems:
        raise LabConfigError(problems, source)
    cfg._warnings = found + checked
    return cfg


def load_lab_config(path: str | Path, overrides: Sequence[str] = (), check_files: bool = True) -> LabConfigSpec:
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
    LabConfigSpec
        With ``pose.log`` / ``pose.scenario`` made absolute (relative to the file).

    Raises
    ------
    LabConfigError
        Unreadable file, TOML syntax, a bad override, a field that does not validate.
    """
    path = Path(path)
    data, warnings, aliases = read_config(path, overrides, LabConfigError, RENAMED)
    try:
        cfg = validate_lab_config(data, str(path), warnings)
    except LabConfigError as exc:
        raise name_old_keys(exc, aliases) from None
    pose = cfg.pose
    key = "log" if isinstance(pose, ReplayPoseSpec) else "scenario" if isinstance(pose, SimPoseSpec) else None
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
        found = cfg._warnings
        cfg = cfg.model_copy(update={"pose": pose.model_copy(update={key: str(p)})})
        cfg._warnings = list(found)
    return cfg


# --------------------------------------------------------------------------- conversions

def safety_limits(cfg: LabConfigSpec) -> SafetyLimits:
    """The :class:`SafetyLimits` of a configuration (hover thrust m g unless given)."""
    d = cfg.limits.model_dump()
    d["hover_thrust_n"] = cfg.hover_thrust_n
    d["geofence_min_m"] = tuple(d["geofence_min_m"])
    d["geofence_max_m"] = tuple(d["geofence_max_m"])
    return SafetyLimits(**d)


def stick_map_fields(cfg: LabConfigSpec) -> dict:
    """``qa_stick_map`` fields (for :func:`quadadrc.core.fill_struct`), thrust map included;
    ``angle_from_rates`` defaults from ``fc.betaflight_version`` (4.5+: true).

    Raises
    ------
    LabConfigError
        A hover thrust map the core cannot fit.
    """
    try:
        return spec_stick_map_fields(cfg.stick_map, angle_from_rates=cfg.fc.betaflight_version in ("4.5", "4.6"),
                                     hover_thrust_n=cfg.outer_loop.mass_kg * G_MPS2)
    except ValueError as exc:
        raise LabConfigError([str(exc)]) from None


def stick_map(cfg: LabConfigSpec):
    """A filled, validated cffi ``qa_stick_map *`` (the same map the simulator uses).

    Raises
    ------
    LabConfigError
        When the core refuses the map (e.g. a hover point it cannot fit).
    """
    from quadadrc._core import ffi, lib
    from quadadrc.config.sticks import new_stick_map
    from quadadrc.core import ConfigError

    try:
        m = new_stick_map(stick_map_fields(cfg))
    except ConfigError as exc:
        raise LabConfigError([str(exc)]) from None
    rc = lib.qa_stick_map_validate(m)
    if rc != lib.QA_OK:
        msg = ffi.string(lib.qa_status_message(rc)).decode()
        raise LabConfigError([f"stick_map: the core refuses the map ({msg})"])
    return m


def outer_params(cfg: LabConfigSpec) -> dict:
    """Fields of ``qa_outer_params`` for :class:`quadadrc.core.OuterLoop` (thrust limits
    left out of ``[outer_loop]``: 0 and 2 m g)."""
    return spec_outer_params(cfg.outer_loop, g=G_MPS2, thrust_min_n=0.0,
                             thrust_max_n=2.0 * cfg.outer_loop.mass_kg * G_MPS2)


# --------------------------------------------------------------------------- checks at load

#: Hover thrust above this fraction of the stick map's full-throttle thrust is an error:
#: the controller would keep less than 1/0.8 − 1 = 25 % of hover thrust to climb, brake a
#: descent and hold height while tilted (F cos θ cos φ), and a battery sagging under load
#: takes the rest. Lab quadrotors hover at 25–50 % (the SITL plant: 24 %).
HOVER_FRACTION_MAX = 0.8
#: Above this fraction (50 % margin) the configuration loads with a warning.
HOVER_FRACTION_WARN = 0.65

def _thrust_checks(cfg: LabConfigSpec, m: Any, problems: list, warnings: list) -> None:
    """Hover thrust and the controller's saturation against what the stick map can send."""
    from quadadrc._core import ffi, lib

    full = lib.qa_stick_us_to_thrust(m, m.us_max, ffi.NULL)
    idle = lib.qa_stick_us_to_thrust(m, m.min_check_us, ffi.NULL)
    hover = cfg.hover_thrust_n
    if cfg.limits.hover_thrust_n is not None:
        where = f"limits.hover_thrust_n = {hover:g}"
    else:
        where = f"outer_loop.mass_kg = {cfg.outer_loop.mass_kg:g}"
    fix = "check outer_loop.mass_kg and the stick map's thrust (stick_map.thrust)"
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
    tmax, mass = cfg.outer_loop.thrust_max_n, cfg.outer_loop.mass_kg
    if tmax is not None and tmax > full * (1 + 1e-6):
        problems.append(f"outer_loop.thrust_max_n = {tmax:g}: beyond what the stick map can send; allowed: "
                        f"<= {full:.6g} N (thrust at full throttle)")
    elif tmax is None and 2.0 * mass * G_MPS2 > full * (1 + 1e-6):
        warnings.append(f"outer_loop.thrust_max_n: the default 2 m g = {2.0 * mass * G_MPS2:.4g} N exceeds "
                        f"the stick map's full-throttle {full:.4g} N; the stick map clamps — set "
                        f"outer_loop.thrust_max_n <= {full:.4g}")


def _core_refusal(exc: Exception) -> str:
    """The core's reason without the internal call description."""
    return getattr(exc, "reason", None) or str(exc)


def _angle_checks(cfg: LabConfigSpec, warnings: list) -> None:
    """The controller's tilt command against the supervisor's breach tilt and the stick's range."""
    g = cfg.outer_loop
    if g.angle_max_rad >= cfg.limits.tilt_limit_rad:
        warnings.append(f"outer_loop.angle_max_rad = {g.angle_max_rad:g}: the controller may command a tilt at or "
                        f"beyond limits.tilt_limit_rad = {cfg.limits.tilt_limit_rad:g}, which the supervisor treats "
                        f"as a breach ({cfg.limits.breach_action}); keep angle_max_rad below it")
    plan, heading = cfg.reference, g.heading
    if plan is not None and abs(plan.yaw_rate_radps) > heading.yaw_rate_max_radps:
        warnings.append(f"reference.yaw_rate_radps = {plan.yaw_rate_radps:g}: beyond outer_loop.heading."
                        f"yaw_rate_max_radps = {heading.yaw_rate_max_radps:g}; the heading loop clips the turn and "
                        f"the heading falls behind")
    stick = math.radians(cfg.stick_map.angle_limit_deg)
    if g.angle_max_rad > stick:
        warnings.append(f"outer_loop.angle_max_rad = {g.angle_max_rad:g}: beyond stick_map.angle_limit_deg = "
                        f"{cfg.stick_map.angle_limit_deg:g}° ({stick:.3g} rad); the stick map clips the command")


def _limits_problems(cfg: LabConfigSpec) -> list[str]:
    try:
        safety_limits(cfg)
    except (ValueError, TypeError) as exc:
        text = str(exc).removeprefix("invalid SafetyLimits: ")
        return [f"limits.{part.strip()}" for part in text.split("; ")]
    return []


def lab_checks(cfg: LabConfigSpec) -> tuple[list[str], list[str]]:
    """Everything ``quadadrc fly`` would refuse, and what a user would want to be told.

    Builds what :func:`quadadrc.runtime.loop.build_fly_loop` builds — the stick map
    (:class:`quadadrc.sticks.StickMap`), the :class:`quadadrc.core.OuterLoop` (built only
    on entering FLYING, after arming), the :class:`SafetyLimits`, the reference — and
    checks plausibility: hover thrust inside the stick map with margin, the controller's
    thrust limit between m g and full throttle, its tilt command against the breach tilt
    and the stick's range, and the outer loop's acceptance checks
    (:func:`~quadadrc.config.outer.outer_checks`: observer poles against the Nyquist rate
    and the method's stability limit, the measurement-hold bias at the flight plan's
    speeds, controller poles against the period and the observer), and with an
    ``[inner_loop_model]`` (``quadadrc identify``) the delay margin of the linearized loop
    (:func:`quadadrc.margin.margin_checks`).

    Returns
    -------
    (problems, warnings) : (list of str, list of str)
        One line each, naming the LAB.toml field. Problems make the file unusable.
    """
    from quadadrc import core
    from quadadrc.sticks import StickMap

    problems: list[str] = []
    warnings: list[str] = []
    try:
        m = stick_map(cfg)
        StickMap(m)
    except LabConfigError as exc:
        problems += exc.problems
        m = None
    except (core.CoreError, core.ConfigError) as exc:
        problems.append(f"stick_map: the core refuses the map ({_core_refusal(exc)})")
        m = None
    if m is not None:
        _thrust_checks(cfg, m, problems, warnings)
    _angle_checks(cfg, warnings)
    plan = (cfg.reference or FlightPlanSpec()).reference()   # without one: the 1 m climb in 3 s
    try:
        speeds = max_speeds(plan)
    except (core.CoreError, core.ConfigError) as exc:
        problems.append(f"reference: the core refuses the reference ({_core_refusal(exc)})")
        speeds = [0.0, 0.0, 0.0]
    found, warned = outer_checks(cfg.outer_loop, outer_params(cfg), speeds_mps=speeds)
    problems += found
    warnings += warned
    if cfg.inner_loop_model is not None:   # the delay margin against the identified inner loop
        found, warned = cfg.inner_loop_model.checks(outer_params(cfg))
        problems += [f"inner_loop_model: {p}" for p in found]
        warnings += [f"inner_loop_model: {w}" for w in warned]
    problems += _limits_problems(cfg)
    return problems, warnings
