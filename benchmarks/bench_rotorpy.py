"""Side by side against rotorpy 3.0.0: the same closed-loop work in both simulators.

The work (issue 4): a 10 s circle of radius 1 m at 0.2 Hz at 1 m height, a rigid body
with four rotors and aerodynamic drag, at a fixed step of 10 ms and of 1 ms.

* rotorpy: its default quadrotor with ``aero=True`` (rotor and body drag) under its SE3
  controller (``benchmarks/_rotorpy_runner.py``, run in rotorpy's own environment).
* quadadrc: the flight chain of ``core/include/quadadrc/flight_sim.h`` — rigid body with
  rotors, motor lag and linear + quadratic drag (RK4), Betaflight-like angle-mode loop,
  GPIO observers and the ADRC laws. **Choice of rates**: the plant and the inner loop
  step at the benchmark step (inner loop_hz = 1 / step); the outer loop runs at
  max(step, 5 ms), i.e. 10 ms at the 10 ms step and 5 ms (the experiment's period) at
  the 1 ms step. Motion capture and link are ideal (no latency, noise, drops or loss),
  as rotorpy is run without its mocap model; the floor is off; the drone starts on the
  circle at rest, as rotorpy's does. Observers and filter cut-offs: see circle_config.

Plus the full paper-flight scenario (``scenarios/paper-flight.toml``: 50 s, inner loop
4 kHz, mocap 200 Hz with latency/noise/drops, Bluetooth-like link) on one core, printed
as × real time.

rotorpy is installed on first run into ``benchmarks/.venv-rotorpy`` (``python -m venv``
+ ``pip install rotorpy==3.0.0``); it is never a dependency of quadadrc. Targets: ≥ 100×
rotorpy's speed at the same step; paper-flight ≥ 500× real time.

Usage: ``.venv/bin/python benchmarks/bench_rotorpy.py [--repeat 5] [--skip-rotorpy]``
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
VENV = HERE / ".venv-rotorpy"
ROTORPY = "rotorpy==3.0.0"
SECONDS = 10.0
STEPS = (0.010, 0.001)


def rotorpy_python() -> Path:
    """rotorpy's interpreter; the environment is created and filled on first use."""
    py = VENV / "bin" / "python"
    stamp = VENV / ".rotorpy-3.0.0"
    if not stamp.exists():
        print(f"installing {ROTORPY} into {VENV} (first run only) …", file=sys.stderr, flush=True)
        if not py.exists():
            subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "--upgrade", "pip"], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", ROTORPY], check=True)
        stamp.touch()
    return py


def run_rotorpy(step: float, seconds: float, repeat: int) -> dict:
    """Best wall time of ``repeat`` runs of the runner (each its own process)."""
    py = rotorpy_python()
    best = None
    for _ in range(repeat):
        out = subprocess.run([str(py), str(HERE / "_rotorpy_runner.py"), "--step", str(step),
                              "--seconds", str(seconds)], check=True, capture_output=True, text=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        if best is None or r["wall_s"] < best["wall_s"]:
            best = r
    return best


#: Betaflight's default filter cut-offs (Hz) that a slow loop must keep below Nyquist.
_BF_CUTOFFS = dict(attitude_lpf_hz=50.0, gyro_lpf1_hz=250.0, gyro_lpf2_hz=500.0, dterm_lpf1_hz=75.0,
                   dterm_lpf2_hz=150.0, iterm_relax_cutoff_hz=15.0)


def circle_config(step: float, seconds: float) -> dict:
    """The benchmark's work on our side (see the module docstring for the rates chosen).

    Two departures from the paper-flight scenario, the same at both steps: the observers
    are ζ = 1, ωn = 20 rad/s (EQUATIONS.md §7's x–y observers) because §8's ζ = 4,
    ωn = 35 (fast pole ≈ −275 rad/s) loses the z channel at a 10 ms outer period; and
    Betaflight's filter cut-offs are capped at 0.4 × the loop rate (at 100 Hz the 75–500 Hz
    defaults are beyond Nyquist, which the core refuses). The rate-PID gains stay
    Betaflight's defaults.
    """
    omega = 2 * math.pi * 0.2
    outer = max(step, 0.005)
    loop_hz = 1.0 / step
    bf = {k: min(v, 0.4 * loop_hz) for k, v in _BF_CUTOFFS.items()}
    return dict(
        pos0_m=[1.0, 0.0, 1.0], ground_enabled=0, body_method="rk4",
        bf=dict(loop_hz=loop_hz, **bf), duration_s=seconds,
        outer_loop=dict(period_s=outer, obs=[dict(r=1, zeta=1.0, wn=20.0)] * 3),
        reference=[dict(kind="circle", t_begin=0.0, p0=[0, 0, 1.0], radius=1.0, omega=omega)],
        mocap=dict(rate_hz=min(200.0, 1.0 / step), latency_s=0.0, pos_noise_m=0.0, ang_noise_rad=0.0,
                   drop_prob=0.0),
        link=dict(latency_s=0.0, jitter_s=0.0, loss_prob=0.0),
    )


def best_of(fn, repeat: int) -> tuple[float, object]:
    best, res = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        best = min(best, time.perf_counter() - t0)
    return best, res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="best of N runs (default 5; rotorpy: best of 3)")
    ap.add_argument("--skip-rotorpy", action="store_true", help="only our side (no rotorpy environment)")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT / "src"))
    import numpy as np

    from quadadrc.flight import new_flight_config, simulate_flight
    from quadadrc.scenario import flight_config, load_scenario

    print(f"work: circle r = 1 m, 0.2 Hz, {SECONDS:g} s simulated; rigid body with rotors and drag\n")
    rows = []
    for step in STEPS:
        cfg = new_flight_config(circle_config(step, SECONDS))
        wall, res = best_of(lambda: simulate_flight(cfg, log=False), args.repeat)
        # tracking check on a logged run (second half), so the two do the same job
        logged = simulate_flight(cfg)
        e = np.sqrt(sum((logged[f"{a}_m"] - logged[f"{a}_ref_m"]) ** 2 for a in "xyz"))
        ours = dict(wall_s=wall, per_sim_s=wall / SECONDS, rms_error_m=float(np.sqrt(np.mean(e[len(e) // 2:] ** 2))),
                    inner_steps=res.summary["inner_steps"], diverged=res.summary["diverged"])
        theirs = None if args.skip_rotorpy else run_rotorpy(step, SECONDS, min(args.repeat, 3))
        rows.append((step, ours, theirs))

    print(f"{'step':>6} | {'quadadrc s/s':>13} | {'rotorpy s/s':>12} | {'speed-up':>9} | "
          f"{'RMS err ours':>12} | {'RMS err rotorpy':>15}")
    print("-" * 84)
    for step, ours, theirs in rows:
        if theirs:
            t_s = theirs["wall_s"] / theirs["sim_s"]
            ratio = t_s / ours["per_sim_s"]
            print(f"{step * 1e3:4.0f}ms | {ours['per_sim_s']:13.3e} | {t_s:12.3e} | {ratio:8.0f}× | "
                  f"{ours['rms_error_m']:11.4f}m | {theirs['rms_error_m']:14.4f}m")
        else:
            print(f"{step * 1e3:4.0f}ms | {ours['per_sim_s']:13.3e} | {'–':>12} | {'–':>9} | "
                  f"{ours['rms_error_m']:11.4f}m | {'–':>15}")
    print("(wall seconds per simulated second; speed-up = rotorpy / quadadrc; target ≥ 100×;\n"
          " quadadrc: plant + Betaflight-like loop at the step, outer loop at max(step, 5 ms))\n")

    scn = load_scenario(ROOT / "scenarios" / "paper-flight.toml")
    cfg = new_flight_config(flight_config(scn))
    wall, res = best_of(lambda: simulate_flight(cfg, log=False), args.repeat)
    wall_log, _ = best_of(lambda: simulate_flight(cfg, log=True), max(1, args.repeat // 2))
    d = scn.run.duration_s
    print(f"paper-flight ({d:g} s, inner loop {scn.inner_loop.loop_hz:g} Hz, "
          f"{res.summary['inner_steps']} inner steps), one core:")
    print(f"  summary only: {wall:.4f} s wall = {d / wall:,.0f}× real time "
          f"({wall / res.summary['inner_steps'] * 1e9:.0f} ns per inner step)")
    print(f"  full logging: {wall_log:.4f} s wall = {d / wall_log:,.0f}× real time   (target ≥ 500×)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
