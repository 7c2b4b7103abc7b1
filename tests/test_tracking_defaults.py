"""The outer loop's defaults against the paper's loop on the experiment in silico (issue 9).

The twins scenarios/paper-flight-improved.toml and paper-flight-wind-improved.toml are the
paper's flight scenarios with only the outer loop's method options changed; the circle's
RMS (23 s <= t < 30 s, the paper's index) must meet the issue's targets, and the paper's
scenarios keep the paper's ≈ 3.4 cm. benchmarks/bench_tracking.py prints every combination.
"""
from pathlib import Path

import numpy as np
import pytest

from quadadrc import core, flight, metrics, scenario
from quadadrc.config.outer import IMPROVED_DEFAULTS

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
OPTIONS = ("observer_method", "estimator_form", "observer_input", "inner_lag_s")


def circle_rms(name):
    res = flight.simulate_flight(scenario.flight_config(scenario.load_scenario(SCENARIOS / name), wind=True))
    return metrics.rms(metrics.position_error(res.signals), res["t_s"], 23.0, 30.0)


@pytest.mark.parametrize("paper, twin, target", [
    ("paper-flight.toml", "paper-flight-improved.toml", 0.010),
    ("paper-flight-wind.toml", "paper-flight-wind-improved.toml", 0.015),
])
def test_twins_meet_the_targets_and_the_paper_keeps_its_number(paper, twin, target):
    got_paper, got_twin = circle_rms(paper), circle_rms(twin)
    assert 0.030 < got_paper < 0.038          # the paper's loop: 3.2-3.4 cm (issue 9: 3.4 cm)
    assert got_twin <= target
    assert got_paper / got_twin > 3.0


@pytest.mark.parametrize("paper, twin", [("paper-flight.toml", "paper-flight-improved.toml"),
                                         ("paper-flight-wind.toml", "paper-flight-wind-improved.toml")])
def test_twins_differ_only_in_the_outer_loop_defaults(paper, twin):
    a = scenario.flight_config(scenario.load_scenario(SCENARIOS / paper))
    b = scenario.flight_config(scenario.load_scenario(SCENARIOS / twin))
    oa, ob = (core.outer_loop_fields(c.pop("outer_loop")) for c in (a, b))
    assert a == b
    assert {k: oa[k] for k in oa if k not in OPTIONS} == {k: ob[k] for k in ob if k not in OPTIONS}
    assert {k: ob[k] for k in OPTIONS} == core.outer_loop_fields({k: IMPROVED_DEFAULTS[k] for k in OPTIONS})
    assert {k: oa[k] for k in OPTIONS} == core.outer_loop_fields(
        {"observer_method": "rk4", "estimator_form": "predictor", "observer_input": "commanded", "inner_lag_s": 0.0})


def test_loop_delay_compensation_keeps_a_60_ms_pose_latency_flying():
    """Motion capture 60 ms late: the uncompensated loop oscillates (≈ 15 cm RMS, 23° of
    tilt); with pose_latency_s = 60 ms and input_latency_s = the link's 15 ms it tracks
    (≈ 1.2 cm, benchmarks/bench_tracking.py)."""
    base = scenario.flight_config(scenario.load_scenario(SCENARIOS / "paper-flight-improved.toml"))
    late = {**base, "mocap": {**base["mocap"], "latency_s": 0.060}}
    got = {}
    for name, comp in (("none", (0.0, 0.0)), ("compensated", (0.060, 0.015))):
        cfg = {**late, "outer_loop": {**late["outer_loop"], "pose_latency_s": comp[0], "input_latency_s": comp[1]}}
        res = flight.simulate_flight(cfg)
        t = res["t_s"]
        got[name] = metrics.rms(metrics.position_error(res.signals), t, 23.0, 30.0)
        got[name + "_tilt"] = float(np.degrees(np.max(np.hypot(res["theta_rad"], res["phi_rad"])[t > 5.0])))
    assert got["none"] > 0.10 and got["none_tilt"] > 15.0
    assert got["compensated"] < 0.02 and got["compensated_tilt"] < 10.0
