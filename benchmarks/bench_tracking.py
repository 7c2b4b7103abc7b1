"""Tracking of the paper-flight circle by outer-loop form, discretization and lag option.

Scenario: ``scenarios/paper-flight.toml`` and ``paper-flight-wind.toml`` (the experiment
in silico: RK4 rigid body, Betaflight-like angle mode at 4 kHz, motion capture at 200 Hz
with its noise, latency and drops, the radio link, and in the second the fan), flown by
the C core's flight stepper. The index is the paper's: the RMS of the true 3-D position
error over the circle, 23 s ≤ t < 30 s (the reference jumps onto the circle at 20 s and
back at 30 s; the sample at 30 s is the jump back, not tracking).

Prints, with and without the fan, every combination of

* observer discretization: ``rk4`` (the paper's ode4) and ``sampled`` (designed on the
  exactly sampled plant), with each one's measurement-hold bias,
* estimator form: ``predictor`` (the paper: the laws use x̂[k|k−1]) and ``current``
  (x̂[k|k], corrected with this sample first),
* x–y observer input: ``commanded`` (the paper) and ``attitude`` (measured attitude),
* inner-loop model: none, τ = 30 ms and τ = 100 ms (lead in the x–y law, observers fed the
  model's response),

then the loop-delay compensation on the twins with the motion capture's latency raised to
30 and 60 ms (``pose_latency_s`` = that latency, ``input_latency_s`` = the link's mean
15 ms, against none), and the two scenario twins
``paper-flight-improved.toml`` / ``paper-flight-wind-improved.toml`` (the paper's
scenarios with the outer loop's defaults) against issue 9's targets: ≤ 1.0 cm without
wind, ≤ 1.5 cm with the fan (the paper's loop: ≈ 3.4 cm).

Usage: ``.venv/bin/python benchmarks/bench_tracking.py [--quick]`` (about 10 s; --quick
skips the inner-loop model rows).
"""
from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from quadadrc import core, flight, metrics, scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
CASES = (("no wind", "paper-flight.toml", "paper-flight-improved.toml", 0.010),
         ("fan", "paper-flight-wind.toml", "paper-flight-wind-improved.toml", 0.015))
CIRCLE = (23.0, 30.0)
STEADY = (25.0, 30.0)


def rms(res: core.SimResult, window: tuple[float, float]) -> float:
    """RMS of the true 3-D position error over t0 <= t < t1 (m)."""
    return metrics.rms(metrics.position_error(res.signals), res["t_s"], *window)


def fly(base: dict, **outer) -> core.SimResult:
    return flight.simulate_flight({**base, "outer_loop": {**base["outer_loop"], **outer}}, log=True)


def hold_bias(base: dict, method: str) -> float:
    o = base["outer_loop"]["obs"][0]
    return core.GPIO(o["lambda"], base["outer_loop"]["period_s"], method).hold_bias_per_speed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the inner-loop model rows")
    args = ap.parse_args()
    lags = (0.0,) if args.quick else (0.0, 0.03, 0.1)
    for label, paper, _, _ in CASES:
        base = scenario.flight_config(scenario.load_scenario(SCENARIOS / paper), wind=True)
        print(f"\n{paper} ({label}): RMS of the position error, circle {CIRCLE[0]:g}-{CIRCLE[1]:g} s "
              f"[steady {STEADY[0]:g}-{STEADY[1]:g} s], cm")
        print(f"  {'discretization':17s} {'form':10s} {'x-y input':10s} {'inner model':12s} {'circle':>7s} "
              f"{'steady':>7s} {'tilt max':>9s}")
        for method, form, inp, lag in itertools.product(("rk4", "sampled"), ("predictor", "current"),
                                                        ("commanded", "attitude"), lags):
            res = fly(base, observer_method=method, estimator_form=form, observer_input=inp, inner_lag_s=lag)
            tilt = np.degrees(np.max(np.hypot(res["theta_rad"], res["phi_rad"])[res["t_s"] > 5.0]))
            paper_loop = (method, form, inp, lag) == ("rk4", "predictor", "commanded", 0.0)
            print(f"  {method:7s} ({hold_bias(base, method):+.3f}/s) {form:10s} {inp:10s} "
                  f"{'none' if lag == 0 else f'tau {1e3 * lag:.0f} ms':12s} {100 * rms(res, CIRCLE):7.2f} "
                  f"{100 * rms(res, STEADY):7.2f} {tilt:8.1f}°{'   <- the paper' if paper_loop else ''}")
    print("\nLoop-delay compensation (the twins, motion-capture latency raised), circle / steady RMS, cm:")
    for label, _, twin, _ in CASES:
        base = scenario.flight_config(scenario.load_scenario(SCENARIOS / twin), wind=True)
        for latency in (0.005, 0.030, 0.060):
            cells = []
            for comp in ((0.0, 0.0), (latency, 0.015)):
                cfg = {**base, "mocap": {**base["mocap"], "latency_s": latency},
                       "outer_loop": {**base["outer_loop"], "pose_latency_s": comp[0], "input_latency_s": comp[1]}}
                res = flight.simulate_flight(cfg)
                cells.append(f"{100 * rms(res, CIRCLE):6.2f} / {100 * rms(res, STEADY):5.2f}")
            print(f"  {label:8s} mocap latency {1e3 * latency:3.0f} ms: none {cells[0]}   compensated {cells[1]}")
    print("\nScenario twins (quadadrc compare scenarios/<paper> scenarios/<twin>):")
    for label, paper, twin, target in CASES:
        got = {}
        for name in (paper, twin):
            scn = scenario.load_scenario(SCENARIOS / name)
            got[name] = rms(flight.simulate_flight(scenario.flight_config(scn, wind=True)), CIRCLE)
        ok = "met" if got[twin] <= target else "MISSED"
        print(f"  {label:8s} {paper:24s} {100 * got[paper]:5.2f} cm   {twin:32s} {100 * got[twin]:5.2f} cm   "
              f"target <= {100 * target:.1f} cm: {ok}  (ratio paper/twin {got[paper] / got[twin]:.2f}x)")


if __name__ == "__main__":
    main()
