"""The safety supervisor: every state × event, timing of hold/descent, preflight, and
random event sequences (hypothesis). Fake time only: deterministic and quick."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadadrc.runtime.safety import (IDLE_SETPOINT, STATE_CODES, FcStatus, OperatorCommand, PoseStatus,
                                     SafetyLimits, SafetySupervisor, state_from_code)
from quadadrc.runtime.types import AttitudeSetpoint, FlightState, Pose

S = FlightState
DT = 0.005
HOVER = 0.45 * 9.81


class Rig:
    """Drives a supervisor at 200 Hz on a fake clock."""

    def __init__(self, **limits):
        self.t = 0.0
        self.limits = SafetyLimits(**limits)
        self.sup = SafetySupervisor(self.limits, clock=lambda: self.t)
        self.pos = [0.0, 0.0, 0.02]
        self.euler = [0.0, 0.0, 0.0]
        self.armed = False
        self.auto_arm = True
        self.decisions = []
        self.k = 0

    def pose(self, **kw):
        # motion-capture noise (0.2 mm, 0.1 mrad): a real stream is never bit-identical
        self.k += 1
        p = [v + 2e-4 * math.sin(1.7 * self.k + i) for i, v in enumerate(self.pos)]
        e = [v + 1e-4 * math.cos(2.3 * self.k + i) for i, v in enumerate(self.euler)]
        for i, a in enumerate("xyz"):
            p[i] = kw.get(a, p[i])
        e[1] = kw.get("theta", e[1])
        e[2] = kw.get("phi", e[2])
        return Pose(t_s=self.t, position_m=tuple(p), euler_rad=tuple(e))

    def step(self, pose="good", fc="auto", link=True, cmd=None):
        self.t += DT
        if isinstance(pose, str) and pose == "good":
            pose = self.pose()
        if isinstance(fc, str) and fc == "auto":
            fc = FcStatus(armed=self.armed, t_s=self.t, throttle_us=1000.0)
        d = self.sup.update(self.t, pose, fc, link, cmd)
        self.decisions.append(d)
        # a plausible FC: arms when asked, disarms when ARM drops
        if d.arm and d.state is S.ARMING and self.auto_arm:
            self.armed = True
        if not d.arm:
            self.armed = False
        return d

    def run(self, seconds, **kw):
        d = None
        for _ in range(max(1, round(seconds / DT))):
            d = self.step(**kw)
        return d

    @property
    def state(self):
        return self.sup.state


def bring_to(state: FlightState, **limits) -> Rig:
    r = Rig(**limits)
    if state is S.PREFLIGHT:
        r.run(0.2)
        return r
    if state in (S.DISARMED, S.KILLED):
        r.run(0.05)
        r.step(cmd="land" if state is S.DISARMED else "kill")
        assert r.state is state
        return r
    r.run(0.2)
    assert r.sup.preflight_ok(), r.sup.preflight_report()
    r.auto_arm = False
    r.step(cmd="arm", fc=FcStatus(armed=False, t_s=r.t + DT, throttle_us=1000.0))
    assert r.state is S.ARMING
    if state is S.ARMING:
        return r
    r.armed = r.auto_arm = True
    r.step()          # FC now reports armed
    assert r.state is S.FLYING, r.sup.events
    r.pos = [0.0, 0.0, 1.0]
    # climb in small steps so no sample is a jump
    for z in [0.02 + 0.01 * k for k in range(1, 99)]:
        r.pos[2] = z
        r.step()
    r.run(0.2)        # settle: the velocity the supervisor predicts with decays to zero
    assert r.state is S.FLYING, r.sup.events
    if state is S.FLYING:
        return r
    if state is S.HOLD:
        r.run(0.12, pose=None)
        assert r.state is S.HOLD
        return r
    if state is S.DESCEND:
        r.step(cmd="land")
        assert r.state is S.DESCEND
        return r
    raise AssertionError(state)


# ----------------------------------------------------------------- events

def ev_pose_loss_short(r):
    r.run(0.05, pose=None)
    r.step()


def ev_pose_loss_long(r):
    r.run(0.2, pose=None)


def ev_pose_back(r):
    r.run(0.2, pose=None)
    r.run(0.03)


def ev_link_loss(r):
    r.run(1.0, link=False, fc=None)


def ev_nan(r):
    r.step(pose=r.pose(x=math.nan))


def ev_jump(r):
    r.step(pose=r.pose(x=20.0))


def ev_geofence(r):
    for k in range(1, 42):
        r.pos[0] = 0.05 * k        # drifts out through x = 2 m
        r.step()


def ev_tilt(r):
    for k in range(1, 11):
        r.euler[2] = 0.09 * k      # ramps to 0.9 rad > 45°
        r.step()


def ev_land(r):
    r.step(cmd="land")


def ev_kill(r):
    r.step(cmd=OperatorCommand.KILL)


def ev_fc_not_arming(r):
    for _ in range(round(3.0 / DT)):
        r.t += DT
        r.decisions.append(r.sup.update(r.t, r.pose(), FcStatus(armed=False, t_s=r.t), True, None))


EVENTS = {
    "pose_loss_short": ev_pose_loss_short, "pose_loss_long": ev_pose_loss_long, "pose_back": ev_pose_back,
    "link_loss": ev_link_loss, "nan_pose": ev_nan, "jump": ev_jump, "geofence": ev_geofence, "tilt": ev_tilt,
    "land": ev_land, "kill": ev_kill, "fc_not_arming": ev_fc_not_arming,
}

P, A, F, H, D, X, K = S.PREFLIGHT, S.ARMING, S.FLYING, S.HOLD, S.DESCEND, S.DISARMED, S.KILLED
#            short long back link nan jump fence tilt land kill fc-not-arming/disarmed
TABLE = {
    P: (P, P, P, P, P, P, P, P, X, K, P),
    A: (A, X, X, X, A, A, X, X, X, K, X),
    F: (F, H, F, X, F, F, D, D, D, K, X),
    H: (H, H, F, X, H, H, D, D, D, K, X),
    D: (D, D, D, X, D, D, D, D, D, K, X),
    X: (X,) * 11,
    K: (K,) * 11,
}
CASES = [(s, e, TABLE[s][i]) for s in TABLE for i, e in enumerate(EVENTS)]


@pytest.mark.parametrize("start, event, expected", CASES, ids=[f"{s.name}-{e}" for s, e, _ in CASES])
def test_state_by_event(start, event, expected):
    # hold and descents long enough that the event itself decides
    r = bring_to(start, hold_duration_s=5.0, max_descent_s=30.0)
    n_events = len(r.sup.events)
    EVENTS[event](r)
    assert r.state is expected, (r.sup.events[n_events:], list(r.sup.notes)[-3:])
    for e in r.sup.events:
        assert e.reason
    changed = [d for d in r.decisions if d.reason is not None]
    assert len(changed) == len(r.sup.events) - 0  # one reasoned decision per transition
    if expected is not start:
        assert r.sup.events[-1].to_state is expected


@pytest.mark.parametrize("event", ["nan_pose", "jump"])
def test_bad_samples_are_rejected_and_logged(event):
    r = bring_to(S.FLYING)
    before = r.sup.rejected_samples
    EVENTS[event](r)
    assert r.sup.rejected_samples == before + 1
    kind, msg = r.sup.notes[-1][1:]
    assert kind == "pose" and "rejected" in msg
    assert ("non-finite" in msg) if event == "nan_pose" else ("jump" in msg)
    assert abs(r.sup.last_pose.position_m[0]) < 1e-3   # the bad sample was not used


# ----------------------------------------------------------------- timing and outputs

def test_hold_is_level_at_hover_then_descends_after_hold_duration():
    """At rest when the pose is lost: HOLD stays level (within the motion-capture noise
    the velocity was estimated from) at hover thrust, then descends."""
    r = bring_to(S.FLYING, hold_duration_s=1.0)
    d = r.run(0.12, pose=None)
    assert d.state is S.HOLD and d.arm and not d.use_controller
    assert abs(d.override.roll_rad) < 1e-3 and abs(d.override.pitch_rad) < 1e-3 and d.override.yaw_rate_rad_s == 0
    assert d.override.thrust_n == pytest.approx(HOVER, rel=1e-5)
    r.run(0.85, pose=None)
    assert r.state is S.HOLD
    r.run(0.2, pose=None)
    assert r.state is S.DESCEND
    assert "still lost" in r.sup.events[-1].reason


def test_open_loop_descent_profile_then_disarm():
    lim = dict(hold_duration_s=0.0, descent_rate_mps=0.5, descent_accel_mps2=1.0, spool_down_s=0.5)
    r = bring_to(S.FLYING, **lim)        # at z = 1.0 m
    r.run(0.12, pose=None)
    assert r.state in (S.HOLD, S.DESCEND)
    r.step(pose=None)
    assert r.state is S.DESCEND
    t0 = r.sup.events[-1].t_s
    thrusts = []
    while r.state is S.DESCEND and r.t - t0 < 10:
        d = r.step(pose=None)
        thrusts.append((r.t - t0, d.override.thrust_n if d.override else None, d.state))
    assert r.state is S.DISARMED and "descent time over" in r.sup.events[-1].reason
    m = HOVER / 9.81
    accel = [f for t, f, s in thrusts if s is S.DESCEND and t < 0.45]
    assert accel and all(f == pytest.approx(HOVER - m * 1.0) for f in accel)   # below hover
    coast = [f for t, f, s in thrusts if s is S.DESCEND and 0.6 < t < 1.8]
    assert coast and all(f == pytest.approx(HOVER) for f in coast)
    # ½·0.5·0.5 + 0.5·t_coast = 1.0 − 0.08 → t_land ≈ 0.5 + 1.59; then 0.5 s at zero thrust
    total = thrusts[-1][0]
    assert 2.4 < total < 2.7
    assert all(f == 0.0 for t, f, s in thrusts if s is S.DESCEND and t > 2.15)


def test_closed_loop_descent_follows_ramp_and_disarms_when_landed():
    r = bring_to(S.FLYING, descent_rate_mps=0.5)
    r.step(cmd="land")
    z, vz, m = r.pos[2], 0.0, HOVER / 9.81
    for _ in range(round(6.0 / DT)):
        d = r.step()
        if r.state is not S.DESCEND:
            break
        # point mass under the commanded thrust, level
        acc = d.override.thrust_n / m - 9.81
        vz += acc * DT
        z += vz * DT
        r.pos[2] = z
        assert abs(d.override.roll_rad) < 0.01 and abs(d.override.pitch_rad) < 0.01   # holding x, y (0.2 mm noise)
    assert r.state is S.DISARMED and "landed" in r.sup.events[-1].reason
    assert vz == pytest.approx(-0.5, abs=0.15)


def test_pose_back_with_resume_disabled_descends():
    r = bring_to(S.FLYING, resume_on_pose_back=False, hold_duration_s=5.0)
    ev_pose_back(r)
    assert r.state is S.DESCEND and "resume disabled" in r.sup.events[-1].reason


@pytest.mark.parametrize("event", ["geofence", "tilt"])
def test_breach_action_disarm(event):
    r = bring_to(S.FLYING, breach_action="disarm")
    EVENTS[event](r)
    assert r.state is S.DISARMED and "breach" in r.sup.events[-1].reason


def test_default_breach_action_is_descend():
    assert SafetyLimits().breach_action == "descend"


def test_arming_timeout_names_the_blocking_flags():
    r = bring_to(S.ARMING)
    for _ in range(round(2.5 / DT)):
        r.t += DT
        r.sup.update(r.t, r.pose(), FcStatus(False, r.t, 1000.0, ("RXLOSS", "ANGLE")), True, None)
    assert r.state is S.DISARMED
    assert "did not report armed" in r.sup.events[-1].reason and "RXLOSS" in r.sup.events[-1].reason


def test_arming_asserts_arm_with_idle_throttle():
    r = bring_to(S.ARMING)
    d = r.decisions[-1]
    assert d.arm and not d.use_controller and d.override == IDLE_SETPOINT


# ----------------------------------------------------------------- preflight

def test_preflight_report_lists_each_check():
    r = Rig()
    names = [c.name for c in r.sup.preflight_report(0.0)]
    assert names == ["pose_stream", "pose_plausible", "fc_answering", "fc_disarmed", "controller", "throttle_low"]
    assert not any(c.ok for c in r.sup.preflight_report(0.0)[:4])
    r.run(0.2)
    assert all(c.ok for c in r.sup.preflight_report()), r.sup.preflight_report()


@pytest.mark.parametrize("fault, check", [
    ("throttle_high", "throttle_low"), ("fc_armed", "fc_disarmed"), ("no_fc", "fc_answering"),
    ("few_samples", "pose_stream"), ("outside", "pose_plausible"), ("link_down", "fc_answering"),
])
def test_arm_refused_when_a_check_fails(fault, check):
    r = Rig()
    kw = {}
    if fault == "throttle_high":
        kw["fc"] = FcStatus(False, None, 1300.0)
    elif fault == "fc_armed":
        kw["fc"] = FcStatus(True, None, 1000.0)
    elif fault == "no_fc":
        kw["fc"] = None
    elif fault == "outside":
        r.pos = [5.0, 0.0, 0.0]
    elif fault == "link_down":
        kw["link"] = False
    r.run(0.02 if fault == "few_samples" else 0.2, **kw)
    r.step(cmd="arm", **kw)
    assert r.state is S.PREFLIGHT
    report = {c.name: c for c in r.sup.preflight_report()}
    assert not report[check].ok and report[check].reason
    assert r.sup.notes[-1][1] == "command" and "arm refused" in r.sup.notes[-1][2] and check in r.sup.notes[-1][2]
    assert not any(d.arm for d in r.decisions)


def test_throttle_high_while_arming_aborts():
    r = bring_to(S.ARMING)
    r.step(fc=FcStatus(False, r.t + DT, 1500.0))
    assert r.state is S.DISARMED and "throttle" in r.sup.events[-1].reason
    assert not r.decisions[-1].arm


# ----------------------------------------------------------------- robustness

def test_kill_from_signal_handler_is_immediate():
    r = bring_to(S.FLYING)
    r.sup.kill("SIGINT")
    assert r.state is S.KILLED
    d = r.step()
    assert d.state is S.KILLED and not d.arm and r.sup.events[-1].reason == "SIGINT"


def test_jump_reanchors_after_consistent_samples_on_the_ground():
    r = bring_to(S.PREFLIGHT, jump_reanchor_samples=5)
    r.pos[0] = 1.5                       # the mocap re-identified the body 1.5 m away
    for _ in range(4):
        r.step()
    assert abs(r.sup.last_pose.position_m[0]) < 1e-3
    r.step()
    assert abs(r.sup.last_pose.position_m[0] - 1.5) < 1e-3
    assert any("re-anchored on the ground" in n[2] for n in r.sup.notes)


def test_a_jump_is_never_re_anchored_in_the_air():
    """Consistent samples 1.5 m away: rejected however many arrive; the supervisor loses
    the pose (HOLD) instead of flying the drone to the new position."""
    r = bring_to(S.FLYING, jump_reanchor_samples=5, hold_duration_s=5.0)
    r.pos[0] = 1.5
    r.run(0.5)
    assert abs(r.sup.last_pose.position_m[0]) < 1e-3 and r.state is S.HOLD
    assert r.sup.rejected_by_status[PoseStatus.JUMP] >= 20
    assert r.sup.rejected_by_status[PoseStatus.UNPREDICTED] >= 50
    assert any("not re-anchored in the air" in n[2] for n in r.sup.notes)


@pytest.mark.parametrize("gap_s, move_m, accepted", [
    (0.12, 0.05, True), (0.12, 1.0, False),      # gate 0.1 + ½·3·0.12² = 0.122 m
    (0.5, 0.40, True), (0.5, 0.6, False),        # gate 0.475 m
    (5.0, 0.45, True), (5.0, 0.6, False),        # capped at reacquire_max_m = 0.5 m
])
def test_the_reacquisition_gate_is_bounded_however_long_the_gap(gap_s, move_m, accepted):
    r = bring_to(S.FLYING, hold_duration_s=10.0)
    r.run(gap_s, pose=None)
    r.pos[0] = move_m
    r.run(0.03)
    got = abs(r.sup.last_pose.position_m[0] - move_m) < 1e-3
    assert got is accepted, list(r.sup.notes)[-1]
    assert r.state is (S.FLYING if accepted else S.HOLD)


def test_reacquisition_follows_the_predicted_drift():
    """Drifting at 1 m/s when the pose is lost for 0.4 s (gate 0.34 m): samples back on
    the extrapolated track are accepted, samples back at the loss point are not."""
    for back_at, accepted in ((0.4, True), (0.0, False)):
        r = bring_to(S.FLYING, hold_duration_s=10.0)
        for _ in range(40):
            r.pos[0] += 1.0 * DT
            r.step()
        x_lost = r.pos[0]
        r.run(0.4, pose=None)
        r.pos[0] = x_lost + back_at
        r.run(0.03)
        assert (r.state is S.FLYING) is accepted, list(r.sup.notes)[-1]


def test_stale_repeated_and_frozen_samples_count_as_loss():
    r = bring_to(S.FLYING, hold_duration_s=10.0)
    base = r.pose()
    # the same frame counter again, and an older one
    r.t += DT
    r.sup.update(r.t, Pose(r.t, base.position_m, base.euler_rad, frame=10, source_time_s=1.0))
    for frame, src in ((10, 1.005), (9, 1.010), (11, 1.0)):
        r.t += DT
        r.sup.update(r.t, Pose(r.t, r.pose().position_m, base.euler_rad, frame=frame, source_time_s=src))
        assert r.sup.pose_status is PoseStatus.REPEATED
    # a stream that falls 80 ms behind its own latency floor
    for k in range(12, 20):
        r.t += DT
        r.sup.update(r.t, Pose(r.t, r.pose().position_m, base.euler_rad, frame=k, source_time_s=1.0 + k * DT))
        assert r.sup.pose_status is PoseStatus.ACCEPTED
    r.t += DT + 0.08                     # the next sample arrives 80 ms late
    r.sup.update(r.t, Pose(r.t, r.pose().position_m, base.euler_rad, frame=20, source_time_s=1.0 + 20 * DT))
    assert r.sup.pose_status is PoseStatus.STALE and "latency floor" in r.sup.notes[-1][2]
    # a sample received long before it is used
    r.t += DT
    r.sup.update(r.t, Pose(r.t - 0.3, r.pose().position_m, base.euler_rad))
    assert r.sup.pose_status is PoseStatus.STALE
    # bit-identical values: the fifth in a row is frozen, and so on until they move
    frozen = Pose(r.t, r.pose().position_m, base.euler_rad)
    statuses = []
    for _ in range(30):
        r.t += DT
        r.sup.update(r.t, Pose(r.t, frozen.position_m, frozen.euler_rad))
        statuses.append(r.sup.pose_status)
    assert statuses[:4] == [PoseStatus.ACCEPTED] * 4 and set(statuses[4:]) == {PoseStatus.FROZEN}
    assert r.state is S.HOLD and "pose lost" in r.sup.events[-1].reason
    r.run(0.03)
    assert r.state is S.FLYING


def test_a_controller_fault_holds_then_descends_and_never_resumes():
    r = bring_to(S.FLYING, hold_duration_s=0.5)
    d = r.sup.controller_fault(r.t, "OuterLoop.step raised RuntimeError")
    assert d.state is S.HOLD and not d.use_controller and d.override.thrust_n == pytest.approx(HOVER)
    r.run(0.45)
    assert r.state is S.HOLD                     # good poses, yet no resume
    r.run(0.1)
    assert r.state is S.DESCEND and "controller out of command" in r.sup.events[-1].reason
    while r.state is S.DESCEND and r.pos[2] > 0:
        r.pos[2] = max(0.0, r.pos[2] - 0.3 * DT)
        r.step()
    assert r.state is S.DISARMED and "landed" in r.sup.events[-1].reason


@pytest.mark.parametrize("bad", [
    dict(now_s=math.nan), dict(now_s=-5.0), dict(now_s="x"), dict(pose="not a pose"),
    dict(pose=Pose(0.0, (1, 2), (0, 0, 0))), dict(pose=Pose(0.0, (0, 0, math.inf), (0, 0, 0))),
    dict(fc_status=object()), dict(fc_status=42), dict(link_ok=None), dict(operator_cmd="dance"),
    dict(operator_cmd=3),
])
def test_bad_inputs_never_raise(bad):
    r = bring_to(S.FLYING)
    args = dict(now_s=r.t + DT, pose=r.pose(), fc_status=None, link_ok=True, operator_cmd=None)
    args.update(bad)
    d = r.sup.update(**args)
    assert d.state in (S.FLYING, S.HOLD)
    assert r.sup.notes


def test_state_codes_roundtrip():
    for s, c in STATE_CODES.items():
        assert state_from_code(float(c)) is s
    assert state_from_code(99) is None and state_from_code(math.nan) is None


def test_limits_are_checked():
    with pytest.raises(ValueError, match="pose_timeout_s"):
        SafetyLimits(pose_timeout_s=0)
    with pytest.raises(ValueError, match="geofence"):
        SafetyLimits(geofence_min_m=(0, 0, 0), geofence_max_m=(1, 1, 0))
    with pytest.raises(ValueError, match="breach_action"):
        SafetyLimits(breach_action="panic")


# ----------------------------------------------------------------- random sequences

ACTIONS = st.sampled_from(["good", "none", "nan", "jump", "outside", "tilted", "drift"])
STEP = st.tuples(
    ACTIONS,
    st.sampled_from(["armed", "disarmed", "none", "high_throttle", "garbage"]),
    st.booleans() | st.just(True),
    st.sampled_from([None, None, None, None, "arm", "land", "kill", "bogus"]),
    st.sampled_from([0.0, 0.001, 0.005, 0.005, 0.005, 0.02, 0.15, 0.6, -0.01]),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(STEP, min_size=1, max_size=120), st.sampled_from(["descend", "disarm"]), st.booleans())
def test_random_sequences_keep_the_invariants(steps, breach_action, resume):
    lim = SafetyLimits(breach_action=breach_action, resume_on_pose_back=resume, preflight_samples=3,
                       hold_duration_s=0.2)
    t = [0.0]
    sup = SafetySupervisor(lim, clock=lambda: t[0])
    pos = [0.0, 0.0, 0.5]
    prev_state, prev_arm, last_thr = sup.state, False, None
    sent, t_sent = None, None
    rate, tilt_max = lim.setpoint_rate_rad_s, lim.hold_tilt_max_rad
    for k, (action, fc_kind, link, cmd, dt) in enumerate(steps):
        t[0] += dt
        if action == "good":
            pose = Pose(t[0], tuple(pos), (0.0, 0.0, 0.0))
        elif action == "drift":
            pos[0] += 0.01
            pose = Pose(t[0], tuple(pos), (0.0, 0.0, 0.0))
        elif action == "none":
            pose = None
        elif action == "nan":
            pose = Pose(t[0], (math.nan, 0.0, 0.5), (0.0, 0.0, 0.0))
        elif action == "jump":
            pose = Pose(t[0], (pos[0] + 50.0, 0.0, 0.5), (0.0, 0.0, 0.0))
        elif action == "outside":
            pose = Pose(t[0], (pos[0], 0.0, 2.6), (0.0, 0.0, 0.0))
        else:
            pose = Pose(t[0], tuple(pos), (0.0, 0.0, 1.2))
        fc = {"armed": FcStatus(True, t[0], 1000.0), "disarmed": FcStatus(False, t[0], 1000.0), "none": None,
              "high_throttle": FcStatus(False, t[0], 1600.0), "garbage": "??"}[fc_kind]
        if isinstance(fc, FcStatus):
            last_thr = fc.throttle_us
        t_before = sup._now
        d = sup.update(t[0], pose, fc, link, cmd, last_setpoint=sent)
        assert isinstance(d.state, FlightState)
        if d.use_controller:      # the controller's setpoint, swinging up to ±0.5 rad
            sent = AttitudeSetpoint(0.5 * math.sin(0.7 * k), 0.5 * math.cos(1.3 * k), 0.0, lim.hover_thrust_n)
        elif d.state in (S.HOLD, S.DESCEND) and sent is not None:
            # the supervisor's own setpoint never jumps: rate · Δt (Δt at most 50 ms) from the last sent
            step = rate * min(max(sup._now - t_before, 0.0), 0.05) + 1e-12
            assert abs(d.override.roll_rad - sent.roll_rad) <= step
            assert abs(d.override.pitch_rad - sent.pitch_rad) <= step
            tilt = math.acos(math.cos(d.override.roll_rad) * math.cos(d.override.pitch_rad))
            sent_tilt = math.acos(math.cos(sent.roll_rad) * math.cos(sent.pitch_rad))
            assert tilt <= max(tilt_max, sent_tilt) + 1e-9       # above the limit only ramping down
            sent = d.override
        else:
            sent = d.override
        if prev_state in (S.KILLED, S.DISARMED):
            assert d.state is prev_state                                  # terminal
        if d.arm and not prev_arm:
            assert d.state is S.ARMING and d.override == IDLE_SETPOINT    # arming with idle throttle
            assert last_thr is None or last_thr <= lim.throttle_low_us     # never with high throttle
        if d.state is not prev_state:
            assert d.reason                                               # every transition has a reason
            assert sup.events[-1].to_state is d.state and sup.events[-1].reason == d.reason
        if d.state in (S.KILLED, S.DISARMED, S.PREFLIGHT):
            assert not d.arm
        if d.override is not None:
            assert all(math.isfinite(v) for v in (d.override.roll_rad, d.override.pitch_rad,
                                                   d.override.yaw_rate_rad_s, d.override.thrust_n))
            assert 0.0 <= d.override.thrust_n <= 2 * lim.hover_thrust_n
        prev_state, prev_arm = d.state, d.arm
    for e in sup.events:
        assert e.reason and e.from_state is not e.to_state


def test_hold_brakes_the_known_velocity_then_levels_when_the_pose_is_lost():
    """Moving at +0.6 m/s in x when the pose is lost: HOLD tilts back (pitch < 0) up to
    atan(brake_accel / g) = 0.152 rad, ramping at setpoint_rate_rad_s from level (the
    last setpoint); the predicted velocity (own commands through the inner-loop lag)
    comes to rest on the hold point, and the attitude levels again."""
    r = bring_to(S.FLYING, hold_duration_s=5.0)
    for _ in range(40):
        r.pos[0] += 0.6 * DT
        r.step()
    r.run(0.1, pose=None)
    d = r.run(0.01, pose=None)
    assert r.state is S.HOLD
    t_hold = r.sup.events[-1].t_s
    assert -0.011 <= d.override.pitch_rad < -0.004 and abs(d.override.roll_rad) < 1e-3    # ramping: 1 rad/s
    r.run(0.2, pose=None)
    d = r.decisions[-1]
    assert d.override.pitch_rad == pytest.approx(-math.atan(1.5 / 9.81), abs=0.005)       # braking at 1.5 m/s²
    assert d.override.thrust_n == pytest.approx(HOVER / math.cos(d.override.pitch_rad), rel=1e-3)
    hold_x = r.sup._hold["p0"][0]
    assert hold_x == pytest.approx(r.sup._hold["stop"][0]) and hold_x > r.pos[0] + 0.06 + 0.6 ** 2 / 3.0 - 0.01
    r.run(2.5, pose=None)
    d = r.decisions[-1]
    assert abs(d.override.pitch_rad) < 0.01 and abs(d.override.roll_rad) < 1e-3 and r.t - t_hold > 2.0
    assert r.sup._est_p[0] == pytest.approx(hold_x, abs=0.06) and abs(r.sup._est_v[0]) < 0.02
    pitches = [x.override.pitch_rad for x in r.decisions[-round(2.6 / DT):]]
    assert max(abs(b - a) for a, b in zip(pitches, pitches[1:])) <= 1.0 * DT + 1e-12


def test_the_hold_ramps_from_the_controllers_last_setpoint():
    """FLYING at 0.3 rad of roll (the controller's setpoint) when the pose is lost: the
    hold's setpoint starts there and moves at most setpoint_rate_rad_s · Δt a tick."""
    r = bring_to(S.FLYING, hold_duration_s=5.0, setpoint_rate_rad_s=2.0)
    sent = AttitudeSetpoint(0.3, -0.2, 0.0, HOVER)
    for _ in range(round(0.1 / DT) + 1):
        r.t += DT
        d = r.sup.update(r.t, None, FcStatus(True, r.t, 1000.0), True, None, last_setpoint=sent)
        if d.override is not None:
            break
    assert d.state is S.HOLD
    assert d.override.roll_rad == pytest.approx(0.3 - 2.0 * DT) and d.override.pitch_rad == pytest.approx(-0.2 + 2.0 * DT)
    prev = d.override
    for _ in range(round(3.0 / DT)):
        r.t += DT
        d = r.sup.update(r.t, None, FcStatus(True, r.t, 1000.0), True, None, last_setpoint=prev)
        assert abs(d.override.roll_rad - prev.roll_rad) <= 2.0 * DT + 1e-12
        assert abs(d.override.pitch_rad - prev.pitch_rad) <= 2.0 * DT + 1e-12
        prev = d.override
    assert abs(prev.roll_rad) < 0.01 and abs(prev.pitch_rad) < 0.01


class _Est:
    """What the fly loop passes as ``estimate`` (the fields of core.OuterOutput used)."""

    def __init__(self, pos, vel, xi=(0.0, 0.0, 0.0), u=(0.0, 0.0, 0.0), phi=0.0, theta=0.0):
        self.pos_hat, self.vel_hat, self.xi_hat, self.u = pos, vel, xi, u
        self.phi_ref, self.theta_ref = phi, theta


def test_hold_starts_from_the_observers_estimate():
    """With outer-loop estimates (0.1 s of them with samples), the hold point is where
    the observers' velocity stops at brake_accel_mps2, not the finite differences."""
    r = bring_to(S.FLYING, hold_duration_s=5.0)
    for _ in range(30):                     # the samples say: at rest; the observers: 0.5 m/s in y
        r.t += DT
        r.sup.update(r.t, r.pose(), FcStatus(True, r.t, 1000.0), True, None,
                     estimate=_Est((0.0, 0.0, 1.0), (0.0, 0.5, 0.0)))
    for _ in range(round(0.1 / DT) + 2):
        r.t += DT
        r.sup.update(r.t, None, FcStatus(True, r.t, 1000.0), True, None,
                     estimate=_Est((0.0, 0.0, 1.0), (0.0, 0.5, 0.0)))
    assert r.state is S.HOLD
    # 0.1 s at 0.5 m/s, then 0.5² / (2 · 1.5)
    assert r.sup._hold["p0"][1] == pytest.approx(0.05 + 0.25 / 3.0, abs=0.01)


@pytest.mark.parametrize("v_y, y_edge", [(0.5, 0.3), (-0.5, -0.3)])
def test_a_hold_point_outside_the_fence_is_moved_inside(v_y, y_edge):
    """Heading for the fence (y = ±0.5 m) when the controller fails 0.3 m from it: the hold
    point (0.08 m further on) is moved to the fence less hold_fence_margin_m (0.2 m),
    and the PD pulls towards it."""
    r = bring_to(S.FLYING, hold_duration_s=5.0, geofence_min_m=(-2.0, -0.5, -0.2),
                 geofence_max_m=(2.0, 0.5, 2.5), hold_fence_margin_m=0.2)
    r.pos[1] = y_edge - v_y * 60 * DT
    r.run(0.1)
    for _ in range(60):
        r.pos[1] += v_y * DT
        r.step()
    r.sup.controller_fault(r.t, "test")
    assert r.state is S.HOLD
    assert r.sup._hold["p0"][1] == pytest.approx(math.copysign(0.3, v_y))
    assert abs(r.sup._hold["stop"][1]) > 0.3


def test_fence_braking_may_tilt_up_to_hold_tilt_max():
    """1.5 m/s towards a fence 0.5 m away: braking at 1.5 m/s² would stop 0.75 m on, so the
    bound rises to v² / 2d; at 4 m/s it is capped at hold_tilt_max_rad (20°)."""
    lim = SafetyLimits(geofence_min_m=(-2.0, -2.0, -0.2), geofence_max_m=(2.0, 0.6, 2.5), hold_fence_margin_m=0.2)
    sup = SafetySupervisor(lim, clock=lambda: 0.0)
    assert sup._fence_brake((0.0, 0.0), (0.0, 2.0)) == pytest.approx(4.0 / (2 * 0.5))
    assert sup._fence_brake((0.0, 0.0), (0.0, -2.0)) == pytest.approx(4.0 / (2 * 1.9))
    sup._hold, sup._est_p, sup._est_v, sup._last_pose_t = {"p0": (0.0, 0.4)}, (0.0, 0.0), (0.0, 1.5), 0.0
    ax, ay = sup._hold_accel(0.0)
    assert math.hypot(ax, ay) == pytest.approx(2.25 / (2 * 0.5))   # v² / 2d
    sup._est_v = (0.0, 4.0)
    ax, ay = sup._hold_accel(0.0)
    assert math.hypot(ax, ay) == pytest.approx(9.81 * math.tan(math.radians(20.0)))


def test_blind_beyond_the_prediction_horizon_only_the_velocity_is_damped():
    """Past pose_timeout_s + prediction_horizon_s the predicted position is not pulled to
    the hold point any more: only the predicted velocity is braked (then level)."""
    r = bring_to(S.FLYING, hold_duration_s=5.0, prediction_horizon_s=0.5)
    r.run(0.12, pose=None)
    assert r.state is S.HOLD
    r.sup._est_p = (r.sup._hold["p0"][0] - 0.5, r.sup._hold["p0"][1])    # as if the prediction were off
    r.sup._est_v = (0.0, 0.0)
    r.sup._est_a = (0.0, 0.0)
    assert r.sup._hold_accel(r.t)[0] > 1.0        # within the horizon: pulled to the hold point
    r.run(0.6, pose=None)
    r.sup._est_p = (r.sup._hold["p0"][0] - 0.5, r.sup._hold["p0"][1])
    r.sup._est_v = (0.0, 0.0)
    assert r.sup._hold_accel(r.t) == (0.0, 0.0)   # beyond: the position term is gone
    r.sup._est_v = (0.2, 0.0)
    assert r.sup._hold_accel(r.t)[0] == pytest.approx(-4.0 * 0.2)


def test_hold_with_pose_pulls_back_to_where_it_began():
    """A controller fault with the pose still there: the supervisor's PD brings a drift
    in +y back (roll > 0 accelerates −y), tilt bounded by brake_accel_mps2."""
    r = bring_to(S.FLYING, hold_duration_s=5.0)
    r.sup.controller_fault(r.t, "test")
    r.pos[1] += 0.05
    d = r.run(0.1)
    assert r.state is S.HOLD and d.override.roll_rad > 0.05 and abs(d.override.pitch_rad) < 0.01
    for _ in range(30):                  # drifting away at 1 m/s
        r.pos[1] += 0.005
        d = r.step()
    assert d.override.roll_rad == pytest.approx(math.atan(1.5 / 9.81), abs=1e-3)   # saturated at 1.5 m/s²


def test_a_supervisor_that_keeps_failing_sinks_then_disarms_after_the_longest_descent():
    """_update raising on every call in the air: descend (armed, 90 % hover thrust, level),
    never an idle frame in the air; after max_descent_s of failures, DISARMED."""
    r = bring_to(S.FLYING, max_descent_s=2.0)

    def broken(*a, **k):
        raise ZeroDivisionError("bug")
    r.sup._update = broken
    d = r.step()
    assert d.state is S.DESCEND and d.arm and d.override.thrust_n == pytest.approx(0.9 * HOVER)
    r.run(1.9)
    assert r.state is S.DESCEND and all(x.arm for x in r.decisions[-380:])
    r.run(0.2)
    assert r.state is S.DISARMED and "supervisor failing" in r.sup.events[-1].reason
    assert r.sup.internal_errors > 400 and "ZeroDivisionError" in r.sup.last_internal_traceback
