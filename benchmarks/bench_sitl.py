"""Issue 10's table, flown against Betaflight 4.6 SITL (root, gcc/make; ~30–45 s a flight).

    python benchmarks/bench_sitl.py                  # every case; the paper circle 20 times
    python benchmarks/bench_sitl.py --flights 5 --others 2
    python benchmarks/bench_sitl.py --case latency60_on --case heading90 --others 3
    python benchmarks/bench_sitl.py --list

Each case is ``examples/lab-sitl.toml`` flown by :class:`quadadrc.sitl.flight.SitlFlight`
(the runner of ``tests/test_sitl_flight.py``) with LAB.toml overrides (``fly --set``) and
bridge options; flights run one after another (SITL's timing is sensitive to load: run it
on an otherwise idle machine; the load average is printed). Printed per case: flights,
breaches (FLYING left other than by the planned landing, or killed), circle RMS in the
test's and the issue's window (the whole manoeuvre: the spiral from the centre onto the
circle, the laps and the spiral back, ``[reference] circle_entry = "spiral"``; for the
paper's ``"jump"`` 2 s after the jump to the jump back, which still holds the jump's
transient) and "steady" (the laps on the full circle; after a jump from 5 s after it),
median and worst over the flights, all of the true position (the bridge's truth log at
the loop's ticks; "as seen": the steady error of the pose the loop received, which is as
old as its latency), the largest true tilt in flight
(bridge truth, take-off to landing; in brackets over the steady window), and the
compensated delay in controller periods. The firmware case checks that ``fly`` refuses at
preflight naming ``serial_update_rate_hz`` (exit 2, nothing flown). ``--json FILE``
writes every flight's metrics.

Compensation "on" sets ``outer_loop.pose_latency_s`` / ``input_latency_s``: to
``"measured"`` when the LAB.toml schema accepts it (the runtime measures them on the
ground, quadadrc.runtime.latency), else to the injected latency's nominal value and the
link's ``quadadrc.sitl.flight.SITL_INPUT_LATENCY_S``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LAB = ROOT / "examples" / "lab-sitl.toml"

FAST_CIRCLE = ["reference.circle_radius_m=1.0", "reference.circle_period_s=5.0", "reference.circle_laps=2.0"]


@dataclass
class Case:
    name: str
    title: str
    target: str
    lab_set: list = field(default_factory=list)
    latency_s: float = 0.0
    jitter_s: float = 0.0
    compensate: bool = False
    yaw_deg: float = 0.0
    extra_cli: list = field(default_factory=list)
    refused: bool = False
    paper: bool = False          # flown --flights times (else --others)


#: The paper's x–y observers (ζ 4, ωn 35, p = ωn) instead of lab-sitl's (s + 10)³.
PAPER_XY_OBSERVERS = [f"outer_loop.observer.{a}.{k}={v}" for a in "xy" for k, v in (("zeta", 4.0), ("wn", 35.0))]

#: With the loop delay compensated, the lead is lowered (docs/betaflight-sitl.md §10.3).
COMPENSATED_LEAD = ["outer_loop.inner_lag_s=0.09"]

CASES = [
    Case("paper", "paper circle r 0.5 m, 0.1 Hz", "0 breaches, RMS <= 2 cm", paper=True),
    Case("paper_jump", "paper circle, the paper's jump onto it (circle_entry = jump)", "-",
         lab_set=["reference.circle_entry=\"jump\""]),
    Case("paper_nolag", "paper circle, inner_lag_s 0", "-", lab_set=["outer_loop.inner_lag_s=0.0"]),
    Case("paper_on", "paper circle, compensated (the bridge's own ~3 ms and the link)", "-", compensate=True),
    Case("latency30_off", "30 ± 5 ms pose latency, no compensation", "-", latency_s=0.030, jitter_s=0.005),
    Case("latency30_on", "30 ± 5 ms pose latency, compensated, inner_lag_s 0.09", "0 breaches, RMS <= 3 cm",
         lab_set=COMPENSATED_LEAD, latency_s=0.030, jitter_s=0.005, compensate=True),
    Case("latency30_on_lead150", "30 ± 5 ms compensated, the example's inner_lag_s 0.15", "-",
         latency_s=0.030, jitter_s=0.005, compensate=True),
    Case("latency30_paper_obs", "30 ± 5 ms compensated, the paper's x–y observers", "-",
         lab_set=PAPER_XY_OBSERVERS, latency_s=0.030, jitter_s=0.005, compensate=True),
    Case("latency60_off", "60 ms pose latency, no compensation", "-", latency_s=0.060),
    Case("latency60_on", "60 ms pose latency, compensated, inner_lag_s 0.09", "0 breaches, RMS <= 5 cm",
         lab_set=COMPENSATED_LEAD, latency_s=0.060, compensate=True),
    Case("latency60_on_lead150", "60 ms compensated, the example's inner_lag_s 0.15", "-",
         latency_s=0.060, compensate=True),
    Case("fast", "r 1 m at 0.2 Hz", "RMS <= 3 cm, tilt <= 30°", lab_set=FAST_CIRCLE),
    Case("fast_nolag", "r 1 m at 0.2 Hz, inner_lag_s 0", "-", lab_set=FAST_CIRCLE + ["outer_loop.inner_lag_s=0.0"]),
    Case("heading90", "take-off heading 90°", "as heading 0°", yaw_deg=90.0),
    Case("heading180", "take-off heading 180°", "as heading 0°", yaw_deg=180.0),
    Case("yaw_to_90", "take-off at 0°, reference yaw 90° (turns in the climb)", "as heading 0°",
         lab_set=["reference.yaw_rad=1.5707963"]),
    Case("yaw_sweep", "yaw sweep 0.2 rad/s from take-off", "as heading 0°",
         lab_set=["reference.yaw_rate_radps=0.2"]),
    Case("fw100", "firmware at serial_update_rate_hz = 100", "refused at preflight naming the setting",
         extra_cli=["set serial_update_rate_hz = 100"], refused=True),
]


def compensation_set(case: Case) -> list[str]:
    from quadadrc.sitl.flight import compensation_overrides

    return compensation_overrides(case.latency_s)[0] if case.compensate else []


def fly_case(binary: Path, case: Case, n: int, workroot: Path, seed0: int = 1) -> list[dict]:
    from quadadrc.sitl.errors import SitlError
    from quadadrc.sitl.flight import FlightError, SitlFlight, SitlHostError

    out = []
    for k in range(n):
        wd = workroot / f"{case.name}-{k}"
        fl = SitlFlight(binary, LAB, wd, lab_set=case.lab_set + compensation_set(case),
                        extra_cli=case.extra_cli, pose_latency_s=case.latency_s, pose_jitter_s=case.jitter_s,
                        pose_seed=seed0 + k, yaw_deg=case.yaw_deg, flies=not case.refused)
        load = os.getloadavg()[0]
        try:
            fl.run()
        except (SitlHostError, SitlError) as exc:
            # the firmware itself lagged (measured with our controller not flying) or did
            # not start: not counted
            m = {"host": str(exc).splitlines()[0], "load": load}
            out.append(m)
            print(f"  {case.name} #{k}: HOST {m['host']}", flush=True)
            continue
        except FlightError as exc:
            m = {"error": str(exc).splitlines()[0], "load": load}
            out.append(m)
            print(f"  {case.name} #{k}: ERROR {m['error']}", flush=True)
            continue
        if case.refused:
            refusal = [ln for ln in fl.fly_out.splitlines() if "preflight refused" in ln]
            m = {"fly_rc": fl.fly_rc, "refused": fl.fly_rc == 2 and len(refusal) == 1
                 and "serial_update_rate_hz" in refusal[0], "flew": fl.log_path.exists(),
                 "line": refusal[0] if refusal else fl.fly_out.splitlines()[-1:], "load": load}
        else:
            m = fl.metrics()
            m.update(fly_rc=fl.fly_rc, load=load, workdir=str(wd))
        out.append(m)
        print(f"  {case.name} #{k}: {_short(m)}", flush=True)
    return out


def _short(m: dict) -> str:
    if "error" in m:
        return "error"
    if "host" in m:
        return "host stalled the firmware"
    if "refused" in m:
        return f"rc {m['fly_rc']} refused={m['refused']} flew={m['flew']} (load {m['load']:.2f})"
    lat = m.get("latency") or {}
    return (f"RMS {m.get('circle_rms_m', math.nan) * 100:.2f} cm, max {m.get('circle_max_m', math.nan) * 100:.1f} cm, "
            f"steady RMS {m.get('circle_steady_rms_m', math.nan) * 100:.2f} cm, "
            f"tilt {m['tilt_max_deg']:.1f}° (steady {m.get('tilt_steady_max_deg', math.nan):.1f}°), breaches {len(m['breaches'])} {m['breaches'][:1]}, "
            f"delay {lat.get('delay_samples')} (pose {_ms(lat.get('pose_latency_s'))}, "
            f"input {_ms(lat.get('input_latency_s'))}), pose age {_ms(m.get('pose_age_median_s'))}, "
            f"load {m['load']:.2f}")


def _ms(v) -> str:
    return "-" if v is None else f"{v * 1e3:.1f} ms"


def row(case: Case, ms: list[dict]) -> str:
    host = sum(1 for m in ms if "host" in m)
    ms = [m for m in ms if "host" not in m]   # the firmware lagged: neither a flight nor a breach
    if host:
        case = dataclasses.replace(case, title=f"{case.title} (+{host} not counted: the firmware lagged "
                                                f"or did not start)")
    if case.refused:
        ok = sum(1 for m in ms if m.get("refused") and not m.get("flew"))
        return f"| {case.title} | {len(ms)} | - | refused {ok}/{len(ms)} | - | - | - | - | {case.target} |"
    good = [m for m in ms if "error" not in m and "circle_rms_m" in m]
    breaches = sum(1 for m in ms if "error" in m or m.get("breaches"))
    if not good:
        return f"| {case.title} | {len(ms)} | {breaches} | - | - | - | - | - | {case.target} |"
    rms = [m["circle_rms_m"] * 100 for m in good]
    steady = [m.get("circle_steady_rms_m", math.nan) * 100 for m in good]
    seen = [m.get("circle_steady_rms_measured_m", math.nan) * 100 for m in good]
    tilt = [m["tilt_max_deg"] for m in good]
    tilt_s = [m.get("tilt_steady_max_deg", math.nan) for m in good]
    lat = good[0].get("latency") or {}
    return (f"| {case.title} | {len(ms)} | {breaches} | {statistics.median(rms):.2f} ({max(rms):.2f}) | "
            f"{statistics.median(steady):.2f} ({max(steady):.2f}) | {statistics.median(seen):.2f} | "
            f"{max(tilt):.1f} ({max(tilt_s):.1f}) | "
            f"{lat.get('delay_samples', '-')} | {case.target} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flights", type=int, default=20, help="flights of the paper circle (default 20)")
    ap.add_argument("--others", type=int, default=3, help="flights of every other case (default 3)")
    ap.add_argument("--case", action="append", default=[], help="only these cases (repeatable; --list)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--workdir", type=Path, default=None, help="keep the flights' files here")
    args = ap.parse_args(argv)
    if args.list:
        for c in CASES:
            print(f"{c.name:14s} {c.title}  [{c.target}]")
        return 0
    unknown = set(args.case) - {c.name for c in CASES}
    if unknown:
        ap.error(f"unknown case(s) {sorted(unknown)}; --list")
    if os.geteuid() != 0:
        print("bench_sitl: needs root (SITL runs in a private network namespace)", file=sys.stderr)
        return 2
    from quadadrc.sitl import install_betaflight_sitl

    from quadadrc.sitl.flight import SITL_INPUT_LATENCY_S, measured_latency_supported

    binary = install_betaflight_sitl(timeout_s=900)
    measured = measured_latency_supported(LAB)
    cases = [c for c in CASES if not args.case or c.name in args.case]
    workroot = args.workdir or Path(tempfile.mkdtemp(prefix="bench-sitl-"))
    print(f"SITL bench: {len(cases)} cases, files in {workroot}; compensation "
          f"{'measured on the ground' if measured else f'configured (pose = injected, input {SITL_INPUT_LATENCY_S * 1e3:g} ms)'}; "
          f"load {os.getloadavg()[0]:.2f}", flush=True)
    results = {}
    t0 = time.monotonic()
    for c in cases:
        n = args.flights if c.paper else (1 if c.refused else args.others)
        results[c.name] = fly_case(binary, c, n, workroot)
    print(f"\n{time.monotonic() - t0:.0f} s\n")
    print("| case | flights | breaches | circle RMS cm, median (worst) | steady RMS cm, median (worst) | "
          "steady as seen cm | max tilt ° (steady) | delay (samples) | target |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in cases:
        print(row(c, results[c.name]))
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
