"""The shared outer loop object used by the simulators and the real-time runtime."""
import math

import numpy as np
import pytest

from quadadrc.core import OuterLoop, Reference, gpio_gains_hurwitz


def params(**over):
    lam = list(gpio_gains_hurwitz(1, 4.0, 35.0))
    p = {"period_s": 0.005, "observer_method": "rk4", "obs": [{"r": 1, "lambda": lam}] * 3,
         "z": {"mass_kg": 0.45, "k0z": 9.0, "k1z": 6.0, "thrust_min_n": 0.0, "thrust_max_n": 15.0,
               "tilt_cos_min": 0.2},
         "xy": {"k0": [2.25, 2.25], "k1": [3.0, 3.0], "angle_max_rad": 0.5, "u_z_min": 1.0},
         "k_psi": 2.0, "yaw_rate_max": 3.0, "g": 9.81}
    p.update(over)
    return p


def test_hover_thrust_is_mg_and_heading_loop_is_proportional():
    loop = OuterLoop(params(), pos=(0, 0, 1))
    out = loop.step((0, 0, 1, 0.1, 0, 0), {"pos": (0, 0, 1), "vel": (0, 0, 0), "acc": (0, 0, 0), "yaw": 0.3})
    assert out.thrust_n == pytest.approx(0.45 * 9.81)
    assert out.yaw_rate_cmd == pytest.approx(2.0 * 0.2)
    assert out.xi_hat[2] == pytest.approx(-9.81)


def test_missing_measurement_predicts_without_correction():
    loop = OuterLoop(params(), pos=(0, 0, 1), vel=(0.5, 0, 0))
    ref = {"pos": (0, 0, 1), "vel": (0, 0, 0), "acc": (0, 0, 0)}
    loop.step((0, 0, 1, 0, 0, 0), ref, fresh=True)
    before = loop.step((5.0, 0, 1, 0, 0, 0), ref, fresh=False)   # a wild pose, but not fresh
    after = loop.step((5.0, 0, 1, 0, 0, 0), ref, fresh=False)
    # the x estimate moved by about v·Ts, not toward the ignored 5 m measurement
    assert abs(after.pos_hat[0] - before.pos_hat[0]) < 0.01


@pytest.mark.parametrize("method,bound", [("sampled", 1e-3), ("euler", 5e-3), ("rk4", 0.05)])
def test_closes_the_loop_on_double_integrators_with_unknown_disturbance(method, bound):
    """ẍ = u + ξ per axis with ξ = (0.3, −0.2, −9.81 + 0.5): the loop tracks a circle at
    Ts = 5 ms. RK4 (the paper's ode4) holds the measurement over the sample, which biases
    ξ̂ in proportion to the velocity: centimetres here; the sampled design is exact."""
    loop = OuterLoop(params(observer_method=method), pos=(0, 0, 1))
    ref = Reference([{"kind": "circle", "p0": [0, 0, 1], "radius": 0.5, "omega": 2 * math.pi / 10}])
    q = np.array([0.0, 0.0, 1.0]); v = np.zeros(3)
    xi = np.array([0.3, -0.2, -9.81 + 0.5])
    dt = 0.005
    worst = 0.0
    for k in range(4000):
        t = k * dt
        r = ref(t)
        out = loop.step((*q, 0.0, 0.0, 0.0), r)  # level attitude measured; u is applied directly
        if t > 10:
            worst = max(worst, float(np.linalg.norm(q - r["pos"])))
        acc = np.array(out.u) + xi
        q, v = q + dt * v + 0.5 * dt * dt * acc, v + dt * acc
    assert worst < bound
    if method != "rk4":
        np.testing.assert_allclose(out.xi_hat, xi, atol=0.02)


def test_latency_compensation_set_in_flight_is_bounded_and_refusals_keep_the_loop():
    from quadadrc.core import ConfigError, CoreError
    loop = OuterLoop(params(observer_method="sampled"), pos=(0, 0, 1))
    assert loop.delay_samples == 0
    loop.set_latency(0.030, 0.015)
    assert loop.delay_samples == 9                      # round(45 ms / 5 ms)
    with pytest.raises(ConfigError, match="beyond the 40 periods"):
        loop.set_latency(0.5)
    with pytest.raises(CoreError):
        loop.set_latency(float("nan"))
    with pytest.raises(CoreError):
        loop.set_latency(-0.01)
    assert loop.delay_samples == 9
    out = loop.step((0, 0, 1, 0, 0, 0), {"pos": (0, 0, 1), "vel": (0, 0, 0), "acc": (0, 0, 0)})
    assert np.isfinite(out.thrust_n) and abs(out.thrust_n - 0.45 * 9.81) < 1e-6   # hover: the history holds u_z = g
