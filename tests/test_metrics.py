"""Receding-horizon RMS (eqs. 33–34) and the high-frequency measures against closed forms."""
import time

import numpy as np
import pytest

from quadadrc.metrics import (controller_indices, hf_power_fraction, rms, rms_window, sample_time, settle_time,
                              squared_norm, total_variation_rate)

H = 1e-3
T = np.arange(0.0, 10.0 + H / 2, H)


@pytest.mark.parametrize("amp, freq_hz", [(1.0, 2.0), (0.3, 5.0), (2.5, 1.0)])
def test_sinusoid_index_is_amplitude_over_sqrt2(amp, freq_hz):
    # Given a sinusoid whose period divides the window T = 1 s
    s = amp * np.sin(2 * np.pi * freq_hz * T + 0.4)
    # When the receding-horizon RMS is taken
    r = rms_window(T, s, 1.0)
    # Then it is A/√2 wherever it is defined, and undefined before t = T
    defined = T >= 1.0 - 1e-12
    assert np.all(np.isnan(r[~defined]))
    np.testing.assert_allclose(r[defined], amp / np.sqrt(2), rtol=1e-9)


def test_constant_index_is_its_magnitude():
    r = rms_window(T, np.full_like(T, -0.7), 1.0)
    np.testing.assert_allclose(r[T >= 1.0], 0.7, rtol=1e-12)


def test_step_index_grows_as_square_root_of_time_inside_window():
    # Given a step of height A at t0 (on the sample grid)
    amp, t0 = 2.0, 3.0
    s = np.where(T >= t0 - 1e-12, amp, 0.0)
    r = rms_window(T, s, 1.0)
    # Then RMS(t_k) = A sqrt((t_k − t0 + h)/T), clipped to [0, A]: the samples t0 … t_k in the
    # window (counted on the sample grid: k − j + 1 of N = T/h)
    k, j, n = np.arange(T.size), int(round(t0 / H)), int(round(1.0 / H))
    expected = amp * np.sqrt(np.clip((k - j + 1) / n, 0.0, 1.0))
    ok = T >= 1.0
    np.testing.assert_allclose(r[ok], expected[ok], atol=1e-9)
    assert r[np.searchsorted(T, 2.5)] == 0.0
    np.testing.assert_allclose(r[np.searchsorted(T, 5.0)], amp)


def test_vector_signal_uses_the_norm():
    # three phases 120° apart: ‖s‖² = 1.5 A² at every instant
    amp = 0.8
    s = np.column_stack([amp * np.sin(2 * np.pi * 0.7 * T + k * 2 * np.pi / 3) for k in range(3)])
    np.testing.assert_allclose(squared_norm(s), 1.5 * amp**2, rtol=1e-12)
    np.testing.assert_allclose(rms_window(T, s, 1.0)[T >= 1.0], amp * np.sqrt(1.5), rtol=1e-9)


def test_window_longer_than_the_run_is_all_nan():
    assert np.all(np.isnan(rms_window(T[:100], np.ones(100), 1.0)))


def test_linear_time_on_a_million_samples():
    t = np.arange(1_000_000) * H
    start = time.perf_counter()
    rms_window(t, np.sin(t), 1.0)
    assert time.perf_counter() - start < 1.0


def test_non_uniform_samples_are_refused():
    t = np.array([0.0, 0.1, 0.3, 0.4])
    with pytest.raises(ValueError, match="uniform"):
        sample_time(t)


def test_whole_run_rms_and_window_from():
    s = np.where(T < 5.0, 10.0, 1.0)
    assert rms(s, T, t_from=5.0) == pytest.approx(1.0)
    assert rms(np.full(10, 3.0)) == pytest.approx(3.0)


def test_hf_fraction_splits_power_at_the_cutoff():
    t = T[:-1]                                   # 10 s exactly: whole periods, no leakage
    low, high = np.sin(2 * np.pi * 1.0 * t), np.sin(2 * np.pi * 50.0 * t)
    assert hf_power_fraction(9.81 + low, H, 5.0) == pytest.approx(0.0, abs=1e-12)
    assert hf_power_fraction(9.81 + low + high, H, 5.0) == pytest.approx(0.5, rel=1e-9)
    assert hf_power_fraction(np.column_stack([low, 3 * high]), H, 5.0) == pytest.approx(0.9, rel=1e-9)
    assert hf_power_fraction(np.full(100, 2.0), H, 5.0) == 0.0


def test_total_variation_rate_of_a_sinusoid_is_4_a_f():
    amp, f = 0.5, 2.0
    assert total_variation_rate(amp * np.sin(2 * np.pi * f * T), T) == pytest.approx(4 * amp * f, rel=1e-4)


def test_settle_time_is_when_the_index_stays_below_the_fraction():
    t = np.arange(0.0, 10.0, 0.1)
    index = np.where(t < 1.0, np.nan, np.exp(-(t - 1.0)))
    assert settle_time(t, index, 0.05) == pytest.approx(1.0 + np.log(20.0), abs=0.1)
    assert np.isnan(settle_time(t, np.where(t < 1, np.nan, 1.0), 0.05))


# --------------------------------------------------------------------------- a run that diverged

def _run(n, h=1e-3):
    """Signals of a tracking run (the names controller_indices reads), n samples."""
    t = np.arange(n) * h
    sig = {"t_s": t, "thrust_n": 9.81 + 0.1 * np.sin(t)}
    for k in ("x_m", "y_m", "z_m", "psi_rad", "theta_rad", "phi_rad", "tau_psi_radps2", "tau_theta_radps2",
              "tau_phi_radps2", "xi_x_hat_mps2", "xi_y_hat_mps2", "xi_z_hat_mps2"):
        sig[k] = 0.01 * np.cos(t)
    for k in ("x_ref_m", "y_ref_m", "z_ref_m", "psi_ref_rad", "theta_ref_rad", "phi_ref_rad"):
        sig[k] = np.zeros(n)
    return sig


@pytest.mark.parametrize("n", [0, 1])
def test_fewer_than_two_samples_give_nan_indices_and_a_note(n):
    series, scalars = controller_indices(_run(n), 1.0, 0.5, 5.0, 0.05)
    full_series, full_scalars = controller_indices(_run(3000), 1.0, 0.5, 5.0, 0.05)
    assert set(series) == set(full_series) and set(full_scalars) <= set(scalars)
    assert all(v.shape == (n,) for v in series.values())
    assert all(np.isnan(v) for k, v in scalars.items() if k != "index_notes")
    assert any("no index" in note for note in scalars["index_notes"])


def test_non_finite_samples_cut_the_indices_at_the_divergence():
    sig = _run(3000)
    sig["z_m"][2000:] = np.inf
    sig["thrust_n"][2500:] = np.nan
    series, scalars = controller_indices(sig, 1.0, 0.5, 5.0, 0.05)
    assert scalars["finite_until_s"] == pytest.approx(2.0)
    assert "t = 2 s" in scalars["index_notes"][0]
    r = series["rms_position_error_m"]
    assert np.isfinite(r[1000:2000]).all() and np.isnan(r[2000:]).all()
    assert np.isfinite(scalars["thrust_rms_n" if "thrust_rms_n" in scalars else "thrust_tv_n_per_s"])
    assert 0.0 <= scalars["thrust_hf_fraction"] <= 1.0


def test_observer_estimates_that_are_nan_by_design_are_not_a_divergence():
    sig = _run(2000)
    for k in ("xi_x_hat_mps2", "xi_y_hat_mps2", "xi_z_hat_mps2"):    # CT and PID have no observer
        sig[k] = np.full(2000, np.nan)
    _, scalars = controller_indices(sig, 1.0, 0.5, 5.0, 0.05)
    assert "finite_until_s" not in scalars and "index_notes" not in scalars
    assert np.isfinite(scalars["thrust_tv_n_per_s"]) and np.isnan(scalars["xi_x_hat_rms_mps2"])


def test_empty_steady_window_and_window_longer_than_the_run_give_nan():
    # transient beyond the last sample: the steady measures have no sample
    _, scalars = controller_indices(_run(500), 1.0, 5.0, 5.0, 0.05)
    for k in ("thrust_hf_fraction", "thrust_tv_n_per_s", "aux_controls_rms_rad", "torque_hf_fraction"):
        assert np.isnan(scalars[k]), k
    series, scalars = controller_indices(_run(500), 1.0, 0.0, 5.0, 0.05)
    assert all(np.isnan(v).all() for v in series.values())
    assert "not shorter than the finite part" in scalars["index_notes"][0]
    series, scalars = controller_indices(_run(500), 1e-6, 0.0, 5.0, 0.05)
    assert all(np.isnan(v).all() for v in series.values()) and "shorter than one sample" in scalars["index_notes"][0]


def test_short_signals_give_nan_not_errors():
    assert np.isnan(hf_power_fraction(np.array([1.0]), H, 5.0))
    assert np.isnan(hf_power_fraction(np.array([1.0, np.nan, 2.0]), H, 5.0))
    assert np.isnan(total_variation_rate(np.array([]), np.array([])))
    assert np.isnan(total_variation_rate(np.array([1.0]), np.array([0.0])))
