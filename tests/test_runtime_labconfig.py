"""LAB.toml: the examples load, conversions to the core and supervisor, and one clear
error line per bad field."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from quadadrc.core import OuterLoop, struct_to_dict
from quadadrc.runtime.labconfig import (LabConfigError, load_lab_config, outer_params, safety_limits,
                                        stick_map, validate_lab_config)
from quadadrc.runtime.safety import SafetyLimits

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "lab-paper.toml"
SITL = ROOT / "examples" / "lab-sitl.toml"


def test_paper_example():
    cfg = load_lab_config(PAPER)
    assert cfg.pose.kind == "motioncapture" and cfg.pose.system == "vicon"
    assert cfg.rates.loop_hz == 200.0
    ol, g = cfg.outer_loop, cfg.outer_loop.gains
    assert (ol.observer.x.zeta, ol.observer.z.wn, g.k1z, g.k0z, g.k1xy, g.k0xy, ol.mass_kg) == (4, 35, 6, 9, 3, 2.25, 0.45)
    assert ol.period_s == 0.005 and cfg.warnings == tuple(w for w in cfg.warnings if "held measurement" in w)
    p = outer_params(cfg)
    assert p["obs"][2]["lambda"] == pytest.approx([42875.0, 11025.0, 315.0])   # EQUATIONS.md eq. (10)
    OuterLoop(p)                                        # the core accepts it
    lim = safety_limits(cfg)
    assert isinstance(lim, SafetyLimits) and lim.hover_thrust_n == pytest.approx(0.45 * 9.81)
    m = struct_to_dict(stick_map(cfg))
    assert m["angle_limit_deg"] == 60.0 and m["angle_from_rates"] == 1 and m["rates_type"] == 1


def test_sitl_example():
    cfg = load_lab_config(SITL)
    assert cfg.fc.kind == "tcp" and cfg.fc.port_number == 5761 and cfg.fc.host == "127.0.0.1"
    # the pose comes as motion capture over UDP from the SITL flight-dynamics bridge
    assert cfg.mode == "rx_msp" and cfg.pose.kind == "udp" and cfg.pose.port == 9100
    ph = cfg.reference.phases()
    assert (cfg.reference.circle_radius_m, cfg.reference.circle_period_s) == (0.5, 10.0)  # EQUATIONS.md §8
    assert ph == {"hover": 3.0, "circle": 8.0, "laps": 13.0, "laps_end": 23.0, "circle_end": 28.0, "land": 31.0,
                  "end": 34.0}   # spirals of circle_entry_s = 5 s onto the circle and off it


def test_reference_section_defaults_and_errors():
    from quadadrc.core import Reference

    cfg = load_lab_config(PAPER)
    assert cfg.reference is None  # no section: climb to 1 m and hold (the old default)
    cfg = load_lab_config(SITL, ["reference.circle_radius_m=0.0", "reference.land=false"])
    assert cfg.reference.phases()["circle"] is None and cfg.reference.phases()["end"] is None
    with pytest.raises(LabConfigError, match="reference.hover_s"):
        load_lab_config(SITL, ["reference.hover_s=nan"])
    with pytest.raises(LabConfigError, match="land_height_m"):
        load_lab_config(SITL, ["reference.land_height_m=2.0"])
    with pytest.raises(LabConfigError, match="unknown key"):
        load_lab_config(SITL, ["reference.radius=1.0"])
    spec = load_lab_config(SITL).reference
    ref = Reference(spec.segments((0.2, -0.1, 0.0), 0.0))
    top = ref(3.0)["pos"]
    assert tuple(round(v, 9) for v in top) == (0.2, -0.1, 1.0)
    # the angle ω τ counts from the spiral's start (8 s): half a lap by the laps' start (13 s),
    # three quarters a quarter lap later: y = y0 − r
    assert ref(13.0 + 2.5)["pos"][1] == pytest.approx(-0.1 - 0.5)
    assert ref(34.5)["pos"][2] == pytest.approx(0.05)


def test_overrides_apply():
    cfg = load_lab_config(PAPER, ["outer_loop.period_s=0.01", "rates.loop_hz=100", 'limits.breach_action="disarm"'])
    assert cfg.rates.loop_hz == 100 and safety_limits(cfg).breach_action == "disarm"
    assert outer_params(cfg)["period_s"] == 0.01
    cfg = load_lab_config(SITL, ["rates.loop_hz=100"])             # no period_s in the file: 1 / loop_hz
    assert outer_params(cfg)["period_s"] == 0.01
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(PAPER, ["rates.loop_hz=100"])
    assert exc.value.problems == ["outer_loop.period_s = 0.005: must be 1 / rates.loop_hz = 0.01 s (give one of "
                                  "the two)"]


def test_limits_cover_every_supervisor_field():
    import dataclasses

    from quadadrc.runtime.labconfig import Limits
    assert {f.name for f in dataclasses.fields(SafetyLimits)} == set(Limits.model_fields)


def test_thrust_table_reaches_the_core():
    data = {"mode": "rx_msp", "pose": {"kind": "udp", "port": 9000}, "fc": {"kind": "serial", "port": "/dev/x"},
            "outer_loop": {"mass_kg": 0.45, "observer": {a: {"zeta": 1.0, "wn": 30.0} for a in "xyz"},
                           "gains": {"k1z": 6, "k0z": 9, "k1xy": 3, "k0xy": 2.25}},
            "stick_map": {"thrust": {"source": "table", "us": [1050.0, 1500.0, 2000.0], "thrust_n": [0.0, 5.0, 12.0]}}}
    cfg = validate_lab_config(data)
    m = struct_to_dict(stick_map(cfg))
    assert m["thrust_table_len"] == 3 and m["thrust_table_n"][:3] == [0.0, 5.0, 12.0]
    assert cfg.warnings == ()


BAD = [
    # (override, the dotted field the message must name, a word of what is allowed)
    ('pose.kind="kinect"', "pose.kind = 'kinect'", "motioncapture"),
    ('pose.system="optitrak"', "pose.system = 'optitrak'", "vicon"),
    ('pose.hostname=""', "pose.hostname = ''", "at least 1"),
    ("pose.extra=1", "pose.extra: unknown key", "hostname"),
    ('fc.kind="can"', "fc.kind = 'can'", "serial"),
    ("fc.baud=0", "fc.baud = 0", "greater than 0"),
    ('fc.betaflight_version="3.5"', "fc.betaflight_version = '3.5'", "4.5"),
    ('mode="acro"', "mode = 'acro'", "rx_msp"),
    ("rates.loop_hz=0", "rates.loop_hz = 0", "greater than 0"),
    ("rates.telemetry_hz=300", "rates.telemetry_hz = 300", "less than or equal"),
    ("rates.loop_hz=5", "rates.telemetry_hz = 10.0", "loop_hz"),
    ("outer_loop.mass_kg=-1", "outer_loop.mass_kg = -1", "greater than 0"),
    ("outer_loop.observer.x.zeta=0", "outer_loop.observer.x.zeta = 0", "non-Hurwitz"),
    ("outer_loop.observer.y.r=4", "outer_loop.observer.y.r = 4", "less than or equal to 3"),
    ('outer_loop.observer_method="rk45"', "outer_loop.observer_method = 'rk45'", "sampled"),
    ('outer_loop.observer_input="imu"', "outer_loop.observer_input = 'imu'", "'commanded' or 'attitude'"),
    ('outer_loop.hold_bias="ignore"', "outer_loop.hold_bias = 'ignore'", "'refuse', 'warn' or 'off'"),
    ("outer_loop.gains.k1z=nan", "outer_loop.gains.k1z = nan", "non-Hurwitz"),
    ('outer_loop.gains.k0xy="2"', "outer_loop.gains.k0xy = '2'", "valid number"),
    ("outer_loop.observer.z.wo=30", "outer_loop.observer.z.wo = 30", "not a field of tuning = 'hurwitz'"),
    ("limits.geofence_min_m=[0, 0]", "limits.geofence_min_m = [0, 0]", "at least 3"),
    ("limits.geofence_max_m=[1, 1, -1]", "limits.geofence_max_m = [1.0, 1.0, -1.0]", "z must exceed"),
    ("limits.pose_timeout_s=0.001", "limits.pose_timeout_s = 0.001", "one loop period"),
    ('limits.breach_action="panic"', "limits.breach_action = 'panic'", "descend"),
    ("limits.preflight_samples=0", "limits.preflight_samples = 0", "greater than or equal to 1"),
    ("stick_map.angle_limit_deg=100", "stick_map.angle_limit_deg = 100", "less than or equal to 85"),
    ("stick_map.angle_limit_deg=45.5", "stick_map.angle_limit_deg = 45.5", "whole number"),
    ('stick_map.rates_type="kiss"', "stick_map.rates_type = 'kiss'", "actual"),
    ("stick_map.rates.roll.expo=101", "stick_map.rates.roll.expo = 101", "less than or equal to 100"),
    ("stick_map.thrust_table={us=[1000, 1500], thrust_n=[0, 5]}", "stick_map.thrust_table", "only stick_map.thrust"),
    ("stick_map.thrust.us=2500", "stick_map.thrust.us = 2500", "less than 2000"),
    ('stick_map.thrust={source="from_plant"}', "stick_map.thrust.source", "no plant"),
    ("aux.angle=1", "aux.angle = 1", "differ from arm"),
    ("aux.override=2", "aux.override = 2", "differ"),
    ("aux.range_us=[1710, 2100]", "aux.range_us = [1710, 2100]", "25"),
    ("aux.range_us=[1800, 1900]", "aux.on_us = 2000", "inside range_us"),
    ("log_dir=3", "log_dir = 3", "valid string"),
    ("bogus=1", "bogus: unknown key", "allowed keys here: name, mode, pose"),
]


@pytest.mark.parametrize("override, where, allowed", BAD, ids=[b[0] for b in BAD])
def test_each_bad_field_is_named(override, where, allowed):
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(PAPER, [override])
    err = exc.value
    assert err.source == str(PAPER) or err.source == "overrides"
    line = next((p for p in err.problems if p.startswith(where)), None)
    assert line is not None, err.problems
    assert allowed in line, line


def test_udp_link_address_checked():
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(SITL, ['fc.address="localhost"'])
    assert exc.value.problems == ["fc.address = 'localhost': must be HOST:PORT with a port in 1…65535, "
                                  "e.g. '192.168.4.1:8888' or '[::1]:5761'"]


def test_several_problems_reported_at_once():
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(PAPER, ["rates.loop_hz=0", "outer_loop.mass_kg=0", "aux.arm=20"])
    assert len(exc.value.problems) == 3
    assert str(exc.value).startswith(f"invalid lab configuration {PAPER}:\n  ")


def test_missing_file_syntax_and_required(tmp_path):
    with pytest.raises(LabConfigError, match="cannot read"):
        load_lab_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("mode = \n")
    with pytest.raises(LabConfigError, match="TOML syntax error"):
        load_lab_config(bad)
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(empty)
    assert set(exc.value.problems) == {"mode: required field missing", "pose: required field missing",
                                       "fc: required field missing", "outer_loop: required field missing"}


def test_replay_log_must_exist(tmp_path):
    with pytest.raises(LabConfigError, match=r"pose.log = 'missing.qalog': file not found"):
        load_lab_config(SITL, ['pose={kind="replay", log="missing.qalog"}'])
    with pytest.raises(LabConfigError, match="--set"):
        load_lab_config(SITL, ["no_equals_sign"])


def test_nothing_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(LabConfigError):
        load_lab_config(PAPER, ["rates.loop_hz=0"])
    load_lab_config(PAPER)
    assert list(tmp_path.iterdir()) == []
    assert math.isfinite(load_lab_config(PAPER).hover_thrust_n)


def test_period_bounds_name_the_period_in_seconds():
    from quadadrc.runtime.labconfig import LabConfigError, load_lab_config
    for key, val, msg in (("rates.busy_wait_s", "0.01", "must be shorter than one loop period (0.0050 s)"),
                          ("limits.pose_timeout_s", "0.001", "must be at least one loop period (0.0050 s)")):
        with pytest.raises(LabConfigError) as e:
            load_lab_config("examples/lab-paper.toml", [f"{key}={val}"])
        assert any(p.startswith(f"{key} = {val}") and msg in p for p in e.value.problems), e.value.problems
