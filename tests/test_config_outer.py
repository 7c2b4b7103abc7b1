"""One outer-loop specification: the same [outer_loop] table in the paper scenario, the
flight scenario and LAB.toml, one conversion to qa_outer_params, defaults from one place,
the paper's choices stated by the paper scenarios, and the old names."""
from __future__ import annotations

import copy
import subprocess
import tomllib
from pathlib import Path

import pytest

from quadadrc import core
from quadadrc._core import ffi, lib
from quadadrc.config import outer
from quadadrc.config.outer import IMPROVED_DEFAULTS, ObserverSpec, OuterLoopSpec, outer_checks, outer_params
from quadadrc.runtime.labconfig import LabConfigError, load_lab_config, validate_lab_config
from quadadrc.runtime.labconfig import outer_params as lab_outer_params
from quadadrc.scenario import ScenarioError, core_config, flight_config, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "scenarios" / "paper-sim.toml"
FLIGHT = ROOT / "scenarios" / "paper-flight.toml"
LAB_PAPER = ROOT / "examples" / "lab-paper.toml"
LAB_SITL = ROOT / "examples" / "lab-sitl.toml"
PAPER_SCENARIOS = sorted(p for p in (ROOT / "scenarios").glob("paper-*.toml") if "improved" not in p.name)
#: The commit before the one specification: the files in their old layout.
OLD = "1c4ec87"

MINIMAL = {"period_s": 0.005, "mass_kg": 0.45, "observer": {a: {"zeta": 4.0, "wn": 35.0} for a in "xyz"},
           "gains": {"k0z": 9.0, "k1z": 6.0, "k0xy": 2.25, "k1xy": 3.0}}


def _toml(path: Path) -> dict:
    return tomllib.loads(path.read_text())


def _old_file(path: Path, tmp_path: Path) -> Path:
    """The file as it was at :data:`OLD` (the layout before the one specification)."""
    rel = path.relative_to(ROOT)
    try:
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{OLD}:{rel}"], capture_output=True, text=True,
                              check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("the repository's history is not available")
    out = tmp_path / path.name
    out.write_text(text)
    return out


# ------------------------------------------------------------------ one table, one conversion

def test_the_flight_scenarios_outer_loop_pastes_into_a_lab_toml_and_means_the_same():
    table = _toml(FLIGHT)["outer_loop"]
    assert _toml(LAB_PAPER)["outer_loop"] == table             # the example is the paste
    lab = load_lab_config(LAB_PAPER)
    scn = load_scenario(FLIGHT)
    assert lab.outer_loop == scn.outer_loop == OuterLoopSpec.model_validate(table)
    flown, simulated = lab_outer_params(lab), flight_config(scn)["outer_loop"]
    assert {k: v for k, v in flown.items() if k != "z"} == {k: v for k, v in simulated.items() if k != "z"}
    assert {k: v for k, v in flown["z"].items() if not k.startswith("thrust")} == simulated["z"]


def test_the_paper_models_adrc_position_loop_is_the_same_spec():
    scn = load_scenario(SIM)
    assert isinstance(scn.outer_loop, OuterLoopSpec)
    assert core_config(scn, "adrc")["outer_loop"] == outer_params(scn.outer_loop, g=9.81, mass_kg=1.0)
    lab_data = _toml(LAB_SITL)
    lab_data["outer_loop"] = dict(_toml(SIM)["outer_loop"], mass_kg=0.45, period_s=0.005)
    del lab_data["outer_loop"]["thrust_min_n"], lab_data["outer_loop"]["thrust_max_n"]   # the lab's stick map
    lab_data["outer_loop"]["gains"] = lab_data["outer_loop"]["gains"] | {"k0xy": 2.0, "k1xy": 3.0}
    del lab_data["inner_loop_model"]       # SITL's firmware: that table's margin is not this test's
    lab = validate_lab_config(lab_data)                   # the paper model's table flies too
    assert lab.outer_loop.observer == scn.outer_loop.observer


def test_outer_params_fill_the_core_struct_with_every_field():
    params = outer_params(OuterLoopSpec.model_validate(
        MINIMAL | {"estimator_form": "current", "observer_input": "attitude", "inner_lag_s": 0.03}),
        g=9.81, thrust_min_n=0.0, thrust_max_n=8.8)
    s = ffi.new("qa_outer_params *")
    core.fill_struct(s, params, "outer_loop")            # no unknown field, no wrong type
    assert (s.estimator_form, s.observer_input, s.inner_lag_s) == (lib.QA_FORM_CURRENT, lib.QA_OBS_INPUT_ATTITUDE,
                                                                   pytest.approx(0.03))
    assert s.observer_method == lib.QA_DISC_SAMPLED and s.yaw_rate_max == 1.0 and s.g == pytest.approx(9.81)
    assert lib.qa_outer_check(s) == lib.QA_OK
    core.OuterLoop(params)


def test_enumerations_come_from_the_core():
    assert outer.OBSERVER_METHODS == core.DISCRETIZATIONS
    assert outer.ESTIMATOR_FORMS == {"predictor": lib.QA_FORM_PREDICTOR, "current": lib.QA_FORM_CURRENT}
    assert outer.OBSERVER_INPUTS == {"commanded": lib.QA_OBS_INPUT_COMMANDED, "attitude": lib.QA_OBS_INPUT_ATTITUDE}
    with pytest.raises(ScenarioError, match="'euler', 'rk4', 'zoh' or 'sampled'"):
        load_scenario(FLIGHT, ["outer_loop.observer_method='tustin'"])
    assert load_scenario(FLIGHT, ["outer_loop.observer_method='sampled'"]).outer_loop.observer_method == "sampled"


# ------------------------------------------------------------------ defaults, the paper's choices

def test_defaults_of_new_configs_come_from_improved_defaults(monkeypatch):
    spec = OuterLoopSpec.model_validate(MINIMAL)
    for key, value in IMPROVED_DEFAULTS.items():
        assert getattr(spec, key) == value
    monkeypatch.setitem(IMPROVED_DEFAULTS, "observer_method", "zoh")
    monkeypatch.setitem(IMPROVED_DEFAULTS, "inner_lag_s", 0.02)
    spec = OuterLoopSpec.model_validate(MINIMAL)
    assert (spec.observer_method, spec.inner_lag_s) == ("zoh", 0.02)
    assert load_lab_config(LAB_SITL, ['outer_loop.hold_bias="off"']).outer_loop.observer_method == "zoh"


@pytest.mark.parametrize("path", PAPER_SCENARIOS, ids=lambda p: p.name)
def test_paper_scenarios_state_the_papers_choices(path, monkeypatch):
    for key in IMPROVED_DEFAULTS:           # whatever the defaults become, the paper's loop stays
        monkeypatch.setitem(IMPROVED_DEFAULTS, key, {"observer_method": "zoh", "estimator_form": "current",
                                                      "observer_input": "attitude", "inner_lag_s": 0.05,
                                                      "pose_latency_s": 0.01, "input_latency_s": 0.02,
                                                      "hold_bias": "refuse"}[key])
    ol = load_scenario(path).outer_loop
    method = "rk4" if "flight" in path.name else "euler"
    assert (ol.observer_method, ol.estimator_form, ol.observer_input, ol.inner_lag_s) == \
        (method, "predictor", "commanded", 0.0)
    assert {k: getattr(ol, k) for k in outer.PAPER_CHOICES} == outer.PAPER_CHOICES


# ------------------------------------------------------------------ acceptance checks, hold bias

def test_hold_bias_is_refused_warned_or_ignored_at_the_scenarios_speed():
    warned = load_scenario(FLIGHT).warnings            # the paper's rk4, hold_bias = "warn"
    assert len(warned) == 2 and all("held measurement" in w for w in warned)
    assert "x, y disturbance estimates" in warned[0] and "0.314 m/s" in warned[0]
    with pytest.raises(ScenarioError) as exc:
        load_scenario(FLIGHT, ['outer_loop.hold_bias="refuse"'])
    assert all(p.startswith("outer_loop.observer_method = 'rk4'") for p in exc.value.problems)
    assert load_scenario(FLIGHT, ['outer_loop.hold_bias="off"']).warnings == ()
    assert load_scenario(FLIGHT, ["outer_loop.hold_bias_max_mps2=0.05"]).warnings == ()
    # a ten times slower circle: x and y below the bound, the climb's z still above
    slow = load_scenario(FLIGHT, ["reference.segments.2.omega_radps=0.06283185307179587"])
    assert len(slow.warnings) == 1 and "the z disturbance estimate" in slow.warnings[0]
    # sampled has no hold bias: nothing to warn about
    assert load_scenario(FLIGHT, ['outer_loop.observer_method="sampled"']).warnings == ()


def test_the_paper_models_checks_run_for_scenarios_too():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(SIM, ["outer_loop.gains.k1z=1500", "outer_loop.gains.k0z=250000"])
    assert exc.value.problems[0].startswith("outer_loop.gains.k1z = 1500, outer_loop.gains.k0z = 250000: the "
                                            "closed-loop pole")
    warned = load_scenario(SIM, ["outer_loop.gains.k1z=80", "outer_loop.gains.k0z=1600"]).warnings
    assert any("faster than the slowest observer pole" in w for w in warned), warned


def test_outer_checks_without_params_and_a_bandwidth_observer():
    spec = OuterLoopSpec.model_validate(MINIMAL | {"observer": {a: {"tuning": "bandwidth", "wo": 60.0} for a in "xyz"}})
    assert outer_checks(spec) == ([], [])
    assert ObserverSpec.bandwidth(60.0).gains() == pytest.approx([60.0**3, 3 * 60.0**2, 3 * 60.0])
    assert ObserverSpec.hurwitz(4.0, 35.0).gains() == pytest.approx([42875.0, 11025.0, 315.0])
    with pytest.raises(ValueError, match="required with tuning = 'bandwidth'"):
        ObserverSpec(tuning="bandwidth")
    with pytest.raises(ValueError, match="not a field of tuning = 'hurwitz'"):
        ObserverSpec(zeta=1.0, wn=2.0, wo=3.0)


# ------------------------------------------------------------------ old names

def test_the_old_paper_scenario_layout_loads_with_deprecations_and_gives_the_same_config(tmp_path):
    old = _old_file(SIM, tmp_path)
    scn = load_scenario(old)
    assert any(w.startswith("controller.adrc: deprecated names") and "controller.adrc.position → outer_loop.gains"
               in w for w in scn.warnings), scn.warnings
    assert any("run.controller_period_s → outer_loop.period_s" in w for w in scn.warnings)
    new = load_scenario(SIM)
    # the old file leaves the new choices out (improved defaults); with the paper's, identical
    paper = [f"outer_loop.{k}={v!r}".replace("'", '"') for k, v in
             {**outer.PAPER_CHOICES, "hold_bias": "warn"}.items()]
    for name in ("adrc", "ct", "pid"):
        assert core_config(load_scenario(old, paper), name) == core_config(new, name)


def test_old_names_by_set_work_and_problems_name_them():
    scn = load_scenario(SIM, ["controller.adrc.position.k0xy=5", "run.controller_period_s=0.002",
                              "outer_loop.nominal_mass_kg=1.1"])
    assert (scn.outer_loop.gains.k0xy, scn.outer_loop.period_s, scn.outer_loop.mass_kg) == (5, 0.002, 1.1)
    assert sum(w.startswith("--set ") and "deprecated name" in w for w in scn.warnings) == 3
    with pytest.raises(ScenarioError) as exc:
        load_scenario(SIM, ["controller.adrc.observer.x.zeta=0"])
    assert exc.value.problems == ["outer_loop.observer.x.zeta = 0: gives a non-Hurwitz polynomial; allowed: a finite "
                                  "number > 0 (set as controller.adrc.observer.x.zeta, its old name)"]


@pytest.mark.parametrize("key, new", [
    ("outer_loop.heading.yaw_rate_max_rad_s", "outer_loop.heading.yaw_rate_max_radps"),
    ("outer_loop.heading.yaw_rate_max", "outer_loop.heading.yaw_rate_max_radps"),
    ("outer_loop.yaw_rate_max_radps", "outer_loop.heading.yaw_rate_max_radps"),
    ("outer_loop.k_psi", "outer_loop.heading.k_psi_per_s"),
    ("outer_loop.heading.k_psi", "outer_loop.heading.k_psi_per_s"),
    ("outer_loop.observer.method", "outer_loop.observer_method"),
    ("outer_loop.outer_period_s", "outer_loop.period_s"),
])
def test_other_spellings_inside_outer_loop_fail_with_the_new_name(key, new):
    value = '"rk4"' if key.endswith("method") else "1.0"
    for load, path, error in ((load_scenario, FLIGHT, ScenarioError), (load_scenario, SIM, ScenarioError),
                              (load_lab_config, LAB_SITL, LabConfigError)):
        with pytest.raises(error) as exc:
            load(path, [f"{key}={value}"])
        assert exc.value.problems == [f"{key}: renamed; write it as {new}"]


def test_the_old_lab_toml_layout_loads_with_deprecations(tmp_path):
    for path in (LAB_PAPER, LAB_SITL):
        old = _old_file(path, tmp_path)
        cfg = load_lab_config(old, ['outer_loop.hold_bias="warn"'])     # lab-paper's rk4: refused by default
        assert any(w.startswith("gains: deprecated names") for w in cfg.warnings), cfg.warnings
        assert any(w.startswith("gains.observer: deprecated table") for w in cfg.warnings)
        assert any(w.startswith("stick_map.thrust") and "deprecated" in w for w in cfg.warnings)
        new = load_lab_config(path, [f"outer_loop.observer.{a}={{zeta = 4.0, wn = 35.0}}" for a in "xyz"])
        a, b = lab_outer_params(cfg), lab_outer_params(new)   # the examples may since tune their observers
        for key in ("period_s", "observer_method", "obs", "z", "xy"):
            assert a[key] == b[key], key
        assert cfg.stick_map == new.stick_map


def test_old_lab_names_refused_or_clashing_name_the_new_one():
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(LAB_SITL, ["gains.yaw_rate_max=1.0"])
    assert exc.value.problems == ["gains.yaw_rate_max: renamed; write it as outer_loop.heading.yaw_rate_max_radps"]
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(LAB_SITL, ["gains.observer.zeta=2"])   # the file has outer_loop.observer
    assert exc.value.problems == ["gains.observer: give only outer_loop.observer (the new place of this table)"]
    cfg = load_lab_config(LAB_SITL, ["gains.k_psi=1.5"])
    assert cfg.outer_loop.heading.k_psi_per_s == 1.5
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(LAB_SITL, ["stick_map.thrust_gamma=2.5"])
    assert exc.value.problems == ["stick_map.thrust_gamma: give only stick_map.thrust (the new form of the thrust map)"]


# ------------------------------------------------------------------ LAB.toml specifics

def test_lab_period_and_loop_rate():
    data = _toml(LAB_SITL)
    data["rates"].pop("loop_hz")
    data["outer_loop"]["period_s"] = 0.004
    assert validate_lab_config(copy.deepcopy(data)).rates.loop_hz == pytest.approx(250.0)
    data["outer_loop"].pop("mass_kg")
    with pytest.raises(LabConfigError) as exc:
        validate_lab_config(data)
    assert exc.value.problems == ["outer_loop.mass_kg = None: required in a LAB.toml (the mass the laws use, kg)"]


def test_lab_reference_flies_a_yaw():
    cfg = load_lab_config(LAB_SITL, ["reference.yaw_rad=0.5"])
    ref = core.Reference(cfg.reference.segments((0.0, 0.0, 0.0), yaw_rad=1.2))
    assert all(ref(t)["yaw"] == pytest.approx(0.5) for t in (0.0, 4.0, 12.0, 23.0))
    cfg = load_lab_config(LAB_SITL, ["reference.yaw_rate_radps=0.1"])
    ref = core.Reference(cfg.reference.segments((0.0, 0.0, 0.0), yaw_rad=1.2))   # from the take-off heading
    for t in (0.0, 2.9, 3.1, 8.5, 18.2, 21.5, 24.5):
        assert ref(t)["yaw"] == pytest.approx(1.2 + 0.1 * t) and ref(t)["yaw_rate"] == pytest.approx(0.1)
    with pytest.raises(LabConfigError, match="reference.yaw_rate_radps"):
        load_lab_config(LAB_SITL, ["reference.yaw_rate_radps=5"])
    warned = load_lab_config(LAB_SITL, ["reference.yaw_rate_radps=1.5"]).warnings
    assert warned == ("reference.yaw_rate_radps = 1.5: beyond outer_loop.heading.yaw_rate_max_radps = 1; the heading "
                      "loop clips the turn and the heading falls behind",)


def test_one_stick_map_schema_with_betaflights_ranges():
    for key, value, needle in (("rates.roll.rc_rate", "67.5", "valid integer"), ("rates.yaw.super_rate", "256", "255"),
                               ("angle_limit_deg", "86", "85"), ("rate_limit_dps", "[100, 1998, 1998]", "200")):
        with pytest.raises(ScenarioError, match=needle):
            load_scenario(FLIGHT, [f"inner_loop.sticks.{key}={value}"])
        with pytest.raises(LabConfigError, match=needle):
            load_lab_config(LAB_SITL, [f"stick_map.{key}={value}"])
    with pytest.raises(ScenarioError, match="inner_loop.sticks.thrust"):
        load_scenario(FLIGHT, ["inner_loop.sticks.thrust.source='table'"])
    # a hover point works in a flight scenario too (thrust_n: the controller's m g)
    scn = load_scenario(FLIGHT, ["inner_loop.sticks.thrust={source = 'hover', us = 1431.0}"])
    sticks = flight_config(scn)["bf"]["sticks"]
    assert sticks["thrust_max_n"] > 0 and flight_config(scn)["thrust_map"] == "as_given"


# --------------------------------------------------------------------------- latencies, margin

def test_measured_latency_is_the_fly_loops_word_and_a_flight_scenario_takes_what_it_would_measure():
    from quadadrc.runtime import labconfig
    from quadadrc.scenario import ScenarioError, flight_config, load_scenario

    lab = labconfig.load_lab_config(LAB_SITL, ["outer_loop.pose_latency_s='measured'"],
                                    check_files=False)
    params = labconfig.outer_params(lab)
    assert params["pose_latency_s"] == "measured"          # the runtime measures it on the ground
    with pytest.raises(core.ConfigError, match="only quadadrc fly resolves this"):
        core.OuterLoop(params)
    scn = load_scenario(ROOT / "scenarios" / "paper-flight-improved.toml",
                        ["outer_loop.pose_latency_s='measured'", "outer_loop.input_latency_s='measured'"])
    ol = flight_config(scn)["outer_loop"]
    mocap, link = scn.sensing.mocap, scn.sensing.link
    assert ol["pose_latency_s"] == mocap.latency_s == 0.005
    assert ol["input_latency_s"] == pytest.approx(link.latency_s + link.jitter_s / 2) == 0.015
    with pytest.raises(ScenarioError, match=r"outer_loop.pose_latency_s = 'measured': the paper model has no delays"):
        load_scenario(SIM, ["outer_loop.pose_latency_s='measured'"])


def test_the_inner_loop_lead_buys_delay_margin_against_sitls_firmware():
    """examples/lab-sitl.toml carries SITL's identified attitude loop (τ 121 ms, T 24.4 ms)
    and leads by τ + T (inner_lag_s 0.15): ≈ 155 ms of delay margin, no warning; without
    the lead the same gains keep ≈ 34 ms, under the 50 ms warning line."""
    from quadadrc import margin

    def dm(extra):
        cfg = load_lab_config(LAB_SITL, extra, check_files=False)
        m = cfg.inner_loop_model
        rep = margin.delay_margin(lab_outer_params(cfg), m.tau_s, m.delay_s, m.latency_s)
        return rep.margin_s, [w for w in cfg.warnings if w.startswith("inner_loop_model")]

    led, led_warn = dm([])
    flat, flat_warn = dm(["outer_loop.inner_lag_s=0.0"])
    assert 0.130 < led < 0.180 and not led_warn, (led, led_warn)
    assert 0.025 < flat < 0.045 and len(flat_warn) == 1 and "below 50 ms" in flat_warn[0], (flat, flat_warn)


def test_an_identified_inner_loop_refuses_gains_without_delay_margin():
    """[inner_loop_model] (quadadrc identify): the paper's gains and observers keep ≈ 29 ms of
    delay margin (sampled, current form, no inner-loop lead) with the in-silico
    Betaflight-like loop (τ 171 ms, T 31.5 ms); ωc = 2.5 rad/s has none."""
    from quadadrc.runtime import labconfig

    model = ["inner_loop_model.tau_s=0.171", "inner_loop_model.delay_s=0.0315", "inner_loop_model.latency_s=0.005",
             "inner_loop_model.warn_margin_s=0.025", "inner_loop_model.jitter_s=0.0", "outer_loop.inner_lag_s=0.0"]
    model += [f"outer_loop.observer.{a}.{k}={v}" for a in "xy" for k, v in (("zeta", 4.0), ("wn", 35.0))]
    ok = labconfig.load_lab_config(LAB_SITL, model, check_files=False)
    assert not [w for w in ok.warnings if w.startswith("inner_loop_model")]
    with pytest.raises(labconfig.LabConfigError) as exc:
        labconfig.load_lab_config(LAB_SITL, model + ["outer_loop.gains.k0xy=6.25",
                                                                       "outer_loop.gains.k1xy=5.0"],
                                  check_files=False)
    msg = "\n".join(exc.value.problems)
    assert "inner_loop_model: outer_loop: the x-y loop" in msg and "propose_gains" in msg
