"""Know the inner loop (quadadrc.identify): the first-order-plus-delay fit recovers known
systems, the core's Betaflight-like loop is fitted within its own measured numbers, and the
fit works from an in-silico flight, an excitation flight and a flight log written by the
runtime's writer; the snippet is a valid [inner_loop_model] table."""
from __future__ import annotations

import copy
import io
import math
import tomllib

import numpy as np
import pytest

from quadadrc import core, identify
from quadadrc.config.flight import flight_config
from quadadrc.config.inner import InnerLoopModelSpec
from quadadrc.config.scenario import load_scenario
from quadadrc.flight import simulate_flight
from quadadrc.runtime.flightlog import FlightLogWriter
from quadadrc.runtime.loop import RUNTIME_FIELDS
from quadadrc.runtime.safety import STATE_CODES
from quadadrc.runtime.types import FlightState

TS = 0.005


def _prbs(n: int, hold: int, amp: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.repeat(rng.choice([-amp, amp], size=n // hold + 1), hold)[:n]


@pytest.fixture(scope="module")
def paper_cfg() -> dict:
    return flight_config(load_scenario("scenarios/paper-flight.toml"), wind=False)


# --------------------------------------------------------------------------- synthetic

@pytest.mark.parametrize("tau,delay", [(0.05, 0.0312), (0.17, 0.0225), (0.02, 0.0713)])
def test_fit_recovers_a_first_order_plus_delay_system(tau, delay):
    """Given a first-order lag with a non-integer (in samples) delay driven by held random
    steps and 0.06° of measurement noise, the fit recovers T within 0.5 ms and τ within 3 %,
    with K = 1 within 1 % and a VAF above 99 %."""
    t = np.arange(0.0, 20.0, TS)
    u = _prbs(t.size, 40, 0.05, seed=1)
    rng = np.random.default_rng(2)
    y = identify.first_order_delay_response(t, u, tau, delay, t) + 0.01 + rng.normal(0.0, 1e-3, t.size)
    fit = identify.fit_first_order_delay(t, u, t, y)
    assert fit.delay_s == pytest.approx(delay, abs=5e-4)
    assert fit.tau_s == pytest.approx(tau, rel=0.03)
    assert fit.gain == pytest.approx(1.0, abs=0.01)
    assert fit.offset_rad == pytest.approx(0.01, abs=1e-3)
    assert fit.vaf_pct > 99.0
    assert fit.residual_rms_rad == pytest.approx(1e-3, rel=0.1)


def test_response_is_exact_for_a_step():
    """A unit step at t = 0.5 s gives 1 − e^(−(t − 0.5 − T)/τ) after 0.5 s + T, 0 before
    (the lag starts at rest at the first input)."""
    t = np.linspace(0.0, 1.0, 101)
    y = identify.first_order_delay_response([0.0, 0.5], [0.0, 1.0], 0.1, 0.03, t)
    after = t >= 0.53
    assert np.allclose(y[after], 1.0 - np.exp(-(t[after] - 0.53) / 0.1))
    assert np.all(y[t < 0.53] == 0.0)


def test_a_setpoint_that_does_not_move_is_refused():
    t = np.arange(0.0, 2.0, TS)
    with pytest.raises(ValueError, match="does not move"):
        identify.fit_first_order_delay(t, np.zeros_like(t), t, np.zeros_like(t))


# --------------------------------------------------------------------------- the known answer

def _doublets(amp: float):
    def ref(t: float) -> tuple[float, float]:
        p = amp if 0.5 <= t < 1.5 else -amp if 1.5 <= t < 2.5 else 0.0
        r = amp if 3.0 <= t < 4.0 else -amp if 4.0 <= t < 5.0 else 0.0
        return r, p
    return ref


@pytest.fixture(scope="module")
def bf_fit(paper_cfg):
    d = identify.betaflight_like_response(_doublets(math.radians(3.0)), 6.0, flight_config=paper_cfg)
    return identify.identify_signals(d["t_ref_s"], d["pitch_ref_rad"], d["roll_ref_rad"], d["t_s"],
                                     d["pitch_rad"], d["roll_rad"])


def test_betaflight_like_loop_fits_its_own_step_and_sine_responses(paper_cfg, bf_fit):
    """The fit of the core's Betaflight-like loop (3° doublets) against the loop's own
    measured numbers: (i) the phase of a 2° sine at 2, 4.8 and 6 rad/s (the band of the
    outer loop's crossover, 4.8 rad/s for the paper's gains) is the model's within 3°, the
    amplitude within 3 %; (ii) a 2° pitch step reaches 63 % within 25 ms of T + τ (the
    loop's step is S-shaped, faster in the middle and with a slow I-term tail: first order
    plus delay is exact in the crossover band, not everywhere). Its numbers: τ ≈ 173 ms,
    T ≈ 21 ms (Betaflight's angle_p_gain 50 makes a 5 /s angle loop)."""
    fit = bf_fit.pitch
    assert fit.vaf_pct > 99.5
    assert 0.15 < fit.tau_s < 0.20 and 0.015 < fit.delay_s < 0.03
    assert bf_fit.roll.tau_s == pytest.approx(fit.tau_s, rel=0.05)
    amp = math.radians(2.0)
    d = identify.betaflight_like_response(lambda t: (0.0, amp if t >= 0.2 else 0.0), 2.0, flight_config=paper_cfg)
    t, p = d["t_s"] - 0.2, d["pitch_rad"] / amp
    t63 = t[np.argmax((t > 0) & (p >= 1 - math.exp(-1)))]
    assert t63 == pytest.approx(fit.delay_s + fit.tau_s, abs=0.025)
    for w in (2.0, 4.8, 6.0):
        d = identify.betaflight_like_response(lambda t: (0.0, amp * math.sin(w * t)), 4 * 2 * math.pi / w + 1.0,
                                              flight_config=paper_cfg)
        t, p = d["t_s"], d["pitch_rad"]
        late = t > 2 * math.pi / w                         # after a period of transient
        basis = np.column_stack([np.sin(w * t[late]), np.cos(w * t[late]), np.ones(late.sum())])
        (s, c, _), *_ = np.linalg.lstsq(basis, p[late], rcond=None)
        measured = complex(s, c) / amp                     # y = Im(G e^{jωt}): G = s + j c
        model = fit.gain * np.exp(-1j * w * fit.delay_s) / (1j * w * fit.tau_s + 1)
        assert abs(measured) == pytest.approx(abs(model), rel=0.03)
        assert math.degrees(np.angle(measured / model)) == pytest.approx(0.0, abs=3.0)


def test_in_silico_flight_gives_the_loop_plus_the_link(paper_cfg, bf_fit):
    """From scenarios/paper-flight.toml's flight (θ* → true θ): τ as the Betaflight-like
    loop's within 5 %, T = its T plus the link's mean latency (12 ms + U[0, 6) ms) within
    6 ms; latency = the motion capture's 5 ms."""
    ident = identify.identify_flight_sim(simulate_flight(copy.deepcopy(paper_cfg)))
    link = paper_cfg["link"]["latency_s"] + paper_cfg["link"]["jitter_s"] / 2
    for fl, bf in ((ident.pitch, bf_fit.pitch), (ident.roll, bf_fit.roll)):
        assert fl.vaf_pct > 99.0
        assert fl.tau_s == pytest.approx(bf.tau_s, rel=0.05)
        assert fl.delay_s == pytest.approx(bf.delay_s + link, abs=0.006)
    assert ident.latency_s == pytest.approx(paper_cfg["mocap"]["latency_s"], abs=5e-4)


def test_excitation_flight_identifies_the_loop(paper_cfg):
    """The excitation plan flies in silico with the paper's gains (stepped sines: the
    commanded tilt below 10°, within 0.25 m of the hover point) and gives the same model as
    the paper's whole flight."""
    segs = identify.excitation_reference((0.0, 0.0, 1.0))
    assert len(segs) <= 8
    core.Reference(segs)                                   # valid for the core
    cfg = copy.deepcopy(paper_cfg)
    cfg["reference"] = segs
    end = segs[-1]["t_begin"] + segs[-1]["duration"]
    cfg["duration_s"] = round(end / TS) * TS
    res = simulate_flight(cfg)
    t = res["t_s"]
    shaking = (t > segs[2]["t_begin"]) & (t < segs[-2]["t_begin"])
    assert np.max(np.abs(res["theta_ref_rad"][shaking])) < math.radians(10)
    assert np.max(np.hypot(res["x_m"][shaking], res["y_m"][shaking])) < 0.25
    ident = identify.identify_flight_sim(res)
    assert ident.pitch.vaf_pct > 98 and ident.roll.vaf_pct > 98
    assert ident.tau_s == pytest.approx(0.171, rel=0.06)
    assert ident.delay_s == pytest.approx(0.0315, abs=0.004)
    toml = identify.excitation_toml(segs)
    from quadadrc.config.reference import ReferenceSpec

    ReferenceSpec.model_validate(tomllib.loads(toml)["reference"])


# --------------------------------------------------------------------------- a flight log

def _write_log(path, tau, delay, transport, to_loop, clock_offset=0.0, seed=3):
    """A log as the runtime writes it: setpoints sent at t + compute, attitude captured
    `transport` (a number or one per row) before it is received, received `to_loop` before
    the setpoint is written."""
    n = 3000
    t = 100.0 + np.arange(n) * TS
    compute = 0.0005
    t_sent = t + compute
    pitch_ref = _prbs(n, 30, math.radians(3), seed)
    roll_ref = _prbs(n, 50, math.radians(3), seed + 1)
    recv = t + compute - to_loop                         # latency_s = sent − received
    capture = recv - transport
    pitch = identify.first_order_delay_response(t_sent, pitch_ref, tau, delay, capture)
    roll = identify.first_order_delay_response(t_sent, roll_ref, tau, delay, capture)
    flying = float(STATE_CODES[FlightState.FLYING])
    with FlightLogWriter(path, RUNTIME_FIELDS, config={"outer_params": None}, clock=lambda: 0.0) as w:
        for k in range(n):
            row = {name: math.nan for name in w.field_names[1:]} if hasattr(w, "field_names") else {}
            row.update(t_s=t[k], pose_t_s=recv[k], pose_fresh=1.0, pose_accepted=1.0, pose_source_t_s=capture[k]
                       + clock_offset, pose_theta_rad=pitch[k], pose_phi_rad=roll[k], setpoint_pitch_rad=pitch_ref[k],
                       setpoint_roll_rad=roll_ref[k], latency_s=t_sent[k] - recv[k], compute_s=compute,
                       state_code=flying if k >= 100 else 0.0, use_controller=1.0 if k >= 100 else 0.0)
            w.append_named(row)


@pytest.mark.parametrize("same_clock", [True, False])
def test_flight_log_fit_and_latency(tmp_path, same_clock):
    """Given a log written by FlightLogWriter with τ = 60 ms, T = 25 ms, 3 ms capture →
    receipt and 2 ms receipt → setpoint: on the loop's clock the fit gives T and a latency
    of 5 ms; with the source on another clock, T includes the transport (28 ms) and the
    latency is 2 ms: their sum is the same."""
    p = tmp_path / "flight.qalog"
    _write_log(p, 0.06, 0.025, 0.003, 0.002, clock_offset=0.0 if same_clock else 5000.0)
    ident = identify.identify_flight_log(p)
    T, lat = (0.025, 0.005) if same_clock else (0.028, 0.002)
    for fit in (ident.pitch, ident.roll):
        assert fit.tau_s == pytest.approx(0.06, rel=0.03)
        assert fit.delay_s == pytest.approx(T, abs=5e-4)
        assert fit.vaf_pct > 99.9
    assert ident.latency_s == pytest.approx(lat, abs=1e-6)
    assert ident.delay_s + ident.latency_s == pytest.approx(0.030, abs=5e-4)
    table = tomllib.loads(ident.toml())["inner_loop_model"]
    spec = InnerLoopModelSpec.model_validate(table)
    assert spec.tau_s == pytest.approx(0.06, rel=0.03) and spec.latency_s == pytest.approx(lat, abs=1e-4)


def test_identify_command_prints_the_snippet(tmp_path, capsys):
    p = tmp_path / "flight.qalog"
    _write_log(p, 0.06, 0.025, 0.003, 0.002)
    from quadadrc.cli import main

    assert main(["identify", str(p)]) == 0
    out = capsys.readouterr().out
    assert "[inner_loop_model]" in out and "VAF" in out
    InnerLoopModelSpec.model_validate(tomllib.loads(out)["inner_loop_model"])
    assert main(["identify", str(tmp_path / "missing.qalog")]) == 2
    buf = io.StringIO()
    assert identify.run_identify(None, plan=True, out=buf) == 0 and "[[reference.segments]]" in buf.getvalue()


def test_inner_loop_model_spec_is_strict():
    from pydantic import ValidationError

    InnerLoopModelSpec(tau_s=0.17, delay_s=0.03)
    with pytest.raises(ValidationError):
        InnerLoopModelSpec(tau_s=-0.1, delay_s=0.03)
    with pytest.raises(ValidationError):
        InnerLoopModelSpec(tau_s=0.1, delay_s=0.03, gain=1.0)
    with pytest.raises(ValidationError):
        InnerLoopModelSpec(tau_s="0.1", delay_s=0.03)
    with pytest.raises(ValidationError):
        InnerLoopModelSpec(tau_s=0.1, delay_s=0.03, required_margin_s=0.05, warn_margin_s=0.02)


# --------------------------------------------------------------------------- the pose jitter

def test_latency_jitter_is_the_band_about_the_median_holding_p1_to_p99():
    """Uniform ages 30 ± 5 ms: p1, p99 = 30 ∓ 4.9 ms, jitter_s = 9.8 ms; exponential ages
    (20 ms + Exp(2 ms), a long tail): the band is set by the tail, jitter_s =
    2 (p99 − median) = 4 ms · ln(100/2) = 15.6 ms; a constant age has none."""
    rng = np.random.default_rng(5)
    jit, p1, p99 = identify.latency_jitter(0.030 + rng.uniform(-0.005, 0.005, 200_000))
    assert jit == pytest.approx(0.0098, abs=1e-4)
    assert p1 == pytest.approx(0.0251, abs=1e-4) and p99 == pytest.approx(0.0349, abs=1e-4)
    jit, _, _ = identify.latency_jitter(0.020 + rng.exponential(0.002, 200_000))
    assert jit == pytest.approx(0.004 * math.log(50.0), rel=0.02)
    assert identify.latency_jitter(np.full(100, 0.005))[0] == 0.0
    with pytest.raises(ValueError):
        identify.latency_jitter([math.nan])


def test_flight_log_jitter_is_measured_and_printed(tmp_path, capsys):
    """A log whose capture → receipt time is 3 ms + U[0, 6) ms (receipt → setpoint 2 ms):
    the pose ages are 5–11 ms, median 8 ms; identify gives latency_s = 8 ms and jitter_s =
    2 · 0.49 · 6 ms = 5.9 ms, exactly latency_jitter of the ages written; the snippet
    carries jitter_s and loads as [inner_loop_model] (and the fit is unchanged)."""
    rng = np.random.default_rng(11)
    transport = 0.003 + rng.uniform(0.0, 0.006, 3000)
    p = tmp_path / "flight.qalog"
    _write_log(p, 0.06, 0.025, transport, 0.002)
    ident = identify.identify_flight_log(p)
    ages = 0.002 + transport[100:]                        # the rows flown (state FLYING from row 100)
    assert ident.latency_s == pytest.approx(float(np.median(ages)), abs=1e-6)
    assert ident.latency_s == pytest.approx(0.008, abs=2e-4)
    assert ident.jitter_s == pytest.approx(identify.latency_jitter(ages)[0], abs=1e-6)
    assert ident.jitter_s == pytest.approx(0.0059, abs=2e-4)
    assert ident.latency_p1_s < ident.latency_s < ident.latency_p99_s
    assert ident.pitch.delay_s == pytest.approx(0.025, abs=5e-4) and ident.pitch.vaf_pct > 99.9
    spec = InnerLoopModelSpec.model_validate(tomllib.loads(ident.toml())["inner_loop_model"])
    assert spec.jitter_s == pytest.approx(ident.jitter_s, abs=1e-4)
    assert ident.to_dict()["jitter_s"] == ident.jitter_s
    from quadadrc.cli import main

    assert main(["identify", str(p)]) == 0
    out = capsys.readouterr().out
    assert f"jitter_s = {ident.jitter_s:.4f}" in out and "p1 " in out and "p99 " in out
