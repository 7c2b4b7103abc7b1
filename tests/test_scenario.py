"""Scenario files: the §7 numbers, overrides, conversion to the core, every validation error."""
import math
from pathlib import Path

import numpy as np
import pytest

from quadadrc.core import gpio_gains_hurwitz, simulate
from quadadrc.scenario import (ScenarioError, apply_overrides, core_config, load_scenario,
                               parse_overrides)

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper-sim.toml"
YAW = ROOT / "scenarios" / "paper-sim-yaw.toml"


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER)


def test_paper_scenario_holds_the_section_7_numbers(paper):
    p, s0, run = paper.plant, paper.initial_state, paper.run
    assert p.model == "paper" and p.mass_kg == 1.0 and p.g_mps2 == 9.81
    assert (p.inertia_kgm2.xx, p.inertia_kgm2.yy, p.inertia_kgm2.zz) == (0.0142, 0.0142, 0.0071)
    assert s0.position_m == [0.2, -0.2, 0.0] and s0.angles_rad == [0.0, 0.0, 0.0]
    (seg,) = paper.reference.segments
    assert seg.kind == "lissajous" and seg.amp_m == [1.0, 1.0, 0.5]
    assert seg.freq_radps == [0.3, 0.6, 0.3] and seg.offset_m == [0.0, 0.0, 1.0] and seg.yaw_amp_rad == 0.0
    d = paper.disturbances
    assert d.x.drag == 0.1 and d.x.sines[0].amp == 0.2 and d.x.sines[0].freq_radps == 0.5
    assert d.y.sines[0].phase_rad == pytest.approx(math.pi / 2)
    assert d.z.sines[0].amp == 0.1 and d.z.sines[0].freq_radps == 1.0
    assert all(getattr(d, a).sines[0].amp == 0.1 for a in ("psi", "theta", "phi"))
    o, a = paper.outer_loop.observer, paper.controller.adrc.observer
    assert [o.x.wn, o.y.wn, o.z.wn, a.psi.wn, a.theta.wn, a.phi.wn] == [20, 20, 30, 60, 60, 60]
    assert {o.x.zeta, o.z.zeta, a.phi.zeta} == {1.0} and o.z.r == 1
    g = paper.outer_loop.gains
    assert (g.k1z, g.k0z, g.k1xy, g.k0xy) == (6, 9, 4, 4)
    ol = paper.outer_loop
    assert (ol.period_s, ol.observer_method, ol.estimator_form, ol.observer_input, ol.inner_lag_s) == \
        (1e-3, "euler", "predictor", "commanded", 0.0)      # the paper's choices, stated by the file
    assert (paper.controller.adrc.attitude.k1, paper.controller.adrc.attitude.k0) == (40, 400)
    assert run.dt_s == 1e-3 and run.duration_s == 40.0 and run.integrator == "euler"
    assert paper.metrics.rms_window_s == 1.0 and run.transient_s == 15.0


def test_every_reconstructed_number_is_tagged_with_its_source():
    text = PAPER.read_text()
    for tag in ("[default] §7", "[rebuilt]", "[text]", "[ours]", "§6"):
        assert tag in text


def test_core_config_observer_gains_come_from_the_core(paper):
    cfg = core_config(paper, "adrc")
    np.testing.assert_allclose(cfg["outer_loop"]["obs"][2]["lambda"], gpio_gains_hurwitz(1, 1.0, 30.0))
    np.testing.assert_allclose(cfg["obs_att"][0]["lambda"], gpio_gains_hurwitz(1, 1.0, 60.0))
    assert cfg["outer"] == cfg["attitude"] == "adrc"
    assert cfg["x0"][:3] == [0.2, -0.2, 0.0] and len(cfg["x0"]) == 12


def test_experiment_observer_reproduces_the_surviving_numbers():
    scn = load_scenario(PAPER, ["outer_loop.observer.z.zeta=4", "outer_loop.observer.z.wn=35"])
    lam = core_config(scn, "adrc")["outer_loop"]["obs"][2]["lambda"]
    assert lam[0] == pytest.approx(42875) and lam[1] == pytest.approx(11025) and lam[2] == pytest.approx(315)


def test_bandwidth_tuning_is_offered():
    scn = load_scenario(PAPER, ["outer_loop.observer.z={tuning = 'bandwidth', r = 2, wo = 30.0}"])
    lam = core_config(scn, "adrc")["outer_loop"]["obs"][2]["lambda"]
    np.testing.assert_allclose(lam, [30.0**4, 4 * 30.0**3, 6 * 30.0**2, 4 * 30.0])


def test_ct_gains_from_L(paper):
    ct = core_config(paper, "ct")["ct_pos"][0]
    L = 0.5
    assert ct["k1"] == pytest.approx(7 * L ** (2 / 3)) and ct["k4"] == pytest.approx(1.1 * L)


@pytest.mark.parametrize("name", ["adrc", "ct", "pid"])
def test_each_controller_runs_a_short_scenario(paper, name):
    scn = load_scenario(PAPER, ["run.duration_s=2", "run.transient_s=1"])
    res = simulate(core_config(scn, name))
    assert res.summary["steps"] == 2000 and not res.summary["diverged"]


def test_yaw_variant_extends_the_paper_scenario():
    scn = load_scenario(YAW)
    assert scn.name == "paper-sim-yaw" and scn.run.controllers == ["adrc"]
    seg = scn.reference.segments[0]
    assert seg.yaw_amp_rad == 0.8 and seg.amp_m == [1.0, 1.0, 0.5]
    assert scn.run.duration_s == 40.0 and scn.plant.mass_kg == 1.0   # inherited


def test_overrides_parse_toml_values_and_fall_back_to_strings():
    got = dict((".".join(k), v) for k, v in parse_overrides(
        ["run.dt_s=0.002", "run.integrator=rk4", "a.b=[1, 2]", "x='quoted'", "flag=true"]))
    assert got == {"run.dt_s": 0.002, "run.integrator": "rk4", "a.b": [1, 2], "x": "quoted", "flag": True}


def test_override_indexes_lists():
    data = {"reference": {"segments": [{"amp_m": [1, 1, 1]}]}}
    apply_overrides(data, parse_overrides(["reference.segments.0.amp_m=[2, 2, 2]"]))
    assert data["reference"]["segments"][0]["amp_m"] == [2, 2, 2]
    with pytest.raises(ScenarioError, match="reference.segments"):
        apply_overrides(data, parse_overrides(["reference.segments.3.amp_m=1"]))


# Each: overrides → text the one-line message must contain (the dotted field, the bad value
# and what is allowed).
BAD = {
    "unknown key": (["outer_loop.observer.z.wm=40"],
                    ["outer_loop.observer.z.wm", "unknown key", "40", "allowed keys here: tuning, r, zeta, wn, p, wo"]),
    "unknown table": (["controller.lqr.k=1"], ["controller.lqr", "unknown key", "adrc, ct, pid"]),
    "wrong type": (["run.dt_s='fast'"], ["run.dt_s", "'fast'", "valid number"]),
    "bool for number": (["plant.mass_kg=true"], ["plant.mass_kg", "True", "valid number"]),
    "non-positive dt": (["run.dt_s=0"], ["run.dt_s", "= 0", "greater than 0"]),
    "negative dt": (["run.dt_s=-0.001"], ["run.dt_s", "-0.001", "greater than 0"]),
    "dt above period": (["run.dt_s=0.002"], ["run.dt_s", "0.002", "outer_loop.period_s", "dt_s <= the controller period"]),
    "period not multiple of dt": (["outer_loop.period_s=0.0015"],
                                  ["outer_loop.period_s", "0.0015", "integer multiple of run.dt_s"]),
    "duration not multiple of dt": (["run.duration_s=40.0005"], ["run.duration_s", "40.0005", "integer multiple of dt_s"]),
    "duration not multiple of period": (["outer_loop.period_s=0.005", "run.duration_s=40.001"],
                                        ["run.duration_s", "40.001", "integer multiple of outer_loop.period_s"]),
    "zeta zero": (["outer_loop.observer.z.zeta=0"], ["outer_loop.observer.z.zeta", "= 0", "non-Hurwitz", "> 0"]),
    "zeta negative": (["controller.adrc.observer.psi.zeta=-1"], ["controller.adrc.observer.psi.zeta", "-1", "non-Hurwitz"]),
    "negative k": (["outer_loop.gains.k0z=-9"], ["outer_loop.gains.k0z", "-9", "non-Hurwitz", "> 0"]),
    "negative attitude k": (["controller.adrc.attitude.k1=-40"], ["controller.adrc.attitude.k1", "-40", "non-Hurwitz"]),
    "negative CT gain": (["controller.ct.position.L=-1"], ["controller.ct.position.L", "-1", "greater than 0"]),
    "unknown controller": (["run.controllers=['adrc', 'lqr']"], ["run.controllers.1", "'lqr'", "'adrc', 'ct' or 'pid'"]),
    "unknown plant model": (["plant.model='quadx'"], ["plant.model", "'quadx'", "'paper'"]),
    "unknown reference kind": (["reference.segments.0.kind='helix'"], ["reference.segments.0.kind", "'helix'", "'lissajous'"]),
    "unknown method": (["outer_loop.observer_method='tustin'"],
                       ["outer_loop.observer_method", "'tustin'", "'euler', 'rk4', 'zoh' or 'sampled'"]),
    "unknown estimator form": (["outer_loop.estimator_form='kalman'"],
                               ["outer_loop.estimator_form", "'kalman'", "'predictor' or 'current'"]),
    "negative inner lag": (["outer_loop.inner_lag_s=-0.01"], ["outer_loop.inner_lag_s", "-0.01", "greater than or equal to 0"]),
    "position observer unstable at Ts (core)": (["outer_loop.observer.x.wn=3000"],
                                                ["outer_loop.observer.x", "refused by the core", "unstable",
                                                 "outer_loop.period_s = 0.001", "outer_loop.observer_method = 'euler'"]),
    "short vector": (["initial_state.position_m=[0.2, -0.2]"], ["initial_state.position_m", "at least 3"]),
    "transient after end": (["run.transient_s=50"], ["run.transient_s", "50", "below duration_s"]),
    "observer unstable at Ts (core)": (["controller.adrc.observer.psi.wn=3000"],
                                       ["controller.adrc.observer.psi", "refused by the core", "unstable"]),
    "bad --set syntax": (["run.dt_s"], ["--set", "KEY=VALUE"]),
    "set through a value": (["run.dt_s.x=1"], ["run.dt_s", "not a table"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_validation_errors_name_the_field_value_and_what_is_allowed(case):
    overrides, needles = BAD[case]
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER, overrides)
    text = "\n".join(exc.value.problems)
    for needle in needles:
        assert needle in text, f"{needle!r} missing from {text!r}"
    assert len(exc.value.problems) == 1


def test_controller_named_but_not_defined(tmp_path):
    g = tmp_path / "only-adrc.toml"
    text = PAPER.read_text()
    cut = text.index("# ---------------------------------------------------------------- CT baseline")
    end = text.index("# ---------------------------------------------------------------- run")
    g.write_text(text[:cut] + text[end:])
    with pytest.raises(ScenarioError) as exc:
        load_scenario(g)
    assert "run.controllers" in str(exc.value) and "'ct'" in str(exc.value) and "defined" in str(exc.value)
    with pytest.raises(ScenarioError, match="controller.ct: not defined"):
        core_config(load_scenario(g, ["run.controllers=['adrc']"]), "ct")


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\n")
    with pytest.raises(ScenarioError, match="TOML syntax error"):
        load_scenario(bad)


def test_paper_config_loads_the_scenario_file():
    from paper_config import paper_sim_config

    cfg = paper_sim_config("ct", "adrc", duration_s=1.0)
    assert cfg["outer"] == "ct" and cfg["attitude"] == "adrc" and cfg["duration_s"] == 1.0
    assert cfg["plant"]["mass_kg"] == 1.0
    cfg["plant"]["mass_kg"] = 5.0          # a copy: the next call is unaffected
    assert paper_sim_config()["plant"]["mass_kg"] == 1.0


def test_ct_rate_source_names_map_to_the_core():
    scn = load_scenario(PAPER, ["controller.ct.rate_source=true_state"])
    assert core_config(scn, "ct")["ct_rate_source"] == "true"
    assert core_config(load_scenario(PAPER), "ct")["ct_rate_source"] == "red"
