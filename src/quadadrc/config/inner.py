"""The identified attitude loop as a configuration table, ``[inner_loop_model]``.

``quadadrc identify`` prints this table from a flight (:mod:`quadadrc.identify`); the
loader checks the outer loop's gains against it (:func:`quadadrc.margin.margin_checks`):

    [inner_loop_model]
    tau_s = 0.171            # τ of θ/θ* = e^(−sT)/(τ s + 1), the slower axis
    delay_s = 0.0315         # T: setpoint sent → angle (link + flight controller)
    latency_s = 0.005        # pose capture → setpoint sent (the flight log's pose age)
    required_margin_s = 0.025  # delay margin below which the configuration is refused
    # warn_margin_s = 0.05   # below this a warning (default 2 × required)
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
    computed from it is sent (s). ``required_margin_s``: the delay margin a configuration
    must keep (a problem below it); ``warn_margin_s``: a warning below it (default 2 ×
    required). All in seconds, at most 1 s.
    """

    tau_s: _Seconds
    delay_s: _Seconds
    latency_s: _Seconds = 0.0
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
                             warn_margin_s=self.warn_margin_s, where=where)
