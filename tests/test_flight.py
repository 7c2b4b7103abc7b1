"""The flight experiment in silico through the binding (quadadrc.flight): signals, the
fan's force, motion capture and link statistics, and the paper's flight (§8) without
wind, with the fan, and with 20 % mass error plus 30 ms link latency."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadadrc.core import ConfigError, CoreError
from quadadrc.flight import (
    FLIGHT_SIGNALS, FanWind, Link, MotionCapture, default_flight_config, new_flight_config,
    simulate_flight,
)

G = 9.81

# §8, every experiment number explicit
PAPER_REFERENCE = [
    dict(kind="poly", t_begin=0.0, duration=10.0, p0=[0, 0, 0.05], p1=[0, 0, 1.0]),
    dict(kind="hold", t_begin=10.0, p0=[0, 0, 1.0]),
    dict(kind="circle", t_begin=20.0, p0=[0, 0, 1.0], radius=0.5, omega=2 * math.pi / 10),
    dict(kind="hold", t_begin=30.0, p0=[0, 0, 1.0]),
    dict(kind="poly", t_begin=40.0, duration=10.0, p0=[0, 0, 1.0], p1=[0, 0, 0.05]),
]


def paper_config(**over) -> dict:
    cfg = dict(
        body=dict(mass_kg=0.45), pos0_m=[0, 0, 0.05], ground_enabled=1, ground_z_m=0.05,
        bf=dict(loop_hz=4000.0), duration_s=50.0, reference=PAPER_REFERENCE,
        outer_loop=dict(period_s=0.005, z=dict(mass_kg=0.45, k1z=6.0, k0z=9.0),
                        xy=dict(k1=[3.0, 3.0], k0=[2.25, 2.25]), observer_method="rk4",
                        obs=[dict(r=1, zeta=4.0, wn=35.0)] * 3, k_psi=1.0, yaw_rate_max=1.0),
        mocap=dict(rate_hz=200.0, latency_s=0.005, pos_noise_m=0.0005, ang_noise_rad=0.0035,
                   drop_prob=0.01, seed=11),
        link=dict(latency_s=0.012, jitter_s=0.006, loss_prob=0.015, seed=12),
    )
    for k, v in over.items():
        cfg[k] = dict(cfg[k], **v) if isinstance(v, dict) and isinstance(cfg.get(k), dict) else v
    return cfg


def window(res, t0, t1):
    t = res.t
    return (t >= t0) & (t < t1)


def pos_err(res):
    return np.sqrt(sum((res[f"{a}_m"] - res[f"{a}_ref_m"]) ** 2 for a in "xyz"))


@pytest.fixture(scope="module")
def no_wind():
    return simulate_flight(paper_config())


def test_signals_named_with_units():
    assert len(FLIGHT_SIGNALS) == len(set(FLIGHT_SIGNALS)) == 67
    for name in ("t_s", "thrust_n", "thrust_true_n", "xi_z_hat_mps2", "rc_throttle_sent_us",
                 "rc_throttle_recv_us", "motor_3", "wind_x_mps", "link_lost", "mocap_fresh", "pose_age_s"):
        assert name in FLIGHT_SIGNALS


def test_defaults_are_the_papers():
    d = default_flight_config()
    ol = d["outer_loop"]
    lam = ol["obs"][2]["lambda"]
    assert lam[:3] == pytest.approx([42875.0, 11025.0, 315.0])
    assert (ol["z"]["k1z"], ol["z"]["k0z"], ol["xy"]["k1"], ol["xy"]["k0"]) == (6.0, 9.0, [3.0, 3.0], [2.25, 2.25])
    assert ol["z"]["mass_kg"] == 0.45 and ol["period_s"] == 0.005 and d["pos0_m"][2] == 0.05
    assert (ol["estimator_form"], ol["observer_input"], ol["inner_lag_s"]) == (0, 0, 0.0)   # the paper's loop


@pytest.mark.parametrize("d, v", [(1, 4.5), (2, 3.4), (3, 2.5), (4, 1.7), (5, 1.0)])
def test_fan_force_is_half_rho_cda_v2(d, v):
    # drone at rest on the fan axis, only quadratic drag ½ρC_dA = ½·1.2·0.01
    w = FanWind()
    p = [-3.0 + d, 0.0, 1.0]
    assert w.speed(p)[0] == pytest.approx(v, abs=1e-12)
    f = w.force(p, body=dict(drag_lin=[0, 0, 0], drag_quad=[0.006, 0.006, 0.012]))[0]
    assert f == pytest.approx([0.5 * 1.2 * 0.01 * v * v, 0, 0], abs=1e-12)


def test_fan_cone_edge_is_continuous():
    w = FanWind()
    y = np.linspace(0, 2.0, 4001)
    v = w.speed(np.c_[np.zeros_like(y), y, np.ones_like(y)])  # d = 3 m, r = 1 m
    assert v[0] == pytest.approx(2.5) and v[-1] == 0
    assert np.all(np.diff(v) <= 1e-12) and np.max(np.abs(np.diff(v))) < 0.01


def test_mocap_latency_is_exact_samples():
    m = MotionCapture(dict(latency_s=0.015, pos_noise_m=0, ang_noise_rad=0, drop_prob=0))
    got = []
    for k in range(100):
        t = k / 200
        m.capture(t, [k, 0, 0], [0, 0, 0])
        fresh, f = m.read(t)
        got.append(f["index"])
    assert got[3:] == list(range(97)) and got[:3] == [-1] * 3


def test_mocap_drops_and_noise():
    m = MotionCapture(dict(latency_s=0, drop_prob=0.02, pos_noise_m=0.001, ang_noise_rad=0.004, seed=3))
    n, pos, errs, fresh = 20000, np.array([1.0, 2.0, 3.0]), [], 0
    for k in range(n):
        m.capture(k / 200, pos, [0, 0, 0])
        ok, f = m.read(k / 200)
        if ok:
            fresh += 1
            errs.append(f["pos_m"] - pos)
    rate = m.counts["dropped"] / n
    assert abs(rate - 0.02) < 4 * math.sqrt(0.02 * 0.98 / n)
    assert fresh == n - m.counts["dropped"]
    assert np.std(np.array(errs)) == pytest.approx(0.001, rel=0.05)


def test_link_latency_jitter_loss():
    link = Link(dict(latency_s=0.015, jitter_s=0.004, loss_prob=0.02, seed=4), initial=[1500, 1500, 1000, 1500])
    n, delays, last = 20000, [], -1
    assert link.poll(0.0)[1]["v"][2] == 1000
    for k in range(n):
        t = 0.02 * k
        link.send(t, [k, 0, 0, 0])
        for j in range(80):
            got, pk = link.poll(t + j / 4000)
            if got:
                assert pk["seq"] > last
                last = pk["seq"]
                delays.append(pk["t_arrive_s"] - pk["t_sent_s"])
    d = np.array(delays)
    assert d.mean() == pytest.approx(0.017, rel=0.01)
    assert d.std() == pytest.approx(0.004 / math.sqrt(12), rel=0.05)
    assert d.min() >= 0.015 - 1e-12 and d.max() < 0.019
    assert abs(link.counts["lost"] / n - 0.02) < 4 * math.sqrt(0.02 * 0.98 / n)


def test_no_wind_tracks_within_5cm(no_wind):
    r, e = no_wind, pos_err(no_wind)
    assert not r.summary["diverged"]
    assert e[window(r, 2, 20)].max() < 0.05          # after take-off
    assert e[window(r, 24, 30)].max() < 0.05         # after the circle-start transient
    assert e[window(r, 34, 50)].max() < 0.05
    assert r["xi_z_hat_mps2"][window(r, 12, 20)].mean() == pytest.approx(-G, abs=0.1)
    # hover trim in closed loop: the rotors carry m g
    assert r["thrust_true_n"][window(r, 19, 20)].mean() == pytest.approx(0.45 * G, rel=0.01)


def test_run_is_deterministic(no_wind):
    again = simulate_flight(paper_config())
    assert np.array_equal(again["x_m"], no_wind["x_m"])
    other = simulate_flight(paper_config(mocap=dict(seed=99)))
    assert not np.array_equal(other["x_m"], no_wind["x_m"])


def test_fan_disturbance_grows_nearest_the_fan():
    r = simulate_flight(paper_config(wind=dict(fan_enabled=1)))
    circ = window(r, 22, 30)
    xr, xi = r["x_ref_m"], r["xi_x_hat_mps2"]
    near, far = xi[circ & (xr < -0.45)].mean(), xi[circ & (xr > 0.45)].mean()
    assert near > far + 0.05
    assert r["wind_x_mps"][window(r, 15, 20)].mean() == pytest.approx(2.5, abs=0.01)
    assert pos_err(r)[window(r, 2, 20)].max() < 0.05


@pytest.mark.parametrize("ctrl_mass", [0.36, 0.54])
def test_mass_error_and_link_latency_stay_stable(ctrl_mass):
    r = simulate_flight(paper_config(outer_loop=dict(z=dict(mass_kg=ctrl_mass)), link=dict(latency_s=0.030)))
    s = r.summary
    assert not s["diverged"]
    assert pos_err(r)[window(r, 2, 20)].max() < 0.10
    assert s["max_position_error_m"] < 0.7
    assert s["longest_thrust_saturation_s"] < 0.25


def test_config_errors():
    with pytest.raises(ConfigError):
        new_flight_config(dict(no_such_field=1))
    with pytest.raises(ConfigError):
        new_flight_config(dict(body_method="leapfrog"))
    with pytest.raises(CoreError):
        simulate_flight(dict(outer_loop=dict(period_s=0.0051)))   # not a multiple of 1/4000
    with pytest.raises(CoreError):
        simulate_flight(dict(outer_loop=dict(z=dict(thrust_max_n=100.0))))  # beyond what the stick map can send


def test_flight_log_buffer_over_the_budget_is_refused_before_running():
    from quadadrc.core import BudgetError

    with pytest.raises(BudgetError, match="GiB.*duration_s.*log_every"):
        simulate_flight({"duration_s": 5.0}, memory_budget_gib=1e-5)
