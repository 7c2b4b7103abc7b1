"""HOLD and DESCEND keep horizontal control (issue 10): virtual-time flights of the whole
fly loop (fake FC, simulated drone: tests/test_flight_faults.py's ``Flight``) and one
Betaflight SITL flight.

The issue, measured on SITL: after a breach the drone flew level with no horizontal
control and coasted 2–12 m away; snapping the setpoint to level drove the firmware to
65° of tilt. ``LevelHold`` below is that behaviour (HOLD / DESCEND level at once); the
same flights with it coast 0.9–8 m, with the supervisor's hold they stay within the
bounds asserted here (the numbers measured are in the comments).

Every flight also checks, over its whole log, that the supervisor's setpoint never moves
more than ``setpoint_rate_rad_s`` · Δt a tick (FLYING → HOLD / DESCEND, HOLD → DESCEND
and on), that its commanded tilt stays within ``hold_tilt_max_rad`` once the ramp from
the controller's last setpoint has brought it there, and that the drone landed under
control inside the geofence.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadadrc.runtime.safety import STATE_CODES, SafetyLimits, SafetySupervisor
from test_flight_faults import CIRCLE, Flight, S
from sitl_retry import once_more_on_a_slow_host

#: The observers LAB.toml configurations get (README "Configuration"): sampled design,
#: current-estimator form. The in-silico flight's default (RK4, predictor form) is the
#: ``Flight`` default; its dropout is a held measurement, not a prediction, so the
#: outer loop itself flies the 100 ms before HOLD worse with it (see the bounds).
LAB_OBSERVERS = {"observer_method": 3, "estimator_form": 1}

HOLD_CODES = (STATE_CODES[S.HOLD], STATE_CODES[S.DESCEND])


class LevelHold(SafetySupervisor):
    """The issue's HOLD / DESCEND: level at once (a snapped setpoint), no horizontal control."""

    def _hold_attitude(self, t):
        return 0.0, 0.0


def cut_pose(t_cut):
    """A pose source that stops for good ``t_cut`` s after take-off."""

    class Cut:
        def __init__(self, flight):
            self.f = flight

        def poll(self):
            p = self.f.sim.poll()
            tf = self.f.t_flight
            return None if tf is not None and tf >= t_cut else p

        def close(self):
            pass
    return Cut


def true_tilts(flight):
    """Records (flight time, true tilt) at every scheduler sleep."""
    out = []

    def hook(f):
        if f.t_flight is not None:
            q = f.sim._s.quat
            c = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
            out.append((f.t_flight, math.acos(max(-1.0, min(1.0, c)))))
    flight.hooks.append(hook)
    return out


def drift_after(flight, t_from):
    """(final, largest) horizontal distance of the true position from where it was at
    ``t_from`` s after take-off, until the end of the flight (landed)."""
    tr = np.array(flight.truth)
    k = int(np.searchsorted(tr[:, 0] - flight.loop.t_takeoff_s, t_from))
    d = np.hypot(tr[k:, 1] - tr[k, 1], tr[k:, 2] - tr[k, 2])
    return float(d[-1]), float(d.max())


def assert_hold_setpoints_ok(flight, limits):
    """Over the whole log: the supervisor's roll and pitch move at most rate · Δt per
    tick from the setpoint sent before (whatever state that was), and its tilt never
    exceeds hold_tilt_max_rad except while ramping down from a larger last setpoint."""
    rec = flight.log.records
    t, st = rec["t_s"], rec["state_code"]
    roll, pitch = rec["setpoint_roll_rad"], rec["setpoint_pitch_rad"]
    tilt = np.arccos(np.cos(roll) * np.cos(pitch))
    rate = limits.setpoint_rate_rad_s
    n_checked = 0
    for k in range(1, len(t)):
        if st[k] not in HOLD_CODES:
            continue
        step = rate * min(t[k] - t[k - 1], 0.05) + 1e-9
        assert abs(roll[k] - roll[k - 1]) <= step, (t[k], roll[k - 1], roll[k])
        assert abs(pitch[k] - pitch[k - 1]) <= step, (t[k], pitch[k - 1], pitch[k])
        assert tilt[k] <= max(limits.hold_tilt_max_rad, tilt[k - 1]) + 1e-9, (t[k], tilt[k - 1], tilt[k])
        n_checked += 1
    assert n_checked > 100


def assert_inside_fence(flight, limits):
    tr = np.array(flight.truth)
    for i in range(2):
        assert tr[:, 1 + i].min() >= limits.geofence_min_m[i] and tr[:, 1 + i].max() <= limits.geofence_max_m[i]


# ------------------------------------------------------- the pose lost mid-circle

@pytest.mark.parametrize("observers, t_cut, bound_m", [
    # measured (final / largest distance from where the pose was lost): 0.061 / 0.198,
    # 0.068 / 0.155, 0.034 / 0.164 m (lab observers); 0.50 / 0.57, 0.28 / 0.40 m (RK4
    # predictor: the outer loop itself accelerates the drone in the 100 ms before HOLD)
    ("lab", 3.3, 0.25), ("lab", 3.9, 0.25), ("lab", 4.6, 0.25),
    ("rk4", 3.3, 0.65), ("rk4", 4.6, 0.65),
])
def test_pose_lost_mid_circle_brakes_holds_and_lands_close(tmp_path, observers, t_cut, bound_m):
    """The pose stops for good mid-circle (0.3 m at 0.2 Hz: 0.38 m/s, the issue's speed):
    HOLD brakes the predicted motion (the observers' last estimate carried on with the
    inputs applied) to a stop and holds, DESCEND lands; the drone comes down within
    ``bound_m`` of where the pose was lost (the level hold of the issue: 0.9–1.1 m)."""
    lim = SafetyLimits()
    f = Flight(tmp_path, pose_wrapper=cut_pose(t_cut), outer=LAB_OBSERVERS if observers == "lab" else None)
    tilts = true_tilts(f)
    f.fly(duration_s=20.0)
    f.assert_landed_under_control()
    assert f.states() == [S.ARMING, S.FLYING, S.HOLD, S.DESCEND, S.DISARMED]
    final, largest = drift_after(f, t_cut)
    print(f"\npose lost at {t_cut} s ({observers} observers): drift until landed {final:.3f} m, "
          f"largest {largest:.3f} m")
    assert largest <= bound_m
    assert_hold_setpoints_ok(f, lim)
    assert_inside_fence(f, lim)
    # the drone follows the ramped, bounded setpoint: never more than hold_tilt_max + 3°
    t_hold = f.result.events[2].t_s - f.loop.t_takeoff_s
    assert max(a for tf, a in tilts if tf >= t_hold) < lim.hold_tilt_max_rad + math.radians(3.0)


def test_the_level_hold_of_the_issue_coasts(tmp_path):
    """The same loss with the issue's behaviour (level at once, no horizontal control):
    the drone coasts on at what it had (measured 1.43 m), several times the bound above."""
    f = Flight(tmp_path, pose_wrapper=cut_pose(3.9), outer=LAB_OBSERVERS, supervisor_cls=LevelHold)
    f.fly(duration_s=20.0)
    f.assert_landed_under_control()
    final, _ = drift_after(f, 3.9)
    print(f"\nlevel hold: drift until landed {final:.3f} m")
    assert final > 1.0


# --------------------------------------------------- a tilt breach flying fast

R_FAST, W_FAST = 0.8, 1.5
#: A fast circle: r = 0.8 m at 1.5 rad/s (1.2 m/s, 1.8 m/s² of centripetal acceleration).
FAST_CIRCLE = [CIRCLE[0], CIRCLE[1],
               {"kind": "circle", "t_begin": 2.5, "p0": [-R_FAST, 0, 1.0], "radius": R_FAST, "omega": W_FAST,
                "phase0": 0.0}]


def upset(t_kick, roll_deg):
    """A hook rolling the true body by ``roll_deg`` at once ``t_kick`` s after take-off
    (a gust, a prop strike: the kind of upset that breaches the tilt limit in flight)."""
    def hook(f):
        if f.t_flight is not None and f.t_flight >= t_kick and not hasattr(f, "kick_t"):
            q = f.sim._s.quat
            w, x, y, z = q[0], q[1], q[2], q[3]
            h = math.radians(roll_deg) / 2.0
            c, s = math.cos(h), math.sin(h)
            q[0], q[1], q[2], q[3] = w * c - x * s, w * s + x * c, y * c + z * s, z * c - y * s
            f.kick_t = f.t_flight
    return hook


@pytest.mark.parametrize("supervisor_cls, bound_m", [(SafetySupervisor, 1.0), (LevelHold, None)])
def test_a_tilt_breach_flying_fast_is_braked_to_a_stop(tmp_path, supervisor_cls, bound_m):
    """At 1.2 m/s on the fast circle the body is rolled to 60°: tilt breach → DESCEND with
    the pose: the setpoint ramps from the controller's, the drone is braked (the fence
    3 m away needs no more than brake_accel_mps2) and lands 0.78 m from the breach
    (measured; the upset itself throws it 1.9 m out and back); the issue's level descent
    coasts 6.4 m (measured) and would leave any lab."""
    lim = SafetyLimits(geofence_min_m=(-6.0, -6.0, -0.2), geofence_max_m=(6.0, 6.0, 2.5)) \
        if supervisor_cls is LevelHold else SafetyLimits(geofence_min_m=(-3.0, -3.0, -0.2),
                                                         geofence_max_m=(3.0, 3.0, 2.5))
    f = Flight(tmp_path, reference=FAST_CIRCLE, limits=lim, outer=LAB_OBSERVERS, supervisor_cls=supervisor_cls)
    f.hooks.append(upset(5.5, 60.0))
    tilts = true_tilts(f)
    f.fly(duration_s=20.0)
    f.assert_landed_under_control()
    assert f.states() == [S.ARMING, S.FLYING, S.DESCEND, S.DISARMED]
    breach = f.result.events[2]
    assert "tilt breach" in breach.reason and breach.t_s - f.loop.t_takeoff_s - f.kick_t < 0.05
    final, largest = drift_after(f, f.kick_t)
    print(f"\ntilt breach at 1.2 m/s ({supervisor_cls.__name__}): drift until landed {final:.3f} m, "
          f"largest {largest:.3f} m")
    if bound_m is None:
        assert final > 4.0
        return
    assert final <= bound_m
    assert_hold_setpoints_ok(f, lim)
    assert_inside_fence(f, lim)
    # once the firmware has recovered from the upset (0.5 s), the tilt follows the bounded setpoint
    assert max(a for tf, a in tilts if tf >= f.kick_t + 0.5) < lim.hold_tilt_max_rad + math.radians(3.0)


# ------------------------------------------------------------ the geofence

def test_a_hold_point_near_the_fence_edge_is_moved_inside(tmp_path):
    """Pose lost heading for the fence (y ≤ 0.4 m, the circle reaches 0.3 m): the stop
    point beyond y = 0.1 m (fence less hold_fence_margin_m) is moved there; the drone
    brakes, comes back and lands inside, never beyond the fence (measured: at most
    y = 0.26 m, blind all the way down)."""
    lim = SafetyLimits(geofence_min_m=(-2.0, -2.0, -0.2), geofence_max_m=(2.0, 0.4, 2.5))
    f = Flight(tmp_path, pose_wrapper=cut_pose(3.2), limits=lim, outer=LAB_OBSERVERS)
    f.fly(duration_s=20.0)
    f.assert_landed_under_control()
    hold = f.loop.supervisor._hold
    assert hold["stop"][1] > 0.1 and hold["p0"][1] == pytest.approx(0.4 - lim.hold_fence_margin_m)
    assert_inside_fence(f, lim)
    tr = np.array(f.truth)
    assert tr[-1, 2] < 0.4 - 0.5 * lim.hold_fence_margin_m
    assert_hold_setpoints_ok(f, lim)


def test_a_geofence_breach_descends_back_inside(tmp_path):
    """The circle runs through the fence (x ≥ −0.45 m, the circle reaches −0.6 m): the
    breach descends towards a hold point inside (x ≥ −0.15 m) and lands there; a descent
    never heads out."""
    lim = SafetyLimits(geofence_min_m=(-0.45, -2.0, -0.2), geofence_max_m=(2.0, 2.0, 2.5))
    f = Flight(tmp_path, limits=lim, outer=LAB_OBSERVERS)
    f.fly(duration_s=20.0)
    f.assert_landed_under_control()
    ev = f.result.events[2]
    assert ev.to_state is S.DESCEND and "geofence breach" in ev.reason
    assert f.loop.supervisor._hold["p0"][0] == pytest.approx(-0.45 + lim.hold_fence_margin_m)
    rec = f.log.records
    x = rec["pose_x_m"][np.isin(rec["state_code"], HOLD_CODES)]
    assert x.min() > -0.45 - 0.1 and x[-1] > -0.45 + 0.5 * lim.hold_fence_margin_m
    assert_hold_setpoints_ok(f, lim)


# ------------------------------------------------------------ Betaflight SITL

@pytest.mark.sitl
@once_more_on_a_slow_host
def test_sitl_pose_cut_mid_circle_lands_close(sitl_binary, tmp_path):
    """Betaflight 4.6 SITL with examples/lab-sitl.toml: the pose stream is cut mid-circle
    (r = 0.5 m, 0.1 Hz: 0.31 m/s); HOLD → DESCEND → DISARMED on the prediction, on time
    (the loss seen within pose_timeout_s, HOLD for hold_duration_s, the height held), and
    the drone lands within 0.5 m of where the pose was lost, never tilted beyond 25° (the
    issue: 2–12 m, 65°), the firmware disarmed. The SITL proof of the pose-loss failsafe
    (a cut in the hover, the easier case, is not flown separately)."""
    from pathlib import Path

    from quadadrc.runtime.labconfig import load_lab_config
    from quadadrc.sitl.flight import SitlFlight

    lab_path = Path(__file__).resolve().parents[1] / "examples" / "lab-sitl.toml"
    lab = load_lab_config(lab_path)
    ph = lab.reference.phases()
    # "airborne" is z > 0.5 m, half-way up the take-off: cut half a lap into the full circle
    cut_after = ph["laps"] + 0.5 * lab.reference.circle_period_s - 0.5 * ph["hover"]
    fl = SitlFlight(sitl_binary, lab_path, tmp_path, cut_after_airborne_s=cut_after).run()
    rc, tr, cut_t, out = fl.fly_rc, fl.truth, fl.cut_t, fl.fly_out
    transitions = [(t, a, b) for t, a, b, _m in fl.transitions()]
    detail = f"exit {rc}; transitions {transitions}\n" + "\n".join(out.splitlines()[-15:])
    names = [(a, b) for _t, a, b in transitions]
    assert rc == 0 and cut_t is not None, detail
    assert names[-3:] == [("flying", "hold"), ("hold", "descend"), ("descend", "disarmed")], detail
    t_flying = next(t for t, _a, b in transitions if b == "flying")
    assert t_flying + ph["laps"] + 2.0 < cut_t < t_flying + ph["laps_end"] - 2.0
    k = int(np.searchsorted(tr[:, 0], cut_t))
    d = np.hypot(tr[k:, 1] - tr[k, 1], tr[k:, 2] - tr[k, 2])
    speed = float(np.hypot(tr[k, 4], tr[k, 5]))
    tilt = np.degrees(np.arccos(np.cos(tr[k:, 8]) * np.cos(tr[k:, 9])))
    print(f"\nSITL pose cut mid-circle at {speed:.2f} m/s: drift until landed {d[-1]:.3f} m, "
          f"largest {d.max():.3f} m; largest tilt after the cut {tilt.max():.1f}°")
    assert speed > 0.2, detail
    assert d.max() < 0.5 and tilt.max() < 25.0, detail
    assert tr[-1, 3] < 0.05, detail
    # on time: the loss seen after pose_timeout_s (+ scheduling slack), HOLD for
    # hold_duration_s at the height of the cut, on the ground at the disarm
    i = names.index(("flying", "hold"))
    (t_hold, _, _), (t_desc, _, _), (t_disarm, _, _) = transitions[i:i + 3]
    assert 0.0 < t_hold - cut_t < lab.limits.pose_timeout_s + 0.15, detail
    assert t_desc - t_hold == pytest.approx(lab.limits.hold_duration_s, abs=0.1), detail
    assert "pose" in fl.transitions()[i][3].lower(), detail
    t, z = tr[:, 0], tr[:, 3]
    z_cut = float(np.interp(cut_t, t, z))
    assert abs(z[(t >= t_hold) & (t < t_desc)] - z_cut).max() < 0.2, detail
    assert float(np.interp(t_disarm, t, z)) < 0.15, detail
    assert not fl.fc_armed, f"MSP_STATUS still armed after the failsafe\n{detail}"
