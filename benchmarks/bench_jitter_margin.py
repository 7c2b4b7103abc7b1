"""Jitter margin against in-silico flights with a jittered pose (issue 10).

The core's flight (``simulate_flight``: rigid body, Betaflight-like loop at 4 kHz, link,
outer loop at 5 ms, motion capture) with the pose delivered latency ± J after its capture,
order kept (``[sensing.mocap] latency_s`` = latency − J, ``jitter_s`` = 2J): the pose jitter
of the SITL benchmark's bridge, in silico.

Scenario: ``scenarios/paper-flight-improved.toml`` (the defaults of examples/lab-sitl.toml:
sampled observers, current-estimator form), 30 ms pose latency compensated
(``pose_latency_s`` = 30 ms, ``input_latency_s`` = the link's mean 15 ms), x–y observers the
paper's (ζ 4, ωn 35, p 35) or lab-sitl's (s + 10)³, jitter ±J for J = 0, 5, 10, … ms.
Prints, per flight: the pose ages flown (1st, 50th, 99th percentile), the delay margin at
the median age, the jitter margin at the shortest (p1) against the spread p99 − p1 ("ok":
the criterion guarantees stability for these ages), and the flight's circle error (RMS
23–30 s), largest commanded tilt (after 10 s) and angle-saturated ticks.

Usage: ``.venv/bin/python benchmarks/bench_jitter_margin.py [--seeds N] [--jitters-ms 0,5,10]``
(one process, about 6 s per flight).
"""
from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

import numpy as np

from quadadrc import core, margin, metrics
from quadadrc.config.flight import flight_config
from quadadrc.config.scenario import load_scenario
from quadadrc.flight import simulate_flight

ROOT = Path(__file__).resolve().parents[1]
#: The inner loop of paper-flight as tests/test_identify.py identifies it (τ, T: the
#: Betaflight-like loop plus the link's mean delay).
MODEL = {"tau_s": 0.171, "delay_s": 0.0315}
OBSERVERS = {"paper (z4, wn35, p35)": (4.0, 35.0, 35.0), "(s+10)^3": (1.0, 10.0, 10.0)}


def fly(values: dict, latency_s: float, jitter_s: float, seed: int) -> dict:
    """The core's flight (``simulate_flight``) with the pose delivered latency ± jitter
    after capture, as the SITL bridge's delay line (``qa_mocap_params``: latency − J +
    U[0, 2J), order kept), mocap seed ``seed``."""
    cfg = copy.deepcopy(values)
    cfg["mocap"].update(latency_s=latency_s - jitter_s, jitter_s=2.0 * jitter_s, seed=seed)
    return simulate_flight(cfg)


def flight_metrics(d) -> dict:
    t = d["t_s"]
    tilt = np.degrees(np.maximum(np.abs(d["theta_ref_rad"]), np.abs(d["phi_ref_rad"])))
    hover = (t > 12.0) & (t < 20.0)
    done = t[-1] >= 30.0
    return {"circle_rms_cm": 100 * metrics.rms(metrics.position_error(d), t, 23.0, 30.0) if done else math.inf,
            "hover_theta_std_deg": float(np.degrees(np.std(d["theta_ref_rad"][hover]))),
            "max_tilt_deg": float(np.max(tilt[t > 10.0])), "sat": int(np.sum(d["angle_saturated"]))}


#: The SITL-like variant: a faster, later inner loop (SITL's identified pitch: τ 96 ms,
#: T 47–68 ms, docs/betaflight-sitl.md §10) and the runtime's compensation of the link's
#: one-way time only (≈ 7 ms), a noise-free pose as the bridge's.
SITL_LIKE = {"angle_strength": 89.0, "link_latency_s": 0.040, "input_latency_s": 0.007}


def case_config(base: dict, obs: tuple, latency_s: float, duration_s: float, *, mocap_hz: float = 200.0,
                sitl_like: bool = False) -> dict:
    cfg = copy.deepcopy(base)
    ol = cfg["outer_loop"]
    lam = [float(x) for x in core.gpio_gains_hurwitz(1, *obs)]
    ol["obs"][0] = {"r": 1, "lambda": lam}
    ol["obs"][1] = {"r": 1, "lambda": lam}
    ol["pose_latency_s"] = latency_s
    ol["input_latency_s"] = cfg["link"]["latency_s"] + 0.5 * cfg["link"]["jitter_s"]
    cfg["mocap"]["latency_s"] = latency_s
    cfg["mocap"]["rate_hz"] = mocap_hz
    if sitl_like:
        cfg["bf"]["angle_strength"] = SITL_LIKE["angle_strength"]
        cfg["link"]["latency_s"] = SITL_LIKE["link_latency_s"]
        ol["input_latency_s"] = SITL_LIKE["input_latency_s"]
        cfg["mocap"].update(pos_noise_m=0.0, ang_noise_rad=0.0, drop_prob=0.0)
    cfg["duration_s"] = duration_s
    return cfg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--jitters-ms", default="0,5,10,15,20")
    ap.add_argument("--latency-ms", type=float, default=30.0)
    ap.add_argument("--duration-s", type=float, default=32.0)
    ap.add_argument("--mocap-hz", type=float, default=199.0,
                    help="capture rate: off the loop's 200 Hz the capture instants drift against its ticks "
                         "(asynchronous clocks, as the SITL bridge's); 200: aligned, ages in whole periods")
    ap.add_argument("--sitl-like", action="store_true", help="the SITL-like inner loop (SITL_LIKE)")
    args = ap.parse_args()
    base = flight_config(load_scenario(ROOT / "scenarios" / "paper-flight-improved.toml"), wind=False)
    lat = args.latency_ms * 1e-3
    opts = {"mocap_hz": args.mocap_hz, "sitl_like": args.sitl_like}
    model = MODEL
    if args.sitl_like:   # the margins against this loop's own identified inner loop
        from quadadrc.identify import identify_flight_sim

        ident = identify_flight_sim(simulate_flight(case_config(base, OBSERVERS["(s+10)^3"], 0.005, 30.0,
                                                                **opts)))
        model = ident.model()
    print(f"\npaper-flight-improved{' SITL-like' if args.sitl_like else ''}, capture {args.mocap_hz:g} Hz, pose "
          f"latency {args.latency_ms:g} ms compensated, inner model tau {model['tau_s'] * 1e3:g} ms, "
          f"T {model['delay_s'] * 1e3:g} ms; DM at the median age, JM at the shortest (p1) against the spread "
          f"p99 - p1 (ok: JM >= spread)")
    print(f"{'observer':22s} {'jitter':>6s} {'age p1/p50/p99 ms':>18s} {'DM':>6s} {'JM':>6s} {'spread':>6s} "
          f"{'JM Hz':>5s} {'ok':>3s} | {'circle cm':>9s} {'max tilt':>8s} {'sat':>5s}")
    for name, obs in OBSERVERS.items():
        for jm_ms in [float(x) for x in args.jitters_ms.split(",")]:
            j = jm_ms * 1e-3
            cfg = case_config(base, obs, lat, args.duration_s, **opts)
            for k in range(args.seeds):
                d = fly(copy.deepcopy(cfg), lat, j, seed=1 + k)
                m = flight_metrics(d)
                age = d["pose_age_s"][d["t_s"] > 1.0]
                p1, p50, p99 = (float(np.percentile(age, q)) for q in (1, 50, 99))
                # the criterion on the ages flown: nominal the shortest (p1), extra delay in [0, p99 − p1]
                rep = margin.delay_margin(cfg["outer_loop"], model=model, latency_s=p50)
                jmr = margin.delay_margin(cfg["outer_loop"], model=model, latency_s=p1, search_unstable=False)
                spread = p99 - p1
                hz = f"{jmr.jitter_hz:5.2f}" if jmr.jitter_hz is not None else "    -"
                print(f"{name:22s} {'±%g' % jm_ms:>6s} {p1 * 1e3:6.1f}/{p50 * 1e3:4.1f}/{p99 * 1e3:5.1f} "
                      f"{rep.margin_ms:6.1f} {jmr.jitter_margin_s * 1e3:6.1f} {spread * 1e3:6.1f} {hz} "
                      f"{'yes' if jmr.jitter_margin_s >= spread else 'NO':>3s} | {m['circle_rms_cm']:9.2f} "
                      f"{m['max_tilt_deg']:8.1f} {m['sat']:5d}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
