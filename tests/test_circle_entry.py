"""The flight plan's way onto the circle (LAB.toml ``[reference] circle_entry``): spirals
from the centre onto the circle and back (the default, core kind ``QA_REF_SPIRAL``) with
every derivative continuous, or the paper's jump (§8), and what each costs in tracking."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from quadadrc import core, flight, metrics, scenario
from quadadrc.config.reference import FlightPlanSpec, ReferenceSpec

ROOT = Path(__file__).resolve().parents[1]
DERIVS = ("pos", "vel", "acc", "jerk", "snap")


def plan(**kw) -> FlightPlanSpec:
    base = dict(takeoff_height_m=1.0, takeoff_s=3.0, hover_s=5.0, circle_radius_m=0.5, circle_period_s=10.0,
                hover_after_s=2.0, land=True, land_s=3.0)
    return FlightPlanSpec(**{**base, **kw})


def test_phases_of_each_entry():
    assert plan().phases() == {"hover": 3.0, "circle": 8.0, "laps": 18.0, "laps_end": 28.0, "circle_end": 38.0,
                               "land": 40.0, "end": 43.0}
    assert plan(circle_entry_s=4.0, circle_laps=1.5).phases()["circle_end"] == 8.0 + 4.0 + 15.0 + 4.0
    jump = plan(circle_entry="jump").phases()
    assert (jump["circle"], jump["laps"], jump["laps_end"], jump["circle_end"]) == (8.0, 8.0, 18.0, 18.0)
    assert plan(circle_entry="jump", circle_entry_s=4.0).entry_s() == 0.0


@pytest.mark.parametrize("laps", [1.0, 1.5, 2.25])
def test_spiral_plan_is_smooth_at_every_boundary(laps):
    """Position and its four derivatives continuous where the hover, the spirals, the laps
    and the hold meet (to rounding), for a whole and a fractional number of laps; the
    distance from the centre r β(τ/T) on the way out and r (1 − β) on the way back."""
    p = plan(circle_laps=laps, circle_entry_s=4.0)
    ph = p.phases()
    ref = core.Reference(p.segments((0.3, -0.2, 0.0), 0.4))
    for t in (ph["circle"], ph["laps"], ph["laps_end"], ph["circle_end"]):
        a, b = ref(t - 1e-9), ref(t + 1e-9)
        for name in DERIVS:
            # a C⁴ signal moves by at most |next derivative| · 2e-9 across the boundary
            assert np.max(np.abs(a[name] - b[name])) < 1e-7, (t, name, a[name], b[name])
    beta = core.ffi.new("qa_real[5]")
    for frac in (0.25, 0.5, 0.75):
        core.lib.qa_smooth_step(frac, beta)
        d = list(beta)
        s_out = ref(ph["circle"] + frac * 4.0)["pos"]
        s_in = ref(ph["laps_end"] + frac * 4.0)["pos"]
        assert math.hypot(s_out[0] - 0.3, s_out[1] + 0.2) == pytest.approx(0.5 * d[0], abs=1e-15)
        assert math.hypot(s_in[0] - 0.3, s_in[1] + 0.2) == pytest.approx(0.5 * (1.0 - d[0]), abs=1e-15)
    # the laps are on the circle at the plan's angular rate, from angle 0 at the start of the spiral
    w = 2.0 * math.pi / 10.0
    for t in np.linspace(ph["laps"], ph["laps_end"], 7):
        s = ref(t)["pos"]
        assert math.hypot(s[0] - 0.3, s[1] + 0.2) == pytest.approx(0.5, abs=1e-12)
        assert math.atan2(s[1] + 0.2, s[0] - 0.3) == pytest.approx(
            math.remainder(w * (t - ph["circle"]), 2 * math.pi), abs=1e-9)
    assert ref(ph["end"] + 1.0)["pos"] == pytest.approx((0.3, -0.2, 0.05))


def test_jump_plan_keeps_the_papers_jump():
    p = plan(circle_entry="jump")
    ph = p.phases()
    ref = core.Reference(p.segments((0.0, 0.0, 0.0)))
    before, after = ref(ph["circle"] - 1e-9)["pos"], ref(ph["circle"] + 1e-9)["pos"]
    assert after[0] - before[0] == pytest.approx(0.5, abs=1e-8)     # §8: centre → (r, 0)
    assert [s["kind"] for s in p.reference().core()] == ["poly", "hold", "circle", "hold", "poly", "hold"]
    assert [s["kind"] for s in plan().reference().core()] == ["poly", "hold", "spiral", "spiral", "hold", "poly",
                                                              "hold"]


def test_spiral_segment_spec_and_errors():
    spec = ReferenceSpec.model_validate({"segments": [
        {"kind": "spiral", "centre_m": [0, 0, 1], "radius_m": 0.5, "omega_radps": 1.0, "duration_s": 3.0}]})
    seg = spec.core()[0]
    assert seg["kind"] == "spiral" and seg["radius0"] == 0.0 and seg["duration"] == 3.0
    core.Reference(spec.core())
    with pytest.raises(ValidationError, match="duration_s"):
        ReferenceSpec.model_validate({"segments": [
            {"kind": "spiral", "centre_m": [0, 0, 1], "radius_m": 0.5, "omega_radps": 1.0, "duration_s": 0.0}]})
    with pytest.raises(ValidationError, match="radius_from_m"):
        ReferenceSpec.model_validate({"segments": [
            {"kind": "spiral", "centre_m": [0, 0, 1], "radius_m": 0.5, "omega_radps": 1.0, "duration_s": 2.0,
             "radius_from_m": -0.1}]})
    with pytest.raises(ValidationError, match="circle_entry"):
        plan(circle_entry="smooth")
    with pytest.raises(ValidationError, match="circle_entry_s"):
        plan(circle_entry_s=0.0)


def _fly(p: FlightPlanSpec) -> tuple[float, float]:
    """The paper's experiment in silico (paper-flight-improved.toml: drone, Betaflight-like
    loop, motion capture, link) flying the plan: RMS of the x–y error over the manoeuvre
    (a jump: from 2 s after it) and over the laps."""
    base = scenario.flight_config(scenario.load_scenario(ROOT / "scenarios" / "paper-flight-improved.toml"))
    ph = p.phases()
    res = flight.simulate_flight({**base, "reference": core.reference_fields(p.segments((0.0, 0.0, 0.05))),
                                  "duration_s": ph["circle_end"] + 1.0}, log=True)
    e = metrics.position_error(res)[:, :2]
    jump = p.circle_entry == "jump"
    return (metrics.rms(e, res["t_s"], ph["circle"] + (2.0 if jump else 0.0), ph["circle_end"]),
            metrics.rms(e, res["t_s"], ph["laps"] + (5.0 if jump else 0.0), ph["laps_end"]))


def test_spiral_entry_tracks_the_papers_circle_far_better_than_the_jump():
    """Measured (in silico, paper circle, outer-loop defaults): the jump leaves 2.5 cm RMS
    from 2 s after it (its transient: the gains' 1.5 rad/s), the spirals of one period
    0.27 cm over the whole manoeuvre, the laps' own error ~0.2 cm either way."""
    kw = dict(takeoff_s=10.0, hover_s=10.0)
    jump_w, jump_s = _fly(plan(circle_entry="jump", **kw))
    spiral_w, spiral_s = _fly(plan(**kw))
    print(f"\njump: window {100 * jump_w:.2f} cm, laps {100 * jump_s:.2f} cm; "
          f"spiral: window {100 * spiral_w:.2f} cm, laps {100 * spiral_s:.2f} cm")
    assert 0.02 < jump_w < 0.03
    assert spiral_w < 0.004 and spiral_w < 0.2 * jump_w
    assert spiral_s < 0.003 and jump_s < 0.004
