"""The paper's flight experiment in silico (EQUATIONS.md §8): typed access to the C core.

The whole chain runs in C in one call (``core/include/quadadrc/flight_sim.h``): reference
→ motion capture (200 Hz, latency, noise, drops) → GPIO observers and the ADRC z / x–y
laws every 5 ms → heading loop → stick map (θ*, φ*, yaw rate, F → RC µs) → setpoint link
(latency, jitter, loss) → Betaflight-like angle-mode loop at 4 kHz → rigid body with
rotors in the fan's wind field. This module only moves values in and out of the C
structs; it holds no model arithmetic of its own.

Examples
--------
>>> res = simulate_flight({"duration_s": 5.0})                        # doctest: +SKIP
>>> res["xi_z_hat_mps2"][-1]                                          # doctest: +SKIP
-9.81...
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from quadadrc._core import ffi, lib
from quadadrc.core import (
    MEMORY_BUDGET_GIB, ConfigError, SimResult, check, fill_struct, gpio_gains_hurwitz, outer_loop_fields,
    reference_fields, run_stepper, struct_to_dict,
)

__all__ = [
    "FLIGHT_SIGNALS", "RIGID_METHODS", "WIND_BEYOND", "default_flight_config", "new_flight_config",
    "simulate_flight", "FanWind", "MotionCapture", "Link", "thrust_map_from_plant",
]

#: Logged signal names with units, in the core's column order (``qa_flight_signal_name``).
FLIGHT_SIGNALS: tuple[str, ...] = tuple(
    ffi.string(lib.qa_flight_signal_name(i)).decode() for i in range(lib.QA_FS_COUNT))

RIGID_METHODS = {"euler": lib.QA_RIGID_EULER, "rk4": lib.QA_RIGID_RK4}
WIND_BEYOND = {"zero": lib.QA_WIND_BEYOND_ZERO, "taper": lib.QA_WIND_BEYOND_TAPER}
FRAMES = {"x": lib.QA_FRAME_X, "plus": lib.QA_FRAME_PLUS}


def _enum(value: Any, table: Mapping[str, int], what: str) -> Any:
    if isinstance(value, str):
        try:
            return table[value.lower()]
        except KeyError:
            raise ConfigError(f"{what} must be one of {sorted(table)}, got {value!r}") from None
    return value


def _observer_fields(obs: Any, where: str) -> Any:
    """An observer given as {"r", "zeta", "wn", "p"} becomes {"r", "lambda"} (eq. 10)."""
    if not isinstance(obs, Mapping) or "lambda" in obs or not ({"zeta", "wn"} & set(obs)):
        return obs
    extra = set(obs) - {"r", "zeta", "wn", "p"}
    if extra:
        raise ConfigError(f"{where}: unknown keys {sorted(extra)} (use r, zeta, wn, p or r, lambda)")
    r = int(obs.get("r", 1))
    try:
        lam = gpio_gains_hurwitz(r, float(obs["zeta"]), float(obs["wn"]), obs.get("p"))
    except KeyError as e:
        raise ConfigError(f"{where}: missing {e.args[0]!r}") from None
    return {"r": r, "lambda": [float(v) for v in lam]}


def default_flight_config() -> dict:
    """The core's documented defaults (``qa_flight_config_default``) as a nested dict."""
    c = ffi.new("qa_flight_config *")
    check(lib.qa_flight_config_default(c), "qa_flight_config_default")
    return struct_to_dict(c)


def thrust_map_from_plant(config: Any) -> None:
    """Set the stick map's thrust curve of a ``qa_flight_config *`` from its plant and mixer.

    See ``qa_flight_thrust_map_from_plant``: F = F_max (u0 + (1 − u0) t)², exact for the
    rigid body's rotors behind the Betaflight-like mixer at zero attitude demand.
    """
    check(lib.qa_flight_thrust_map_from_plant(ffi.addressof(config, "body"), ffi.addressof(config, "bf"),
                                              ffi.addressof(config.bf, "sticks")),
          "thrust map from the plant")


def new_flight_config(values: Mapping[str, Any] | None = None) -> Any:
    """A ``qa_flight_config *``: the core's defaults overridden by a nested mapping.

    Parameters
    ----------
    values : mapping, optional
        Fields of ``qa_flight_config`` by their C names (nested tables for the structs;
        only the given fields change). Conveniences: ``body_method`` ("euler", "rk4"),
        the enumerations of ``outer_loop`` by name (:func:`quadadrc.core.outer_loop_fields`),
        ``wind.beyond`` ("zero", "taper"), ``body.frame`` ("x", "plus"); ``reference`` may
        be a list of segments (kinds by name); each ``outer_loop.obs`` entry may be
        ``{"r", "zeta", "wn", "p"}`` (gains by eq. 10).
        The extra key ``thrust_map`` is ``"from_plant"`` (default: the stick map's thrust
        curve is re-identified from the configured plant and mixer, and unless given the
        law's thrust limits follow it: F(throttle 0) and 0.8 F(full)) or ``"as_given"``.

    Returns
    -------
    cffi ``qa_flight_config *``

    Raises
    ------
    ConfigError
        An unknown field, a wrong shape or type.
    """
    v = dict(values or {})
    mode = v.pop("thrust_map", "from_plant")
    if mode not in ("from_plant", "as_given"):
        raise ConfigError(f"thrust_map must be 'from_plant' or 'as_given', got {mode!r}")
    if "body_method" in v:
        v["body_method"] = _enum(v["body_method"], RIGID_METHODS, "body_method")
    if isinstance(v.get("wind"), Mapping) and "beyond" in v["wind"]:
        v["wind"] = dict(v["wind"], beyond=_enum(v["wind"]["beyond"], WIND_BEYOND, "wind.beyond"))
    if isinstance(v.get("body"), Mapping) and "frame" in v["body"]:
        v["body"] = dict(v["body"], frame=_enum(v["body"]["frame"], FRAMES, "body.frame"))
    if isinstance(v.get("reference"), (list, tuple)):
        v["reference"] = reference_fields(v["reference"])
    if "outer_loop" in v:
        ol = outer_loop_fields(v["outer_loop"])
        if "obs" in ol:
            if not isinstance(ol["obs"], (list, tuple)):
                raise ConfigError("outer_loop.obs must be a list of three observers (x, y, z)")
            ol["obs"] = [_observer_fields(o, f"outer_loop.obs[{i}]") for i, o in enumerate(ol["obs"])]
        v["outer_loop"] = ol
    c = ffi.new("qa_flight_config *")
    check(lib.qa_flight_config_default(c), "qa_flight_config_default")
    fill_struct(c, v)
    if mode == "from_plant":
        body = ffi.new("qa_rigid_params *", c.body)
        check(lib.qa_rigid_params_init(body), "flight configuration: body")
        thrust_map_from_plant(c)
        ol = v.get("outer_loop", {})
        z = ol.get("z", {}) if isinstance(ol.get("z"), Mapping) else {}
        sticks = ffi.addressof(c.bf, "sticks")
        if "thrust_min_n" not in z:
            c.outer_loop.z.thrust_min_n = lib.qa_stick_us_to_thrust(sticks, c.bf.sticks.min_check_us, ffi.NULL)
        if "thrust_max_n" not in z:
            c.outer_loop.z.thrust_max_n = 0.8 * lib.qa_stick_us_to_thrust(sticks, c.bf.sticks.us_max, ffi.NULL)
    return c


def _summary(s: Any) -> dict:
    d = struct_to_dict(s)
    d["diverged"] = bool(d["diverged"])
    return d


def simulate_flight(config: Mapping[str, Any] | Any | None = None, log: bool = True,
                    memory_budget_gib: float = MEMORY_BUDGET_GIB) -> SimResult:
    """Run the flight experiment in silico through the C core.

    Parameters
    ----------
    config : mapping or cffi ``qa_flight_config *``, optional
        See :func:`new_flight_config` (default: the core's defaults, a hover at the start).
    log : bool
        Keep every signal (:data:`FLIGHT_SIGNALS`, one row per outer tick).
    memory_budget_gib : float
        Refuse (before allocating) a log buffer larger than this.

    Returns
    -------
    SimResult
        ``signals`` by name; ``summary`` with ``position_error_rms_m``,
        ``max_position_error_m``, ``max_position_error_at_s``, ``yaw_error_rms_rad``,
        ``thrust_rms_n``, saturation counts, ``longest_thrust_saturation_s``,
        mocap/link counters, ``diverged`` …

    Raises
    ------
    ConfigError, CoreError
        On an invalid configuration (nothing is run).
    BudgetError
        The log buffer would exceed ``memory_budget_gib`` (nothing is allocated or run).
    """
    cfg = config if isinstance(config, ffi.CData) else new_flight_config(config)
    signals, summary = run_stepper(cfg, lib.qa_flight_check, lib.qa_flight_rows, lib.qa_flight_run,
                                   "qa_flight_summary *", FLIGHT_SIGNALS, "simulate_flight", log,
                                   memory_budget_gib)
    return SimResult(signals, _summary(summary))


def _points(points: Any) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (3,) or (N, 3), got {p.shape}")
    return p


class FanWind:
    """The fan's wind field (``wind.h``): air velocity and the drag force it causes.

    Parameters
    ----------
    params : mapping, optional
        Fields of ``qa_wind_params`` overriding the §8 defaults (fan at (−3, 0, 1) m
        blowing +x, table 4.5 … 1.0 m/s at 1 … 5 m, cone 0.5 m at 1 m widening 0.25 m/m).
        ``beyond`` may be "zero" or "taper".

    Raises
    ------
    ConfigError, CoreError
        Unknown field; invalid table or cone.
    """

    def __init__(self, params: Mapping[str, Any] | None = None):
        p = ffi.new("qa_wind_params *")
        lib.qa_wind_params_default(p)
        v = dict(params or {})
        if "beyond" in v:
            v["beyond"] = _enum(v["beyond"], WIND_BEYOND, "beyond")
        fill_struct(p, v, "wind")
        self._w = ffi.new("qa_wind *")
        check(lib.qa_wind_init(self._w, p), "FanWind parameters")

    @property
    def params(self) -> dict:
        """The parameters in use (axis normalised)."""
        return struct_to_dict(self._w.p)

    def speed(self, points: Any) -> np.ndarray:
        """Mean fan speed (m/s, along the axis) at each point, shape (N,)."""
        p = _points(points)
        return np.array([lib.qa_wind_fan_speed(self._w, ffi.new("qa_real[3]", list(q))) for q in p])

    def air_velocity(self, points: Any) -> np.ndarray:
        """Air velocity (world, m/s) at each point now (uniform + fan + turbulence), (N, 3)."""
        p = _points(points)
        out = np.empty_like(p)
        a = ffi.new("qa_real[3]")
        for i, q in enumerate(p):
            lib.qa_wind_eval(self._w, ffi.new("qa_real[3]", list(q)), a)
            out[i] = list(a)
        return out

    def advance(self, dt: float) -> None:
        """Advance the turbulence by ``dt`` seconds."""
        lib.qa_wind_advance(self._w, float(dt))

    def force(self, points: Any, body: Mapping[str, Any] | None = None, velocity: Sequence[float] = (0, 0, 0),
              yaw_rad: float = 0.0) -> np.ndarray:
        """Drag force (world, N) on the drone at each point, from the rigid body's drag.

        Parameters
        ----------
        points : array_like, (3,) or (N, 3)
            Drone positions (m).
        body : mapping, optional
            Fields of ``qa_rigid_params`` overriding its defaults (e.g. ``drag_lin``).
        velocity : sequence of 3 floats
            Drone world velocity (m/s); level attitude with yaw ``yaw_rad``.

        Returns
        -------
        numpy.ndarray, (N, 3)
        """
        b = ffi.new("qa_rigid_params *")
        check(lib.qa_rigid_params_default(b), "rigid body defaults")
        if body:
            fill_struct(b, dict(body), "body")
            check(lib.qa_rigid_params_init(b), "rigid body parameters")
        p = _points(points)
        out = np.empty_like(p)
        s = ffi.new("qa_rigid_state *")
        air = ffi.new("qa_real[3]")
        f = ffi.new("qa_real[3]")
        for i, q in enumerate(p):
            pos = ffi.new("qa_real[3]", list(q))
            check(lib.qa_rigid_state_init(b, s, pos, float(yaw_rad)), "rigid state")
            for k in range(3):
                s.vel_m_s[k] = float(velocity[k])
            lib.qa_wind_eval(self._w, pos, air)
            check(lib.qa_wind_force_on_body(b, s, air, f), "wind force")
            out[i] = list(f)
        return out


def _frame(f: Any) -> dict:
    return {"t_capture_s": f.t_capture_s, "pos_m": np.array(list(f.pos_m)),
            "eta_rad": np.array(list(f.eta_rad)), "index": f.index}


class MotionCapture:
    """Motion capture (``sensing.h``): sample rate, latency, noise, dropped frames.

    Parameters
    ----------
    params : mapping, optional
        Fields of ``qa_mocap_params`` overriding the defaults (200 Hz, 5 ms, 0.5 mm,
        3.5 mrad, 1 % drops, seed 1).
    """

    def __init__(self, params: Mapping[str, Any] | None = None):
        p = ffi.new("qa_mocap_params *")
        lib.qa_mocap_params_default(p)
        fill_struct(p, dict(params or {}), "mocap")
        self._m = ffi.new("qa_mocap *")
        check(lib.qa_mocap_init(self._m, p), "MotionCapture parameters")

    @property
    def next_capture_s(self) -> float:
        """When the next capture is due (s)."""
        return lib.qa_mocap_next_capture_s(self._m)

    @property
    def counts(self) -> dict:
        """captured, dropped, delivered, overwritten."""
        m = self._m
        return {"captured": m.captured, "dropped": m.dropped, "delivered": m.delivered,
                "overwritten": m.overwritten}

    def capture(self, t: float, pos_m: Sequence[float], eta_rad: Sequence[float]) -> bool:
        """Sample the true pose at ``t`` if a capture is due; True when one was taken."""
        return bool(lib.qa_mocap_capture(self._m, float(t), ffi.new("qa_real[3]", [float(x) for x in pos_m]),
                                         ffi.new("qa_real[3]", [float(x) for x in eta_rad])))

    def read(self, t: float) -> tuple[bool, dict]:
        """(fresh, frame): the newest delivered frame at ``t``; fresh is False when no new one."""
        f = ffi.new("qa_mocap_frame *")
        fresh = lib.qa_mocap_read(self._m, float(t), f)
        return bool(fresh), _frame(f)


class Link:
    """The setpoint link (``sensing.h``): latency + uniform jitter, loss, FIFO, hold.

    Parameters
    ----------
    params : mapping, optional
        Fields of ``qa_link_params`` overriding the defaults (12 ms + U[0, 6) ms, 1.5 %
        loss, seed 2).
    initial : sequence of 4 floats, optional
        What the receiver holds before the first packet (default zeros).
    """

    def __init__(self, params: Mapping[str, Any] | None = None, initial: Sequence[float] | None = None):
        p = ffi.new("qa_link_params *")
        lib.qa_link_params_default(p)
        fill_struct(p, dict(params or {}), "link")
        self._l = ffi.new("qa_link *")
        init = ffi.new("qa_real[]", [float(x) for x in initial]) if initial is not None else ffi.NULL
        if initial is not None and len(initial) != lib.QA_LINK_WIDTH:
            raise ValueError(f"initial must have {lib.QA_LINK_WIDTH} values")
        check(lib.qa_link_init(self._l, p, init), "Link parameters")

    @property
    def counts(self) -> dict:
        """sent, lost, delivered, overflowed."""
        l = self._l
        return {"sent": l.sent, "lost": l.lost, "delivered": l.delivered, "overflowed": l.overflowed}

    def send(self, t: float, values: Sequence[float]) -> bool:
        """Send 4 values at ``t``; False when the packet is lost."""
        if len(values) != lib.QA_LINK_WIDTH:
            raise ValueError(f"a packet has {lib.QA_LINK_WIDTH} values")
        return bool(lib.qa_link_send(self._l, float(t), ffi.new("qa_real[]", [float(x) for x in values])))

    def poll(self, t: float) -> tuple[int, dict]:
        """(n, packet): how many arrived since the last poll, and the held packet."""
        k = ffi.new("qa_link_packet *")
        n = lib.qa_link_poll(self._l, float(t), k)
        return int(n), {"t_sent_s": k.t_sent_s, "t_arrive_s": k.t_arrive_s, "v": np.array(list(k.v)),
                        "seq": k.seq}
