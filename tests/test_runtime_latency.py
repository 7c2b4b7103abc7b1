"""The loop delay the fly loop compensates (quadadrc.runtime.latency): configured or
measured on the ground, applied once before take-off, never changed in the air."""
from __future__ import annotations

import os
import statistics

import pytest

from quadadrc.core import OuterLoop, Reference
from quadadrc.msp.fake_fc import FakeFlightController
from quadadrc.msp.transport import FdTransport
from quadadrc.runtime.flightlog import FlightLogWriter, read_flight_log
from quadadrc.runtime.latency import MEASURED, MIN_POSE_SAMPLES, LatencyPlan, measure_link_rtt
from quadadrc.runtime.loop import EXIT_OK, RUNTIME_FIELDS, FlyLoop, default_outer_params
from quadadrc.runtime.pose import SimPoseSource, sim_stick_map
from quadadrc.runtime.safety import SafetyLimits, SafetySupervisor
from quadadrc.runtime.scheduler import PeriodicScheduler
from quadadrc.runtime.sink import MspSetpointSink
from quadadrc.runtime.types import Pose

TAKEOFF = [{"kind": "poly", "p0": [0, 0, 0], "p1": [0, 0, 1.0], "duration": 1.5},
           {"kind": "hold", "t_begin": 1.5, "p0": [0, 0, 1.0]}]


def _pose(t, age):
    return Pose(t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None, t - age)


def test_configured_values_pass_through():
    plan = LatencyPlan(0.03, 0.007)
    d = plan.decide()
    assert (d.pose_latency_s, d.input_latency_s, d.pose_source, d.input_source) == (0.03, 0.007, "configured",
                                                                                      "configured")
    assert plan.decide() is d


def test_measured_pose_latency_is_the_median_age_on_the_ground():
    plan = LatencyPlan(MEASURED, 0.0)
    ages = [0.030 + 0.004 * ((k * 7) % 11 - 5) / 5 for k in range(200)] + [0.5, 0.4]  # two outliers
    for k, a in enumerate(ages):
        plan.observe_pose(_pose(10.0 + 0.005 * k, a))
    d = plan.decide()
    assert d.pose_source == "measured"
    assert d.pose_latency_s == pytest.approx(statistics.median(ages))
    assert abs(d.pose_latency_s - 0.030) < 0.002          # the outliers do not move it
    assert "median age of 202 poses" in d.message
    plan.observe_pose(_pose(20.0, 0.1))                     # after the decision: ignored
    assert plan.decide().pose_latency_s == d.pose_latency_s


@pytest.mark.parametrize("ages, why", [([0.03] * (MIN_POSE_SAMPLES - 1), "timestamped samples"),
                                       ([-5.0] * 50, "not on this machine's monotonic clock"),
                                       ([3600.0] * 50, "not on this machine's monotonic clock")])
def test_unusable_pose_measurements_are_refused(ages, why):
    plan = LatencyPlan(MEASURED, 0.0)
    for k, a in enumerate(ages):
        plan.observe_pose(_pose(10.0 + 0.005 * k, a))
    d = plan.decide()
    assert d.pose_source == "refused" and d.pose_latency_s == 0.0 and why in d.message


def test_untimed_poses_are_counted_and_refused():
    plan = LatencyPlan(MEASURED, 0.0)
    for k in range(100):
        plan.observe_pose(Pose(1.0 + k, (0, 0, 0), (0, 0, 0)))
    d = plan.decide()
    assert d.pose_source == "refused" and "100 without a timestamp" in d.message


def test_measured_input_latency_is_half_the_round_trip_plus_a_serial_period():
    plan = LatencyPlan(0.0, MEASURED, serial_rate_hz=500)
    plan.rtts = [0.010, 0.011, 0.009, 0.030]
    d = plan.decide()
    assert d.input_source == "measured"
    assert d.input_latency_s == pytest.approx(statistics.median(plan.rtts) / 2 + 0.002)
    none = LatencyPlan(0.0, MEASURED, serial_rate_hz=1000).decide()
    assert none.input_source == "refused" and none.input_latency_s == pytest.approx(0.001)


def test_default_serial_rate_is_what_betaflight_config_prescribes():
    from quadadrc.runtime.betaflight_cli import serial_update_rate_hz

    assert LatencyPlan(0, MEASURED, loop_hz=200).serial_rate_hz == serial_update_rate_hz(200) == 500


@pytest.mark.parametrize("bad", ["sometimes", -0.01, float("nan")])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError, match="pose_latency_s"):
        LatencyPlan(bad, 0.0)


def test_apply_sets_the_outer_loop_and_a_refusal_leaves_it_uncompensated():
    params = default_outer_params()
    outer = OuterLoop(LatencyPlan.construction_params({**params, "pose_latency_s": MEASURED}))
    assert outer.delay_samples == 0
    plan = LatencyPlan(0.030, 0.005)
    d = plan.apply(outer)
    assert outer.delay_samples == 7 and d.data["delay_samples"] == 7 and "7 controller periods" in d.message
    too_much = LatencyPlan(0.15, 0.15)
    outer2 = OuterLoop(params)
    d2 = too_much.apply(outer2)
    assert outer2.delay_samples == 0 and d2.pose_source == "refused" and "refused by the outer loop" in d2.message


def test_measure_link_rtt_against_the_fake_fc():
    a, b = os.openpty()
    fc = FakeFlightController(FdTransport(b))
    fc.start(0.001)
    try:
        sink = MspSetpointSink(FdTransport(a), sim_stick_map())
        rtts = measure_link_rtt(sink, requests=5)
        assert len(rtts) == 5 and all(0 < r < 0.25 for r in rtts)
        plan = LatencyPlan(0.0, MEASURED, serial_rate_hz=500)
        plan.measure_link(sink)
        assert len(plan.rtts) == 10
        assert plan.decide().input_source == "measured"
    finally:
        fc.stop()
    assert measure_link_rtt(object()) == []


class VClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


def test_fly_loop_measures_pose_age_on_the_ground_and_applies_it_once(tmp_path):
    """Virtual time, the simulated drone seen through 30 ms of pose latency, outer loop
    ``pose_latency_s = "measured"``: the median age over preflight and arming is applied
    at take-off (a ``latency`` event), the flight is flown with it, and nothing changes
    it later (the outer loop's delay is the same at the end)."""
    clk = VClock()
    holder = {}

    def sleep(dt):
        clk.t += dt
        holder["fc"].service()

    a, b = os.openpty()
    fc = FakeFlightController(FdTransport(b), clock=clk)
    holder["fc"] = fc
    sm = sim_stick_map()
    sim = SimPoseSource(lambda: fc.rc_channels_us, armed_input=lambda: fc.armed, stick_map=sm, clock=clk,
                        latency_s=0.030)
    sink = MspSetpointSink(FdTransport(a), sm, clock=clk)
    params = {**default_outer_params(), "pose_latency_s": MEASURED, "input_latency_s": 0.005}
    sched = PeriodicScheduler(0.005, clock=clk, sleep=sleep, busy_wait_s=0)
    log = FlightLogWriter(tmp_path / "flight.qalog", RUNTIME_FIELDS, clock=clk)
    loop = FlyLoop(sim, sink, params, Reference(TAKEOFF), SafetySupervisor(SafetyLimits(), clk), log=log,
                   scheduler=sched, clock=clk, arm_delay_s=0.5)
    result = loop.run(duration_s=3.0, max_s=20.0, handle_signals=False)
    fc.service()
    assert result.exit_code == EXIT_OK, result.reason
    d = loop.latency.decision
    assert d is not None and d.pose_source == "measured" and d.input_source == "configured"
    assert 0.030 <= d.pose_latency_s <= 0.036, d          # 30 ms + the wait for the loop's poll
    assert loop.outer.delay_samples == round((d.pose_latency_s + 0.005) / 0.005)
    _h, rec, events = read_flight_log(tmp_path / "flight.qalog")
    lat = [e for e in events if e["kind"] == "latency"]
    assert len(lat) == 1 and lat[0]["pose_source"] == "measured" and lat[0]["delay_samples"] >= 7
    flying_t = [e["t_s"] for e in events if e["kind"] == "transition" and e["to_state"] == "flying"][0]
    assert lat[0]["t_s"] == pytest.approx(flying_t)
    assert lat[0]["pose_samples"] >= MIN_POSE_SAMPLES
