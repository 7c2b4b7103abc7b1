"""Design with margin (quadadrc.margin): the linearized loop is the core's outer loop, the
delay margin of a known case matches its analytic value, and the margin tells the in-silico
flights that track from those that oscillate."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from quadadrc import core, margin
from quadadrc.config.flight import flight_config
from quadadrc.config.inner import InnerLoopModelSpec
from quadadrc.config.scenario import load_scenario
from quadadrc.flight import default_flight_config, simulate_flight
from quadadrc.identify import identify_flight_sim

G = 9.81
#: The attitude loop of scenarios/paper-flight.toml as identified from its flight
#: (tests/test_identify.py measures it: τ ≈ 171 ms, T ≈ 31.5 ms, latency 5 ms).
PAPER_MODEL = {"tau_s": 0.171, "delay_s": 0.0315}
PAPER_LATENCY_S = 0.005


# --------------------------------------------------------------------------- the linearization

def _outer(**kw) -> dict:
    p = default_flight_config()["outer_loop"]
    p["z"]["thrust_min_n"], p["z"]["thrust_max_n"] = 0.0, 20.0
    p.update(kw)
    return p


@pytest.mark.parametrize("form", ["predictor", "current"])
@pytest.mark.parametrize("obs_input", ["commanded", "attitude"])
@pytest.mark.parametrize("lag", [0.0, 0.1])
@pytest.mark.parametrize("pose_latency", [0.0, 0.015])
@pytest.mark.parametrize("method", ["rk4", "sampled"])
def test_linear_controller_is_the_cores_outer_loop(form, obs_input, lag, pose_latency, method):
    """Given an outer loop (every estimator form, observer input, inner-lag model and
    compensated delay), when the core's OuterLoop and controller_lti are fed the same small
    position and attitude sequences at hover, then u = g tan θ* agrees to rounding."""
    p = _outer(estimator_form=form, observer_input=obs_input, inner_lag_s=lag, pose_latency_s=pose_latency,
               input_latency_s=0.0, observer_method=method)
    loop = core.OuterLoop(p, pos=(0.0, 0.0, 1.0))
    ac, bc, cc, dc = margin.controller_lti(margin.axis_design(p, 0))
    rng = np.random.default_rng(7)
    y, a = 1e-3 * rng.standard_normal(200), 1e-3 * rng.standard_normal(200)
    ref = {"pos": (0, 0, 1), "vel": (0, 0, 0), "acc": (0, 0, 0), "yaw": 0.0, "yaw_rate": 0.0}
    xc = np.zeros(ac.shape[0])
    worst, scale = 0.0, 0.0
    for k in range(200):
        out = loop.step((y[k], 0.0, 1.0, 0.0, math.atan(a[k] / G), 0.0), ref)
        meas = np.array([y[k], a[k]])
        u_lin = float((cc @ xc + dc @ meas)[0])
        xc = ac @ xc + bc @ meas
        worst = max(worst, abs(G * math.tan(out.theta_ref) - u_lin))
        scale = max(scale, abs(u_lin))
    assert worst <= 1e-9 * max(scale, 1.0)


# --------------------------------------------------------------------------- a known case

def _pd(k0: float, k1: float, ts: float):
    """u = −k0 y − k1 (y − y[k−1]) / Ts as (Ac, Bc, Cc, Dc) from [y; a]: state y[k−1]."""
    return (np.array([[0.0]]), np.array([[1.0, 0.0]]), np.array([[k1 / ts]]),
            np.array([[-k0 - k1 / ts, 0.0]]))


@pytest.mark.parametrize("k0,k1,delay", [(25.0, 10.0, 0.0), (25.0, 10.0, 0.05), (100.0, 14.0, 0.01)])
def test_pd_on_a_double_integrator_has_the_analytic_delay_margin(k0, k1, delay):
    """Given a PD on ẍ = u (no inner lag) at Ts = 2 ms with a delay D, the delay margin
    is the continuous one, PM/ωc − D with ωc² = (k1² + √(k1⁴ + 4k0²))/2 and
    PM = atan(k1 ωc / k0), less what the sampling costs (ZOH Ts/2, backward difference
    ≈ Ts/2): within 1.5 Ts. The phase margin of the loop broken at the plant input agrees."""
    ts = 0.002
    wc = math.sqrt((k1 ** 2 + math.sqrt(k1 ** 4 + 4 * k0 ** 2)) / 2)
    pm = math.atan(k1 * wc / k0)
    expected = pm / wc - delay - ts
    rep = margin.delay_margin_lti(_pd(k0, k1, ts), ts, margin.InnerModel(0.0, delay))
    assert rep.stable
    assert rep.margin_s == pytest.approx(expected, abs=1.5 * ts)
    assert rep.critical_hz == pytest.approx(wc / (2 * math.pi), rel=0.02)


def test_margin_is_the_phase_margin_over_crossover_for_the_paper_loop():
    """The eigenvalue margin and PM/ωc of the loop broken at the plant input agree (one
    crossover), for the paper's flight loop."""
    p = flight_config(load_scenario("scenarios/paper-flight.toml"), wind=False)["outer_loop"]
    rep = margin.delay_margin(p, model=PAPER_MODEL, latency_s=PAPER_LATENCY_S)
    lm = margin.loop_margins(p, model=PAPER_MODEL, latency_s=PAPER_LATENCY_S)
    assert len(lm.crossovers_radps) == 1
    assert lm.delay_margin_s == pytest.approx(rep.margin_s, abs=0.002)
    assert rep.critical_hz == pytest.approx(lm.crossovers_radps[0] / (2 * math.pi), rel=0.05)


def test_extra_latency_uses_up_the_margin_one_for_one():
    """Adding pose latency reduces the margin by the same amount."""
    p = _outer()
    a = margin.delay_margin(p, model=PAPER_MODEL, latency_s=0.005)
    b = margin.delay_margin(p, model=PAPER_MODEL, latency_s=0.015)
    assert a.margin_s - b.margin_s == pytest.approx(0.010, abs=2e-4)


# --------------------------------------------------------------------------- the flights

def _variant(base: dict, wc: float, wo: float | None, mocap_latency_s: float | None = None,
             outer: dict | None = None) -> dict:
    cfg = copy.deepcopy(base)
    ol = cfg["outer_loop"]
    ol["xy"]["k1"], ol["xy"]["k0"] = [2 * wc] * 2, [wc * wc] * 2
    if wo is not None:
        lam = [float(v) for v in core.gpio_gains_bandwidth(1, wo)]
        ol["obs"][0] = {"r": 1, "lambda": lam}
        ol["obs"][1] = {"r": 1, "lambda": lam}
    if mocap_latency_s is not None:
        cfg["mocap"]["latency_s"] = mocap_latency_s
    ol.update(outer or {})
    cfg["duration_s"] = 20.0                         # rise and hover (§8 timeline)
    return cfg


def _hover_behaviour(cfg: dict) -> tuple[float, int]:
    """(std of θ* in hover, angle-saturated ticks) of the flight."""
    res = simulate_flight(cfg)
    t = res["t_s"]
    hover = (t > 12.0) & (t < 20.0)
    return float(np.std(res["theta_ref_rad"][hover])), int(res.summary["angle_saturated_steps"])


@pytest.fixture(scope="module")
def paper_flight() -> dict:
    return flight_config(load_scenario("scenarios/paper-flight.toml"), wind=False)


def test_the_model_is_identified_from_the_paper_flight(paper_flight):
    """The numbers the margin tests use are those of the paper's flight (within 5 %)."""
    cfg = copy.deepcopy(paper_flight)
    ident = identify_flight_sim(simulate_flight(cfg))
    assert ident.tau_s == pytest.approx(PAPER_MODEL["tau_s"], rel=0.05)
    assert ident.delay_s == pytest.approx(PAPER_MODEL["delay_s"], abs=0.003)
    assert ident.latency_s == pytest.approx(PAPER_LATENCY_S, abs=5e-4)


#: (ωc, observer bandwidth ωo or None for the paper's ζ = 4, ωn = 35, mocap latency or None
#: for the scenario's 5 ms, outer-loop fields changed)
LAG = {"inner_lag_s": 0.171}
#: The compensated cases fly the paper's RK4 observers: their Smith prediction is the
#: exactly sampled plant (qa_gpio_predict). It was the observers' own map ad + ld C, whose
#: velocity-to-position term is 0.45 Ts for RK4, and then both oscillated (margin < 0).
TRACKING = [(1.5, None, None, None), (1.5, None, None, LAG), (1.5, None, None, {"pose_latency_s": 0.005}),
            (1.5, None, None, {"pose_latency_s": 0.005, "input_latency_s": 0.0315}),
            (1.5, None, 0.030, {"pose_latency_s": 0.030, "input_latency_s": 0.015})]
OSCILLATING = [(2.5, None, None, None), (2.5, 20.0, None, None), (2.5, 30.0, None, None), (2.5, 40.0, None, None),
               (1.5, 20.0, None, None), (1.5, None, 0.06, None)]


@pytest.mark.parametrize("case", TRACKING + OSCILLATING, ids=str)
def test_margin_tells_tracking_flights_from_oscillating_ones(paper_flight, case):
    """Given scenarios/paper-flight.toml with the paper's gains or faster ones (ωc = 2.5,
    bandwidth observers 20–40 rad/s), 60 ms of pose latency, or the core's compensations
    (inner_lag_s, pose_latency_s, input_latency_s), when flown in silico, then the flights
    whose θ* oscillates in hover are exactly those the margin calls unstable, and the
    tracking ones keep at least the default required margin."""
    wc, wo, lat, outer = case
    cfg = _variant(paper_flight, wc, wo, lat, outer)
    spread, saturated = _hover_behaviour(cfg)
    latency = PAPER_LATENCY_S if lat is None else lat
    rep = margin.delay_margin(cfg["outer_loop"], model=PAPER_MODEL, latency_s=latency)
    problems, _ = margin.margin_checks(cfg["outer_loop"], PAPER_MODEL, latency)
    if case in TRACKING:
        assert spread < 0.02 and saturated == 0
        assert rep.stable and rep.margin_s >= margin.DEFAULT_REQUIRED_MARGIN_S
        assert problems == []
    else:
        assert spread > 0.03                        # θ* swings by ±2–20° (tracking: < 0.7°)
        assert not rep.stable and rep.margin_s < 0
        assert problems and "unstable" in problems[0]


# --------------------------------------------------------------------------- checks and gains

def test_margin_checks_give_problems_and_warnings_with_the_numbers():
    p = _outer()
    problems, warnings = margin.margin_checks(p, PAPER_MODEL, PAPER_LATENCY_S, required_margin_s=0.025)
    assert problems == [] and len(warnings) == 1              # 31 ms: above 25, below 2 × 25
    assert "31." in warnings[0] and "ms" in warnings[0] and "x-y" in warnings[0]
    problems, warnings = margin.margin_checks(p, PAPER_MODEL, PAPER_LATENCY_S, required_margin_s=0.040)
    assert len(problems) == 1 and "below the required 40 ms" in problems[0]
    assert margin.margin_checks(p, PAPER_MODEL, PAPER_LATENCY_S, required_margin_s=0.01) == ([], [])
    fast = _outer(xy={**p["xy"], "k0": [6.25, 6.25], "k1": [5.0, 5.0]})
    problems, _ = margin.margin_checks(fast, PAPER_MODEL, PAPER_LATENCY_S)
    assert "unstable" in problems[0] and "eigenvalue" in problems[0] and "Hz" in problems[0]
    # the same through the configuration table
    spec = InnerLoopModelSpec(tau_s=0.171, delay_s=0.0315, latency_s=0.005, required_margin_s=0.025)
    assert spec.checks(p)[0] == [] and len(spec.checks(p)[1]) == 1


def test_different_axes_are_reported_separately():
    p = _outer()
    p["xy"] = {**p["xy"], "k0": [2.25, 6.25], "k1": [3.0, 5.0]}
    problems, warnings = margin.margin_checks(p, PAPER_MODEL, PAPER_LATENCY_S)
    assert len(problems) == 1 and "the y loop is unstable" in problems[0]
    assert len(warnings) == 1 and "the x loop" in warnings[0]


def test_latency_compensation_is_part_of_the_design():
    """The core's Smith predictor (pose_latency_s, input_latency_s) is in the linear loop:
    compensating a 20 ms pose latency raises the margin from 16 to 30 ms, most of the way
    back to the 36 ms of the loop without that latency (a prediction by the exact plant
    cannot do better than no delay)."""
    none = margin.delay_margin(_outer(), model=PAPER_MODEL, latency_s=0.0)
    plain = margin.delay_margin(_outer(), model=PAPER_MODEL, latency_s=0.02)
    comp = margin.delay_margin(_outer(pose_latency_s=0.02), model=PAPER_MODEL, latency_s=0.02)
    assert margin.axis_design(_outer(pose_latency_s=0.02)).delay_samples == 4
    assert plain.stable and comp.margin_s > plain.margin_s + 0.010
    assert none.margin_s - 0.010 < comp.margin_s < none.margin_s


@pytest.mark.parametrize("ratio", [4.0, None])
def test_propose_gains_is_the_fastest_design_meeting_the_margin(paper_flight, ratio):
    p = paper_flight["outer_loop"]
    req = 0.025
    prop = margin.propose_gains(p, PAPER_MODEL, PAPER_LATENCY_S, req, observer_ratio=ratio)
    assert prop.report.stable and prop.report.margin_s >= req
    assert prop.k1xy == pytest.approx(2 * prop.wc_radps) and prop.k0xy == pytest.approx(prop.wc_radps ** 2)
    faster = margin._with_gains(margin._params_dict(p), prop.wc_radps * 1.05,
                                None if ratio is None else {"r": 1, "wo": ratio * prop.wc_radps * 1.05})
    assert margin.delay_margin(faster, model=PAPER_MODEL, latency_s=PAPER_LATENCY_S).margin_s < req
    assert "[outer_loop.gains]" in prop.toml()
    # and it flies: the proposal tracks in silico
    cfg = copy.deepcopy(paper_flight)
    cfg["outer_loop"] = prop.params
    cfg["duration_s"] = 20.0
    spread, saturated = _hover_behaviour(cfg)
    assert spread < 0.02 and saturated == 0


def test_propose_gains_refuses_when_nothing_meets_the_margin():
    with pytest.raises(ValueError, match="no design"):
        margin.propose_gains(_outer(), {"tau_s": 0.3, "delay_s": 0.25}, 0.05, 0.2, wc_range_radps=(0.5, 5.0))


def test_negative_margin_is_the_delay_to_remove():
    """An unstable loop's margin −m: with m + 1 ms less delay it is stable, with m − 1 ms
    less it is not."""
    p = _outer(xy={**_outer()["xy"], "k0": [6.25, 6.25], "k1": [5.0, 5.0]})
    rep = margin.delay_margin(p, model=PAPER_MODEL, latency_s=PAPER_LATENCY_S)
    assert not rep.stable and -0.03 < rep.margin_s < 0
    m = -rep.margin_s
    for less, stable in ((m + 0.001, True), (m - 0.001, False)):
        model = {"tau_s": PAPER_MODEL["tau_s"], "delay_s": PAPER_MODEL["delay_s"] - less}
        assert margin.delay_margin(p, model=model, latency_s=PAPER_LATENCY_S).stable is stable


def test_measured_latencies_are_analysed_as_the_fly_loop_would_set_them():
    """``"measured"`` pose latency is the expected pose latency, measured input latency 0."""
    as_numbers = margin.delay_margin(_outer(pose_latency_s=0.005), model=PAPER_MODEL, latency_s=0.005)
    p = {**_outer(), "pose_latency_s": "measured", "input_latency_s": "measured"}
    assert margin.delay_margin(p, model=PAPER_MODEL, latency_s=0.005).margin_s == pytest.approx(as_numbers.margin_s)
    problems, warnings = margin.margin_checks(p, PAPER_MODEL, 0.005, required_margin_s=0.03)
    assert problems == [] and "measured" in warnings[0]


def test_params_may_be_a_spec_or_a_core_outer_loop():
    """The same margin from the qa_outer_params fields, an OuterLoopSpec and a core.OuterLoop."""
    from quadadrc.config.outer import OuterLoopSpec, outer_params

    spec = OuterLoopSpec.model_validate({
        "period_s": 0.005, "mass_kg": 0.45, "observer_method": "rk4", "estimator_form": "predictor",
        "observer": {a: {"zeta": 4.0, "wn": 35.0} for a in "xyz"},
        "gains": {"k0z": 9.0, "k1z": 6.0, "k0xy": 2.25, "k1xy": 3.0}})
    fields = outer_params(spec, g=G, thrust_min_n=0.0, thrust_max_n=9.0)
    reps = [margin.delay_margin(x, model=InnerLoopModelSpec(**PAPER_MODEL), latency_s=PAPER_LATENCY_S)
            for x in (fields, spec, core.OuterLoop(fields))]
    assert reps[0].margin_s == pytest.approx(0.0312, abs=5e-4)
    assert all(r.margin_s == pytest.approx(reps[0].margin_s, abs=1e-9) for r in reps)


# --------------------------------------------------------------------------- the jitter margin

@pytest.mark.parametrize("wc", [2.0, 5.0, 10.0])
def test_jitter_margin_of_a_pd_on_a_double_integrator_is_one_over_k1(wc):
    """Given a critically damped PD (k0 = ωc², k1 = 2ωc) on ẍ = u at Ts = 1 ms, no delay:
    T = (2ωc s + ωc²)/(s + ωc)², and with x = ω²/ωc², ω²|T|²/ωc² = x(4x + 1)/(x + 1)²
    rises monotonically (derivative (7x + 1)/(x + 1)³ > 0) to 4: sup ω|T| = k1 at high
    frequency, so Kao & Lincoln's bound is J = 1/k1. The sampled loop's is that less about
    one period (its ZOH and backward difference), in both forms of the criterion; the peak
    is far above the crossover."""
    ts = 0.001
    k0, k1 = wc * wc, 2 * wc
    for whole in (False, True):
        jm, hz = margin.jitter_margin_lti(_pd(k0, k1, ts), ts, margin.InnerModel(0.0, 0.0), whole_samples=whole)
        assert 1 / k1 - 1.5 * ts < jm < 1 / k1
        assert 2 * math.pi * hz > 5 * wc


def _bandwidth_outer(wo: float, **kw) -> dict:
    p = flight_config(load_scenario("scenarios/paper-flight-improved.toml"), wind=False)["outer_loop"]
    lam = [float(v) for v in core.gpio_gains_bandwidth(1, wo)]
    p["obs"] = [{"r": 1, "lambda": lam}, {"r": 1, "lambda": lam}, p["obs"][2]]
    p.update(kw)
    return p


COMPENSATED_30 = {"pose_latency_s": 0.030, "input_latency_s": 0.015}


def test_jitter_margin_falls_with_the_observer_bandwidth():
    """The paper's gains, (s + ωo)³ observers, 30 ms pose latency compensated: the jitter
    margin falls strictly as ωo rises (30 → 18 → 11 → 1.3 ms for ωo = 6, 8, 10, 15 rad/s) and
    is 0 once the loop is unstable (ωo = 20)."""
    jm = [margin.jitter_margin(_bandwidth_outer(wo, **COMPENSATED_30), PAPER_MODEL, 0.030) for wo in (6, 8, 10, 15, 20)]
    assert all(a > b for a, b in zip(jm, jm[1:-1]))
    assert jm[0] > 0.025 and 0.0005 < jm[3] < 0.005 and jm[-1] == 0.0
    assert not margin.delay_margin(_bandwidth_outer(20, **COMPENSATED_30), model=PAPER_MODEL, latency_s=0.03).stable


@pytest.mark.parametrize("case", [
    ("paper", None, 0.005, {}), ("paper", None, 0.030, COMPENSATED_30), ("(s+8)^3", 8.0, 0.030, COMPENSATED_30),
    ("(s+10)^3", 10.0, 0.005, {"pose_latency_s": 0.005})], ids=lambda c: f"{c[0]}-{c[2]}")
def test_jitter_margin_is_at_most_the_delay_margin_and_the_continuous_form_at_most_the_sampled(case):
    """A constant extra delay is one of the time-varying ones the criterion covers, so J
    cannot exceed the delay margin; for these one-crossover loops it is close to it (within
    15 %, its peak at the crossover). The continuous form (any sub-sample age) is at most
    the whole-samples form (it bounds the per-sample difference by the velocity)."""
    _, wo, lat, kw = case
    p = _bandwidth_outer(wo, **kw) if wo else {**flight_config(load_scenario("scenarios/paper-flight-improved.toml"),
                                                               wind=False)["outer_loop"], **kw}
    rep = margin.delay_margin(p, model=PAPER_MODEL, latency_s=lat)
    assert rep.stable and 0 < rep.jitter_margin_s <= rep.margin_s
    assert rep.jitter_margin_s > 0.85 * rep.margin_s
    assert rep.jitter_hz == pytest.approx(rep.critical_hz, rel=0.2)
    assert rep.jitter_margin_s <= margin.jitter_margin(p, PAPER_MODEL, lat, whole_samples=True) + 1e-9
    lm = margin.loop_margins(p, model=PAPER_MODEL, latency_s=lat)
    assert lm.jitter_margin_s == pytest.approx(rep.jitter_margin_s, rel=1e-9)
    assert "jitter margin" in rep.describe() and f"{rep.jitter_margin_s * 1e3:.1f} ms" in rep.describe()


def test_an_unread_attitude_channel_does_not_enter_but_a_read_one_does():
    """With the commanded input the observers never read the pose's attitude, so its jitter
    cannot act; with observer_input = "attitude" it does, and the jitter margin is smaller."""
    base = _outer(pose_latency_s=0.005)
    cmd = margin.jitter_margin(base, PAPER_MODEL, 0.005)
    att = margin.jitter_margin({**base, "observer_input": "attitude"}, PAPER_MODEL, 0.005)
    assert 0 < att < cmd


def test_jitter_checks_refuse_and_warn_with_the_field_and_the_numbers():
    """(s + 10)³ observers at 30 ms compensated: jitter_s refuses when the jitter margin
    at the shortest pose age (30 − jitter_s/2 ms) is below it, warns below twice it,
    passes otherwise; the messages name [inner_loop_model] jitter_s and carry both numbers;
    jitter_s = 0 (the default) checks nothing."""
    p = _bandwidth_outer(10.0, **COMPENSATED_30)
    lat = 0.030

    def jm(j):
        return margin.jitter_margin(p, PAPER_MODEL, lat - j / 2)

    assert margin.margin_checks(p, PAPER_MODEL, lat, 0.005) == ([], [])
    assert 2 * 0.004 < jm(0.004)
    assert margin.margin_checks(p, PAPER_MODEL, lat, 0.005, jitter_s=0.004) == ([], [])
    assert 0.010 < jm(0.010) < 0.020
    problems, warnings = margin.margin_checks(p, PAPER_MODEL, lat, 0.005, jitter_s=0.010)
    assert problems == [] and len(warnings) == 1
    assert "jitter margin" in warnings[0] and "[inner_loop_model] jitter_s = 20 ms" in warnings[0]
    assert f"{jm(0.010) * 1e3:.1f} ms" in warnings[0] and "pose age 25.0-35.0 ms" in warnings[0]
    assert jm(0.030) < 0.030
    problems, _ = margin.margin_checks(p, PAPER_MODEL, lat, 0.005, jitter_s=0.030)
    assert len(problems) == 1 and "below the expected pose jitter [inner_loop_model] jitter_s = 30 ms" in problems[0]
    assert f"jitter margin {jm(0.030) * 1e3:.1f} ms" in problems[0] and "propose_gains" in problems[0]
    # through the configuration table: jitter_s is the spec's
    spec = InnerLoopModelSpec(tau_s=0.171, delay_s=0.0315, latency_s=0.030, jitter_s=0.030, required_margin_s=0.005)
    assert "jitter_s = 30 ms" in spec.checks(p)[0][0]


def test_propose_gains_respects_the_jitter():
    """With a pose jitter larger than the plain proposal's jitter margin (the paper's loop
    at 30 ms compensated, jitter_s 40 ms), the proposal is slower and meets it (the x axis's
    jitter margin at the shortest age ≥ jitter_s; margin_checks passes it)."""
    p = {**flight_config(load_scenario("scenarios/paper-flight-improved.toml"), wind=False)["outer_loop"],
         **COMPENSATED_30}
    plain = margin.propose_gains(p, PAPER_MODEL, 0.030, 0.015)
    assert margin._jitter_at(margin.axis_design(plain.params), PAPER_MODEL, 0.030, 0.04)[0] < 0.04
    prop = margin.propose_gains(p, PAPER_MODEL, 0.030, 0.015, jitter_s=0.04)
    assert prop.wc_radps < plain.wc_radps
    assert prop.jitter_margin_s >= 0.04 and "jitter margin" in prop.toml()
    assert margin.margin_checks(prop.params, PAPER_MODEL, 0.030, 0.015, jitter_s=0.04)[0] == []
