"""The paper scenarios' signals in reproduction mode, for tests/test_reproduction.py.

``python tests/reproduction.py --write`` stores every logged signal of every paper scenario
(every controller of the paper model; every run of the flight scenarios), decimated, in
tests/data/reproduction.npz. The test compares a fresh run with it: the paper's numbers
stay what they were whatever the configuration layer or the defaults become.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from quadadrc import core, flight, scenario

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "reproduction.npz"
PAPER = ("paper-sim.toml", "paper-sim-yaw.toml")
FLIGHT = ("paper-flight.toml", "paper-flight-wind.toml")
#: keep one row in DECIMATE (the whole signal would be ~100 MB)
DECIMATE = 50


def runs():
    """(key, signals dict, summary dict) of every reproduction run."""
    for name in PAPER:
        scn = scenario.load_scenario(ROOT / "scenarios" / name)
        for ctrl in scn.run.controllers:
            res = core.simulate(scenario.core_config(scn, ctrl))
            yield f"{name}:{ctrl}", res.signals, res.summary
    for name in FLIGHT:
        scn = scenario.load_scenario(ROOT / "scenarios" / name)
        for run, cfg in scenario.flight_variants(scn).items():
            res = flight.simulate_flight(cfg)
            yield f"{name}:{run}", res.signals, res.summary


def table() -> dict[str, np.ndarray]:
    out = {}
    for key, signals, summary in runs():
        for sig, values in signals.items():
            out[f"{key}:{sig}"] = np.asarray(values, dtype=np.float64)[::DECIMATE].copy()
        for idx, value in summary.items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                out[f"{key}:summary:{idx}"] = np.array([float(value)])
    return out


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/reproduction.py --write")
    t = table()
    np.savez_compressed(DATA, **t)
    print(f"wrote {DATA} ({len(t)} arrays, {DATA.stat().st_size / 1e6:.1f} MB)")
