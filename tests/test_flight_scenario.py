"""Flight scenarios (plant.model = "rigid"): the §8 numbers, conversion to the core's flight
configuration, the no-wind twin, and every validation error naming its dotted field."""
import math
from pathlib import Path

import numpy as np
import pytest

from quadadrc.core import gpio_gains_hurwitz
from quadadrc.flight import default_flight_config, new_flight_config
from quadadrc.scenario import (FlightScenario, ScenarioError, flight_config, flight_variants, load_scenario)

ROOT = Path(__file__).resolve().parents[1]
FLIGHT = ROOT / "scenarios" / "paper-flight.toml"
WIND = ROOT / "scenarios" / "paper-flight-wind.toml"


@pytest.fixture(scope="module")
def wind():
    return load_scenario(WIND)


def test_paper_flight_holds_the_section_8_numbers():
    s = load_scenario(FLIGHT)
    assert isinstance(s, FlightScenario) and s.plant.model == "rigid" and s.plant.mass_kg == 0.45
    ol = s.outer_loop
    assert ol.period_s == 0.005 and ol.observer_method == "rk4" and ol.mass_kg == 0.45
    assert (ol.observer.z.zeta, ol.observer.z.wn, ol.observer.z.p) == (4.0, 35.0, 35.0)
    g = ol.gains
    assert (g.k1z, g.k0z, g.k1xy, g.k0xy) == (6.0, 9.0, 3.0, 2.25)
    assert ol.heading.k_psi_per_s == 1.0
    assert s.inner_loop.loop_hz == 4000.0 and s.sensing.mocap.rate_hz == 200.0
    kinds = [(seg.kind, seg.t_begin_s) for seg in s.reference.segments]
    assert kinds == [("poly", 0), ("hold", 10), ("circle", 20), ("hold", 30), ("poly", 40)]
    circ = s.reference.segments[2]
    assert circ.radius_m == 0.5 and circ.omega_radps == pytest.approx(2 * math.pi / 10)
    assert s.reference.segments[0].start_m[2] == 0.05 and s.reference.segments[0].end_m[2] == 1.0
    assert not s.wind.active() and list(flight_variants(s)) == ["no_wind"]


def test_wind_scenario_has_the_fan_and_its_twin(wind):
    f = wind.wind.fan
    assert f.enabled and f.position_m[0] == -3.0 and f.axis == [1.0, 0.0, 0.0]
    assert f.table.distance_m == [1, 2, 3, 4, 5] and f.table.speed_mps == [4.5, 3.4, 2.5, 1.7, 1.0]
    v = flight_variants(wind)
    assert list(v) == ["wind", "no_wind"]
    assert v["wind"]["wind"]["fan_enabled"] == 1 and v["no_wind"]["wind"]["fan_enabled"] == 0
    # the twin differs in the wind only
    a, b = dict(v["wind"]), dict(v["no_wind"])
    a.pop("wind"), b.pop("wind")
    assert a == b
    assert list(flight_variants(load_scenario(WIND, ["run.compare_without_wind=false"]))) == ["wind"]


def test_every_reconstructed_number_is_tagged():
    for path in (FLIGHT, WIND):
        text = path.read_text()
        assert "[default] §8" in text and "[text] §8" in text and "[ours]" in text
    assert "k_psi" in FLIGHT.read_text() and "limit-cycles" in FLIGHT.read_text()


def test_flight_config_reaches_the_core(wind):
    c = new_flight_config(flight_config(wind))
    assert c.bf.loop_hz == 4000.0 and c.outer_loop.period_s == 0.005 and c.wind.fan_enabled == 1
    lam = [getattr(c.outer_loop.obs[2], "lambda")[i] for i in range(3)]
    np.testing.assert_allclose(lam, gpio_gains_hurwitz(1, 4.0, 35.0, 35.0))
    assert lam[:2] == pytest.approx([42875.0, 11025.0])
    assert c.body.inertia_kgm2[1][1] == 6.0e-4 and c.body.mass_kg == 0.45 and c.ground_enabled == 1
    # the scenario's inner loop equals the core's Betaflight defaults it documents
    d = default_flight_config()["bf"]
    for k in ("pid_p", "pid_i", "pid_d", "angle_strength", "dterm_lpf1_hz", "motor_idle"):
        got = getattr(c.bf, k)
        assert (list(got) if not isinstance(got, float) else got) == d[k], k


def test_measured_thrust_table_and_curve(tmp_path):
    tab = load_scenario(FLIGHT, ['inner_loop.sticks.thrust={source="table", us=[1050, 1500, 2000], '
                                 'thrust_n=[0.4, 4.5, 18.0]}'])
    c = new_flight_config(flight_config(tab))
    assert c.bf.sticks.thrust_table_len == 3 and c.outer_loop.z.thrust_max_n == pytest.approx(0.8 * 18.0)
    assert c.outer_loop.z.thrust_min_n == pytest.approx(0.4)
    cur = load_scenario(FLIGHT, ['inner_loop.sticks.thrust={source="curve", max_n=18.4, gamma=2.0, offset=0.15}'])
    c = new_flight_config(flight_config(cur))
    assert c.bf.sticks.thrust_table_len == 0 and c.bf.sticks.thrust_max_n == 18.4


# overrides → needles the one-line message must contain
BAD = {
    "unknown key": (["inner_loop.loop_hzz=4000"], ["inner_loop.loop_hzz", "unknown key", "loop_hz"]),
    "unknown plant key": (["plant.mass=0.4"], ["plant.mass", "unknown key", "mass_kg"]),
    "unknown frame": (["plant.frame='hex'"], ["plant.frame", "'hex'", "'x' or 'plus'"]),
    "omega range": (["plant.omega_max_rad_s=100"], ["plant.omega_max_rad_s", "omega_min_rad_s"]),
    "loop rate too low": (["inner_loop.loop_hz=50"], ["inner_loop.loop_hz", "50", "greater than or equal to 100"]),
    "period not multiple": (["outer_loop.period_s=0.00512"], ["outer_loop.period_s", "0.00512", "integer multiple"]),
    "duration not multiple": (["run.duration_s=50.002"], ["run.duration_s", "50.002", "outer_loop.period_s"]),
    "transient after end": (["run.transient_s=60"], ["run.transient_s", "60", "below duration_s"]),
    "zeta zero": (["outer_loop.observer.x.zeta=0"], ["outer_loop.observer.x.zeta", "non-Hurwitz"]),
    "negative gain": (["outer_loop.gains.k0xy=-2.25"], ["outer_loop.gains.k0xy", "-2.25", "non-Hurwitz"]),
    "unknown observer method": (["outer_loop.observer_method='tustin'"], ["outer_loop.observer_method", "'tustin'"]),
    "drop probability 1": (["sensing.mocap.drop_prob=1.0"], ["sensing.mocap.drop_prob", "less than 1"]),
    "negative latency": (["sensing.link.latency_s=-0.01"], ["sensing.link.latency_s", "greater than or equal to 0"]),
    "unknown thrust source": (["inner_loop.sticks.thrust.source='guess'"], ["inner_loop.sticks.thrust.source",
                                                                           "'from_plant'"]),
    "table not increasing": (['inner_loop.sticks.thrust={source="table", us=[1050, 1040], thrust_n=[0.4, 4.5]}'],
                             ["inner_loop.sticks.thrust.us", "strictly increasing"]),
    "below the floor": (["initial_state.position_m=[0, 0, 0.0]"], ["initial_state.position_m", "floor"]),
    "compare without wind": (["run.compare_without_wind=true"], ["run.compare_without_wind", "wind"]),
    "fan table length": (["wind.fan.table.speed_mps=[1.0, 2.0]"], ["wind.fan.table.speed_mps", "distance_m"]),
    # refused by the core, mapped to the field
    "mocap ring (core)": (["sensing.mocap.latency_s=1.0"], ["sensing.mocap", "refused by the core"]),
    "link queue": (["sensing.link.latency_s=0.5"], ["sensing.link.latency_s", "packets in flight"]),
    "observer unstable at Ts (core)": (["outer_loop.observer.z.wn=75"],
                                       ["outer_loop.observer.z", "refused by the core", "unstable"]),
    "observer beyond Nyquist": (["outer_loop.observer.z.wn=3000"], ["outer_loop.observer.z.wn", "Nyquist"]),
    "thrust beyond the stick map": (["outer_loop.thrust_max_n=100"], ["outer_loop.thrust_max_n", "stick map"]),
    "rigid body (core)": (["plant.inertia_kgm2.xy=0.01"], ["plant", "refused by the core"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_validation_errors_name_the_field(case):
    overrides, needles = BAD[case]
    path = WIND if case == "fan table length" else FLIGHT
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path, overrides)
    text = "\n".join(exc.value.problems)
    for needle in needles:
        assert needle in text, f"{needle!r} missing from {text!r}"
    assert len(exc.value.problems) == 1, exc.value.problems


def test_paper_model_scenarios_still_refuse_a_rigid_plant_layout():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(ROOT / "scenarios" / "paper-sim.toml", ["plant.model='rigid'"])
    text = "\n".join(exc.value.problems)
    assert "plant" in text and "required field missing" in text
