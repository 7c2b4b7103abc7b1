"""quadadrc.Controller, the outer loop as a library: construction and its refusals, thrust
limits from the vehicle, named poses reaching the core's slots, the call-rate check,
missing and non-finite poses, reset, bit-for-bit equality with core.OuterLoop, paper mode
against the paper scenarios, and the README example (examples/library_example.py)."""
from __future__ import annotations

import math
import re
import runpy
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import quadadrc
from quadadrc import core
from quadadrc.config.outer import ESTIMATOR_FORMS, IMPROVED_DEFAULTS, OBSERVER_INPUTS, OBSERVER_METHODS
from quadadrc.controller import (G_MPS2, POSITION_LIMIT_M, Controller, ControllerError, ControllerWarning, Pose,
                                 RateError, RateWarning, ReferenceSample)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "library_example.py"

MASS, DT = 0.45, 0.005
DESIGN = dict(observer_bandwidth_rad_s=40.0, control_bandwidth_rad_s={"z": 3.0, "xy": 1.5})
HOVER = ReferenceSample.hold((0.0, 0.0, 1.0))


def make(**kw) -> Controller:
    args = dict(mass_kg=MASS, period_s=DT, thrust_to_weight=2.0, **DESIGN)
    args.update(kw)
    return Controller(**{k: v for k, v in args.items() if v is not None})


def refusal(**kw) -> str:
    with pytest.raises(ControllerError) as exc:
        make(**kw)
    return str(exc.value)


# --------------------------------------------------------------------------- construction

def test_exported_from_the_package():
    assert quadadrc.Controller is Controller and quadadrc.Pose is Pose
    assert quadadrc.ReferenceSample is ReferenceSample


def test_without_a_thrust_limit_it_refuses_and_names_both_ways_to_give_one():
    msg = refusal(thrust_to_weight=None)
    assert msg.startswith("thrust_to_weight: not given")
    assert "thrust_to_weight=2.0" in msg and "thrust_max_n" in msg and "never assumes" in msg


@pytest.mark.parametrize("kw, start, fix", [
    (dict(thrust_to_weight=1.0), "thrust_to_weight = 1:", "must exceed 1"),
    (dict(thrust_to_weight=2.0, thrust_max_n=9.0), "thrust_to_weight and thrust_max_n", "give one"),
    (dict(thrust_to_weight=None, thrust_max_n=4.0), "Controller.thrust_max_n = 4:", "allowed: > 4.415 N"),
    (dict(mass_kg=0.0), "mass_kg = 0:", "must be > 0"),
    (dict(mass_kg=float("nan")), "mass_kg = nan:", "must be finite"),
    (dict(period_s=-0.005), "period_s = -0.005:", "must be > 0"),
    (dict(observer_bandwidth_rad_s=None), "observer: give observer=(zeta, wn)", "observer_bandwidth_rad_s=wo"),
    (dict(observer=(4.0, 35.0)), "observer: give", "not both"),
    (dict(observer_bandwidth_rad_s=None, observer=(4.0,)), "observer['x'] = (4.0,):", "(zeta, wn, p)"),
    (dict(observer_bandwidth_rad_s={"xy": 40.0}), "observer_bandwidth_rad_s: no value for axis 'z'", "'xy' for both"),
    (dict(observer_bandwidth_rad_s={"xy": 40.0, "x": 30.0, "z": 40.0}), "observer_bandwidth_rad_s: axis 'x' given "
                                                                        "twice", "give one"),
    (dict(observer_bandwidth_rad_s={"q": 1.0}), "observer_bandwidth_rad_s: unknown axis 'q'", "allowed: x, xy, y, z"),
    (dict(control_bandwidth_rad_s=None), "gains: give gains={'z': (k0, k1), 'xy': (k0, k1)}",
     "control_bandwidth_rad_s=wc"),
    (dict(control_bandwidth_rad_s=None, gains={"z": (9.0, 6.0), "x": (2.25, 3.0), "y": (1.0, 3.0)}),
     "gains: x (2.25, 3.0) and y (1.0, 3.0) differ", "give 'xy'"),
    (dict(control_bandwidth_rad_s=None, gains={"z": (9.0, -6.0), "xy": (2.25, 3.0)}), "gains['z'] = (9, -6):",
     "must be > 0"),
    (dict(observer_bandwidth_rad_s=1000.0), "Controller.observer.x.wo = 1000:", "lower the observer bandwidth"),
    (dict(observer_method="rk5"), "observer_method = 'rk5':", "'sampled'"),
    (dict(thrust_min_n=20.0), "thrust_max_n = 8.829: must exceed thrust_min_n = 20.0", ""),
    (dict(k_psi_per_s=-1.0), "k_psi_per_s = -1.0:", "greater than or equal to 0"),
    (dict(tilt_cos_min=1.5), "tilt_cos_min = 1.5:", "less than 1"),
    (dict(rate_check="sometimes"), "rate_check = 'sometimes':", "'refuse', 'warn', 'off'"),
    (dict(rate_tolerance=1.5), "rate_tolerance = 1.5:", "(0, 1)"),
    (dict(mode="fast"), "mode = 'fast':", "'improved', 'paper'"),
    (dict(observer_order=4), "observer_order = 4:", "1, 2 or 3"),
    (dict(initial_pose=(0.0, 0.0, 1.0)), "initial_pose = (0.0, 0.0, 1.0):", "Pose(x, y, z, roll, pitch, yaw)"),
])
def test_refusals_name_the_argument_and_the_fix(kw, start, fix):
    msg = refusal(**kw)
    assert msg.startswith(start), msg
    assert fix in msg, msg


def test_a_measurement_hold_bias_is_refused_by_default_and_warned_about_in_paper_mode():
    msg = refusal(observer_method="rk4", max_speed_mps=2.0)
    assert "0.137 m/s² per m/s" in msg and "'sampled' has no such bias" in msg and "hold_bias = 'warn'" in msg
    with pytest.warns(ControllerWarning, match="0.137 m/s² per m/s"):
        Controller.paper(mass_kg=MASS, period_s=DT, thrust_to_weight=2.0, max_speed_mps=2.0, **DESIGN)
    make(observer_method="sampled", max_speed_mps=2.0)  # no bias, no message


def test_a_controller_faster_than_its_observer_is_warned_about():
    with pytest.warns(ControllerWarning, match="faster than the slowest observer pole"):
        make(observer_bandwidth_rad_s=5.0, control_bandwidth_rad_s=6.0)


def test_the_designs_reach_the_core_as_eq_10_and_double_poles():
    c = make(observer_bandwidth_rad_s=None, observer={"xy": (4.0, 35.0, 35.0), "z": (1.0, 30.0)},
             control_bandwidth_rad_s={"z": 3.0, "xy": 1.5})
    obs = c.params["obs"]
    assert obs[0]["lambda"] == pytest.approx([42875.0, 11025.0, 315.0])  # the paper's surviving numbers
    assert obs[2]["lambda"] == pytest.approx(list(core.gpio_gains_hurwitz(1, 1.0, 30.0)))
    z, xy = c.params["z"], c.params["xy"]
    assert (z["k0z"], z["k1z"]) == (9.0, 6.0) and xy["k0"] == [2.25, 2.25] and xy["k1"] == [3.0, 3.0]
    b = make(observer_bandwidth_rad_s={"x": 30.0, "y": 30.0, "z": 50.0})
    assert b.params["obs"][2]["lambda"] == pytest.approx([50.0 ** 3, 3 * 50.0 ** 2, 3 * 50.0])


def test_defaults_are_the_projects_best_and_paper_mode_the_papers_choices():
    p = make().params
    assert p["observer_method"] == OBSERVER_METHODS[IMPROVED_DEFAULTS["observer_method"]] == OBSERVER_METHODS["sampled"]
    assert p["estimator_form"] == ESTIMATOR_FORMS["current"]
    assert p["observer_input"] == OBSERVER_INPUTS["commanded"] and p["inner_lag_s"] == 0.0
    paper = Controller.paper(mass_kg=MASS, period_s=DT, thrust_to_weight=2.0, **DESIGN).params
    assert paper["observer_method"] == OBSERVER_METHODS["rk4"]
    assert paper["estimator_form"] == ESTIMATOR_FORMS["predictor"]
    euler = Controller.paper(method="euler", mass_kg=MASS, period_s=DT, thrust_to_weight=2.0, **DESIGN).params
    assert euler["observer_method"] == OBSERVER_METHODS["euler"]
    with pytest.raises(ControllerError, match="method = 'zoh': the paper's observers are rk4 or euler"):
        Controller.paper(method="zoh", mass_kg=MASS, period_s=DT, thrust_to_weight=2.0, **DESIGN)


# --------------------------------------------------------------------------- thrust limits

@pytest.mark.parametrize("mass, ratio", [(0.45, 2.0), (0.032, 1.9), (1.5, 3.5)])
def test_thrust_limit_is_mass_times_g_times_thrust_to_weight(mass, ratio):
    c = make(mass_kg=mass, thrust_to_weight=ratio)
    assert c.thrust_limits_n == (0.0, ratio * mass * G_MPS2)
    assert c.params["z"]["thrust_max_n"] == ratio * mass * G_MPS2 and c.params["z"]["mass_kg"] == mass
    # a climb far beyond the vehicle's thrust saturates at that limit
    out = c.step(0.0, Pose(0.0, 0.0, 0.0), ReferenceSample.hold((0.0, 0.0, 100.0)))
    assert out.thrust_saturated and out.thrust_n == ratio * mass * G_MPS2


def test_an_explicit_thrust_limit_and_floor_are_used_as_given():
    c = make(thrust_to_weight=None, thrust_max_n=7.5, thrust_min_n=0.5)
    assert c.thrust_limits_n == (0.5, 7.5)
    out = c.step(0.0, Pose(0.0, 0.0, 1.0), ReferenceSample.hold((0.0, 0.0, -50.0)))
    assert out.thrust_saturated and out.thrust_n == 0.5


def test_hover_at_the_reference_is_m_g():
    out = make().step(0.0, Pose(0.0, 0.0, 1.0), HOVER)
    assert out.thrust_n == pytest.approx(MASS * G_MPS2, rel=1e-12)
    assert (out.roll_ref, out.pitch_ref, out.yaw_rate_cmd) == (0.0, 0.0, 0.0)
    assert not out.thrust_saturated and not out.angle_saturated and out.fresh


# --------------------------------------------------------------------------- pose naming

def test_a_tilted_pose_gives_the_z_law_of_its_pitch_and_roll_not_its_yaw():
    # eq. (12) at hover: u_z = g, F = m g / (cos θ cos φ); yaw must not enter
    pitch, roll, yaw = 0.3, 0.2, 1.2
    out = make().step(0.0, Pose(0.0, 0.0, 1.0, roll=roll, pitch=pitch, yaw=yaw), HOVER)
    assert out.thrust_n == pytest.approx(MASS * G_MPS2 / (math.cos(pitch) * math.cos(roll)), rel=1e-12)
    only_pitch = make().step(0.0, Pose(0.0, 0.0, 1.0, pitch=pitch, yaw=yaw), HOVER)
    assert only_pitch.thrust_n == pytest.approx(MASS * G_MPS2 / math.cos(pitch), rel=1e-12)


def test_roll_and_pitch_reach_their_own_slots():
    # fed the measured attitude, the x–y observers get (13): ẍ = u_z tan θ, ÿ = −u_z tan φ / cos θ at ψ = 0
    pitched = make(observer_input="attitude").step(0.0, Pose(0.0, 0.0, 1.0, pitch=0.2), HOVER)
    ux, uy, uz = pitched.accel_applied_mps2
    assert ux == pytest.approx(uz * math.tan(0.2), rel=1e-12) and uy == pytest.approx(0.0, abs=1e-12)
    rolled = make(observer_input="attitude").step(0.0, Pose(0.0, 0.0, 1.0, roll=0.2), HOVER)
    ux, uy, uz = rolled.accel_applied_mps2
    assert uy == pytest.approx(-uz * math.tan(0.2), rel=1e-12) and ux == pytest.approx(0.0, abs=1e-12)


def test_yaw_reaches_the_heading_loop():
    out = make().step(0.0, Pose(0.0, 0.0, 1.0, yaw=0.3), ReferenceSample.hold((0.0, 0.0, 1.0), yaw=0.1))
    assert out.yaw_rate_cmd == pytest.approx(1.0 * (0.1 - 0.3)) and out.yaw_ref == 0.1
    # the angle references are rotated by the measured yaw, eqs. (24)–(25): a +x demand at ψ = π/2 is a roll
    c = make()
    c.step(0.0, Pose(0.0, 0.0, 1.0, yaw=math.pi / 2), HOVER)
    out = c.step(DT, Pose(-0.5, 0.0, 1.0, yaw=math.pi / 2), HOVER)
    assert out.roll_ref > 0.01 and abs(out.pitch_ref) < 1e-9


def test_a_runtime_pose_sample_converts_by_name():
    from quadadrc.runtime.types import Pose as PoseSample

    pose = Pose.from_sample(PoseSample(t_s=1.0, position_m=(1.0, 2.0, 3.0), euler_rad=(0.3, 0.2, 0.1)))
    assert pose == Pose(1.0, 2.0, 3.0, roll=0.1, pitch=0.2, yaw=0.3)


def test_unnamed_arrays_are_refused():
    with pytest.raises(ControllerError, match="pose must be a Pose"):
        make().step(0.0, (0.0, 0.0, 1.0, 0.0, 0.0, 0.0), HOVER)
    with pytest.raises(ControllerError, match="ref must be a ReferenceSample"):
        make().step(0.0, Pose(0.0, 0.0, 1.0), (0.0, 0.0, 1.0))


# --------------------------------------------------------------------------- reference samples

def test_reference_samples_from_the_core_reference():
    ref = core.Reference([{"kind": "circle", "p0": [0.0, 0.0, 1.0], "radius": 1.0, "omega": 1.3, "yaw_rate": 0.2}])
    full = ReferenceSample.from_core(ref(0.7))
    assert full.pos == tuple(ref(0.7)["pos"]) and full.jerk == tuple(ref(0.7)["jerk"]) and full.yaw_rate == 0.2
    fast = ReferenceSample.from_core(ref.sample(0.7))
    assert fast.acc == full.acc and fast.jerk == full.jerk and fast.snap == full.snap   # sample() carries them too
    assert ReferenceSample((1, 2, 3), 0, 0).vel == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("kw, msg", [
    (dict(pos=(0.0, float("nan"), 1.0)), r"ReferenceSample.pos\[1\] = nan: must be finite"),
    (dict(yaw=float("inf")), "ReferenceSample.yaw = inf: must be finite"),
    (dict(vel=(1.0, 2.0)), "ReferenceSample.vel: must be 3 numbers"),
])
def test_a_non_finite_or_misshapen_reference_is_refused_where_it_is_made(kw, msg):
    args = dict(pos=(0.0, 0.0, 1.0), vel=0.0, acc=0.0)
    args.update(kw)
    with pytest.raises(ControllerError, match=msg):
        ReferenceSample(**args)


def test_the_jerk_reaches_the_inner_lag_models_lead():
    # first step at rest on the reference: u_x = τ j_x (outer_loop.c), θ* = atan(τ j_x / g) at ψ = 0
    tau, jerk = 0.05, 2.0
    c = make(inner_lag_s=tau)
    out = c.step(0.0, Pose(0.0, 0.0, 1.0), ReferenceSample((0.0, 0.0, 1.0), 0.0, 0.0, jerk=(jerk, 0.0, 0.0)))
    assert out.pitch_ref == pytest.approx(math.atan(tau * jerk / G_MPS2), rel=1e-12)


def test_the_snap_reaches_the_latency_look_ahead_and_the_latencies_reach_the_core():
    # input latency h: the laws take the reference h ahead, acc + h (jerk + h snap / 2)
    c = make(input_latency_s=0.02, pose_latency_s=0.005)
    assert (c.params["input_latency_s"], c.params["pose_latency_s"]) == (0.02, 0.005)
    still = make(input_latency_s=0.02, pose_latency_s=0.005)
    snap = ReferenceSample((0.0, 0.0, 1.0), 0.0, 0.0, snap=(50.0, 0.0, 0.0))
    pitched = c.step(0.0, Pose(0.0, 0.0, 1.0), snap).pitch_ref
    assert pitched > 0.0 and still.step(0.0, Pose(0.0, 0.0, 1.0), HOVER).pitch_ref == 0.0


# --------------------------------------------------------------------------- the call rate

def test_off_period_calls_are_refused_and_nothing_is_stepped():
    c, twin = make(), make()
    for k in range(3):
        c.step(k * DT, Pose(0.01 * k, 0.0, 1.0), HOVER)
        twin.step(k * DT, Pose(0.01 * k, 0.0, 1.0), HOVER)
    with pytest.raises(RateError, match=r"step\(t = 0.0175\): 7.5 ms after the previous step .* 5 ms ± 20 %"):
        c.step(2 * DT + 1.5 * DT, Pose(0.5, 0.0, 1.0), HOVER)
    assert c.step(3 * DT, Pose(0.03, 0.0, 1.0), HOVER) == twin.step(3 * DT, Pose(0.03, 0.0, 1.0), HOVER)
    assert c.estimates == twin.estimates


@pytest.mark.parametrize("late, ok", [(1.19, True), (0.81, True), (1.21, False), (0.79, False), (2.0, False),
                                      (0.0, False), (-1.0, False)])
def test_the_rate_tolerance_is_20_percent_of_the_period(late, ok):
    c = make()
    c.step(1.0, Pose(0.0, 0.0, 1.0), HOVER)
    if ok:
        c.step(1.0 + late * DT, Pose(0.0, 0.0, 1.0), HOVER)
    else:
        with pytest.raises(RateError):
            c.step(1.0 + late * DT, Pose(0.0, 0.0, 1.0), HOVER)


def test_rate_check_warn_steps_with_a_warning_and_off_is_silent():
    c = make(rate_check="warn")
    c.step(0.0, Pose(0.0, 0.0, 1.0), HOVER)
    with pytest.warns(RateWarning, match="10 ms after the previous step"):
        out = c.step(2 * DT, Pose(0.0, 0.0, 1.0), HOVER)
    assert out.fresh
    c = make(rate_check="off")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c.step(0.0, Pose(0.0, 0.0, 1.0), HOVER)
        c.step(5.0, Pose(0.0, 0.0, 1.0), HOVER)


def test_a_non_finite_time_is_refused_whatever_the_rate_check():
    with pytest.raises(ControllerError, match="step: t = nan: must be finite"):
        make(rate_check="off").step(float("nan"), Pose(0.0, 0.0, 1.0), HOVER)


# --------------------------------------------------------------------------- missing poses

def _core_twin(c: Controller, pose: Pose) -> core.OuterLoop:
    return core.OuterLoop(c.params, pos=pose.position)


def _core_pose(p: Pose) -> tuple:
    return (p.x, p.y, p.z, p.yaw, p.pitch, p.roll)


def test_a_missing_pose_predicts_only_and_holds_the_last_measured_pose_in_the_laws():
    c = make()
    first = Pose(0.1, -0.2, 1.0, roll=0.05, pitch=-0.04, yaw=0.3)
    twin = _core_twin(c, first)
    ref = ReferenceSample((0.0, 0.0, 1.0), (0.3, 0.0, 0.0), 0.0)
    c.step(0.0, first, ref)
    twin.step(_core_pose(first), ref._core(), True)
    for k, (pose, status) in enumerate([(None, "missing"), (Pose(0.0, math.nan, 1.0), "non-finite"),
                                        (Pose(math.inf, 0.0, 1.0), "non-finite"), (None, "missing"),
                                        (Pose(0.0, 0.0, 2e6), "implausible")], start=1):
        out = c.step(k * DT, pose, ref)
        expected = twin.step(_core_pose(first), ref._core(), False)
        assert out.pose_status == status and not out.fresh
        assert (out.thrust_n, out.pitch_ref, out.roll_ref) == (expected.thrust_n, expected.theta_ref, expected.phi_ref)
        assert c.estimates.position_m == expected.pos_hat
        assert all(math.isfinite(v) for v in (out.thrust_n, out.roll_ref, out.pitch_ref, out.yaw_rate_cmd))


def test_a_repeated_measurement_is_used_by_the_laws_without_correcting_the_observers():
    c = make()
    pose = Pose(0.0, 0.0, 1.0)
    twin = _core_twin(c, pose)
    c.step(0.0, pose, HOVER)
    twin.step(_core_pose(pose), HOVER._core(), True)
    out = c.step(DT, Pose(0.02, 0.0, 1.0), HOVER, fresh=False)
    expected = twin.step((0.02, 0.0, 1.0, 0.0, 0.0, 0.0), HOVER._core(), False)
    assert out.pose_status == "repeated" and out.pitch_ref == expected.theta_ref


def test_before_any_measured_pose_a_missing_one_is_refused():
    with pytest.raises(ControllerError, match=r"pose is missing and no pose has been measured yet; give a measured"):
        make().step(0.0, None, HOVER)
    with pytest.raises(ControllerError, match="pose is non-finite"):
        make().step(0.0, Pose(math.nan, 0.0, 0.0), HOVER)
    # with an initial pose the first sample may be missing: the laws use the initial pose
    out = make(initial_pose=Pose(0.0, 0.0, 1.0)).step(0.0, None, HOVER)
    assert out.pose_status == "missing" and out.thrust_n == pytest.approx(MASS * G_MPS2, rel=1e-12)


# --------------------------------------------------------------------------- reset

def _fly(c: Controller, t0: float, poses) -> list:
    return [c.step(t0 + k * DT, p, HOVER) for k, p in enumerate(poses)]


POSES = [Pose(0.1 * k, -0.05 * k, 1.0 + 0.02 * k, roll=0.01 * k, pitch=-0.02 * k, yaw=0.03 * k) for k in range(6)]


def test_reset_forgets_the_observers_and_the_clock():
    c = make()
    _fly(c, 0.0, POSES)
    assert c.estimates is not None
    c.reset()
    assert c.estimates is None
    # restarted at the next measured pose, at any time: as a new controller
    assert _fly(c, 42.0, POSES) == _fly(make(), 42.0, POSES)
    c.reset(POSES[3])
    fresh = make(initial_pose=POSES[3])
    assert _fly(c, 7.0, [None] + POSES) == _fly(fresh, 7.0, [None] + POSES)
    assert c.estimates == fresh.estimates
    with pytest.raises(ControllerError, match="reset"):
        c.reset(Pose(math.nan, 0.0, 0.0))


# --------------------------------------------------------------------------- the core, bit for bit

@pytest.mark.parametrize("mode", ["improved", "paper"])
def test_equal_bit_for_bit_to_core_outer_loop_fed_the_same_inputs(mode):
    c = make(mode=mode, observer_bandwidth_rad_s=None, observer=(4.0, 35.0, 35.0))
    ref = core.Reference([{"kind": "circle", "p0": [0.0, 0.0, 1.0], "radius": 0.5, "omega": 1.2}])
    rng = np.random.default_rng(5)
    twin = held = None
    for k in range(400):
        t = k * DT
        sample = ref(t)
        measured = sample["pos"] + rng.normal(0.0, 0.01, 3)
        pose = None if k % 17 == 5 else Pose(*measured, roll=rng.normal(0, 0.05), pitch=rng.normal(0, 0.05),
                                              yaw=rng.normal(0, 0.1))
        twin = twin or _core_twin(c, pose)  # the controller starts its observers at the first pose
        out = c.step(t, pose, ReferenceSample.from_core(sample))
        held = pose or held
        expected = twin.step(_core_pose(held), sample, pose is not None)
        assert (out.thrust_n, out.pitch_ref, out.roll_ref, out.yaw_ref, out.yaw_rate_cmd) == (
            expected.thrust_n, expected.theta_ref, expected.phi_ref, expected.psi_ref, expected.yaw_rate_cmd)
        assert (out.thrust_saturated, out.angle_saturated, out.accel_applied_mps2) == (
            expected.sat_thrust, expected.sat_angle, expected.u)
        est = c.estimates
        assert (est.position_m, est.velocity_mps, est.disturbance_mps2) == (
            expected.pos_hat, expected.vel_hat, expected.xi_hat)


@settings(max_examples=300)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=6, max_size=6),
       st.lists(st.floats(-1e6, 1e6), min_size=9, max_size=9), st.floats(-1e3, 1e3))
def test_never_nan_whatever_the_pose(values, ref_values, yaw):
    c = make(initial_pose=Pose(0.0, 0.0, 1.0))
    ref = ReferenceSample(ref_values[0:3], ref_values[3:6], ref_values[6:9], yaw=yaw)
    for k in range(3):
        out = c.step(k * DT, Pose(*values), ref)
        assert all(math.isfinite(v) for v in (out.thrust_n, out.roll_ref, out.pitch_ref, out.yaw_ref,
                                              out.yaw_rate_cmd, *out.accel_applied_mps2))
        assert all(math.isfinite(v) for v in (*c.estimates.position_m, *c.estimates.velocity_mps,
                                              *c.estimates.disturbance_mps2))
        expected = ("non-finite" if not all(math.isfinite(v) for v in values) else
                    "implausible" if max(abs(v) for v in values[:3]) > POSITION_LIMIT_M else "measured")
        assert out.pose_status == expected


# --------------------------------------------------------------------------- scenarios and specs

def test_paper_mode_equals_the_paper_simulation_scenarios_outer_loop():
    from quadadrc.config.scenario import scenario_outer_params
    from quadadrc.scenario import load_scenario

    scenario = scenario_outer_params(load_scenario(ROOT / "scenarios" / "paper-sim.toml", check=False))
    paper = Controller.paper(method="euler", mass_kg=1.0, period_s=0.001, thrust_max_n=40.0,
                             observer={"xy": (1.0, 20.0), "z": (1.0, 30.0)}, gains={"z": (9.0, 6.0), "xy": (4.0, 4.0)},
                             tilt_cos_min=0.2, angle_max_rad=0.6)
    assert paper.params == scenario
    assert Controller.from_config(ROOT / "scenarios" / "paper-sim.toml").params == scenario


def test_paper_mode_equals_the_paper_flight_scenarios_outer_loop():
    from quadadrc.config.flight import flight_config
    from quadadrc.scenario import load_scenario

    scenario = flight_config(load_scenario(ROOT / "scenarios" / "paper-flight.toml", check=False))["outer_loop"]
    paper = Controller.paper(mass_kg=0.45, period_s=0.005, thrust_to_weight=2.0, observer=(4.0, 35.0, 35.0),
                             gains={"z": (9.0, 6.0), "xy": (2.25, 3.0)}, angle_max_rad=0.35).params
    # the flight stepper derives the thrust limits from its stick map; the controller is given them
    for key in ("thrust_min_n", "thrust_max_n"):
        scenario["z"].pop(key, None)
        paper["z"].pop(key)
    assert paper == scenario


def test_from_config_needs_a_thrust_limit_the_table_leaves_out():
    with pytest.raises(ControllerError) as exc:
        Controller.from_config(ROOT / "scenarios" / "paper-flight.toml")
    assert re.match(r"thrust_to_weight: not given and .*paper-flight.toml \[outer_loop\] leaves thrust_max_n out; "
                    r"give the vehicle's thrust-to-weight ratio", str(exc.value))
    c = Controller.from_config(ROOT / "examples" / "lab-paper.toml", thrust_to_weight=2.0)
    assert c.thrust_limits_n == (0.0, 2.0 * 0.45 * G_MPS2) and c.spec.observer_method == "rk4"


def test_from_a_table_and_a_spec():
    table = {"period_s": 0.005, "observer": {a: {"wo": 40.0, "tuning": "bandwidth"} for a in "xyz"},
             "gains": {"k0z": 9.0, "k1z": 6.0, "k0xy": 2.25, "k1xy": 3.0}}
    c = Controller.from_config(table, mass_kg=MASS, thrust_to_weight=2.0)
    assert c.params == make().params  # the table's omissions are the improved defaults, as the constructor's
    again = Controller.from_spec(c.spec)
    assert again.params == c.params
    with pytest.raises(ControllerError, match="mass_kg: the spec gives mass_kg = 0.45; do not give it again"):
        Controller.from_spec(c.spec, mass_kg=0.5)
    with pytest.raises(ControllerError, match="mass_kg: \\[outer_loop\\] leaves it out; give the vehicle's mass_kg"):
        Controller.from_config(table, thrust_to_weight=2.0)
    with pytest.raises(ControllerError, match="outer_loop.period_s"):
        Controller.from_config({**table, "period_s": -1.0}, mass_kg=MASS, thrust_to_weight=2.0)


# --------------------------------------------------------------------------- the README example

def _readme_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("### The controller as a library", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_readme_shows_the_example_file():
    assert _readme_example() == EXAMPLE.read_text(encoding="utf-8")


def _example_rms(source: str) -> float:
    scope: dict = {"__name__": "__main__"}
    exec(compile(source, str(EXAMPLE), "exec"), scope)
    return float(scope["rms"])


def test_the_example_tracks_the_circle_within_a_centimetre(capsys):
    # measured 0.63 cm RMS over 10–30 s (1 m circle at 0.2 Hz, 1.26 m/s; 40 ms attitude lag,
    # 11 % mass error, 0.58 m/s² of wind): the bound is issue 9's 1 cm target for the
    # improved defaults on the paper's flight circle
    rms = runpy.run_path(str(EXAMPLE), run_name="__main__")["rms"]
    assert rms < 0.010
    assert re.fullmatch(r"RMS tracking error over 10-30 s: \d+\.\d\d cm\n", capsys.readouterr().out)


def test_on_the_examples_plant_the_papers_choices_track_ten_times_worse():
    # the same plant and gains with the paper's rk4 observers and predictor form: the
    # measurement-hold bias of rk4 (proportional to the speed) dominates, measured 6.4 cm
    source = EXAMPLE.read_text(encoding="utf-8")
    assert source.count("ctrl = Controller(") == 1
    paper = _example_rms(source.replace("ctrl = Controller(", "ctrl = Controller.paper("))
    assert paper > 0.05


def test_the_modules_docstring_example_runs():
    import doctest

    from quadadrc import controller

    assert doctest.testmod(controller).failed == 0
