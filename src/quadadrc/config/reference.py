"""Reference specifications: the scenarios' segment sequences (``[[reference.segments]]``)
and LAB.toml's flight plan (``[reference]``: take-off, hover, circle, landing), which is
flown as those same segments.

Yaw on every segment: ψ* = yaw0 + yaw_rate τ + yaw_amp sin(yaw_freq τ + yaw_phase), τ the
segment's local time. LAB.toml's plan holds ``yaw_rad`` (default: the take-off heading)
and turns at ``yaw_rate_radps`` from take-off on, continuous across its segments.
"""
from __future__ import annotations

import math
from typing import Annotated, Any, Literal, Sequence, Union

import numpy as np
from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from quadadrc._core import lib
from quadadrc.config.base import FiniteFloat, NonNegativeFloat, PositiveFloat, Strict, Vec3

__all__ = ["HoldSegmentSpec", "LissajousSegmentSpec", "CircleSegmentSpec", "SpiralSegmentSpec", "PolySegmentSpec",
           "SegmentSpec",
           "ReferenceSpec", "FlightPlanSpec", "max_speeds"]


class _SegmentSpec(Strict):
    """Fields every reference segment has: its start time and the yaw reference."""

    t_begin_s: NonNegativeFloat = 0.0
    yaw0_rad: FiniteFloat = 0.0
    yaw_rate_radps: FiniteFloat = 0.0
    yaw_amp_rad: FiniteFloat = 0.0
    yaw_freq_radps: NonNegativeFloat = 0.0
    yaw_phase_rad: FiniteFloat = 0.0

    def _yaw(self) -> dict:
        return {"t_begin": self.t_begin_s, "yaw0": self.yaw0_rad, "yaw_rate": self.yaw_rate_radps,
                "yaw_amp": self.yaw_amp_rad, "yaw_freq": self.yaw_freq_radps, "yaw_phase": self.yaw_phase_rad}

    def span_s(self) -> float:
        """How long the segment takes to show all it does (a period, a transition), for sampling."""
        return 1.0


class HoldSegmentSpec(_SegmentSpec):
    """Hold a point."""

    kind: Literal["hold"]
    point_m: Vec3

    def core(self) -> dict:
        """Fields of ``qa_ref_segment``."""
        return {"kind": "hold", "p0": self.point_m, **self._yaw()}


class LissajousSegmentSpec(_SegmentSpec):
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

    def span_s(self) -> float:
        slowest = min((abs(w) for w in self.freq_radps if w != 0), default=0.0)
        return 2.0 * math.pi / slowest if slowest > 0 else 1.0


class CircleSegmentSpec(_SegmentSpec):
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

    def span_s(self) -> float:
        return 2.0 * math.pi / abs(self.omega_radps) if self.omega_radps != 0 else 1.0


class SpiralSegmentSpec(CircleSegmentSpec):
    """The circle with a radius going smoothly from ``radius_from_m`` to ``radius_m`` over
    ``duration_s`` (ρ = r0 + (r − r0) β(τ / duration), §8 β), then a circle of ``radius_m``:
    onto a circle from its centre (``radius_from_m = 0``) or off it (``radius_m = 0``) with
    the velocity, acceleration, jerk and snap continuous (no jump for the loop to absorb)."""

    kind: Literal["spiral"]
    radius_m: NonNegativeFloat
    radius_from_m: NonNegativeFloat = 0.0
    duration_s: PositiveFloat

    def core(self) -> dict:
        """Fields of ``qa_ref_segment``."""
        return {**super().core(), "kind": "spiral", "radius0": self.radius_from_m, "duration": self.duration_s}

    def span_s(self) -> float:
        return max(self.duration_s, super().span_s())


class PolySegmentSpec(_SegmentSpec):
    """Smooth polynomial transition p = p0 + (p1 − p0) β(τ / duration) of §8."""

    kind: Literal["poly"]
    start_m: Vec3
    end_m: Vec3
    duration_s: PositiveFloat

    def core(self) -> dict:
        """Fields of ``qa_ref_segment``."""
        return {"kind": "poly", "p0": self.start_m, "p1": self.end_m, "duration": self.duration_s, **self._yaw()}

    def span_s(self) -> float:
        return self.duration_s


SegmentSpec = Annotated[Union[HoldSegmentSpec, LissajousSegmentSpec, CircleSegmentSpec, SpiralSegmentSpec,
                              PolySegmentSpec],
                        Field(discriminator="kind")]


class ReferenceSpec(Strict):
    """A sequence of segments sorted by ``t_begin_s``; the first also covers t < t_begin."""

    segments: Annotated[list[SegmentSpec], Field(min_length=1, max_length=lib.QA_REF_MAX_SEGMENTS)]

    @model_validator(mode="after")
    def _sorted(self) -> "ReferenceSpec":
        starts = [s.t_begin_s for s in self.segments]
        if starts != sorted(starts):
            raise PydanticCustomError("unsorted", "segments must be sorted by t_begin_s",
                                      {"field": "segments", "value": starts})
        return self

    def core(self) -> list[dict]:
        """The segments as ``qa_ref_segment`` fields (for :class:`quadadrc.core.Reference`)."""
        return [s.core() for s in self.segments]

    def end_s(self) -> float:
        """When the last segment has shown all it does (its start plus :meth:`span_s`)."""
        last = self.segments[-1]
        return last.t_begin_s + last.span_s()


def max_speeds(spec: ReferenceSpec, t_end_s: float | None = None, dt_s: float = 0.01) -> list[float]:
    """Largest |velocity| of the reference on x, y, z (m/s), sampled every ``dt_s`` from 0 to
    ``t_end_s`` (default :meth:`ReferenceSpec.end_s`), through the core's reference."""
    from quadadrc import core

    t_end = spec.end_s() if t_end_s is None else t_end_s
    n = int(min(max(t_end / dt_s, 1.0), 1e6)) + 1
    ref = core.Reference(spec.core())
    vel = np.array([ref.sample(t)["vel"] for t in np.linspace(0.0, t_end, n)])
    return [float(v) for v in np.max(np.abs(vel), axis=0)]


class FlightPlanSpec(Strict):
    """LAB.toml's ``[reference]``: what ``quadadrc fly`` flies, timed from take-off (entry
    into FLYING), as reference segments (:meth:`reference`).

    Without this section the reference is a smooth climb to 1 m in 3 s, then a hold until
    ``--duration`` or Ctrl-C. With it::

        take-off   poly (EQUATIONS.md §8 β) from the take-off pose to takeoff_height_m
                   over takeoff_s, then a hold for hover_s (omit: hold until
                   --duration / Ctrl-C; nothing below is flown)
        circle     (circle_radius_m > 0) x = x0 + r cos ωτ, y = y0 + r sin ωτ at the hover
                   height, ω = 2π / circle_period_s, for circle_laps laps, then the centre
                   held for hover_after_s. circle_entry = "spiral" (default): onto the
                   circle from its centre and back along spirals of circle_entry_s each
                   (default one period; radius r β(τ / circle_entry_s), §8 β) with every
                   derivative continuous; "jump": as in the paper's experiment (§8) the
                   reference jumps from the centre onto the circle and back
        land       (land = true) poly down to land_height_m over land_s, then the
                   supervisor's LAND (controlled descent below landed_height_m, spool
                   down, disarm); the session ends DISARMED
        yaw        ψ* = yaw_rad + yaw_rate_radps · t on every segment (t from take-off);
                   yaw_rad left out: the take-off heading

    The paper's circle: ``circle_radius_m = 0.5``, ``circle_period_s = 10``.
    """

    takeoff_height_m: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 1.0
    takeoff_s: PositiveFloat = 3.0
    hover_s: NonNegativeFloat | None = None
    circle_radius_m: NonNegativeFloat = 0.0
    circle_period_s: PositiveFloat = 10.0
    circle_laps: PositiveFloat = 1.0
    circle_entry: Literal["spiral", "jump"] = "spiral"
    circle_entry_s: PositiveFloat | None = Field(None, description="default: circle_period_s")
    hover_after_s: NonNegativeFloat = 2.0
    land: bool = False
    land_s: PositiveFloat = 3.0
    land_height_m: NonNegativeFloat = 0.05
    yaw_rad: FiniteFloat | None = Field(None, description="default: the heading at take-off")
    yaw_rate_radps: Annotated[float, Field(ge=-3.0, le=3.0, allow_inf_nan=False)] = 0.0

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

    def reference(self, start_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> ReferenceSpec:
        """The plan as reference segments from a take-off position (x0, y0, z0) and
        heading (used when ``yaw_rad`` is left out)."""
        x, y, z = (float(v) for v in start_m)
        top, rate = [x, y, self.takeoff_height_m], self.yaw_rate_radps
        psi0 = self.yaw_rad if self.yaw_rad is not None else float(yaw_rad)

        def yaw(t: float) -> dict:
            return {"t_begin_s": t, "yaw0_rad": psi0 + rate * t, "yaw_rate_radps": rate}

        segs: list[dict[str, Any]] = [
            {"kind": "poly", "start_m": [x, y, z], "end_m": top, "duration_s": self.takeoff_s, **yaw(0.0)},
            {"kind": "hold", "point_m": top, **yaw(self.takeoff_s)}]
        phase = self.phases()
        if phase["circle"] is not None:
            circle = {"centre_m": top, "radius_m": self.circle_radius_m,
                      "omega_radps": 2.0 * math.pi / self.circle_period_s}
            if self.circle_entry == "jump":
                segs.append({"kind": "circle", **circle, **yaw(phase["circle"])})
            else:
                entry_s, w = self.entry_s(), circle["omega_radps"]
                segs.append({"kind": "spiral", **circle, "duration_s": entry_s, **yaw(phase["circle"])})
                # off the circle where the laps end: the angle ω (entry + laps · period)
                segs.append({"kind": "spiral", **circle, "radius_m": 0.0, "radius_from_m": self.circle_radius_m,
                             "duration_s": entry_s,
                             "phase0_rad": math.remainder(w * (phase["laps_end"] - phase["circle"]), 2.0 * math.pi),
                             **yaw(phase["laps_end"])})
            segs.append({"kind": "hold", "point_m": top, **yaw(phase["circle_end"])})
        if phase["land"] is not None:
            low = [x, y, self.land_height_m]
            segs.append({"kind": "poly", "start_m": top, "end_m": low, "duration_s": self.land_s,
                         **yaw(phase["land"])})
            segs.append({"kind": "hold", "point_m": low, **yaw(phase["end"])})
        return ReferenceSpec.model_validate({"segments": segs})

    def segments(self, start_m: Sequence[float], yaw_rad: float = 0.0) -> list[dict]:
        """``qa_ref_segment`` fields of :meth:`reference` (for :class:`quadadrc.core.Reference`)."""
        return self.reference(start_m, yaw_rad).core()

    def entry_s(self) -> float:
        """How long each spiral onto and off the circle takes (0 for ``"jump"``)."""
        if self.circle_entry == "jump":
            return 0.0
        return self.circle_entry_s if self.circle_entry_s is not None else self.circle_period_s

    def phases(self) -> dict:
        """Start times (s from take-off) of each phase: ``hover``, ``circle`` (leaving the
        centre), ``laps`` (on the full circle), ``laps_end``, ``circle_end`` (back at the
        centre), ``land``, ``end`` (the LAND command); None for phases not flown. With
        ``circle_entry = "jump"`` laps = circle and laps_end = circle_end."""
        out = {"hover": self.takeoff_s, "circle": None, "laps": None, "laps_end": None, "circle_end": None,
               "land": None, "end": None}
        if self.hover_s is None:
            return out
        t = self.takeoff_s + self.hover_s
        if self.circle_radius_m > 0:
            out["circle"] = t
            out["laps"] = t = t + self.entry_s()
            out["laps_end"] = t = t + self.circle_laps * self.circle_period_s
            out["circle_end"] = t = t + self.entry_s()
            t += self.hover_after_s
        if self.land:
            out["land"] = t
            out["end"] = t + self.land_s
        return out
