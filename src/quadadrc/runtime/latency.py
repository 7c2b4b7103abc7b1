"""The loop delay the outer loop compensates: configured, or measured on the ground.

The C outer loop compensates a loop delay (``qa_outer_params.pose_latency_s``, the age of
the pose when the loop uses it, and ``input_latency_s``, from the loop's output to the
drone; :meth:`quadadrc.core.OuterLoop.set_latency`). LAB.toml's ``[outer_loop]`` gives
each as a number of seconds, or as ``"measured"``: the fly loop then measures it while
the drone is on the ground and applies it once, before take-off.

What is measured
----------------
``pose_latency_s = "measured"``
    The median pose age over the preflight and arming phases: ``Pose.t_s`` (when this
    process read the sample, the instant the loop uses it) minus ``Pose.source_time_s``
    (the pose's own timestamp, the instant of the state it describes), over the samples
    the supervisor accepted. The median, not the mean: one descheduled read or one late
    datagram must not move the compensation. This needs a source whose timestamps are on
    this machine's monotonic clock (the SITL bridge; a motion-capture relay that stamps
    with ``time.monotonic()`` on this host). Ages outside 0 … :data:`POSE_AGE_MAX_S`, or
    fewer than :data:`MIN_POSE_SAMPLES` samples with a timestamp, mean the clocks are not
    comparable (or the source has no timestamps): the measurement is refused, the pose
    latency is not compensated (0), and the event says why.
``input_latency_s = "measured"``
    The link's one-way time plus the flight controller's serial task period:
    ``RTT / 2 + 1 / serial_update_rate_hz``. The round trip is the median of
    :data:`RTT_REQUESTS` ``MSP_API_VERSION`` requests at setup (before the loop starts;
    :func:`measure_link_rtt`). Why this sum: a setpoint written now reaches the FC after
    the one-way time of the link (half the round trip on a symmetric link: USB, a UART
    bridge, SITL's TCP) and then waits in the FC's receive buffer until its serial task
    runs, which Betaflight schedules at ``serial_update_rate_hz``; the round trip counts
    that wait once for two legs, so half of it is under-counted, and a full task period
    is the bound (0.5–2 ms at 500–2000 Hz, below one 5 ms controller period either way).
    What follows (RC processing, the PID loop at kHz rates, ESCs) is well below a period,
    and the attitude loop's own lag is a dynamic response, not a delay: it is
    ``inner_lag_s``'s business, not this one's. The serial rate is the one
    ``quadadrc betaflight-config`` prescribes for the loop rate
    (:func:`quadadrc.runtime.betaflight_cli.serial_update_rate_hz`), which the preflight's
    setpoint-rate check holds the FC to.

When
-----
Measured values are frozen when the supervisor first enters FLYING and applied to the
fresh outer loop there, before its first step; they are never re-estimated in the air
(a jump of the compensation in flight is a step disturbance of the position loop). Every
later entry into FLYING uses the same values. Each decision is a ``latency`` event in the
flight log (values, how they were obtained, sample counts, the delay in samples).
"""
from __future__ import annotations

import math
import statistics
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Mapping

from quadadrc.config.outer import MEASURED, without_measured

__all__ = ["MEASURED", "LatencyPlan", "LatencyDecision", "measure_link_rtt", "POSE_AGE_MAX_S",
           "MIN_POSE_SAMPLES", "RTT_REQUESTS"]

#: The LAB.toml value that asks for a measurement.
#: A median pose age beyond this (or below 0) is not a latency but a clock offset.
POSE_AGE_MAX_S = 0.2
#: Fewest timestamped pose samples for a measured pose latency.
MIN_POSE_SAMPLES = 20
#: Round trips measured at setup for a measured input latency.
RTT_REQUESTS = 10
#: Pose ages kept (the newest; 10 s at 200 Hz).
_POSE_WINDOW = 2000


@dataclass(frozen=True)
class LatencyDecision:
    """The loop delay applied at take-off.

    Attributes
    ----------
    pose_latency_s, input_latency_s : float
        What :meth:`quadadrc.core.OuterLoop.set_latency` gets.
    pose_source, input_source : str
        ``"configured"``, ``"measured"`` or ``"refused"`` (a measurement that could not be
        used: 0 is applied).
    message : str
        One line for the console and the flight log.
    data : dict
        The numbers behind it (sample counts, median, round trip …).
    """

    pose_latency_s: float
    input_latency_s: float
    pose_source: str
    input_source: str
    message: str
    data: dict = field(default_factory=dict)


def _setting(value: Any, name: str) -> float | str:
    if isinstance(value, str):
        if value.strip().lower() != MEASURED:
            raise ValueError(f"outer_loop.{name} must be a number of seconds or {MEASURED!r}, got {value!r}")
        return MEASURED
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"outer_loop.{name} must be a finite number >= 0 s, got {value!r}")
    return v


def measure_link_rtt(sink: Any, requests: int = RTT_REQUESTS, timeout_s: float = 0.25) -> list[float]:
    """Round trips (s) of ``requests`` blocking ``MSP_API_VERSION`` requests on the
    sink's MSP client (setup time only, before the loop starts); a request that fails
    or times out is left out."""
    from quadadrc.msp import commands as msp

    client = getattr(sink, "client", None)
    out: list[float] = []
    if client is None or not hasattr(client, "request"):
        return out
    for _ in range(requests):
        t0 = time.monotonic()
        try:
            client.request(msp.MSP_API_VERSION, timeout_s=timeout_s)
        except Exception:  # noqa: BLE001 - a lost reply is just not a sample
            continue
        out.append(time.monotonic() - t0)
    return out


class LatencyPlan:
    """Configured or measured loop delay (module docstring), decided once at take-off.

    Parameters
    ----------
    pose_latency_s, input_latency_s : float or "measured"
        The LAB.toml values (``outer_loop.pose_latency_s`` / ``input_latency_s``).
    serial_rate_hz : float, optional
        The FC's serial task rate for a measured input latency (default: what
        ``quadadrc betaflight-config`` prescribes for ``loop_hz``).
    loop_hz : float, optional
        The loop rate (for the default serial rate).
    """

    def __init__(self, pose_latency_s: Any = 0.0, input_latency_s: Any = 0.0, *,
                 serial_rate_hz: float | None = None, loop_hz: float = 200.0):
        self.pose_setting = _setting(pose_latency_s, "pose_latency_s")
        self.input_setting = _setting(input_latency_s, "input_latency_s")
        if serial_rate_hz is None:
            from quadadrc.runtime.betaflight_cli import serial_update_rate_hz

            serial_rate_hz = serial_update_rate_hz(loop_hz)
        self.serial_rate_hz = float(serial_rate_hz)
        self._ages: deque = deque(maxlen=_POSE_WINDOW)
        self.pose_samples_seen = 0
        self.pose_samples_untimed = 0
        self.rtts: list[float] = []
        self.decision: LatencyDecision | None = None

    @classmethod
    def from_params(cls, params: Mapping[str, Any], **kw: Any) -> "LatencyPlan":
        """From ``qa_outer_params`` fields (missing latencies: 0; the loop rate, unless
        given, from ``period_s``)."""
        if "loop_hz" not in kw and "serial_rate_hz" not in kw and params.get("period_s"):
            kw["loop_hz"] = 1.0 / float(params["period_s"])
        return cls(params.get("pose_latency_s", 0.0), params.get("input_latency_s", 0.0), **kw)

    @staticmethod
    def construction_params(params: Mapping[str, Any]) -> dict:
        """``params`` with a ``"measured"`` latency replaced by 0 (what the outer loop is
        built with; :meth:`apply` then sets the decided values)."""
        return without_measured(params)

    @property
    def measures_pose(self) -> bool:
        return self.pose_setting == MEASURED

    @property
    def measures_input(self) -> bool:
        return self.input_setting == MEASURED

    # ----------------------------------------------------------- measuring

    def measure_link(self, sink: Any) -> None:
        """At setup: the link's round trips, when the input latency is measured."""
        if self.measures_input and self.decision is None:
            self.rtts = measure_link_rtt(sink)

    def observe_pose(self, pose: Any) -> None:
        """An accepted pose on the ground (preflight, arming): its age. Ignored once decided."""
        if self.decision is not None or pose is None:
            return
        self.pose_samples_seen += 1
        src = getattr(pose, "source_time_s", None)
        t = getattr(pose, "t_s", None)
        if src is None or t is None or not (math.isfinite(src) and math.isfinite(t)):
            self.pose_samples_untimed += 1
            return
        self._ages.append(t - src)

    # ------------------------------------------------------------ deciding

    def decide(self) -> LatencyDecision:
        """Freeze the values (first call; later calls return the same decision)."""
        if self.decision is not None:
            return self.decision
        data: dict = {}
        notes = []
        # pose
        if self.pose_setting == MEASURED:
            ages = list(self._ages)
            data["pose_samples"] = len(ages)
            data["pose_samples_untimed"] = self.pose_samples_untimed
            if len(ages) < MIN_POSE_SAMPLES:
                pose, psrc = 0.0, "refused"
                notes.append(f"pose latency not measured ({len(ages)} timestamped samples on the ground, "
                             f"need {MIN_POSE_SAMPLES}; {self.pose_samples_untimed} without a timestamp): "
                             "not compensated")
            else:
                med = statistics.median(ages)
                q = statistics.quantiles(ages, n=20) if len(ages) >= 2 else [med, med]
                data.update(pose_age_median_s=med, pose_age_p5_s=q[0], pose_age_p95_s=q[-1])
                if not 0.0 <= med <= POSE_AGE_MAX_S:
                    pose, psrc = 0.0, "refused"
                    notes.append(f"pose latency not usable: median pose age {med * 1e3:.1f} ms is outside "
                                 f"0 … {POSE_AGE_MAX_S * 1e3:.0f} ms (the pose source's timestamps are not "
                                 "on this machine's monotonic clock?): not compensated")
                else:
                    pose, psrc = med, "measured"
                    notes.append(f"pose {med * 1e3:.1f} ms measured (median age of {len(ages)} poses on the "
                                 f"ground, p5–p95 {q[0] * 1e3:.1f}–{q[-1] * 1e3:.1f} ms)")
        else:
            pose, psrc = float(self.pose_setting), "configured"
            notes.append(f"pose {pose * 1e3:.1f} ms configured")
        # input
        serial = 1.0 / self.serial_rate_hz
        if self.input_setting == MEASURED:
            data["rtt_samples"] = len(self.rtts)
            if not self.rtts:
                inp, isrc = serial, "refused"
                notes.append(f"input: no link round trip measured, the FC's serial task period "
                             f"{serial * 1e3:.1f} ms alone")
            else:
                rtt = statistics.median(self.rtts)
                inp, isrc = rtt / 2.0 + serial, "measured"
                data.update(rtt_median_s=rtt, rtt_min_s=min(self.rtts), rtt_max_s=max(self.rtts))
                notes.append(f"input {inp * 1e3:.1f} ms measured (link round trip {rtt * 1e3:.1f} ms / 2 "
                             f"+ serial task {serial * 1e3:.1f} ms at {self.serial_rate_hz:g} Hz)")
            data["serial_rate_hz"] = self.serial_rate_hz
        else:
            inp, isrc = float(self.input_setting), "configured"
            notes.append(f"input {inp * 1e3:.1f} ms configured")
        data.update(pose_latency_s=pose, input_latency_s=inp, pose_source=psrc, input_source=isrc)
        msg = "latency compensation: " + "; ".join(notes)
        self.decision = LatencyDecision(pose, inp, psrc, isrc, msg, data)
        return self.decision

    def apply(self, outer: Any) -> LatencyDecision:
        """Decide (once) and set the outer loop's compensation before its first step;
        the message gains the delay in samples."""
        d = self.decide()
        try:
            outer.set_latency(d.pose_latency_s, d.input_latency_s)
        except Exception as exc:  # noqa: BLE001 - beyond what the loop can compensate: fly without
            outer.set_latency(0.0, 0.0)
            d = LatencyDecision(0.0, 0.0, "refused", "refused",
                                f"{d.message}; refused by the outer loop ({exc}): not compensated",
                                {**d.data, "pose_latency_s": 0.0, "input_latency_s": 0.0})
            self.decision = d
        samples = int(getattr(outer, "delay_samples", 0))
        if "delay_samples" not in d.data:
            d.data["delay_samples"] = samples
            self.decision = LatencyDecision(d.pose_latency_s, d.input_latency_s, d.pose_source, d.input_source,
                                            f"{d.message} → {samples} controller periods compensated"
                                            if samples else f"{d.message} → none compensated (0 periods)",
                                            d.data)
        return self.decision
