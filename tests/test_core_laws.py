"""Control laws through the binding: closed z loop, angle references, saturation, no NaN."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadadrc._core import ffi, lib
from quadadrc.core import (GPIO, AdrcXY, AdrcZ, AttitudeAdrc, ConfigError, ContinuousTwisting, CoreError, PaperPlant,
                           Pid, Reference, RobustExactDifferentiator, angle_references, check,
                           gpio_gains_hurwitz, simulate, xy_accel_from_angles)

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
any_float = st.floats(allow_nan=True, allow_infinity=True)


def test_closed_z_loop_with_perfect_observer_has_the_designed_error_dynamics():
    """ë_z = −k1z ė_z − k0z e_z: with k1z = 6, k0z = 9 (double pole at −3),
    e(t) = e0 (1 + 3t) e^(−3t) from e(0) = e0, ė(0) = 0."""
    law = AdrcZ(mass_kg=1.0, k0z=9.0, k1z=6.0, thrust_max_n=100.0)
    dt, z, vz, e0 = 1e-4, 1.3, 0.0, 0.3
    xi = -9.81 + 0.4  # constant disturbance known exactly to the "perfect observer"
    worst = 0.0
    for k in range(30000):
        t = k * dt
        worst = max(worst, abs((z - 1.0) - e0 * (1 + 3 * t) * math.exp(-3 * t)))
        out = law((1.0, 0.0, 0.0), z, vz, xi, 0.0, 0.0)
        acc = out.thrust_n / 1.0 + xi            # eq. (3) at level attitude
        z, vz = z + dt * vz + 0.5 * dt * dt * acc, vz + dt * acc
    assert worst < 2e-4  # O(dt) discretisation of the continuous law


@settings(max_examples=300, deadline=None)
@given(ux=st.floats(-20, 20), uy=st.floats(-20, 20), uz=st.floats(0.5, 30), psi=st.floats(-math.pi, math.pi))
def test_angle_references_invert_eq13(ux, uy, uz, psi):
    th, ph = angle_references(ux, uy, uz, psi)
    bx, by = xy_accel_from_angles(th, ph, psi, uz)
    assert bx == pytest.approx(ux, abs=1e-12 * max(1.0, abs(ux)))
    assert by == pytest.approx(uy, abs=1e-12 * max(1.0, abs(uy)))


def test_angle_references_random_seeded_1e12():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        ux, uy = rng.uniform(-15, 15, 2)
        uz, psi = rng.uniform(0.5, 25), rng.uniform(-np.pi, np.pi)
        bx, by = xy_accel_from_angles(*angle_references(ux, uy, uz, psi), psi, uz)
        assert abs(bx - ux) < 1e-12 and abs(by - uy) < 1e-12


@settings(max_examples=300, deadline=None)
@given(ref=st.lists(any_float, min_size=3, max_size=3), z=any_float, z2=any_float, z3=any_float,
       th=any_float, ph=any_float)
def test_z_law_never_nan_and_respects_thrust_limits(ref, z, z2, z3, th, ph):
    law = AdrcZ(mass_kg=0.45, k0z=9.0, k1z=6.0, thrust_min_n=0.5, thrust_max_n=18.0, tilt_cos_min=0.2)
    out = law(ref, z, z2, z3, th, ph)
    assert all(math.isfinite(v) for v in (out.u_z, out.thrust_n, out.u_z_applied))
    assert 0.5 <= out.thrust_n <= 18.0


def test_z_law_guards_the_tilt_singularity():
    law = AdrcZ(mass_kg=1.0, k0z=9.0, k1z=6.0, thrust_max_n=1e3, tilt_cos_min=0.2)
    out = law((1.0, 0.0, 0.0), 1.0, 0.0, -9.81, math.pi / 2, 0.0)  # cθ = 0
    assert out.thrust_n == pytest.approx(9.81 / 0.2)
    assert math.isfinite(out.u_z_applied)


@settings(max_examples=300, deadline=None)
@given(vals=st.lists(any_float, min_size=14, max_size=14))
def test_xy_law_never_nan_and_respects_angle_limits(vals):
    law = AdrcXY(k0=(4.0, 4.0), k1=(4.0, 4.0), angle_max_rad=0.5, u_z_min=1.0)
    v = vals
    out = law(v[0:2], v[2:4], v[4:6], v[6:8], v[8:10], v[10:12], v[12], v[13])
    assert all(math.isfinite(x) for x in (*out.u, out.theta_ref, out.phi_ref, *out.u_applied))
    assert abs(out.theta_ref) <= 0.5 and abs(out.phi_ref) <= 0.5


def test_xy_saturation_feeds_the_applied_input():
    law = AdrcXY(k0=(4.0, 4.0), k1=(4.0, 4.0), angle_max_rad=0.2, u_z_min=1.0)
    out = law((10.0, 0.0), (0, 0), (0, 0), (0, 0), (0, 0), (0, 0), 9.81, 0.0)
    assert out.saturated and out.theta_ref == pytest.approx(0.2)
    assert out.u_applied[0] == pytest.approx(9.81 * math.tan(0.2))   # (13) at the clamped angle
    assert out.u[0] == pytest.approx(40.0)


@settings(max_examples=200, deadline=None)
@given(e=any_float, r=any_float, g=any_float, s=any_float, sd=any_float, ff=any_float)
def test_attitude_ct_pid_red_never_nan(e, r, g, s, sd, ff):
    att = AttitudeAdrc(400.0, 40.0, tau_max=200.0)
    tau = att(e, r, g)
    assert math.isfinite(tau) and abs(tau) <= 200.0
    ct = ContinuousTwisting(L=2.0, out_max=50.0)
    for _ in range(3):
        v = ct(s, sd, ff, 1e-3)
        assert math.isfinite(v) and abs(v) <= 50.0 and math.isfinite(ct.nu)
    pid = Pid(2.0, 1.0, 0.5, i_limit=1.0, out_limit=5.0, d_cutoff_hz=30.0)
    for _ in range(3):
        u = pid(e, s, 1e-3)
        assert math.isfinite(u) and abs(u) <= 5.0
    red = RobustExactDifferentiator(5.0)
    for _ in range(3):
        assert math.isfinite(red(s, 1e-3))


@settings(max_examples=200, deadline=None)
@given(y=st.lists(finite, min_size=20, max_size=20), u=st.lists(finite, min_size=20, max_size=20),
       method=st.sampled_from(["euler", "rk4", "zoh"]), r=st.sampled_from([1, 2, 3]))
def test_observer_never_nan_for_finite_inputs(y, u, method, r):
    o = GPIO(gpio_gains_hurwitz(r, 1.0, 30.0), 1e-3, method)
    for a, b in zip(y, u):
        assert np.all(np.isfinite(o.step(a, b)))


def test_ct_default_gains_from_L():
    ct = ContinuousTwisting(L=8.0)
    assert ct.gains == pytest.approx((7 * 4.0, 5 * math.sqrt(8.0), 2.3 * 8, 1.1 * 8))


def test_red_differentiates_a_sine():
    d = RobustExactDifferentiator(1.5)
    dt, worst = 1e-3, 0.0
    for k in range(20000):
        v = d(math.sin(k * dt), dt)
        if k * dt > 5:
            worst = max(worst, abs(v - math.cos(k * dt)))
    assert worst < 1e-2


def test_smooth_polynomial_reference_endpoints_and_derivatives():
    ref = Reference([{"kind": "poly", "p0": [0, 0, 0.05], "p1": [0, 0, 1.0], "duration": 10.0}])
    assert ref(0.0)["pos"][2] == pytest.approx(0.05)
    assert ref(10.0)["pos"][2] == pytest.approx(1.0)
    # β is not symmetric about s = ½: β(½) = 0.623046875 exactly (2^-5 · 19.9375)
    assert ref(5.0)["pos"][2] == pytest.approx(0.05 + 0.95 * 0.623046875, abs=1e-15)
    for t in (0.0, 10.0):
        s = ref(t)
        for key in ("vel", "acc", "jerk", "snap"):
            assert s[key][2] == pytest.approx(0.0, abs=1e-12)
    # analytic derivatives agree with finite differences in the middle
    h = 1e-5
    for key, lower in (("vel", "pos"), ("acc", "vel"), ("jerk", "acc"), ("snap", "jerk")):
        fd = (ref(3.0 + h)[lower][2] - ref(3.0 - h)[lower][2]) / (2 * h)
        assert ref(3.0)[key][2] == pytest.approx(fd, rel=1e-5)


def test_circle_sequence_and_lissajous():
    ref = Reference([{"kind": "hold", "p0": [0, 0, 1]},
                     {"kind": "circle", "t_begin": 20.0, "p0": [0, 0, 1], "radius": 0.5, "omega": 2 * math.pi / 10}])
    assert ref(19.999)["pos"] == pytest.approx([0, 0, 1])
    s = ref(22.5)
    assert s["pos"] == pytest.approx([0.0, 0.5, 1.0], abs=1e-12)
    assert s["acc"] == pytest.approx([0.0, -0.5 * (2 * math.pi / 10) ** 2, 0.0], abs=1e-12)
    lis = Reference([{"kind": "lissajous", "amp": [1, 1, 0.5], "freq": [0.3, 0.6, 0.3], "offset": [0, 0, 1]}])
    s = lis(2.0)
    assert s["pos"] == pytest.approx([math.sin(0.6), math.sin(1.2), 1 + 0.5 * math.sin(0.6)])
    assert s["vel"][1] == pytest.approx(0.6 * math.cos(1.2))


def test_plant_level_hover_and_gyroscopic_terms():
    plant = PaperPlant({"mass_kg": 1.0, "ixx": 0.0142, "iyy": 0.0142, "izz": 0.0071, "g": 9.81, "gyroscopic": 1})
    s = plant.step(0.0, [0, 0, 1] + [0] * 9, 9.81, [0, 0, 0], 0.01, "rk4")
    assert s[2] == pytest.approx(1.0, abs=1e-15) and s[8] == pytest.approx(0.0, abs=1e-15)
    # ξθ = φ̇ ψ̇ (Izz − Ixx)/Iyy
    xi = plant.xi(0.0, [0] * 9 + [2.0, 0.0, 3.0])
    assert xi[4] == pytest.approx(3.0 * 2.0 * (0.0071 - 0.0142) / 0.0142)
    assert xi[2] == pytest.approx(-9.81)


# ---------------------------------------------------------------- errors reach Python

@pytest.mark.parametrize("code", range(1, 11))
def test_every_core_status_code_becomes_a_clear_exception(code):
    with pytest.raises(CoreError) as ei:
        check(code, "doing X")
    msg = str(ei.value)
    assert msg.startswith("doing X: ") and "unknown status" not in msg and ei.value.code == code


def test_real_core_errors_raise_with_their_meaning():
    with pytest.raises(CoreError, match="order r must be 1, 2 or 3") as e:
        GPIO([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], 1e-3)
    assert e.value.code == lib.QA_ERR_ORDER
    with pytest.raises(CoreError, match="not Hurwitz"):
        GPIO([5.0, 1.0, 1.0], 1e-3)
    with pytest.raises(CoreError, match="NaN or infinite"):
        GPIO([1.0, float("nan"), 1.0], 1e-3)
    with pytest.raises(CoreError, match="time step must be positive"):
        GPIO([1.0, 3.0, 2.0], 0.0)
    with pytest.raises(CoreError, match="out of its allowed range"):
        AdrcZ(mass_kg=-1.0, k0z=9.0, k1z=6.0)
    with pytest.raises(ConfigError, match="method must be one of"):
        GPIO([1.0, 3.0, 2.0], 1e-3, "trapezoid")
    with pytest.raises(CoreError, match="unknown method or kind"):
        Reference([{"kind": 9}])


def test_capacity_error_from_a_too_small_buffer():
    import sys
    sys.path.insert(0, "tests")
    from paper_config import paper_sim_config

    from quadadrc.core import new_sim_config
    cfg = new_sim_config(paper_sim_config(duration_s=0.01))
    buf = np.empty((lib.QA_SIG_COUNT, 2))
    summary = ffi.new("qa_sim_summary *")
    with pytest.raises(CoreError, match="buffer too small"):
        check(lib.qa_sim_run(cfg, ffi.cast("qa_real *", buf.ctypes.data), 2, summary), "run")
    with pytest.raises(ConfigError, match="unknown field 'plant.mas'"):
        simulate(paper_sim_config(plant={"mas": 1.0}))
