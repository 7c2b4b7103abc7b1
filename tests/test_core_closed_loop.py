"""The paper's closed loop (§7 numbers) through the C stepper."""
import math

import numpy as np
import pytest

from paper_config import paper_sim_config
from quadadrc.core import simulate, simulate_batch


def _with(cfg, **parts):
    """cfg with some fields of its sub-tables replaced (deep: nested tables merge)."""
    for key, fields in parts.items():
        cfg[key] = _merged(cfg[key], fields)
    return cfg


def _merged(base, over):
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _window(res, t0, t1):
    return (res.t >= t0) & (res.t <= t1)


def _pos_err(res):
    return np.sqrt(sum((res[f"{a}_m"] - res[f"{a}_ref_m"]) ** 2 for a in "xyz"))


@pytest.fixture(scope="module")
def adrc():
    return simulate(paper_sim_config("adrc", "adrc"))


def test_adrc_tracks_lissajous_below_1cm(adrc):
    w = _window(adrc, 20, 40)
    rms = float(np.sqrt(np.mean(_pos_err(adrc)[w] ** 2)))
    assert rms < 0.01
    assert adrc.summary["steps"] == 40000 and not adrc.summary["diverged"]
    assert adrc.summary["thrust_saturated_steps"] == 0


def test_z_disturbance_estimate_settles_near_minus_g(adrc):
    w = _window(adrc, 20, 40)
    target = -9.81 + float(np.mean(adrc["xi_z_mps2"][w] + 9.81))  # −g plus the mean of d_z
    assert float(np.mean(adrc["xi_z_hat_mps2"][w])) == pytest.approx(target, rel=0.02)
    # and it follows the time-varying ξz itself, not only its mean
    assert float(np.max(np.abs(adrc["xi_z_hat_mps2"][w] - adrc["xi_z_mps2"][w]))) < 0.05


def test_observers_reconstruct_velocity(adrc):
    w = _window(adrc, 5, 40)
    for a in "xyz":
        assert float(np.max(np.abs(adrc[f"v{a}_hat_mps"][w] - adrc[f"v{a}_mps"][w]))) < 0.02


def test_signals_are_finite_and_controller_outputs_never_nan(adrc):
    for name in ("thrust_n", "tau_psi_radps2", "tau_theta_radps2", "tau_phi_radps2", "theta_ref_rad", "phi_ref_rad"):
        assert np.all(np.isfinite(adrc[name])), name


@pytest.mark.parametrize("rate_source", ["true", "red"])
def test_continuous_twisting_converges(rate_source):
    res = simulate(paper_sim_config("ct", "ct", ct_rate_source=rate_source), log=False)
    s = res.summary
    assert not s["diverged"]
    assert s["position_error_rms_m"] < 0.02
    assert s["max_position_error_m"] < 0.05


def test_pid_baseline_converges():
    s = simulate(paper_sim_config("pid", "pid"), log=False).summary
    assert not s["diverged"] and s["position_error_rms_m"] < 0.1


def test_time_varying_yaw_adrc_only():
    res = simulate(paper_sim_config("adrc", "adrc", reference=[{
        "kind": "lissajous", "amp": [1.0, 1.0, 0.5], "freq": [0.3, 0.6, 0.3], "offset": [0.0, 0.0, 1.0],
        "yaw_amp": 0.8, "yaw_freq": 0.2}]))
    w = _window(res, 20, 40)
    assert float(np.sqrt(np.mean(_pos_err(res)[w] ** 2))) < 0.01
    assert float(np.max(np.abs(res["psi_rad"][w] - res["psi_ref_rad"][w]))) < 0.01


def test_plant_step_finer_than_controller_period_and_rk4():
    cfg = paper_sim_config(dt_s=2.5e-4, integrator="rk4")
    cfg["outer_loop"].update(period_s=1e-3, observer_method="zoh")
    res = simulate(cfg, log=False)
    assert res.summary["position_error_rms_m"] < 0.01 and res.summary["steps"] == 40000


def test_batch_equals_single_runs():
    cfgs = [_with(paper_sim_config(duration_s=5.0), plant={"mass_kg": m}) for m in (0.9, 1.0, 1.2)]
    batch = simulate_batch(cfgs, log=True)
    for cfg, b in zip(cfgs, batch):
        single = simulate(cfg)
        np.testing.assert_array_equal(b["x_m"], single["x_m"])
        assert b.summary == single.summary
    # a 20 % mass error is absorbed by the observer's disturbance estimate
    assert batch[2].summary["position_error_rms_m"] < 0.02


def test_logging_decimation():
    res = simulate(paper_sim_config(duration_s=1.0, log_every=10))
    assert len(res.t) == 101 and res.t[1] == pytest.approx(0.01)


def test_saturation_is_reported_and_respected():
    res = simulate(_with(paper_sim_config(duration_s=3.0), outer_loop={"z": {"thrust_max_n": 10.5}, "xy": {"angle_max_rad": 0.05}}))
    assert res.summary["thrust_saturated_steps"] > 0 and res.summary["angle_saturated_steps"] > 0
    assert np.all(res["thrust_n"] <= 10.5 + 1e-12)
    assert np.all(np.abs(res["theta_ref_rad"]) <= 0.05 + 1e-12)
    assert np.all(np.isfinite(res["x_m"]))


def test_divergence_is_reported_not_raised():
    # a wildly wrong model (10x mass) with the thrust limit forces a fall; the run ends cleanly
    res = simulate(_with(paper_sim_config(duration_s=2.0), plant={"mass_kg": 100.0}, outer_loop={"z": {"thrust_max_n": 20.0}}))
    assert res.summary["steps"] == 2000 and np.all(np.isfinite(res["z_m"]))
    assert res["z_m"][-1] < -10  # it fell: the numbers say so rather than hiding it


@pytest.mark.parametrize("duration_s", [3e6, 1e30])
def test_absurdly_long_runs_are_refused_without_overflow(duration_s):
    from quadadrc.core import CoreError
    with pytest.raises(CoreError, match="out of its allowed range"):
        simulate(paper_sim_config(duration_s=duration_s), log=False)
