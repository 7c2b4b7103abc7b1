"""Fault injection in flight: the whole fly loop against the fake flight controller with
the simulated drone (virtual time, deterministic), one test per class of hostile input of
issue 8 with seeded random variants, and an exception raised on purpose inside each
component mid-flight.

Every flight asserts the same three things: the drone is never disarmed in the air (the
fake FC's armed flag drops only with the true body within 15 cm of the floor, unless the
test kills it), it does not fly away (the true position stays near the reference or where
the fault found it), and the flight log says why (fault events, rejected samples with
their reason, the supervisor's transitions).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import socket
import struct

import numpy as np
import pytest

from quadadrc.core import Reference
from quadadrc.msp import commands as msp
from quadadrc.msp.codec import encode_v1, encode_v2
from quadadrc.msp.fake_fc import FakeFlightController
from quadadrc.msp.transport import FdTransport
from quadadrc.runtime.flightlog import FlightLogWriter, read_flight_log
from quadadrc.runtime.loop import EXIT_ERROR, EXIT_OK, RUNTIME_FIELDS, FlyLoop, default_outer_params
from quadadrc.runtime.pose import SimPoseSource, UdpPoseSource, euler_to_quat, sim_stick_map
from quadadrc.runtime.safety import STATE_CODES, PoseStatus, SafetyLimits, SafetySupervisor
from quadadrc.runtime.scheduler import PeriodicScheduler
from quadadrc.runtime.sink import MspSetpointSink
from quadadrc.runtime.types import FlightState, Pose
from test_runtime_loop import VClock

S = FlightState
R_CIRCLE, OMEGA = 0.3, 2.0 * math.pi / 5.0
#: Take off to 1 m in 1.5 s, hold until 2.5 s, then a circle of 0.3 m at 0.2 Hz that
#: starts where the drone is (centre 0.3 m to −x).
CIRCLE = [{"kind": "poly", "p0": [0, 0, 0], "p1": [0, 0, 1.0], "duration": 1.5},
          {"kind": "hold", "t_begin": 1.5, "p0": [0, 0, 1.0]},
          {"kind": "circle", "t_begin": 2.5, "p0": [-R_CIRCLE, 0, 1.0], "radius": R_CIRCLE, "omega": OMEGA,
           "phase0": 0.0}]
LANDED_Z = 0.15       # a disarm with the true body higher than this is a disarm in the air


class Flight:
    """One virtual-time flight; ``hooks`` run at every scheduler sleep (fault injection)."""

    def __init__(self, tmp_path, *, limits=None, pose_wrapper=None, reference=CIRCLE, seed=0, outer=None,
                 supervisor_cls=SafetySupervisor):
        self.clk = VClock()
        a, b = os.openpty()
        self.fc = FakeFlightController(FdTransport(b), clock=self.clk)
        sm = sim_stick_map()
        # motion-capture noise of a real system (0.2 mm, 0.1 mrad)
        self.sim = SimPoseSource(lambda: self.fc.rc_channels_us, armed_input=lambda: self.fc.armed, stick_map=sm,
                                 clock=self.clk, pos_noise_m=2e-4, ang_noise_rad=1e-4, seed=seed)
        self.source = pose_wrapper(self) if pose_wrapper else self.sim
        self.sink = MspSetpointSink(FdTransport(a), sm, clock=self.clk)
        sched = PeriodicScheduler(0.005, clock=self.clk, sleep=self._sleep, busy_wait_s=0)
        self.log_path = tmp_path / "flight.qalog"
        log = FlightLogWriter(self.log_path, RUNTIME_FIELDS, clock=self.clk,
                              config={"outer_params": default_outer_params()})
        outer_params = {**default_outer_params(), **(outer or {})}
        self.loop = FlyLoop(self.source, self.sink, outer_params, Reference(reference),
                            supervisor_cls(limits or SafetyLimits(), self.clk), log=log, scheduler=sched,
                            clock=self.clk)
        self.rng = random.Random(seed)
        self.hooks = []
        self.disarms = []       # (t, true z) each time the FC went from armed to disarmed
        self.truth = []         # (t, x, y, z) every 10 ms
        self._armed = False
        self._k = 0

    @property
    def t_flight(self):
        """Time since take-off (None before)."""
        t0 = self.loop.t_takeoff_s
        return None if t0 is None else self.clk.t - t0

    def _watch(self):
        armed = self.fc.armed
        if self._armed and not armed:
            self.disarms.append((self.clk.t, self.sim.truth.position_m[2]))
        self._armed = armed

    def _sleep(self, dt):
        self.clk.t += dt
        self.fc.service()
        self._watch()
        self._k += 1
        if self._k % 2 == 0:
            self.truth.append((self.clk.t, *self.sim.truth.position_m))
        for hook in self.hooks:
            hook(self)

    def fly(self, duration_s=7.0, max_s=40.0):
        result = self.loop.run(duration_s=duration_s, max_s=max_s, handle_signals=False)
        self.fc.service()
        self._watch()
        self.result = result
        self.log = read_flight_log(self.log_path)
        return result

    # ------------------------------------------------------------- verdicts

    def assert_landed_under_control(self):
        """Ended disarmed on the ground, never disarmed in the air, the log complete."""
        r = self.result
        assert r.final_state is S.DISARMED, (r.reason, r.events)
        assert self.disarms and all(z < LANDED_Z for _, z in self.disarms), (self.disarms, r.events)
        assert not self.fc.armed and self.sim.truth.position_m[2] < LANDED_Z
        assert self.log.header["reader"]["problems"] == []
        assert self.log.events[-1]["kind"] == "end"

    def deviation_from_circle(self, t_from, t_to):
        """Largest distance of the true position from the reference over a take-off window."""
        ref = Reference(CIRCLE)
        worst = 0.0
        for t, x, y, z in self.truth:
            tf = t - self.loop.t_takeoff_s
            if t_from <= tf <= t_to:
                p = ref(tf)["pos"]
                worst = max(worst, math.dist(p, (x, y, z)))
        return worst

    def max_distance_from(self, point, t_from):
        """Largest horizontal distance of the true position from ``point`` after ``t_from``."""
        return max((math.dist(point[:2], (x, y)) for t, x, y, z in self.truth
                    if t - self.loop.t_takeoff_s >= t_from), default=0.0)

    def statuses(self):
        return self.log.records["pose_status"]

    def events(self, kind):
        return [e for e in self.log.events if e["kind"] == kind]

    def states(self):
        return [e.to_state for e in self.result.events]


def fault_when(flight, t_from, fn):
    """A hook that calls ``fn(flight)`` once, ``t_from`` s after take-off."""
    done = []

    def hook(f):
        if not done and f.t_flight is not None and f.t_flight >= t_from:
            done.append(True)
            fn(f)
    flight.hooks.append(hook)


# ---------------------------------------------------------------- baseline

def test_the_fault_free_circle_flight_is_clean(tmp_path):
    """The rig itself: take off, circle, land; nothing rejected, no fault."""
    f = Flight(tmp_path)
    r = f.fly()
    f.assert_landed_under_control()
    assert r.exit_code == EXIT_OK and f.loop.fault_counts == {}
    assert f.states() == [S.ARMING, S.FLYING, S.DESCEND, S.DISARMED]
    assert f.deviation_from_circle(3.5, 7.0) < 0.08
    flying = f.log.records[f.log.records["state_code"] == STATE_CODES[S.FLYING]]
    assert set(flying["pose_status"]) <= {float(PoseStatus.NONE), float(PoseStatus.ACCEPTED)}
    assert np.mean(flying["pose_status"] == float(PoseStatus.ACCEPTED)) > 0.95


# ------------------------------------------------------- class 1: pose datagrams

def _hostile_datagrams(rng, good):
    """Malformed datagrams of every kind found in issue 8, and more."""
    deep = b"[" * 100_000 + b"]" * 100_000
    pos, quat = good["pos"], good["quat"]
    return [
        json.dumps({"pos": [1e308 * 10 if False else 1e308, 0, 1], "quat": quat}).replace("1e+308", "1e999").encode(),
        b'{"pos": [1e999, 0, 1], "quat": [1, 0, 0, 0]}',
        b'{"pos": ' + deep + b', "quat": [1, 0, 0, 0]}',
        b'{"pos": [' + b"[" * 5000 + b"]" * 5000 + b'], "quat": [1, 0, 0, 0]}',
        json.dumps({"pos": pos[:2], "quat": quat}).encode(),
        json.dumps({"pos": pos + [0.0], "quat": quat}).encode(),
        json.dumps({"pos": pos, "quat": quat[:3]}).encode(),              # a quaternion of 3 numbers
        json.dumps({"pos": pos, "quat": [0, 0, 0, 0]}).encode(),
        json.dumps({"pos": pos, "euler": [0, 0]}).encode(),
        json.dumps({"pos": [True, False, True], "quat": quat}).encode(),
        json.dumps({"pos": ["1", "2", "3"], "quat": quat}).encode(),
        json.dumps({"pos": pos, "quat": quat, "frame": 10 ** 30}).encode(),
        json.dumps({"pos": pos, "quat": quat, "frame": "x"}).encode(),
        json.dumps({"pos": pos, "quat": quat, "t": "now"}).encode(),
        b'{"pos": [NaN, 0, 1], "quat": [1, 0, 0, 0]}',
        b'{"pos": [' + b"9" * 5000 + b', 0, 1], "quat": [1, 0, 0, 0]}',
        json.dumps([1, 2, 3]).encode(), b"null", b"", b"\xff\xfe\x00garbage",
        struct.pack("<7d", 0.0, 5.0, 5.0, 5.0, 0.0, 0.0, 0.0),          # the doubles format, not ours
        b"QAP1" + bytes(rng.getrandbits(8) for _ in range(68)),          # the binary format, not ours
        bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 1400))),
    ]


def udp_bridge(hostile_rate):
    """The simulator's poses sent as JSON datagrams over loopback to a UdpPoseSource,
    with hostile datagrams mixed in (before the good one of the same sample)."""

    class Bridge:
        def __init__(self, flight):
            self.f = flight
            self.udp = UdpPoseSource(0, "127.0.0.1", format="json", clock=flight.clk)
            self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sent_hostile = 0

        def poll(self):
            p = self.f.sim.poll()
            if p is not None:
                good = {"frame": p.frame, "t": p.source_time_s, "pos": list(p.position_m),
                        "quat": list(euler_to_quat(p.euler_rad))}
                if self.f.t_flight is not None and self.f.rng.random() < hostile_rate:
                    for d in self.f.rng.sample(_hostile_datagrams(self.f.rng, good), 3):
                        if len(d) < 60000:
                            self.tx.sendto(d, self.udp.address)
                            self.sent_hostile += 1
                self.tx.sendto(json.dumps(good).encode(), self.udp.address)
            return self.udp.poll()

        def close(self):
            self.udp.close()
            self.tx.close()

    return Bridge


@pytest.mark.parametrize("seed", range(3))
def test_malformed_pose_datagrams_never_end_the_flight(tmp_path, seed):
    """A third of the samples arrive behind three hostile datagrams (overflowing numbers,
    deep nesting, wrong lengths, wrong types, other formats, noise): every hostile one is
    rejected by the source, every good one flown, the circle tracked as without them."""
    f = Flight(tmp_path, pose_wrapper=udp_bridge(0.33), seed=seed)
    r = f.fly()
    f.assert_landed_under_control()
    bridge = f.source
    assert bridge.sent_hostile > 300
    assert bridge.udp.stats.dropped == bridge.sent_hostile
    assert f.loop.fault_counts == {} and r.exit_code == EXIT_OK
    assert f.deviation_from_circle(3.5, 7.0) < 0.08


# ------------------------------------------------- class 2: line noise from the FC

NOISE = [
    b"$M>\xff\x6c\xff\xff",                    # v1 jumbo header announcing 65535 bytes
    b"$X>\x00\x65\x00\xff\x7f",                # v2 header announcing 32767 bytes of MSP_STATUS
    b"$M>\xc8\x65",                            # v1 header announcing 200 bytes of MSP_STATUS
    b"$X>\x00\x01\x00\x10\x00",                # v2 header announcing 16 bytes, then nothing
    b"$$$$MMMM>>>>",
    encode_v1(msp.MSP_STATUS, bytes(11), ">")[:-3],    # a truncated reply
    encode_v2(msp.MSP_ATTITUDE, bytes(6), 0, ">")[:-1],
]


@pytest.mark.parametrize("seed", range(3))
def test_line_noise_from_the_fc_never_drops_the_link(tmp_path, seed):
    """Bogus headers announcing long frames, truncated replies and noise injected into
    the FC → host stream 20 times a second while real replies keep trickling in: the
    link never times out, the flight is not disturbed."""
    f = Flight(tmp_path, seed=seed)
    rng = random.Random(seed)

    def noise(fl):
        if fl.t_flight is not None and fl.t_flight > 1.0 and rng.random() < 0.1:
            junk = rng.choice(NOISE + [bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 40)))])
            fl.fc.inject_bytes(junk)
    f.hooks.append(noise)
    r = f.fly()
    f.assert_landed_under_control()
    assert f.fc.bytes_injected > 100
    assert r.exit_code == EXIT_OK and f.loop.fault_counts == {}
    assert f.states() == [S.ARMING, S.FLYING, S.DESCEND, S.DISARMED]
    airborne = f.log.records[f.log.records["state_code"] == STATE_CODES[S.FLYING]]
    assert np.nanmax(airborne["link_age_s"]) < 0.1          # the link timeout is 0.2 s
    assert f.deviation_from_circle(3.5, 7.0) < 0.08


# -------------------------------------------- class 3: a jump after a short loss

def jump_after_loss(t_loss, gap_s, offset_m):
    class JumpAfterLoss:
        def __init__(self, flight):
            self.f = flight

        def poll(self):
            p = self.f.sim.poll()
            tf = self.f.t_flight
            if p is None or tf is None or tf < t_loss:
                return p
            if tf < t_loss + gap_s:
                return None
            x, y, z = p.position_m
            return Pose(p.t_s, (x + offset_m[0], y + offset_m[1], z + offset_m[2]), p.euler_rad, p.frame,
                        p.source_time_s)

        def close(self):
            pass
    return JumpAfterLoss


@pytest.mark.parametrize("seed", range(4))
def test_a_jump_after_a_short_pose_loss_is_not_followed(tmp_path, seed):
    """Mid-circle, the pose is lost for 0.3–0.7 s and comes back 1–3 m away (the mocap
    picked another body): never accepted, the drone holds, descends where it was and
    disarms on the floor; the log gives 'unpredicted' as the reason."""
    rng = random.Random(seed)
    t_loss, gap = rng.uniform(3.0, 4.5), rng.uniform(0.3, 0.7)
    ang = rng.uniform(0, 2 * math.pi)
    dist = rng.uniform(1.0, 3.0)
    offset = (dist * math.cos(ang), dist * math.sin(ang), rng.uniform(-0.3, 0.3))
    f = Flight(tmp_path, pose_wrapper=jump_after_loss(t_loss, gap, offset), seed=seed)
    f.fly(duration_s=20.0)
    f.assert_landed_under_control()
    assert f.states()[:4] == [S.ARMING, S.FLYING, S.HOLD, S.DESCEND]
    assert float(PoseStatus.UNPREDICTED) in set(f.statuses())
    assert float(PoseStatus.ACCEPTED) not in set(f.statuses()[f.log.records["t_s"] > f.loop.t_takeoff_s + t_loss + gap])
    lost_at = Reference(CIRCLE)(t_loss)["pos"]
    # no pose: the velocity known at the loss is braked open loop, then level; what is
    # left drifts until the floor (2–3 m with a level hold alone)
    assert f.max_distance_from(lost_at, t_loss) < 2.0
    notes = [e["message"] for e in f.events("note")]
    assert any("rejected (unpredicted)" in m for m in notes)


# ------------------------------------------------ class 4: stale and frozen streams

def frozen_stream(t_freeze, freeze_s, same_frame):
    class Frozen:
        """From ``t_freeze`` the driver repeats its last pose (new frame numbers and
        times, like a mocap server that lost the body; or the same frame when
        ``same_frame``)."""

        def __init__(self, flight):
            self.f = flight
            self.last = None

        def poll(self):
            p = self.f.sim.poll()
            tf = self.f.t_flight
            if p is None:
                return None
            if tf is not None and t_freeze <= tf < t_freeze + freeze_s and self.last is not None:
                if same_frame:
                    return self.last
                return Pose(p.t_s, self.last.position_m, self.last.euler_rad, p.frame, p.source_time_s)
            self.last = p
            return p

        def close(self):
            pass
    return Frozen


@pytest.mark.parametrize("seed, same_frame", [(0, False), (1, False), (2, True), (3, True)])
def test_a_frozen_stream_mid_circle_is_pose_loss_not_a_fly_away(tmp_path, seed, same_frame):
    """The stream freezes mid-circle for 0.3–3 s: within 25 ms the samples count as lost
    (frozen or repeated), the drone holds level instead of chasing a standing target,
    then either resumes when the values move again or descends; never a fly-away."""
    rng = random.Random(seed)
    t_freeze, freeze_s = rng.uniform(3.0, 4.5), rng.uniform(0.3, 3.0)
    f = Flight(tmp_path, pose_wrapper=frozen_stream(t_freeze, freeze_s, same_frame), seed=seed)
    f.fly(duration_s=9.0)
    f.assert_landed_under_control()
    expected = PoseStatus.REPEATED if same_frame else PoseStatus.FROZEN
    rec = f.log.records
    t_rel = rec["t_s"] - f.loop.t_takeoff_s
    bad = t_rel[rec["pose_status"] == float(expected)]
    assert bad.size and bad[0] - t_freeze < 0.03
    assert S.HOLD in f.states()
    hold_t = next(e.t_s for e in f.result.events if e.to_state is S.HOLD) - f.loop.t_takeoff_s
    assert hold_t - t_freeze < 0.16                       # ≤ 25 ms to detect + 100 ms pose timeout
    frozen_at = Reference(CIRCLE)(t_freeze)["pos"]
    assert f.max_distance_from(frozen_at, t_freeze) < 2.0


def delayed_stream(t_from, extra_s):
    class Delayed:
        """From ``t_from`` every sample is delivered ``extra_s`` late (a bridge that
        buffers), its source timestamp telling the truth."""

        def __init__(self, flight):
            self.f = flight
            self.queue = []

        def poll(self):
            p = self.f.sim.poll()
            tf = self.f.t_flight
            now = self.f.clk.t
            if tf is None or tf < t_from:
                return p
            if p is not None:
                self.queue.append((now + extra_s, p))
            ready = [q for t, q in self.queue if t <= now]
            self.queue = [(t, q) for t, q in self.queue if t > now]
            if not ready:
                return None
            q = ready[-1]
            return Pose(now, q.position_m, q.euler_rad, q.frame, q.source_time_s)

        def close(self):
            pass
    return Delayed


@pytest.mark.parametrize("extra_s", [0.08, 0.3])
def test_a_stream_that_falls_behind_is_stale(tmp_path, extra_s):
    """From mid-circle every sample arrives 80 or 300 ms late: rejected as stale (the
    source's own timestamps say so), hold, descent, disarm on the floor."""
    f = Flight(tmp_path, pose_wrapper=delayed_stream(3.5, extra_s), seed=5)
    f.fly(duration_s=20.0)
    f.assert_landed_under_control()
    assert float(PoseStatus.STALE) in set(f.statuses())
    assert f.states()[:4] == [S.ARMING, S.FLYING, S.HOLD, S.DESCEND]
    assert any("rejected (stale)" in e["message"] for e in f.events("note"))


# ------------------------------------ an exception inside each component mid-flight

class Raising:
    """Wraps a callable; raises ``exc`` on calls whose flight time is in [t0, t0 + span),
    and at least on the first call at or after t0 (``span`` 0: exactly once)."""

    def __init__(self, flight, fn, t0, span, exc=RuntimeError("injected fault")):
        self.f, self.fn, self.t0, self.span, self.exc = flight, fn, t0, span, exc
        self.raised = 0

    def __call__(self, *a, **k):
        tf = self.f.t_flight
        if tf is not None and tf >= self.t0 and (self.raised == 0 or tf < self.t0 + self.span):
            self.raised += 1
            raise self.exc
        return self.fn(*a, **k)


def _nan_output(real):
    def step(*a, **k):
        return dataclasses.replace(real(*a, **k), thrust_n=math.nan)
    return step


COMPONENTS = {
    # name: (what to break, the fault_counts key, whether the controller is taken out)
    "pose source once": (lambda f, t0: setattr(f.source, "poll", Raising(f, f.source.poll, t0, 0.0)),
                         "pose source", False),
    "pose source 0.3 s": (lambda f, t0: setattr(f.source, "poll", Raising(f, f.source.poll, t0, 0.3)),
                          "pose source", False),
    "sink send": (lambda f, t0: setattr(f.sink, "send", Raising(f, f.sink.send, t0, 0.0)), "sink", True),
    "sink poll": (lambda f, t0: setattr(f.sink, "poll", Raising(f, f.sink.poll, t0, 0.05)), "sink", False),
    "link_ok": (lambda f, t0: setattr(f.sink, "link_ok", Raising(f, f.sink.link_ok, t0, 0.05)), "sink", False),
    "outer loop step": (lambda f, t0: fault_when(
        f, t0, lambda fl: setattr(fl.loop.outer, "step", Raising(fl, fl.loop.outer.step, t0, 1.0))),
        "controller", True),
    "outer loop NaN": (lambda f, t0: fault_when(
        f, t0, lambda fl: setattr(fl.loop.outer, "step", _nan_output(fl.loop.outer.step))), "controller", True),
    "reference": (lambda f, t0: setattr(f.loop, "reference", Raising(f, f.loop.reference.sample, t0, 1.0)),
                  "controller", True),
    "log append": (lambda f, t0: setattr(f.loop.log, "append", Raising(f, f.loop.log.append, t0, 0.5, OSError(28, "No space left on device"))),
                   "log", False),
    "supervisor": (lambda f, t0: setattr(f.loop.supervisor, "_update", Raising(f, f.loop.supervisor._update, t0, 0.0)),
                   "supervisor", True),
    "telemetry": (lambda f, t0: setattr(f.loop, "_fc_status", Raising(f, f.loop._fc_status, t0, 0.1)),
                  "telemetry", False),
    "loop glue": (lambda f, t0: setattr(f.loop, "_operator_command", Raising(f, f.loop._operator_command, t0, 0.0)),
                  "loop", True),
}


@pytest.mark.parametrize("component", list(COMPONENTS))
def test_an_exception_inside_a_component_mid_flight_never_disarms_in_the_air(tmp_path, component):
    """The component raises (or the controller gives NaN) mid-circle at a seeded random
    moment: the fault is counted and logged, the drone keeps flying (transient faults of
    inputs) or the supervisor holds and descends (the controller or the loop failed);
    it is disarmed only on the floor."""
    breaker, key, controller_out = COMPONENTS[component]
    rng = random.Random(component)
    t0 = rng.uniform(3.0, 4.0)
    f = Flight(tmp_path, seed=len(component))
    breaker(f, t0)
    r = f.fly(duration_s=7.0)
    f.assert_landed_under_control()
    assert r.exit_code == EXIT_ERROR
    if key is not None:
        assert f.loop.fault_counts.get(key, 0) >= 1, f.loop.fault_counts
        faults = f.events("fault")
        assert faults and faults[0]["component"] == key and faults[0]["traceback"]
    if controller_out:
        # held where the fault found it (the supervisor's own position hold), then down
        assert f.loop.supervisor.controller_failed is not None or component == "supervisor"
        assert S.DESCEND in f.states() and f.states()[-1] is S.DISARMED
        assert f.max_distance_from(Reference(CIRCLE)(t0)["pos"], t0) < 0.3
    elif component == "pose source 0.3 s":
        # a real pose loss: hold (braked to a stop), pose back on the predicted track, circle
        # resumed (the circle went on 0.4 s without the drone: 0.10 m behind 1.5 s later)
        assert f.states() == [S.ARMING, S.FLYING, S.HOLD, S.FLYING, S.DESCEND, S.DISARMED]
        assert f.deviation_from_circle(t0 + 1.5, 7.0) < 0.10
        # resuming, the fresh outer loop starts from the supervisor's velocity estimate (from
        # zero velocity: 6.5° at the first tick, and 0.102 m behind), and its first setpoints
        # ramp from the hold's last one at setpoint_rate_rad_s (without: 4° at the first tick)
        rec = f.log.records
        st = rec["state_code"]
        fly, hold = STATE_CODES[S.FLYING], STATE_CODES[S.HOLD]
        resumed = [i for i in range(1, len(st)) if st[i] == fly and st[i - 1] == hold]
        assert len(resumed) == 1
        w = slice(resumed[0] - 1, resumed[0] + 60)
        step = f.loop.supervisor.limits.setpoint_rate_rad_s * 0.05        # the ramp's bound
        for axis in ("roll", "pitch"):
            sp = rec[f"setpoint_{axis}_rad"]
            moves = [abs(b - a) for a, b in zip(sp[w][:-1], sp[w][1:])]
            print(f"\nresume {axis}: first tick {math.degrees(moves[0]):.3f}°, largest in 0.3 s "
                  f"{math.degrees(max(moves)):.3f}°")
            assert moves[0] <= step + 1e-12 and max(moves) < math.radians(2.0)
    else:
        # inputs that failed briefly: the circle goes on as if nothing happened
        assert f.states() == [S.ARMING, S.FLYING, S.DESCEND, S.DISARMED]
        assert f.deviation_from_circle(t0, 7.0) < 0.08


def _flight_with_a_hangup(tmp_path, handler, t_hangup_s: float, duration_s: float):
    """A flight started with SIGHUP's disposition ``handler`` (SIG_DFL: from a terminal;
    SIG_IGN: under nohup) and a SIGHUP ``t_hangup_s`` after take-off; the disposition
    after the run is checked to be the one it started with."""
    import signal

    before = signal.signal(signal.SIGHUP, handler)
    try:
        f = Flight(tmp_path)
        fault_when(f, t_hangup_s, lambda fl: os.kill(os.getpid(), signal.SIGHUP))
        r = f.loop.run(duration_s=duration_s, max_s=40.0, handle_signals=True)
        assert signal.getsignal(signal.SIGHUP) is handler          # restored after the run
    finally:
        signal.signal(signal.SIGHUP, before)
    f.fc.service()
    f._watch()
    f.result, f.log = r, read_flight_log(f.log_path)
    f.assert_landed_under_control()
    assert r.exit_code == EXIT_OK and f.states() == [S.ARMING, S.FLYING, S.DESCEND, S.DISARMED]
    return f, f.result.events[2].t_s - f.loop.t_takeoff_s


def test_sighup_mid_flight_lands_under_control(tmp_path):
    """The terminal (an SSH session) goes away mid-circle: SIGHUP lands the drone
    instead of killing the process with its motors running on the FC's failsafe."""
    import signal

    f, land_t = _flight_with_a_hangup(tmp_path, signal.SIG_DFL, 3.0, 30.0)
    assert 3.0 <= land_t < 3.02
    assert any("SIGHUP" in e["message"] for e in f.events("note"))


def test_under_nohup_sighup_is_ignored_and_the_flight_goes_on(tmp_path):
    """Started with SIGHUP ignored (``nohup quadadrc fly …``): the operator asked the
    flight to outlive the terminal, so a hang-up changes nothing; the flight lands when
    planned (here after 5 s) and SIGHUP is still ignored afterwards."""
    import signal

    f, land_t = _flight_with_a_hangup(tmp_path, signal.SIG_IGN, 2.0, 5.0)
    assert 5.0 <= land_t < 5.02
    assert not any("SIGHUP" in e["message"] for e in f.events("note"))
