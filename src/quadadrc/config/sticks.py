"""The stick map's specification (``stick_map.h``): setpoints ↔ RC µs and throttle → thrust,
one schema for the flight scenario's ``[inner_loop.sticks]`` and LAB.toml's ``[stick_map]``.

Every field may be left out: the core's documented default applies (read from
``qa_stick_map_default``: Betaflight 4.5 ranges, ACTUAL rates 67/67/0, angle limit 60°,
the thrust curve 25 N, γ = 2). Bounds are Betaflight's CLI ranges (the stricter of what
the two files accepted before): ``rc_rate`` 1–255, ``super_rate`` 0–255, ``expo`` 0–100,
integers (the CLI's); ``angle_limit_deg`` 10–85 whole degrees; ``rate_limit_dps``
200–1998; ``deadband_us`` 0–32; ``yaw_deadband_us`` 0–100; ``min_check_us`` 1000–1200;
``us_mid`` 1200–1700 (``mid_rc``); ``us_min`` 750–1250 and ``us_max`` 1750–2250 (the
receiver range); a thrust table of 2–16 points, strictly increasing, thrust ≥ 0.

The thrust map (``thrust``) is one of: ``{source = "from_plant"}`` (identified from the
simulated plant and mixer, flight scenarios only); ``{source = "table", us = [...],
thrust_n = [...]}`` measured; ``{source = "curve", max_n, gamma, offset}``
F = max_n (offset + (1 − offset) t)^gamma on the throttle fraction t; ``{source = "hover",
us, thrust_n, gamma, offset}`` the curve through a measured hover point (thrust_n
defaults to the controller's m g).
"""
from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import Field, model_validator

from quadadrc._core import lib
from quadadrc.config.base import (FiniteFloat, Fraction, NonNegativeFloat, PositiveFloat, Strict, WholeNumber,
                                  check_table)

__all__ = ["RateCurveSpec", "AxisRatesSpec", "ThrustFromPlantSpec", "ThrustTableSpec", "ThrustCurveSpec",
           "ThrustHoverSpec", "ThrustSpec", "StickMapSpec", "RATES_TYPES", "stick_map_fields", "new_stick_map"]

#: ``qa_stick_map.rates_type``, from the core.
RATES_TYPES = {"actual": lib.QA_RATES_ACTUAL, "betaflight": lib.QA_RATES_BETAFLIGHT}


def _bounded(lo: float, hi: float) -> Any:
    return Annotated[float, Field(ge=lo, le=hi, allow_inf_nan=False)]


def _core_defaults() -> dict:
    """``qa_stick_map_default`` as a dict (the defaults of every field below)."""
    from quadadrc import core
    from quadadrc._core import ffi

    m = ffi.new("qa_stick_map *")
    lib.qa_stick_map_default(m)
    return core.struct_to_dict(m)


_CORE = _core_defaults()
_RATE = _CORE["rates"][0]


class RateCurveSpec(Strict):
    """One axis of a Betaflight rate profile in the CLI's integer units (``qa_rate_curve``;
    ACTUAL: centre sensitivity and max rate in 10 °/s; BETAFLIGHT: rc_rate, super rate,
    expo × 0.01)."""

    rc_rate: Annotated[int, Field(ge=1, le=255)] = round(_RATE["rc_rate"])
    super_rate: Annotated[int, Field(ge=0, le=255)] = round(_RATE["super_rate"])
    expo: Annotated[int, Field(ge=0, le=100)] = round(_RATE["expo"])


class AxisRatesSpec(Strict):
    """Rates of roll, pitch and yaw (each defaults to the linear 67/67/0)."""

    roll: RateCurveSpec = RateCurveSpec()
    pitch: RateCurveSpec = RateCurveSpec()
    yaw: RateCurveSpec = RateCurveSpec()


class ThrustFromPlantSpec(Strict):
    """Throttle → thrust identified from the plant and mixer (``qa_flight_thrust_map_from_plant``)."""

    source: Literal["from_plant"]


class ThrustTableSpec(Strict):
    """A measured throttle (µs) → thrust (N) table, piecewise-linear, strictly increasing."""

    source: Literal["table"]
    us: Annotated[list[FiniteFloat], Field(min_length=2, max_length=lib.QA_STICK_TABLE_MAX)]
    thrust_n: Annotated[list[NonNegativeFloat], Field(min_length=2, max_length=lib.QA_STICK_TABLE_MAX)]

    @model_validator(mode="after")
    def _table(self) -> "ThrustTableSpec":
        check_table(self, "us", "thrust_n", ["us", "thrust_n"])
        return self


class ThrustCurveSpec(Strict):
    """The parametric curve F(t) = max_n (offset + (1 − offset) t)^gamma on the throttle fraction t."""

    source: Literal["curve"]
    max_n: PositiveFloat
    gamma: PositiveFloat = 2.0
    offset: Fraction = 0.0


class ThrustHoverSpec(Strict):
    """The parametric curve through a measured hover point (``qa_stick_map_set_thrust_hover``)."""

    source: Literal["hover"]
    us: Annotated[float, Field(gt=1000, lt=2000, allow_inf_nan=False)]
    thrust_n: PositiveFloat | None = Field(None, description="default: the controller's mass × g")
    gamma: PositiveFloat = 2.0
    offset: Fraction = 0.0


ThrustSpec = Annotated[Union[ThrustFromPlantSpec, ThrustTableSpec, ThrustCurveSpec, ThrustHoverSpec],
                       Field(discriminator="source")]


class StickMapSpec(Strict):
    """The stick map (``qa_stick_map``): setpoints ↔ RC µs, shared by the simulator and the
    sender. A field left out takes the core's default (``angle_from_rates``: LAB.toml
    derives it from ``fc.betaflight_version``, a flight scenario takes the core's)."""

    us_min: _bounded(750, 1250) = _CORE["us_min"]
    us_mid: _bounded(1200, 1700) = _CORE["us_mid"]
    us_max: _bounded(1750, 2250) = _CORE["us_max"]
    deadband_us: _bounded(0, 32) = _CORE["deadband_us"]
    yaw_deadband_us: _bounded(0, 100) = _CORE["yaw_deadband_us"]
    min_check_us: _bounded(1000, 1200) = _CORE["min_check_us"]
    rates_type: Literal[tuple(RATES_TYPES)] = next(  # type: ignore[valid-type]
        k for k, v in RATES_TYPES.items() if v == _CORE["rates_type"])
    rates: AxisRatesSpec = AxisRatesSpec()
    rate_limit_dps: Annotated[list[_bounded(200, 1998)], Field(min_length=3, max_length=3)] = \
        list(_CORE["rate_limit_dps"])
    angle_limit_deg: Annotated[WholeNumber, Field(ge=10, le=85)] = _CORE["angle_limit_deg"]
    angle_from_rates: bool | None = None
    thrust: ThrustSpec | None = Field(None, description="default: the core's curve (25 N, gamma 2)")


_PLAIN_KEYS = ("us_min", "us_mid", "us_max", "deadband_us", "yaw_deadband_us", "min_check_us", "angle_limit_deg")

#: ``qa_stick_map`` fields whose spec names differ (``<sticks>.thrust.*``), for messages.
FIELD_NAMES = {"thrust_table_us": "thrust.us", "thrust_table_n": "thrust.thrust_n", "thrust_max_n": "thrust.max_n",
               "thrust_gamma": "thrust.gamma", "thrust_offset": "thrust.offset", "thrust_table_len": "thrust"}


def stick_map_fields(spec: StickMapSpec, *, angle_from_rates: bool | None = None,
                     hover_thrust_n: float | None = None, where: str = "stick_map") -> dict:
    """The ``qa_stick_map`` fields of a spec (for :func:`quadadrc.core.fill_struct`); a
    thrust map left out is not given (the core's default curve stays).

    Parameters
    ----------
    spec : StickMapSpec
    angle_from_rates : bool, optional
        Used when the spec leaves ``angle_from_rates`` out.
    hover_thrust_n : float, optional
        The hover thrust of a ``hover`` thrust map that gives none (the controller's m g).
    where : str
        The table's dotted name, for messages.

    Raises
    ------
    ValueError
        A ``hover`` map the core cannot fit (one line naming ``where``).
    """
    d: dict[str, Any] = {k: getattr(spec, k) for k in _PLAIN_KEYS}
    afr = spec.angle_from_rates if spec.angle_from_rates is not None else angle_from_rates
    if afr is not None:
        d["angle_from_rates"] = int(afr)
    d["rates_type"] = RATES_TYPES[spec.rates_type]
    d["rates"] = [{k: float(v) for k, v in getattr(spec.rates, axis).model_dump().items()}
                  for axis in ("roll", "pitch", "yaw")]
    d["rate_limit_dps"] = list(spec.rate_limit_dps)
    th = spec.thrust
    if isinstance(th, ThrustTableSpec):
        d.update(thrust_table_len=len(th.us), thrust_table_us=list(th.us), thrust_table_n=list(th.thrust_n))
    elif isinstance(th, ThrustCurveSpec):
        d.update(thrust_table_len=0, thrust_max_n=th.max_n, thrust_gamma=th.gamma, thrust_offset=th.offset)
    elif isinstance(th, ThrustHoverSpec):
        d.update(thrust_table_len=0, **_hover_curve(th, d, hover_thrust_n, where))
    return d


def _hover_curve(th: ThrustHoverSpec, fields: dict, hover_thrust_n: float | None, where: str) -> dict:
    """The curve (max_n, gamma, offset) through the hover point, fitted by the core."""
    from quadadrc._core import ffi

    thrust = th.thrust_n if th.thrust_n is not None else hover_thrust_n
    if thrust is None:
        raise ValueError(f"{where}.thrust.thrust_n: required (no controller mass to take m g from)")
    m = new_stick_map(fields)
    rc = lib.qa_stick_map_set_thrust_hover(m, th.us, thrust, th.gamma, th.offset)
    if rc != lib.QA_OK:
        msg = ffi.string(lib.qa_status_message(rc)).decode()
        raise ValueError(f"{where}.thrust = {{source = 'hover', us = {th.us:g}, thrust_n = {thrust:.4g}, gamma = "
                         f"{th.gamma:g}, offset = {th.offset:g}}}: the core cannot fit the thrust curve through this "
                         f"hover point ({msg})")
    return {"thrust_max_n": float(m.thrust_max_n), "thrust_gamma": float(m.thrust_gamma),
            "thrust_offset": float(m.thrust_offset)}


def new_stick_map(fields: dict, where: str = "stick_map"):
    """A cffi ``qa_stick_map *``: the core's defaults, then ``fields`` (not validated)."""
    from quadadrc import core
    from quadadrc._core import ffi

    m = ffi.new("qa_stick_map *")
    lib.qa_stick_map_default(m)
    core.fill_struct(m, dict(fields), where)
    return m
