"""Preflight measures how many setpoints the FC applies per second and refuses a slow one.

The fake FC's ``serial_update_rate_hz`` handles one request per serial task run, as
Betaflight does; at its default 100 Hz a 200 Hz setpoint stream cannot be applied.
Over loopback TCP (as SITL's UART) and a pty (as a serial port).
"""
from __future__ import annotations

import time

import pytest

from quadadrc.msp import commands as msp
from quadadrc.msp.fake_fc import FakeFlightController
from quadadrc.runtime.sink import SETPOINT_LAG_MAX_S, MspSetpointSink, SetpointRateError
from quadadrc.sticks import StickMap
from test_runtime_sink import pty_pair, tcp_pair  # the loopback and pty transport pairs

CALIBRATION = {"angle_limit_deg": 45.0, "hover": {"us": 1420, "thrust_n": 0.45 * 9.81}}


@pytest.fixture(params=["tcp", "pty"])
def make(request):
    made = []

    def build(serial_update_rate_hz, mode="rx_msp", telemetry_rate_hz=10.0):
        sink_t, fc_t = tcp_pair() if request.param == "tcp" else pty_pair()
        fc = FakeFlightController(fc_t, serial_update_rate_hz=serial_update_rate_hz)
        fc.start(poll_interval_s=0.0005)
        sink = MspSetpointSink(sink_t, StickMap.from_calibration(CALIBRATION), mode=mode,
                               telemetry_rate_hz=telemetry_rate_hz)
        made.append((fc, sink_t, fc_t))
        return sink, fc

    yield build
    for fc, a, b in made:
        fc.stop()
        a.close()
        b.close()


def test_default_serial_rate_is_refused_naming_the_setting(make):
    # Given a flight controller at Betaflight's default serial_update_rate_hz (100)
    sink, fc = make(100.0)
    # when the 200 Hz loop's preflight measures it
    with pytest.raises(SetpointRateError) as info:
        sink.setup(2.0, setpoint_rate_hz=200.0)
    text = str(info.value)
    # then it is refused, naming the setting, the rates and the value to set
    assert text.startswith("preflight refused: the flight controller applies ")
    assert "serial_update_rate_hz" in text and "set serial_update_rate_hz = 500" in text
    assert "cannot keep up with the 200 Hz loop" in text
    applied = int(text.split("applies ")[1].split(" of")[0])
    sent = int(text.split("of the ")[1].split(" setpoints")[0])
    assert 180 <= sent <= 210 and applied <= 100, text     # one command per run, MSP_RC included
    assert isinstance(info.value, ValueError)              # `fly` reports it as a configuration error (exit 2)


def test_fast_enough_fc_passes_and_reports_its_rate(make):
    sink, fc = make(1000.0)
    check = sink.setup(2.0, setpoint_rate_hz=200.0)["setpoint_rate"]
    assert check.ok is True
    assert check.applied_hz == pytest.approx(check.sent_hz, rel=0.05)
    assert 180 <= check.sent_hz <= 210
    assert check.lag_s <= SETPOINT_LAG_MAX_S and check.samples >= 8
    assert check.reason.startswith("setpoint rate: the flight controller applies ")


def test_the_check_stays_disarmed_and_leaves_the_sticks_centred(make):
    sink, fc = make(None)
    sink.setup(2.0, setpoint_rate_hz=200.0)
    idle = sink.channels_for(None, False)
    deadline = time.monotonic() + 2.0
    while fc.rc_channels_us != idle and time.monotonic() < deadline:
        sink.client.transport.flush()
        time.sleep(0.002)
    frames = [msp.unpack_set_raw_rc(r.frame.payload) for r in fc.received_frames(msp.MSP_SET_RAW_RC)]
    assert len(frames) > 200
    assert all(f[4] == sink.disarm_us and f[2] == 1000 and f[1] == f[3] == 1500 for f in frames)
    assert {f[0] for f in frames} == set(range(1468, 1532))   # the counter: 1500 ± 32 µs
    assert frames[-1] == idle                                 # roll back at centre
    assert not fc.armed
    assert fc.received_frames(msp.MSP_RC)                     # read back while sending


def test_without_the_override_switch_nothing_is_measured(make):
    sink, fc = make(100.0, mode="msp_override")
    check = sink.setup(2.0, setpoint_rate_hz=200.0)["setpoint_rate"]
    assert check.ok is None and "MSP OVERRIDE is not active" in check.reason
    assert not fc.received_frames(msp.MSP_SET_RAW_RC)


@pytest.mark.parametrize("rate_hz, lag_min_s, lag_max_s", [(1000.0, 0.0, 0.03), (100.0, 0.15, 1.0)])
def test_the_read_back_tells_how_late_setpoints_reach_the_fc_in_flight(make, rate_hz, lag_min_s, lag_max_s):
    """In flight the roll channel carries no counter, but the sticks change every frame: the
    MSP_RC read-back matched to the frames sent tells how old the setpoint the FC holds is
    (SinkTelemetry.setpoint_lag_s, logged as setpoint_lag_s). A fast FC: a few ms; one at
    Betaflight's default 100 Hz serial task: the queue grows (~0.1 s a second here)."""
    from quadadrc.runtime.types import AttitudeSetpoint

    sink, fc = make(rate_hz, telemetry_rate_hz=30.0)
    lags = []
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < 2.0:
        # a roll ramp of distinct µs values (a flight's sticks rarely repeat within a second)
        sp = AttitudeSetpoint(roll_rad=-0.7 + 0.0035 * (k % 400), pitch_rad=0.0, yaw_rate_rad_s=0.0, thrust_n=3.0)
        sink.send(sp, arm=True)
        if sink.telemetry.setpoint_lag_s is not None and sink.telemetry.rc_t_s is not None:
            lags.append((sink.telemetry.rc_t_s, sink.telemetry.setpoint_lag_s))
        k += 1
        time.sleep(0.005)
    late = [lag for t, lag in lags if t > t0 + 1.5]
    assert late, (lags[-5:], sink.stats)
    assert lag_min_s <= max(late) <= lag_max_s, (late, rate_hz)
    if rate_hz >= 1000:
        assert sink.stats.readbacks_unmatched == 0, sink.stats
    # held sticks: several frames had them, so no lag is claimed
    for _ in range(60):
        sink.send(AttitudeSetpoint(0.0, 0.0, 0.0, 3.0), arm=True)
        time.sleep(0.005)
    before = sink.stats.readbacks_ambiguous
    t1 = time.monotonic()
    while time.monotonic() - t1 < 0.5:
        sink.send(AttitudeSetpoint(0.0, 0.0, 0.0, 3.0), arm=True)
        time.sleep(0.005)
    if rate_hz >= 1000:
        assert sink.stats.readbacks_ambiguous > before and sink.telemetry.setpoint_lag_s is None, sink.stats
