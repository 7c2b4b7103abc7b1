"""The paper model's scenario (``plant.model = "paper"``): TOML validated with pydantic,
converted to ``qa_sim_config``.

A scenario names the plant, the initial state, the reference, the disturbances, the
outer loop (:class:`~quadadrc.config.outer.OuterLoopSpec`: the ADRC position loop, its
period, and the saturations and guards every outer law shares so that comparisons are
fair), one section per controller (``controller.adrc`` the attitude ADRC,
``controller.ct``, ``controller.pid``), the run settings and the metric settings. Every
number lives in the file; nothing here holds a default that the paper's study depends on
except where the file may leave a field out on purpose (zero disturbance, zero initial
velocity …).

Loading never raises a traceback at the user: every problem becomes one line of a
:class:`ScenarioError` naming the field by its dotted path (the same path ``--set``
takes), the bad value and what is allowed. The flight scenario (``plant.model =
"rigid"``) is :mod:`quadadrc.config.flight`; :func:`load_scenario` reads either.

Examples
--------
>>> scn = load_scenario("scenarios/paper-sim.toml", ["run.duration_s=3"])  # doctest: +SKIP
>>> cfg = core_config(scn, "adrc")                                         # doctest: +SKIP
>>> quadadrc.core.simulate(cfg)                                            # doctest: +SKIP
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Mapping, Sequence

from pydantic import BaseModel, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from quadadrc import CONTROLLERS, core
from quadadrc._core import lib
from quadadrc.config.base import (FileSpec, FiniteFloat, HurwitzGain, NonNegativeFloat, PositiveFloat, ProblemsError,
                                  Renamed, Strict, Vec3, multiple_of, name_old_keys, read_config, rename_fields,
                                  validation_problems)
from quadadrc.config.outer import (LATENCY_FIELDS, MEASURED, ObserverSpec, OuterLoopSpec, observer_check,
                                   outer_checks, outer_params, outer_renames)
from quadadrc.config.plant import PaperPlantSpec, PlantSpec
from quadadrc.config.reference import ReferenceSpec, max_speeds

__all__ = ["ScenarioError", "ScenarioSpec", "load_scenario", "validate_scenario", "core_config",
           "check_with_core", "is_flight", "RENAMED", "MAX_STEPS", "MAX_LOG_EVERY", "MetricSettingsSpec"]

#: Most steps a run may take: the core counts them in a C ``long``, 32 bits on the
#: Cortex-M4 (``qa_sim_check`` / ``qa_flight_check`` refuse more than 2·10⁹).
MAX_STEPS = 2_000_000_000

#: Largest ``log_every`` (a C ``int``).
MAX_LOG_EVERY = 2**31 - 1

ControllerName = Literal["adrc", "ct", "pid"]


class ScenarioError(ProblemsError):
    """A scenario cannot be used; ``problems`` holds one line per problem (CLI: exit code 2)."""

    what = "scenario"


#: Fields of the paper scenario that moved when its ADRC position loop became the shared
#: :class:`OuterLoopSpec` (kept: read at the new place with a deprecation warning).
RENAMED = (
    Renamed("run.controller_period_s", "outer_loop.period_s"),
    Renamed("outer_loop.nominal_mass_kg", "outer_loop.mass_kg"),
    Renamed("controller.adrc.observer_method", "outer_loop.observer_method"),
    Renamed("controller.adrc.observer_init_from_state", "outer_loop.observer_init_from_state"),
    Renamed("controller.adrc.position", "outer_loop.gains"),
    Renamed("controller.adrc.observer.x", "outer_loop.observer.x"),
    Renamed("controller.adrc.observer.y", "outer_loop.observer.y"),
    Renamed("controller.adrc.observer.z", "outer_loop.observer.z"),
) + outer_renames()


# --------------------------------------------------------------------------- state, disturbances

class InitialStateSpec(Strict):
    """Initial position, orientation (ψ, θ, φ) and their rates."""

    position_m: Vec3 = [0.0, 0.0, 0.0]
    angles_rad: Vec3 = [0.0, 0.0, 0.0]
    velocity_mps: Vec3 = [0.0, 0.0, 0.0]
    rates_radps: Vec3 = [0.0, 0.0, 0.0]


# --------------------------------------------------------------------------- disturbances

class SineSpec(Strict):
    """One term ``amp sin(freq t + phase)`` of a disturbance."""

    amp: FiniteFloat
    freq_radps: NonNegativeFloat
    phase_rad: FiniteFloat = 0.0


class DisturbanceSpec(Strict):
    """d(t, v) = constant + slope t − drag v + Σ sines, per unit mass (acceleration units).

    ``v`` is the rate of the channel's own coordinate. In z, −g is added by the plant.
    """

    constant: FiniteFloat = 0.0
    slope: FiniteFloat = 0.0
    drag: FiniteFloat = 0.0
    sines: Annotated[list[SineSpec], Field(max_length=lib.QA_DIST_SINES)] = []


class DisturbancesSpec(Strict):
    """One disturbance per channel: x, y, z (m/s²) and ψ, θ, φ (rad/s²)."""

    x: DisturbanceSpec = DisturbanceSpec()
    y: DisturbanceSpec = DisturbanceSpec()
    z: DisturbanceSpec = DisturbanceSpec()
    psi: DisturbanceSpec = DisturbanceSpec()
    theta: DisturbanceSpec = DisturbanceSpec()
    phi: DisturbanceSpec = DisturbanceSpec()


# --------------------------------------------------------------------------- ADRC attitude

class AttitudeObserversSpec(Strict):
    """One GPIO per orientation error (ψ, θ, φ), discretized by ``outer_loop.observer_method``."""

    psi: ObserverSpec
    theta: ObserverSpec
    phi: ObserverSpec


class AdrcAttitudeSpec(Strict):
    """Gains K0η, K1η of eq. (32) (same for ψ, θ, φ) and the |τ| limit."""

    k0: HurwitzGain
    k1: HurwitzGain
    tau_max_radps2: PositiveFloat


class AdrcControllerSpec(Strict):
    """Linear ADRC: the position loop is ``[outer_loop]`` (§2–§3); here the orientation (§4)."""

    observer: AttitudeObserversSpec
    attitude: AdrcAttitudeSpec


# --------------------------------------------------------------------------- CT

class CtChannelSpec(Strict):
    """Continuous-twisting gains (§5), either from ``L`` or explicit k1 … k4."""

    L: PositiveFloat | None = None
    k1: PositiveFloat | None = None
    k2: PositiveFloat | None = None
    k3: PositiveFloat | None = None
    k4: PositiveFloat | None = None
    nu_max: PositiveFloat
    out_max: PositiveFloat

    @model_validator(mode="after")
    def _gains_given(self) -> "CtChannelSpec":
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


class CtControllerSpec(Strict):
    """Continuous twisting on position and orientation, σ̇ from the true state or a RED."""

    rate_source: Literal["true_state", "red"] = "red"  # σ̇ from the true state, or from a RED
    red_L_pos: PositiveFloat
    red_L_att: PositiveFloat
    position: CtChannelSpec
    attitude: CtChannelSpec


# --------------------------------------------------------------------------- PID

class PidGainsSpec(Strict):
    """PID with derivative on measurement, PT1-filtered D, clamped I and output."""

    kp: NonNegativeFloat
    ki: NonNegativeFloat = 0.0
    kd: NonNegativeFloat = 0.0
    i_limit: NonNegativeFloat
    out_limit: PositiveFloat
    d_cutoff_hz: NonNegativeFloat = 0.0


class PidAttitudeSpec(Strict):
    """Cascaded angle P → rate PID (a Betaflight-like angle mode)."""

    kp_angle: PositiveFloat
    rate_max_radps: PositiveFloat
    rate: PidGainsSpec


class PidControllerSpec(Strict):
    """PID baseline: one gain set for x, y, z (output m/s²) and one for ψ, θ, φ."""

    position: PidGainsSpec
    attitude: PidAttitudeSpec


class ControllersSpec(Strict):
    """The controllers a scenario defines (``adrc``, ``ct``, ``pid``)."""

    adrc: AdrcControllerSpec | None = None
    ct: CtControllerSpec | None = None
    pid: PidControllerSpec | None = None

# --------------------------------------------------------------------------- run settings

class RunSettingsSpec(Strict):
    """Fixed-step settings: plant step, duration, statistics window, the controllers run.
    The controller period of every law is ``outer_loop.period_s``."""

    dt_s: PositiveFloat
    duration_s: PositiveFloat
    integrator: Literal["euler", "rk4"] = "euler"
    transient_s: NonNegativeFloat = 0.0
    log_every: Annotated[int, Field(ge=1, le=MAX_LOG_EVERY)] = 1
    controllers: Annotated[list[ControllerName], Field(min_length=1)]
    # GiB the logged signals of all runs may take; `simulate` refuses a longer run before
    # allocating (rows = duration_s / outer_loop.period_s / log_every + 1, 58 signals × 8 B)
    memory_budget_gib: PositiveFloat = core.MEMORY_BUDGET_GIB

    @model_validator(mode="after")
    def _steps(self) -> "RunSettingsSpec":
        if not multiple_of(self.duration_s, self.dt_s):
            raise PydanticCustomError(
                "duration_multiple", "not an integer multiple of dt_s = {dt}",
                {"field": "duration_s", "value": self.duration_s, "dt": self.dt_s})
        if self.transient_s >= self.duration_s:
            raise PydanticCustomError(
                "transient", "must be below duration_s = {d}",
                {"field": "transient_s", "value": self.transient_s, "d": self.duration_s})
        return self


class MetricSettingsSpec(Strict):
    """Settings of the indices: RMS window T of eqs. (33)–(34) and the high-frequency measures."""

    rms_window_s: PositiveFloat = 1.0
    hf_cutoff_hz: PositiveFloat = 5.0
    settle_fraction: Annotated[float, Field(gt=0, lt=1)] = 0.05


class ScenarioSpec(FileSpec):
    """A whole paper-model scenario file."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    plant: PlantSpec
    initial_state: InitialStateSpec = InitialStateSpec()
    reference: ReferenceSpec
    disturbances: DisturbancesSpec = DisturbancesSpec()
    outer_loop: OuterLoopSpec
    controller: ControllersSpec
    run: RunSettingsSpec
    metrics: MetricSettingsSpec = MetricSettingsSpec()

    @model_validator(mode="after")
    def _consistent(self) -> "ScenarioSpec":
        if not isinstance(self.plant, PaperPlantSpec):  # a rigid plant is read by FlightScenarioSpec
            raise PydanticCustomError("plant_model", "this table layout is for model = 'paper'",
                                      {"field": "plant.model", "value": self.plant.model})
        missing = [c for c in self.run.controllers if getattr(self.controller, c) is None]
        if missing:
            raise PydanticCustomError(
                "controller_undefined", "names {missing} without a [controller.<name>] section; defined: {have}",
                {"field": "run.controllers", "value": self.run.controllers, "missing": missing,
                 "have": self.defined_controllers()})
        for key in LATENCY_FIELDS:
            if getattr(self.outer_loop, key) == MEASURED:
                raise PydanticCustomError("measured", "the paper model has no delays to measure; give seconds (0)",
                                          {"field": f"outer_loop.{key}", "value": MEASURED})
        if self.outer_loop.thrust_max_n is None:
            raise PydanticCustomError("thrust_max", "required in a paper scenario (no stick map to take it from)",
                                      {"field": "outer_loop.thrust_max_n", "value": None})
        dt, ts, run = self.run.dt_s, self.outer_loop.period_s, self.run
        if dt > ts * (1 + 1e-9):
            raise PydanticCustomError(
                "dt_period", "exceeds outer_loop.period_s = {ts}; allowed: dt_s <= the controller period",
                {"field": "run.dt_s", "value": dt, "ts": ts})
        if not multiple_of(ts, dt):
            raise PydanticCustomError(
                "period_multiple", "not an integer multiple of run.dt_s = {dt}",
                {"field": "outer_loop.period_s", "value": ts, "dt": dt})
        if ts > run.duration_s:
            raise PydanticCustomError(
                "period_long", "is longer than run.duration_s = {d}",
                {"field": "outer_loop.period_s", "value": ts, "d": run.duration_s})
        if run.duration_s / ts > MAX_STEPS:
            raise PydanticCustomError(
                "too_long", "is more than {n} controller periods of {ts} s; the core counts steps in 32 bits",
                {"field": "run.duration_s", "value": run.duration_s, "n": f"{MAX_STEPS:.0e}", "ts": ts})
        if not multiple_of(run.duration_s, ts):
            raise PydanticCustomError(
                "duration_multiple", "not an integer multiple of outer_loop.period_s = {ts}",
                {"field": "run.duration_s", "value": run.duration_s, "ts": ts})
        return self

    def defined_controllers(self) -> list[str]:
        """Names of the controller sections present, in the order of :data:`CONTROLLERS`."""
        return [c for c in CONTROLLERS if getattr(self.controller, c) is not None]


def is_flight(scn: Any) -> bool:
    """Whether ``scn`` is a flight scenario (rigid plant)."""
    from quadadrc.config.flight import FlightScenarioSpec

    return isinstance(scn, FlightScenarioSpec)


# --------------------------------------------------------------------------- loading

def _scenario_class(data: Mapping[str, Any]) -> type[BaseModel]:
    """The top-level model for a raw scenario: the flight scenario's for a rigid plant."""
    from quadadrc.config.flight import FlightScenarioSpec

    plant = data.get("plant") if isinstance(data, Mapping) else None
    return FlightScenarioSpec if isinstance(plant, Mapping) and plant.get("model") == "rigid" else ScenarioSpec


def _renamed(cls: type[BaseModel]) -> tuple:
    from quadadrc.config import flight

    return flight.RENAMED if cls is flight.FlightScenarioSpec else RENAMED


def validate_scenario(data: Mapping[str, Any], source: str = "", warnings: Sequence[str] = ()):
    """Validate a raw scenario mapping.

    ``plant.model`` selects the layout: "paper" → :class:`ScenarioSpec`, "rigid" →
    :class:`~quadadrc.config.flight.FlightScenarioSpec`. Old field names (:data:`RENAMED`)
    are read at their new place, with a deprecation line on ``warnings``.

    Parameters
    ----------
    data : mapping
        The scenario as read from TOML (after ``extends`` and overrides).
    source : str
        Origin used in error messages.
    warnings : sequence of str
        Warnings found before (reading, overrides), kept on the result.

    Returns
    -------
    ScenarioSpec or FlightScenarioSpec

    Raises
    ------
    ScenarioError
        With one line per problem.
    """
    cls = _scenario_class(data)
    found = list(warnings)
    if isinstance(data, dict):
        data = dict(data)
        problems = rename_fields(data, _renamed(cls), found)
        if problems:
            raise ScenarioError(problems, source)
    try:
        scn = cls.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(validation_problems(exc, data, cls, "the scenario reference"), source) from None
    scn._warnings = found
    return scn


def read_scenario(path: str | Path, overrides: Sequence[str] = ()) -> tuple[dict, list[str], dict[str, str]]:
    """The raw mapping of a scenario file (``extends`` resolved, old names renamed,
    overrides applied), the deprecation warnings found, and the overrides given by an old
    name (new key → old key)."""
    from quadadrc.config import flight

    return read_config(path, overrides, ScenarioError, tuple(dict.fromkeys(RENAMED + flight.RENAMED)), extends=True)


def load_scenario(path: str | Path, overrides: Sequence[str] = (), check: bool = True):
    """Read, override, validate and (by default) check a scenario against the core.

    Parameters
    ----------
    path : str or path-like
        The TOML file.
    overrides : sequence of str
        ``a.b.c=value`` items applied before validation (values parsed as TOML).
    check : bool
        Also run :func:`check_with_core` for every defined controller (its warnings are
        added to the scenario's ``warnings``).

    Returns
    -------
    ScenarioSpec or FlightScenarioSpec

    Raises
    ------
    ScenarioError
        Unreadable file, TOML syntax, a bad override, a field that does not validate, or
        a configuration the core refuses.
    """
    data, warnings, aliases = read_scenario(path, overrides)
    try:
        scn = validate_scenario(data, str(path), warnings)
        if check:
            check_with_core(scn, source=str(path))
    except ScenarioError as exc:
        raise name_old_keys(exc, aliases) from None
    return scn


# --------------------------------------------------------------------------- to the core

def _dist(d: DisturbanceSpec) -> dict:
    n = lib.QA_DIST_SINES
    pad = lambda xs: xs + [0.0] * (n - len(xs))  # noqa: E731
    return {"constant": d.constant, "slope": d.slope, "drag": d.drag,
            "amp": pad([s.amp for s in d.sines]), "freq": pad([s.freq_radps for s in d.sines]),
            "phase": pad([s.phase_rad for s in d.sines])}


def _plant(scn: ScenarioSpec) -> dict:
    p = scn.plant
    ds = scn.disturbances
    return {"mass_kg": p.mass_kg, "ixx": p.inertia_kgm2.xx, "iyy": p.inertia_kgm2.yy, "izz": p.inertia_kgm2.zz,
            "g": p.g_mps2, "gyroscopic": int(p.gyroscopic),
            "dist": [_dist(getattr(ds, c)) for c in ("x", "y", "z", "psi", "theta", "phi")]}


def _pid(g: PidGainsSpec) -> dict:
    return g.model_dump()


def scenario_outer_params(scn: ScenarioSpec) -> dict:
    """``qa_outer_params`` of the scenario's outer loop (mass default: the plant's)."""
    return outer_params(scn.outer_loop, g=scn.plant.g_mps2, mass_kg=scn.plant.mass_kg)


def core_config(scn: ScenarioSpec, outer: str, attitude: str | None = None) -> dict:
    """The core configuration dict (``qa_sim_config`` fields) for one controller.

    Every defined controller's parameters are filled; ``outer`` and ``attitude`` select
    the laws that run (a controller name selects both).

    Parameters
    ----------
    scn : ScenarioSpec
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
    if is_flight(scn):
        raise ScenarioError([f"plant.model = 'rigid': scenario {scn.name!r} is a flight scenario; "
                             "use flight_config()"])
    attitude = outer if attitude is None else attitude
    for which, name in (("outer", outer), ("attitude", attitude)):
        if name not in CONTROLLERS:
            raise ScenarioError([f"{which} = {name!r}: unknown controller; allowed: {', '.join(CONTROLLERS)}"])
        if getattr(scn.controller, name) is None:
            raise ScenarioError([f"controller.{name}: not defined in scenario {scn.name!r}; "
                                 f"defined: {', '.join(scn.defined_controllers())}"])
    run, s0 = scn.run, scn.initial_state
    adrc, ct, pid = scn.controller.adrc, scn.controller.ct, scn.controller.pid
    cfg: dict[str, Any] = {
        "plant": _plant(scn),
        "reference": scn.reference.core(),
        "x0": s0.position_m + s0.angles_rad + s0.velocity_mps + s0.rates_radps,
        "dt_s": run.dt_s, "duration_s": run.duration_s,
        "integrator": run.integrator, "transient_s": run.transient_s, "log_every": run.log_every,
        "outer": outer, "attitude": attitude,
        "outer_loop": scenario_outer_params(scn),
        "observer_init_from_state": int(scn.outer_loop.observer_init_from_state),
    }
    if adrc:
        o = adrc.observer
        cfg.update({
            "obs_att": [{"r": m.r, "lambda": m.gains()} for m in (o.psi, o.theta, o.phi)],
            "att": [{"k0": adrc.attitude.k0, "k1": adrc.attitude.k1,
                     "tau_max": adrc.attitude.tau_max_radps2}] * 3,
        })
    if ct:
        cfg.update({"ct_pos": [ct.position.gains()] * 3, "ct_att": [ct.attitude.gains()] * 3,
                    "ct_rate_source": {"true_state": "true", "red": "red"}[ct.rate_source],
                    "red_L_pos": ct.red_L_pos, "red_L_att": ct.red_L_att})
    if pid:
        a = pid.attitude
        cfg.update({"pid_pos": [_pid(pid.position)] * 3,
                    "pid_att": [{"kp_angle": a.kp_angle, "rate_max": a.rate_max_radps, "rate": _pid(a.rate)}] * 3})
    return cfg


def check_with_core(scn: ScenarioSpec, controllers: Sequence[str] | None = None, source: str = "") -> None:
    """Ask the core to accept every part of the scenario; report refusals with the field path.

    Checks the plant, the reference, the outer loop (:func:`~quadadrc.config.outer.outer_checks`
    at the reference's speeds: observers, hold bias, controller poles), the attitude
    observers at the controller period, the CT and PID gains, then each controller's whole
    configuration. Warnings are added to ``scn.warnings``.

    Raises
    ------
    ScenarioError
        One line per refusal, naming the scenario field and the core's reason.
    """
    if is_flight(scn):
        from quadadrc.config.flight import check_flight_with_core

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
    ref = attempt("reference", core.Reference, scn.reference.core())
    speeds = max_speeds(scn.reference, scn.run.duration_s) if ref is not None else (0.0, 0.0, 0.0)
    found, warned = outer_checks(scn.outer_loop, scenario_outer_params(scn), speeds_mps=speeds,
                                 mass_field="plant.mass_kg")
    problems += found
    ol, adrc, ct, pid = scn.outer_loop, scn.controller.adrc, scn.controller.ct, scn.controller.pid
    if adrc:
        for axis in ("psi", "theta", "phi"):
            observer_check(getattr(adrc.observer, axis), f"controller.adrc.observer.{axis}", ol.period_s,
                           ol.observer_method, problems, warned, period_name="outer_loop.period_s",
                           method_name="outer_loop.observer_method")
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
    scn._warnings.extend(w for w in warned if w not in scn._warnings)
