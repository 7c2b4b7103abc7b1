"""Jitter margin against in-silico flights with a jittered pose (issue 10).

The core's flight stepper has no pose jitter (``qa_mocap_params``: rate, latency, noise,
drops), so this benchmark flies the same chain with the same C pieces in the same order as
``qa_flight_run`` (rigid body, Betaflight-like loop at 4 kHz, link, outer loop at 5 ms,
motion capture's capture, noise and drops) and only replaces the capture → delivery delay
by the SITL bridge's delay line (``quadadrc.sitl.bridge.PoseDelayLine``: latency + U[−J, J],
order kept): the pose jitter of the SITL benchmark, in silico. Without jitter it reproduces
``simulate_flight`` (checked first).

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

from quadadrc import core, margin
from quadadrc._core import ffi, lib
from quadadrc.config.flight import flight_config
from quadadrc.config.scenario import load_scenario
from quadadrc.flight import new_flight_config, simulate_flight
from quadadrc.sitl.bridge import PoseDelayLine

ROOT = Path(__file__).resolve().parents[1]
#: The inner loop of paper-flight as tests/test_identify.py identifies it (τ, T: the
#: Betaflight-like loop plus the link's mean delay).
MODEL = {"tau_s": 0.171, "delay_s": 0.0315}
OBSERVERS = {"paper (z4, wn35, p35)": (4.0, 35.0, 35.0), "(s+10)^3": (1.0, 10.0, 10.0)}


def fly(values: dict, latency_s: float, jitter_s: float, seed: int) -> dict:
    """``qa_flight_run``'s loop with the capture → delivery delay of ``PoseDelayLine``
    (``values``: fields of ``qa_flight_config``; its mocap latency is replaced). Per outer
    tick: t, true and reference position, θ*, φ*, angle saturation, pose age."""
    c = new_flight_config(values)
    body = ffi.new("qa_rigid_params *", c.body)
    core.check(lib.qa_rigid_params_init(body), "body")
    s = ffi.new("qa_rigid_state *")
    core.check(lib.qa_rigid_state_init(body, s, c.pos0_m, c.yaw0_rad), "state")
    bf = ffi.new("qa_bf *")
    core.check(lib.qa_bf_init(bf, ffi.addressof(c, "bf")), "bf")
    dt = float(lib.qa_bf_dt(bf))
    mp = ffi.new("qa_mocap_params *", c.mocap)
    mp.latency_s = 0.0                                  # delivered at capture, then delayed below
    mocap = ffi.new("qa_mocap *")
    core.check(lib.qa_mocap_init(mocap, mp), "mocap")
    link = ffi.new("qa_link *")
    st = c.bf.sticks
    core.check(lib.qa_link_init(link, ffi.addressof(c, "link"), ffi.new("qa_real[4]", [st.us_mid, st.us_mid,
                                                                                         st.us_min, st.us_mid])), "link")
    wind = ffi.new("qa_wind *")
    core.check(lib.qa_wind_init(wind, ffi.addressof(c, "wind")), "wind")
    outer = ffi.new("qa_outer *")
    core.check(lib.qa_outer_init(outer, ffi.addressof(c, "outer_loop"), c.pos0_m, ffi.new("qa_real[3]")), "outer")
    if not c.observer_init_from_state:
        for i in range(3):
            lib.qa_gpio_set_state(ffi.addressof(outer.obs[i]), ffi.new("qa_real[]", lib.QA_GPIO_MAX_N))
    line = PoseDelayLine(latency_s, jitter_s, seed)
    n_in = int(round(float(c.outer_loop.period_s) / dt))
    n_total = n_in * int(round(float(c.duration_s) / float(c.outer_loop.period_s)))
    eta, air, pose = ffi.new("qa_real[3]"), ffi.new("qa_real[3]"), ffi.new("qa_real[6]")
    frame, held = ffi.new("qa_mocap_frame *"), ffi.new("qa_link_packet *")
    r, oo = ffi.new("qa_ref_sample *"), ffi.new("qa_outer_output *")
    sp, rc_sent, rc = ffi.new("qa_stick_setpoint *"), ffi.new("qa_rc_channels *"), ffi.new("qa_rc_channels *")
    bm, bo = ffi.new("qa_bf_measurement *"), ffi.new("qa_bf_output *")
    v = ffi.new("qa_real[4]")
    for i in range(4):
        bo.motor[i] = c.bf.motor_idle
    meas = [c.pos0_m[0], c.pos0_m[1], c.pos0_m[2], c.yaw0_rad, 0.0, 0.0, -math.inf]   # pose, capture time
    rows = []
    for j in range(n_total + 1):
        t = j * dt
        lib.qa_quat_to_eta(s.quat, eta)
        if lib.qa_mocap_capture(mocap, t, s.pos_m, eta) and lib.qa_mocap_read(mocap, t, frame):
            line.push(frame.t_capture_s, (*frame.pos_m, *frame.eta_rad, frame.t_capture_s))
        if j % n_in == 0:
            due = line.due(t + 8 * np.finfo(float).eps * (1 + t))    # the core's time slack (sensing.c)
            fresh = bool(due)
            if fresh:
                meas = list(due[-1])
            lib.qa_reference_eval(ffi.addressof(c, "reference"), t, r)
            for i in range(6):
                pose[i] = meas[i]
            lib.qa_outer_step(outer, pose, 1 if fresh else 0, r, oo)
            sp.roll_rad, sp.pitch_rad, sp.yaw_rate_rad_s, sp.thrust_n = oo.phi_ref, oo.theta_ref, oo.yaw_rate_cmd, oo.thrust_n
            lib.qa_stick_map_to_rc(ffi.addressof(c.bf, "sticks"), sp, rc_sent)
            v[0], v[1], v[2], v[3] = rc_sent.roll_us, rc_sent.pitch_us, rc_sent.throttle_us, rc_sent.yaw_us
            lib.qa_link_send(link, t, v)
            rows.append((t, s.pos_m[0], s.pos_m[1], s.pos_m[2], r.pos[0], r.pos[1], r.pos[2], oo.theta_ref,
                         oo.phi_ref, oo.sat_angle, t - meas[6]))
            if j == n_total:
                break
        lib.qa_link_poll(link, t, held)
        lib.qa_wind_eval(wind, s.pos_m, air)
        bm.roll_rad, bm.pitch_rad = eta[2], eta[1]
        for i in range(3):
            bm.gyro_rad_s[i] = s.rates_rad_s[i]
        rc.roll_us, rc.pitch_us, rc.throttle_us, rc.yaw_us = held.v[0], held.v[1], held.v[2], held.v[3]
        lib.qa_bf_step(bf, rc, bm, bo)
        if lib.qa_rigid_step(body, s, bo.motor, air, dt, c.body_method) != lib.QA_OK or max(
                abs(s.pos_m[i]) for i in range(3)) > 1e4:
            break
        lib.qa_wind_advance(wind, dt)
        if c.ground_enabled:
            lib.qa_rigid_ground_contact(s, c.ground_z_m, 0)
    a = np.array(rows)
    names = ("t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", "theta_ref_rad", "phi_ref_rad",
             "sat_angle", "pose_age_s")
    return {n: a[:, i] for i, n in enumerate(names)}


def flight_metrics(d: dict) -> dict:
    t = d["t_s"]
    err = np.sqrt((d["x_m"] - d["x_ref_m"]) ** 2 + (d["y_m"] - d["y_ref_m"]) ** 2 + (d["z_m"] - d["z_ref_m"]) ** 2)
    circle = (t >= 23.0) & (t < 30.0)
    hover = (t > 12.0) & (t < 20.0)
    tilt = np.degrees(np.maximum(np.abs(d["theta_ref_rad"]), np.abs(d["phi_ref_rad"])))
    done = t[-1] >= 30.0
    return {"circle_rms_cm": 100 * float(np.sqrt(np.mean(err[circle] ** 2))) if done else math.inf,
            "hover_theta_std_deg": float(np.degrees(np.std(d["theta_ref_rad"][hover]))),
            "max_tilt_deg": float(np.max(tilt[t > 10.0])), "sat": int(np.sum(d["sat_angle"]))}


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
    # the co-simulation is the core's flight without jitter
    cfg = case_config(base, OBSERVERS["paper (z4, wn35, p35)"], lat, 24.0, **opts)
    ref = simulate_flight(copy.deepcopy(cfg))
    mine = fly(copy.deepcopy(cfg), lat, 0.0, 1)
    dx = float(np.max(np.abs(ref["x_m"][: mine["x_m"].size] - mine["x_m"])))
    print(f"check: co-simulation vs simulate_flight without jitter, max |x difference| = {dx:.2e} m")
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
