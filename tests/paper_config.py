"""The §7 numbers of EQUATIONS.md as a core configuration, for the core tests.

The one copy of the numbers is ``scenarios/paper-sim.toml``; this module loads it through
the scenario loader (:mod:`quadadrc.scenario`) and returns the core configuration dict.
"""
import copy
import functools
from pathlib import Path

from quadadrc.scenario import Scenario, core_config, load_scenario

#: The paper's numerical study (EQUATIONS.md §7).
PAPER_SIM = Path(__file__).resolve().parents[1] / "scenarios" / "paper-sim.toml"


def dist(constant=0.0, drag=0.0, sines=()):
    """A ``qa_disturbance`` dict from (amp, freq, phase) triples (at most two)."""
    amp = [a for a, _, _ in sines] + [0.0] * (2 - len(sines))
    freq = [w for _, w, _ in sines] + [0.0] * (2 - len(sines))
    phase = [p for _, _, p in sines] + [0.0] * (2 - len(sines))
    return {"constant": constant, "slope": 0.0, "drag": drag, "amp": amp, "freq": freq, "phase": phase}


@functools.lru_cache(maxsize=1)
def paper_scenario() -> Scenario:
    """The validated ``scenarios/paper-sim.toml`` (cached; do not mutate)."""
    return load_scenario(PAPER_SIM, check=False)


@functools.lru_cache(maxsize=None)
def _config(outer, attitude):
    return core_config(paper_scenario(), outer, attitude)


def paper_sim_config(outer="adrc", attitude="adrc", **over):
    """Core configuration dict of the §7 study with the given outer and attitude laws.

    Keyword arguments replace top-level core keys (``duration_s=2.0``, ``x0=[...]`` …).
    """
    cfg = copy.deepcopy(_config(outer, attitude))
    cfg.update(over)
    return cfg
