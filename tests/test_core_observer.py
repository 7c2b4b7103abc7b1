"""GPIO observer through the binding: gains of eq. (10), discrete poles, reconstruction."""
import math

import numpy as np
import pytest

from quadadrc.core import GPIO, CoreError, gpio_gains_bandwidth, gpio_gains_hurwitz, is_hurwitz


def test_paper_gains_zeta4_wn35():
    lam = gpio_gains_hurwitz(1, 4.0, 35.0)  # p = ωn
    assert lam[2] == pytest.approx(315.0, abs=1e-9)
    assert lam[1] == pytest.approx(11025.0, abs=1e-9)
    assert lam[0] == pytest.approx(42875.0, abs=1e-9)


@pytest.mark.parametrize("r", [1, 2, 3])
def test_gains_have_the_designed_roots(r):
    lam = gpio_gains_hurwitz(r, 0.7, 20.0, 15.0)
    wd = 20.0 * np.sqrt(1 - 0.7**2)
    poles = np.r_[[-15.0] * r, -14.0 + 1j * wd, -14.0 - 1j * wd]
    np.testing.assert_allclose(np.r_[1.0, lam[::-1]], np.poly(poles).real, rtol=1e-12)
    assert is_hurwitz(lam)


def _designed_poles(lam):
    return np.roots(np.r_[1.0, lam[::-1]])


def _match(eig, target):
    """Pair each eigenvalue with its nearest target and return the largest distance."""
    eig, target = list(eig), list(target)
    worst = 0.0
    for t in target:
        i = int(np.argmin([abs(e - t) for e in eig]))
        worst = max(worst, abs(eig.pop(i) - t))
    return worst


@pytest.mark.parametrize("dt", [1e-3, 5e-3])
@pytest.mark.parametrize("method", ["zoh", "sampled"])
def test_zoh_error_transition_is_exp_of_designed_poles(dt, method):
    lam = gpio_gains_hurwitz(1, 4.0, 35.0)
    o = GPIO(lam, dt, method)
    eig = np.linalg.eigvals(o.transition)
    assert _match(eig, np.exp(_designed_poles(lam) * dt)) < 1e-9


@pytest.mark.parametrize("method,order", [("euler", 1), ("rk4", 4)])
def test_euler_rk4_poles_match_exp_to_their_order(method, order):
    lam = gpio_gains_hurwitz(1, 4.0, 35.0)
    s = _designed_poles(lam)
    errs = []
    for dt in (4e-4, 2e-4):
        eig = np.linalg.eigvals(GPIO(lam, dt, method).transition)
        # the Taylor polynomial of exp of the method's order, exactly
        taylor = sum((s * dt) ** k / math.factorial(k) for k in range(order + 1))
        assert _match(eig, taylor) < 1e-9
        errs.append(_match(eig, np.exp(s * dt)))
    # local error shrinks like dt^(order+1) when dt halves
    assert errs[0] / errs[1] == pytest.approx(2 ** (order + 1), rel=0.15)


def test_unstable_discretization_is_refused():
    lam = gpio_gains_hurwitz(1, 4.0, 35.0)  # fastest pole ≈ −275.5 rad/s
    with pytest.raises(CoreError, match="unstable at this sample time"):
        GPIO(lam, 0.008, "euler")  # 1 − 275.5·0.008 < −1
    GPIO(lam, 0.008, "zoh")  # exact discretization is stable at any dt


@pytest.mark.parametrize("method", ["euler", "rk4", "zoh", "sampled"])
def test_reconstructs_velocity_and_constant_disturbance_r1(method):
    o = GPIO(gpio_gains_hurwitz(1, 1.0, 30.0), 1e-3, method)
    dt, xi = 1e-3, -9.81
    worst_v = worst_d = 0.0
    for k in range(6000):
        t = k * dt
        y = 0.5 * np.sin(2 * t)          # ÿ = −2 sin 2t = u + ξ  with u = −2 sin 2t − ξ
        if t > 2:
            worst_v = max(worst_v, abs(o.state[1] - np.cos(2 * t)))
            worst_d = max(worst_d, abs(o.state[2] - xi))
        o.step(y, -2 * np.sin(2 * t) - xi)
    assert worst_v < 2e-3
    assert worst_d < 5e-2


@pytest.mark.parametrize("method", ["euler", "rk4", "zoh"])
def test_reconstructs_ramp_disturbance_r2(method):
    o = GPIO(gpio_gains_hurwitz(2, 1.0, 40.0), 1e-3, method)
    dt = 1e-3
    worst = np.zeros(3)
    for k in range(10000):
        t = k * dt
        xi = 0.5 + 0.2 * t
        if t > 2:
            worst = np.maximum(worst, np.abs(o.state[1:4] - [np.cos(t), xi, 0.2]))
        o.step(np.sin(t), -np.sin(t) - xi)
    assert worst[0] < 1e-3          # velocity
    assert worst[1] < 3e-2          # ramp disturbance ξ
    assert worst[2] < 0.3           # its slope (RK4/ZOH: sampled ripple of the held measurement)


def test_bandwidth_gains():
    np.testing.assert_allclose(gpio_gains_bandwidth(2, 10.0), [1e4, 4e3, 600.0, 40.0])
