"""The flight scenario (``plant.model = "rigid"``): the experiment of §8 in silico
(``flight_sim.h``), converted to ``qa_flight_config``.

Rigid body with rotors, Betaflight-like inner loop (``[inner_loop]``, its stick map
``[inner_loop.sticks]`` a :class:`~quadadrc.config.sticks.StickMapSpec`), motion capture,
setpoint link, wind, and the outer ADRC loop ``[outer_loop]``: the same
:class:`~quadadrc.config.outer.OuterLoopSpec` as the paper model's and LAB.toml's. Fields
of the inner loop, the stick map and the seeds may be left out: the core's documented
defaults (Betaflight 4.4, ``qa_bf_params_default`` / ``qa_stick_map_default``) apply.
"""
from __future__ import annotations

from typing import Annotated, Any, Iterable, Literal, Mapping, Sequence

from pydantic import BaseModel, Field, model_validator
from pydantic_core import PydanticCustomError

from quadadrc import core
from quadadrc._core import lib
from quadadrc.config.base import (FileSpec, FiniteFloat, Fraction, NonNegativeFloat, NonNegativeVec3, PositiveFloat,
                                  Renamed, Strict, Vec3, check_table, format_value, multiple_of)
from quadadrc.config.outer import MEASURED, OuterLoopSpec, outer_checks, outer_params, outer_renames
from quadadrc.config.plant import G_MPS2, PlantSpec, RigidPlantSpec
from quadadrc.config.reference import ReferenceSpec, max_speeds
from quadadrc.config.scenario import MAX_LOG_EVERY, MAX_STEPS, MetricSettingsSpec, ScenarioError
from quadadrc.config.sticks import FIELD_NAMES, StickMapSpec, ThrustFromPlantSpec, new_stick_map, stick_map_fields

__all__ = ["FlightScenarioSpec", "flight_config", "flight_variants", "check_flight_with_core", "WIND_RUN",
           "NO_WIND_RUN", "RENAMED"]

#: Old names of the flight scenario's fields: the outer loop's names elsewhere, refused
#: with the current name (the flight scenario's tables kept their names).
RENAMED: tuple[Renamed, ...] = outer_renames()

OptNonNeg = NonNegativeFloat | None
OptPos = PositiveFloat | None
OptNonNegVec3 = NonNegativeVec3 | None
Seed = Annotated[int, Field(ge=0, le=2**31 - 1)]


class FlightInitialStateSpec(Strict):
    """Start: at rest, level, rotors at idle, at ``position_m`` with heading ``yaw_rad``."""

    position_m: Vec3
    yaw_rad: FiniteFloat = 0.0




class InnerLoopSpec(Strict):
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
    sticks: StickMapSpec


class MocapSpec(Strict):
    """Motion capture (``qa_mocap_params``): rate, latency (delivery latency + U[0, jitter),
    order kept), white noise, dropped frames."""

    rate_hz: PositiveFloat
    latency_s: NonNegativeFloat
    jitter_s: NonNegativeFloat = 0.0
    pos_noise_m: NonNegativeFloat
    ang_noise_rad: NonNegativeFloat
    drop_prob: Fraction
    seed: Seed | None = None


class LinkSpec(Strict):
    """The setpoint link (``qa_link_params``): delay latency + U[0, jitter), loss."""

    latency_s: NonNegativeFloat
    jitter_s: NonNegativeFloat
    loss_prob: Fraction
    seed: Seed | None = None


class SensingSpec(Strict):
    """Pose measurement and the setpoint link."""

    mocap: MocapSpec
    link: LinkSpec


class FanTableSpec(Strict):
    """Air speed against distance along the fan's axis (Table 1 of the paper)."""

    distance_m: Annotated[list[PositiveFloat], Field(min_length=1, max_length=lib.QA_WIND_TABLE_MAX)]
    speed_mps: Annotated[list[NonNegativeFloat], Field(min_length=1, max_length=lib.QA_WIND_TABLE_MAX)]

    @model_validator(mode="after")
    def _table(self) -> "FanTableSpec":
        check_table(self, "distance_m", "speed_mps", ["distance_m"])
        return self


class FanConeSpec(Strict):
    """The jet's widening cone: radius r(d) = radius_m + spread (d − ref_distance_m)."""

    radius_m: PositiveFloat
    ref_distance_m: NonNegativeFloat
    spread: NonNegativeFloat
    edge: Annotated[float, Field(gt=0, le=2, allow_inf_nan=False)]


class FanSpec(Strict):
    """A fan at a fixed point blowing along ``axis`` (``wind.h``)."""

    enabled: bool = True
    position_m: Vec3
    axis: Vec3
    table: FanTableSpec
    beyond: Literal["taper", "zero"] = "taper"
    taper_m: PositiveFloat
    cone: FanConeSpec

    @model_validator(mode="after")
    def _axis(self) -> "FanSpec":
        if not any(abs(a) > 0 for a in self.axis):
            raise PydanticCustomError("axis_zero", "must not be the zero vector",
                                      {"field": "axis", "value": self.axis})
        return self


class TurbulenceSpec(Strict):
    """First-order Gauss–Markov turbulence: std = sigma_mps + intensity · local fan speed."""

    sigma_mps: NonNegativeVec3 = [0.0, 0.0, 0.0]
    intensity: NonNegativeFloat = 0.0
    tau_s: PositiveFloat


class WindSpec(Strict):
    """Air velocity field: optional fan, uniform wind, optional turbulence."""

    fan: FanSpec | None = None
    uniform_mps: Vec3 = [0.0, 0.0, 0.0]
    turbulence: TurbulenceSpec | None = None
    seed: Seed | None = None

    def active(self) -> bool:
        """Whether any wind blows (fan on, uniform wind or turbulence)."""
        fan = self.fan is not None and self.fan.enabled
        turb = self.turbulence is not None and (any(self.turbulence.sigma_mps) or self.turbulence.intensity > 0)
        return fan or any(self.uniform_mps) or bool(turb)




class FlightRunSpec(Strict):
    """Duration and logging of a flight run; ``compare_without_wind`` also runs the no-wind twin."""

    duration_s: PositiveFloat
    transient_s: NonNegativeFloat = 0.0
    log_every: Annotated[int, Field(ge=1, le=MAX_LOG_EVERY)] = 1
    compare_without_wind: bool = False
    #: largest memory the run's logged signals may take (GiB); above it the run is refused
    memory_budget_gib: PositiveFloat = core.MEMORY_BUDGET_GIB


class FlightScenarioSpec(FileSpec):
    """A whole flight scenario file (``plant.model = "rigid"``)."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    plant: PlantSpec
    initial_state: FlightInitialStateSpec
    reference: ReferenceSpec
    inner_loop: InnerLoopSpec
    sensing: SensingSpec
    wind: WindSpec = WindSpec()
    outer_loop: OuterLoopSpec
    run: FlightRunSpec
    metrics: MetricSettingsSpec = MetricSettingsSpec()

    @model_validator(mode="after")
    def _consistent(self) -> "FlightScenarioSpec":
        if not isinstance(self.plant, RigidPlantSpec):
            raise PydanticCustomError("plant_model", "this table layout is for model = 'rigid'",
                                      {"field": "plant.model", "value": self.plant.model})
        dt, ts, run = 1.0 / self.inner_loop.loop_hz, self.outer_loop.period_s, self.run
        if ts > run.duration_s:
            raise PydanticCustomError(
                "period_long", "is longer than run.duration_s = {d}",
                {"field": "outer_loop.period_s", "value": ts, "d": run.duration_s})
        if not multiple_of(ts, dt):
            raise PydanticCustomError(
                "period_multiple", "not an integer multiple of the inner-loop step 1/loop_hz = {dt} s",
                {"field": "outer_loop.period_s", "value": ts, "dt": f"{dt:g}"})
        if run.duration_s / dt > MAX_STEPS:
            raise PydanticCustomError(
                "too_long", "is more than {n} inner-loop steps of {dt} s; the core counts steps in 32 bits",
                {"field": "run.duration_s", "value": run.duration_s, "n": f"{MAX_STEPS:.0e}", "dt": f"{dt:g}"})
        if not multiple_of(run.duration_s, ts):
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
        if self.inner_loop.sticks.thrust is None:
            raise PydanticCustomError(
                "thrust_map", "required in a flight scenario, e.g. {{source = 'from_plant'}}",
                {"field": "inner_loop.sticks.thrust", "value": None})
        return self

    def defined_controllers(self) -> list[str]:
        """The flight chain runs the outer ADRC loop only."""
        return ["adrc"]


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
def _sticks(scn: "FlightScenarioSpec") -> tuple[dict, str]:
    """``qa_stick_map`` fields and the binding's ``thrust_map`` mode."""
    st = scn.inner_loop.sticks
    fields = stick_map_fields(st, hover_thrust_n=_controller_mass(scn) * G_MPS2, where="inner_loop.sticks")
    return fields, "from_plant" if isinstance(st.thrust, ThrustFromPlantSpec) else "as_given"


def _controller_mass(scn: "FlightScenarioSpec") -> float:
    """The mass the laws use: ``outer_loop.mass_kg``, else the plant's."""
    return scn.outer_loop.mass_kg if scn.outer_loop.mass_kg is not None else scn.plant.mass_kg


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

    m = new_stick_map(sticks_fields, "inner_loop.sticks")
    return fraction * lib.qa_stick_us_to_thrust(m, getattr(m, us_key), ffi.NULL)


def flight_outer_params(scn: "FlightScenarioSpec", sticks: Mapping[str, Any], mode: str) -> dict:
    """``qa_outer_params`` of the flight scenario's outer loop. Thrust limits left out:
    F at throttle min_check and 0.8 × F at full throttle of the stick map (from the plant:
    the flight stepper derives them after identifying the map)."""
    limits = {}
    if mode == "as_given":
        limits = {"thrust_min_n": _stick_thrust(sticks, "min_check_us", 1.0),
                  "thrust_max_n": _stick_thrust(sticks, "us_max", 0.8)}
    params = outer_params(scn.outer_loop, g=G_MPS2, mass_kg=_controller_mass(scn), **limits)
    # "measured": what quadadrc fly would measure in this flight (runtime/latency.py)
    mocap, link = scn.sensing.mocap, scn.sensing.link
    if params["pose_latency_s"] == MEASURED:
        params["pose_latency_s"] = mocap.latency_s + 0.5 * mocap.jitter_s
    if params["input_latency_s"] == MEASURED:
        params["input_latency_s"] = link.latency_s + 0.5 * link.jitter_s
    return params


def flight_config(scn: FlightScenarioSpec, wind: bool = True) -> dict:
    """The flight configuration (fields of ``qa_flight_config``) for :func:`quadadrc.flight.new_flight_config`.

    Parameters
    ----------
    scn : FlightScenarioSpec
        A validated flight scenario.
    wind : bool
        False: the no-wind twin (fan off, no uniform wind, no turbulence; all else equal).

    Returns
    -------
    dict
    """
    if not isinstance(scn, FlightScenarioSpec):
        raise ScenarioError([f"plant.model = {scn.plant.model!r}: not a flight scenario; use core_config()"])
    p, il, run = scn.plant, scn.inner_loop, scn.run
    sticks, mode = _sticks(scn)
    bf = _given(il, _BF_KEYS)
    bf["sticks"] = sticks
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
        "reference": scn.reference.core(),
        "duration_s": run.duration_s, "transient_s": run.transient_s, "log_every": run.log_every,
        "outer_loop": flight_outer_params(scn, sticks, mode),
        "observer_init_from_state": int(scn.outer_loop.observer_init_from_state),
    }


#: Run names of a flight scenario's variants (also their output directories).
WIND_RUN, NO_WIND_RUN = "wind", "no_wind"


def flight_variants(scn: FlightScenarioSpec) -> dict[str, dict]:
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
                names += [f"{where}.{FIELD_NAMES.get(k, k)} = {format_value(value[k])}" for k in inner]
                if not inner and refused(section, {key: value}):
                    names.append(where)
            elif refused(section, {key: value}):
                names.append(f"{where} = {format_value(value)}")
    return names


def check_flight_with_core(scn: FlightScenarioSpec, source: str = "") -> None:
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
        core.Reference(scn.reference.core())
    except (core.CoreError, core.ConfigError) as exc:
        refuse("reference", exc)
    status("inner_loop.sticks", lib.qa_stick_map_validate(ffi.addressof(c.bf, "sticks")), "stick map")
    status("inner_loop", lib.qa_bf_init(ffi.new("qa_bf *"), ffi.addressof(c, "bf")), "Betaflight-like loop",
           ("bf",), bf_ok)
    mo = scn.sensing.mocap
    if (mo.latency_s + mo.jitter_s) * mo.rate_hz > lib.QA_MOCAP_RING - 2:
        problems.append(f"sensing.mocap.latency_s = {mo.latency_s!r}: refused by the core: holds more than "
                        f"{lib.QA_MOCAP_RING - 2} frames (its ring) at rate_hz = {mo.rate_hz:g}; allowed: latency_s "
                        f"+ jitter_s <= {(lib.QA_MOCAP_RING - 2) / mo.rate_hz:g} s")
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
    try:
        speeds = max_speeds(scn.reference, scn.run.duration_s)
    except (core.CoreError, core.ConfigError):  # refused above
        speeds = [0.0, 0.0, 0.0]
    found, warned = outer_checks(ol, fields["outer_loop"], speeds_mps=speeds, mass_field="plant.mass_kg")
    problems += found
    if not found:
        status("outer_loop", lib.qa_outer_check(ffi.addressof(c, "outer_loop")), "outer loop")
    f_full = lib.qa_stick_us_to_thrust(ffi.addressof(c.bf, "sticks"), c.bf.sticks.us_max, ffi.NULL)
    if c.outer_loop.z.thrust_max_n > f_full * (1 + 1e-6):
        problems.append(f"outer_loop.thrust_max_n = {c.outer_loop.z.thrust_max_n:.6g}: beyond what the stick map "
                        f"can send; allowed: <= {f_full:.6g} N (thrust at full throttle)")
    if not problems:
        status("scenario", lib.qa_flight_check(c), "flight configuration")
    if problems:
        raise ScenarioError(problems, source)
    scn._warnings.extend(w for w in warned if w not in scn._warnings)
