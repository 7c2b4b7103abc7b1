"""The identified attitude loop as a configuration table, ``[inner_loop_model]``.

``quadadrc identify`` prints this table from a flight (:mod:`quadadrc.identify`); the
loader checks the outer loop's gains against it (:func:`quadadrc.margin.margin_checks`):

    [inner_loop_model]
    tau_s = 0.171            # τ of θ/θ* = e^(−sT)/(τ s + 1), the slower axis
    delay_s = 0.0315         # T: setpoint sent → angle (link + flight controller)
    latency_s = 0.005        # pose capture → setpoint sent (the flight log's pose age)
    jitter_s = 0.0           # peak-to-peak spread of that age: "30 ± 5 ms" is 0.010
    required_margin_s = 0.025  # delay margin below which the configuration is refused
    # warn_margin_s = 0.05   # below this a warning (default 2 × required)

With ``jitter_s`` > 0 the loader also refuses a loop whose jitter margin (Kao & Lincoln
2004, Cervin et al. 2004: :func:`quadadrc.margin.jitter_margin`) at the shortest pose age,
``latency_s − jitter_s/2``, is below ``jitter_s``, and warns below 2 × ``jitter_s``.
"""
from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from quadadrc.config.base import Strict

__all__ = ["InnerLoopModelSpec"]

_Seconds = Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)]


class InnerLoopModelSpec(Strict):
    """The attitude loop (angle setpoint → angle) as first order plus delay, and the pose
    latency, for the outer loop's margin check (:mod:`quadadrc.margin`).

    ``tau_s``: τ (s), the lag of the angle-mode loop (the core's Betaflight-like loop at
    its defaults: ≈ 0.17 s). ``delay_s``: T (s), setpoint sent → the angle starts to move
    (link, scheduling, filters, motors). ``latency_s``: pose capture → the setpoint
    computed from it is sent (s), the median. ``jitter_s``: how much that age varies,
    peak to peak (s): the age is taken to lie in ``latency_s ± jitter_s/2`` ("30 ± 5 ms"
    is ``latency_s = 0.030, jitter_s = 0.010``; ``quadadrc identify`` measures it as twice
    the larger distance of the 1st or 99th percentile from the median); the jitter margin
    must reach it (a problem below, a warning below 2 ×). ``required_margin_s``: the delay
    margin a configuration must keep (a problem below it); ``warn_margin_s``: a warning
    below it (default 2 × required). All in seconds, at most 1 s.
    """

    tau_s: _Seconds
    delay_s: _Seconds
    latency_s: _Seconds = 0.0
    jitter_s: _Seconds = 0.0
    required_margin_s: _Seconds = 0.025
    warn_margin_s: _Seconds | None = None

    @model_validator(mode="after")
    def _warn_above_required(self) -> "InnerLoopModelSpec":
        if self.warn_margin_s is not None and self.warn_margin_s < self.required_margin_s:
            raise PydanticCustomError("margin_order", "must be at least required_margin_s ({req})",
                                      {"field": "warn_margin_s", "value": self.warn_margin_s,
                                       "req": self.required_margin_s})
        return self

    def checks(self, params: Any, where: str = "outer_loop") -> tuple[list[str], list[str]]:
        """(problems, warnings) of an outer loop (``qa_outer_params`` fields) against this
        model (:func:`quadadrc.margin.margin_checks`)."""
        from quadadrc.margin import margin_checks

        return margin_checks(params, self, self.latency_s, self.required_margin_s,
                             warn_margin_s=self.warn_margin_s, jitter_s=self.jitter_s, where=where)
