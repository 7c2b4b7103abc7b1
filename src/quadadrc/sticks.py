"""Typed Python access to the C stick map (``core/include/quadadrc/stick_map.h``).

One implementation of the mapping, in C: the simulator's Betaflight-like inner loop reads
RC microseconds through it and the real-time MSP sender writes them through it, so both
sides interpret the sticks identically. This module only moves values in and out of the
``qa_stick_map`` struct; it holds no mapping arithmetic of its own.

Examples
--------
>>> sm = StickMap.from_calibration({"angle_limit_deg": 45.0,
...                                 "hover": {"us": 1400, "thrust_n": 4.41}})  # doctest: +SKIP
>>> sm.to_rc(AttitudeSetpoint(0.1, 0.0, 0.0, 4.41))                         # doctest: +SKIP
(1563, 1500, 1400, 1500)
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

from quadadrc._core import ffi, lib
from quadadrc.core import ConfigError, check, fill_struct, struct_to_dict
from quadadrc.runtime.types import AttitudeSetpoint

__all__ = ["StickMap", "STICK_FLAGS"]

#: Names of the flag bits the C mapping functions return (``QA_STICK_*`` in stick_map.h;
#: written here because cffi does not export the ``(1u << n)`` macros).
STICK_FLAGS: dict[str, int] = {
    "sat_roll": 1 << 0, "sat_pitch": 1 << 1, "sat_yaw": 1 << 2, "sat_throttle": 1 << 3,
    "nan_roll": 1 << 4, "nan_pitch": 1 << 5, "nan_yaw": 1 << 6, "nan_throttle": 1 << 7,
}

_RATES_TYPES = {"betaflight": lib.QA_RATES_BETAFLIGHT, "actual": lib.QA_RATES_ACTUAL}


class StickMap:
    """Angles, yaw rate and thrust ↔ RC microseconds (Betaflight angle mode), in C.

    Parameters
    ----------
    cdata : cffi ``qa_stick_map *``, optional
        An existing, validated struct to wrap (it is copied). Default: the core's
        defaults (``qa_stick_map_default``).

    Notes
    -----
    Channel order is Betaflight's default AETR: (roll, pitch, throttle, yaw). Setpoint →
    µs rounds half up to integers (what an ``MSP_SET_RAW_RC`` frame carries); non-finite
    input gives the safe value (centre stick, minimum throttle) and sets a ``nan_*``
    flag; out-of-range input is clamped and sets a ``sat_*`` flag. Never NaN out.
    """

    __slots__ = ("_m", "_sp", "_rc", "last_flags")

    def __init__(self, cdata: Any = None):
        self._m = ffi.new("qa_stick_map *")
        if cdata is None:
            lib.qa_stick_map_default(self._m)
        else:
            self._m[0] = cdata[0] if ffi.typeof(cdata).kind == "pointer" else cdata
        check(lib.qa_stick_map_validate(self._m), "StickMap")
        self._sp = ffi.new("qa_stick_setpoint *")
        self._rc = ffi.new("qa_rc_channels *")
        #: Flags (``STICK_FLAGS`` bits) of the last :meth:`to_rc` / :meth:`from_rc`.
        self.last_flags = 0

    @classmethod
    def from_calibration(cls, mapping: Mapping[str, Any] | None = None) -> StickMap:
        """A stick map from the core defaults overridden by a calibration mapping.

        Parameters
        ----------
        mapping : mapping, optional
            Fields of ``qa_stick_map`` by their C names (``angle_limit_deg``,
            ``rates`` = 3 × {rc_rate, super_rate, expo}, ``thrust_max_n`` …);
            ``rates_type`` may be ``"betaflight"`` or ``"actual"``. Two conveniences
            call the core's setters after the fields are copied:

            ``thrust_table = {"us": [...], "n": [...]}``
                a measured throttle → thrust table (``qa_stick_map_set_thrust_table``);
            ``hover = {"us": 1400, "thrust_n": 4.41, "gamma": 2, "offset": 0}``
                the parametric curve through a measured hover point
                (``qa_stick_map_set_thrust_hover``).

        Returns
        -------
        StickMap

        Raises
        ------
        ConfigError
            Unknown field, wrong shape or type (naming the dotted path).
        CoreError
            The resulting map is invalid (``qa_stick_map_validate``).
        """
        values = dict(mapping or {})
        table = values.pop("thrust_table", None)
        hover = values.pop("hover", None)
        if isinstance(values.get("rates_type"), str):
            name = values["rates_type"].lower()
            if name not in _RATES_TYPES:
                raise ConfigError(f"sticks.rates_type must be one of {sorted(_RATES_TYPES)}, "
                                  f"got {values['rates_type']!r}")
            values["rates_type"] = _RATES_TYPES[name]
        m = ffi.new("qa_stick_map *")
        lib.qa_stick_map_default(m)
        fill_struct(m, values, "sticks")
        if table is not None:
            try:
                us, n = [float(v) for v in table["us"]], [float(v) for v in table["n"]]
            except (KeyError, TypeError, ValueError):
                raise ConfigError("sticks.thrust_table must be {us = [...], n = [...]} of numbers") from None
            if len(us) != len(n):
                raise ConfigError(f"sticks.thrust_table: {len(us)} us values but {len(n)} thrust values")
            check(lib.qa_stick_map_set_thrust_table(m, ffi.new("qa_real[]", us), ffi.new("qa_real[]", n), len(us)),
                  "sticks.thrust_table")
        if hover is not None:
            try:
                check(lib.qa_stick_map_set_thrust_hover(
                    m, float(hover["us"]), float(hover["thrust_n"]), float(hover.get("gamma", 2.0)),
                    float(hover.get("offset", 0.0))), "sticks.hover")
            except (KeyError, TypeError, ValueError):
                raise ConfigError("sticks.hover must be {us, thrust_n[, gamma, offset]} numbers") from None
        return cls(m)

    # ------------------------------------------------------------------ access

    @property
    def cdata(self) -> Any:
        """The wrapped ``qa_stick_map *`` (e.g. to copy into ``qa_bf_params.sticks``)."""
        return self._m

    def as_dict(self) -> dict:
        """The struct's fields as a nested dict (``from_calibration`` accepts it back)."""
        return struct_to_dict(self._m)

    @property
    def us_min(self) -> int:
        """Lowest channel value (µs), e.g. minimum throttle."""
        return int(round(self._m.us_min))

    @property
    def us_mid(self) -> int:
        """Centre stick (µs)."""
        return int(round(self._m.us_mid))

    @property
    def us_max(self) -> int:
        """Highest channel value (µs)."""
        return int(round(self._m.us_max))

    # ----------------------------------------------------------------- mapping

    def to_rc(self, sp: AttitudeSetpoint) -> tuple[int, int, int, int]:
        """RC microseconds (roll, pitch, throttle, yaw) for a setpoint (``qa_stick_map_to_rc``).

        The flags of the call are kept in :attr:`last_flags`.
        """
        s = self._sp
        s.roll_rad, s.pitch_rad = sp.roll_rad, sp.pitch_rad
        s.yaw_rate_rad_s, s.thrust_n = sp.yaw_rate_rad_s, sp.thrust_n
        self.last_flags = lib.qa_stick_map_to_rc(self._m, s, self._rc)
        rc = self._rc
        return (int(rc.roll_us), int(rc.pitch_us), int(rc.throttle_us), int(rc.yaw_us))

    def from_rc(self, channels_us: Sequence[float]) -> AttitudeSetpoint:
        """The setpoint Betaflight reads from (roll, pitch, throttle, yaw) µs (``qa_stick_map_from_rc``).

        Extra channels (AUX) after the first four are ignored.
        """
        if len(channels_us) < 4:
            raise ValueError(f"from_rc needs at least 4 channels (AETR), got {len(channels_us)}")
        rc = self._rc
        rc.roll_us, rc.pitch_us = float(channels_us[0]), float(channels_us[1])
        rc.throttle_us, rc.yaw_us = float(channels_us[2]), float(channels_us[3])
        self.last_flags = lib.qa_stick_map_from_rc(self._m, rc, self._sp)
        s = self._sp
        return AttitudeSetpoint(s.roll_rad, s.pitch_rad, s.yaw_rate_rad_s, s.thrust_n)

    def thrust_to_us(self, thrust_n: float) -> float:
        """Throttle µs (unrounded) for a thrust, the inverse of the thrust map."""
        return lib.qa_stick_thrust_to_us(self._m, float(thrust_n), ffi.NULL)

    def us_to_thrust(self, us: float) -> float:
        """Thrust (N) for a throttle value in µs."""
        return lib.qa_stick_us_to_thrust(self._m, float(us), ffi.NULL)

    @staticmethod
    def flag_names(flags: int) -> list[str]:
        """Names of the set bits of a flags value (see :data:`STICK_FLAGS`)."""
        return [name for name, bit in STICK_FLAGS.items() if flags & bit]

    def __repr__(self) -> str:
        return (f"StickMap(angle_limit_deg={self._m.angle_limit_deg:g}, "
                f"thrust_max_n={self._m.thrust_max_n:g}, table={self._m.thrust_table_len})")
