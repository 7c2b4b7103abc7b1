"""Every input boundary of the configuration files (issue 8): hostile files, hostile
``--set`` values, random mutations of the shipped files, and the checks at load that
``quadadrc fly`` / ``quadadrc simulate`` would otherwise only meet after arming or at run
time. Only LabConfigError / ScenarioError may come out, each problem on one line; a
configuration that loads is always accepted by the core."""
from __future__ import annotations

import copy
import json
import math
import os
import socket
import threading
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadadrc import core
from quadadrc._core import lib
from quadadrc.runtime import labconfig
from quadadrc.runtime.labconfig import LabConfigError, load_lab_config, validate_lab_config
from quadadrc.runtime.safety import SafetyLimits
from quadadrc.scenario import (ScenarioError, check_with_core, core_config, flight_variants, is_flight,
                               load_scenario, parse_overrides, validate_scenario)
from quadadrc.sticks import StickMap
from quadadrc.validation import MAX_FILE_BYTES, MAX_NESTING

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "lab-paper.toml"
SITL = ROOT / "examples" / "lab-sitl.toml"
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))
PAPER_SIM = ROOT / "scenarios" / "paper-sim.toml"
PAPER_FLIGHT = ROOT / "scenarios" / "paper-flight.toml"
LABS = [PAPER, SITL]

FUZZ = settings(max_examples=200, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


# ------------------------------------------------------------------ helpers

def assert_one_line_problems(exc: Exception, given: str = "") -> None:
    """The error's problems: at least one, each a non-empty single line without placeholders
    (other than those the user's own input ``given`` spelled, which a problem quotes)."""
    assert isinstance(exc, (LabConfigError, ScenarioError)), repr(exc)
    assert exc.problems
    for line in exc.problems:
        assert isinstance(line, str) and line.strip(), exc.problems
        assert "\n" not in line and "\r" not in line, line
        assert len(line) < 1000, line[:200]
        for placeholder in ("{field}", "{value}", "{why}", "{lo}", "{hz}", "{ts}", "{dt}", "{n}"):
            assert placeholder not in line or placeholder in given, line


def assert_lab_builds(cfg) -> None:
    """What ``fly`` builds before and after arming, from a configuration that loaded."""
    StickMap(labconfig.stick_map(cfg))
    core.OuterLoop(labconfig.outer_params(cfg))
    assert isinstance(labconfig.safety_limits(cfg), SafetyLimits)
    spec = cfg.reference
    core.Reference(spec.segments((0.0, 0.0, 0.0)) if spec is not None else [{"kind": "hold", "p0": [0, 0, 1]}])
    assert all(isinstance(w, str) and "\n" not in w for w in cfg.warnings)


def assert_scenario_runs_check(scn) -> None:
    """What ``simulate`` hands the core, from a scenario that loaded: the core's own check passes."""
    from quadadrc.flight import new_flight_config

    if is_flight(scn):
        for cfg in flight_variants(scn).values():
            core.check(lib.qa_flight_check(new_flight_config(cfg)), "flight")
    else:
        for name in scn.defined_controllers():
            core.check(lib.qa_sim_check(core.new_sim_config(core_config(scn, name))), name)


def load_lab_or_problems(path, overrides=()):
    try:
        cfg = load_lab_config(path, overrides)
    except LabConfigError as exc:
        assert_one_line_problems(exc, " ".join(overrides))
        return None
    assert_lab_builds(cfg)
    return cfg


def load_scenario_or_problems(path, overrides=()):
    try:
        scn = load_scenario(path, overrides)
    except ScenarioError as exc:
        assert_one_line_problems(exc, " ".join(overrides))
        return None
    assert_scenario_runs_check(scn)
    return scn


def leaves(data, prefix=()):
    """Dotted paths of every value (tables and lists included) of a parsed TOML document."""
    out = []
    if isinstance(data, dict):
        for k, v in data.items():
            out.append((*prefix, k))
            out += leaves(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out.append((*prefix, str(i)))
            out += leaves(v, (*prefix, str(i)))
    return out


def set_path(data, path, value):
    node = data
    for part in path[:-1]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    if isinstance(node, list):
        node[int(path[-1])] = value
    else:
        node[path[-1]] = value


def toml_literal(v) -> str:
    """A TOML inline literal of a Python value (for ``--set``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_literal(x)}" for k, x in v.items()) + "}"


HOSTILE_SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, -1.0, 1e-300, 1e300, 1e308, 5e-324, math.nan, math.inf, -math.inf]),
    st.integers(),
    st.sampled_from([0, -1, 2**31, 2**63, -2**63 - 1, 10**400, 10**4000]),
    st.text(max_size=20),
    st.booleans(),
)
HOSTILE_VALUES = st.recursive(HOSTILE_SCALARS,
                              lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                              max_leaves=8)
NESTED = st.integers(MAX_NESTING - 2, 200).map(lambda n: {"a": json.loads("[" * n + "]" * n)})


# ------------------------------------------------------------------ the shipped files

@pytest.mark.parametrize("path", LABS, ids=lambda p: p.name)
def test_shipped_lab_files_load_and_build(path):
    cfg = load_lab_config(path)
    assert_lab_builds(cfg)


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_shipped_scenarios_load_and_pass_the_core_check(path):
    assert_scenario_runs_check(load_scenario(path))


# ------------------------------------------------------------------ hostile files

@FUZZ
@given(st.binary(max_size=400))
def test_arbitrary_bytes_as_lab_file(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("lab") / "LAB.toml"
    path.write_bytes(raw)
    load_lab_or_problems(path)


@FUZZ
@given(st.binary(max_size=400))
def test_arbitrary_bytes_as_scenario_file(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("scn") / "s.toml"
    path.write_bytes(raw)
    load_scenario_or_problems(path)


@FUZZ
@given(st.sampled_from(LABS + SCENARIOS), st.binary(min_size=1, max_size=64), st.integers(0, 10**6))
def test_example_files_with_bytes_spliced_in(tmp_path_factory, src, junk, where):
    raw = src.read_bytes()
    at = where % len(raw)
    path = tmp_path_factory.mktemp("splice") / src.name
    path.write_bytes(raw[:at] + junk + raw[at:])
    if src in LABS:
        load_lab_or_problems(path)
    else:
        load_scenario_or_problems(path)


def test_non_utf8_names_the_byte_offset(tmp_path):
    path = tmp_path / "LAB.toml"
    path.write_bytes(b'name = "lab"\nmode = "\xe9t\xe9"\n')
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(path)
    assert exc.value.problems == ["not UTF-8 text: byte 0xe9 at offset 21 (line 2, column 9); TOML files must be UTF-8"]


@pytest.mark.parametrize("text", ["a = " + "[" * 3000 + "]" * 3000, "a = " + "{b = " * 3000 + "1" + "}" * 3000,
                                  "a = " + "[" * (MAX_NESTING + 1) + "]" * (MAX_NESTING + 1),
                                  "".join(f"[{'.'.join(['t'] * (MAX_NESTING + 1))}]\n")])
def test_deep_nesting_is_one_line_not_a_recursion_error(tmp_path, text):
    path = tmp_path / "deep.toml"
    path.write_text(text)
    for load, err in ((load_lab_config, LabConfigError), (load_scenario, ScenarioError)):
        with pytest.raises(err) as exc:
            load(path)
        assert exc.value.problems == [f"TOML nested too deeply (more than {MAX_NESTING} levels of tables or arrays)"]


def test_integer_beyond_the_int_string_limit_in_a_file(tmp_path):
    path = tmp_path / "LAB.toml"
    path.write_text("name = 1" + "0" * 5000 + "\n")
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(path)
    assert_one_line_problems(exc.value)
    assert exc.value.problems[0].startswith("TOML value refused: Exceeds the limit (4300 digits)")


def test_file_over_the_size_cap(tmp_path):
    path = tmp_path / "big.toml"
    path.write_bytes(b"# " + b"x" * MAX_FILE_BYTES + b"\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    assert exc.value.problems == [f"{path} is {MAX_FILE_BYTES + 3} bytes; a configuration file may have at most "
                                  f"{MAX_FILE_BYTES} bytes"]


def _refused_within(fn, seconds=5.0):
    """Run ``fn`` in a thread; it must finish (not block) and raise a configuration error."""
    box = {}

    def run():
        try:
            fn()
        except (LabConfigError, ScenarioError) as exc:
            box["exc"] = exc
        except BaseException as exc:  # noqa: BLE001 - reported below
            box["other"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), "reading the input blocked"
    assert "other" not in box, box.get("other")
    assert "exc" in box, "accepted"
    assert_one_line_problems(box["exc"])
    return box["exc"].problems


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_fifo_refused_without_blocking(tmp_path):
    fifo = tmp_path / "LAB.toml"
    os.mkfifo(fifo)      # nobody ever writes: an open() for reading would block forever
    assert _refused_within(lambda: load_lab_config(fifo)) == [f"{fifo} is a FIFO (named pipe), not a regular file"]
    assert _refused_within(lambda: load_scenario(fifo)) == [f"{fifo} is a FIFO (named pipe), not a regular file"]


def test_device_directory_and_socket_refused(tmp_path):
    if Path("/dev/zero").exists():   # endless: reading it would never finish
        assert _refused_within(lambda: load_lab_config("/dev/zero")) == \
            ["/dev/zero is a character device, not a regular file"]
    assert _refused_within(lambda: load_scenario(tmp_path)) == [f"{tmp_path} is a directory, not a regular file"]
    sock_path = tmp_path / "s.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(str(sock_path))
        assert _refused_within(lambda: load_lab_config(sock_path)) == [f"{sock_path} is a socket, not a regular file"]
    finally:
        sock.close()


def test_missing_file_and_extends_to_a_fifo(tmp_path):
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(tmp_path / "none.toml")
    assert exc.value.problems == [f"cannot read {tmp_path / 'none.toml'}: No such file or directory"]
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "base.toml")
        child = tmp_path / "child.toml"
        child.write_text('extends = "base.toml"\n')
        problems = _refused_within(lambda: load_scenario(child))
        assert problems == [f"{tmp_path / 'base.toml'} is a FIFO (named pipe), not a regular file"]


# ------------------------------------------------------------------ --set

@FUZZ
@given(st.text(max_size=60))
def test_arbitrary_set_strings(item):
    for path in (SITL, PAPER_SIM):
        if path.parent.name == "examples":
            load_lab_or_problems(path, [item])
        else:
            load_scenario_or_problems(path, [item])


@FUZZ
@given(st.sampled_from(["run.log_every", "run.duration_s", "outer_loop.observer.x.r", "plant.mass_kg",
                        "rates.loop_hz", "outer_loop.observer.z.r", "outer_loop.period_s", "aux.arm", "fc.max_payload_bytes", "limits.frozen_samples",
                        "pose.seed", "fc.baud", "reference.segments.0.t_begin_s", "inner_loop.sticks.us_mid"]),
       st.sampled_from(["10**400", "9" * 400, "-" + "9" * 400, "9" * 5000, "1e999", "-1e999", "nan", "inf",
                        "1e308", "2147483648", "-2147483649", "18446744073709551616", "0x7fffffffffffffff",
                        "[" * 100 + "]" * 100, "{a = {b = {c = 1}}}", "''", '"\\u0000"']))
def test_absurd_numbers_by_set_name_the_field(key, raw):
    for path in (PAPER, PAPER_SIM, PAPER_FLIGHT):
        try:
            if path.parent.name == "examples":
                cfg = load_lab_config(path, [f"{key}={raw}"])
                assert_lab_builds(cfg)
            else:
                assert_scenario_runs_check(load_scenario(path, [f"{key}={raw}"]))
        except (LabConfigError, ScenarioError) as exc:
            assert_one_line_problems(exc)
            # the problem names the field given (or says the key is unknown at its parent)
            top = key.split(".")[0]
            assert any(p.startswith((key, "--set", top, "TOML")) for p in exc.problems), exc.problems


def test_huge_log_every_is_refused_by_name_not_overflow():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_SIM, ["run.log_every=" + "9" * 400])
    assert exc.value.problems == ["run.log_every = an integer of 400 digits: input should be less than or "
                                  "equal to 2147483647"]


def test_set_value_nested_too_deeply_and_multiline():
    with pytest.raises(ScenarioError) as exc:
        parse_overrides(["run.x=" + "[" * 500 + "]" * 500, "a=1\nb=2", ".".join(["k"] * 40) + "=1"])
    assert exc.value.problems == [
        "--set run.x: TOML nested too deeply (more than 32 levels of tables or arrays)",
        "--set 'a=1\\nb=2': the value must be on one line",
        f"--set {'.'.join(['k'] * 40)[:60]}: nested too deeply (more than {MAX_NESTING} levels of keys, tables "
        "and arrays)"]


def test_list_index_of_unicode_digits_or_thousands_of_digits():
    from quadadrc.scenario import apply_overrides

    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_SIM, ["reference.segments." + "9" * 5000 + ".t_begin_s=1"])
    assert_one_line_problems(exc.value)
    assert "must index the list of" in exc.value.problems[0]
    with pytest.raises(ScenarioError) as exc:     # '²'.isdigit() is True, int('²') raises
        apply_overrides({"segments": [{}]}, [(["segments", "²", "x"], 1), (["segments", "²"], 1)])
    assert exc.value.problems == ["--set segments.².x: segments.² must index the list of 1 entries (0 … 0)",
                                  "--set segments.²: index must be 0 … 0"]
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_SIM, ["reference.segments.².t_begin_s=1", "run.a\nb=1"])
    assert [p.split(": ", 1)[1] for p in exc.value.problems] == \
        ["each part of the key may use only letters, digits, '_' and '-'"] * 2


def test_scenario_too_many_steps_names_duration():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_SIM, ["run.duration_s=1e300"])
    assert exc.value.problems == ["run.duration_s = 1e+300: is more than 2e+09 controller periods of 0.001 s; the "
                                  "core counts steps in 32 bits"]
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["run.duration_s=1e300"])
    assert exc.value.problems == ["run.duration_s = 1e+300: is more than 2e+09 inner-loop steps of 0.00025 s; the "
                                  "core counts steps in 32 bits"]


def test_flight_period_message_has_no_placeholder():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["outer_loop.period_s=0.0051"])
    assert exc.value.problems == ["outer_loop.period_s = 0.0051: not an integer multiple of the inner-loop step "
                                  "1/loop_hz = 0.00025 s"]


def test_fill_struct_refuses_numbers_c_cannot_hold():
    from quadadrc._core import ffi

    p = ffi.new("qa_sim_config *")
    for value, msg in ((10**400, "log_every = an integer of 401 digits: out of range of the C int"),
                       (2**31, "log_every = 2147483648: out of range of the C int"),
                       (1.5, "log_every must be an integer, got 1.5"),
                       (math.inf, "log_every must be an integer, got inf")):
        with pytest.raises(core.ConfigError) as exc:
            core.fill_struct(p, {"log_every": value})
        assert str(exc.value).startswith(msg), str(exc.value)
    with pytest.raises(core.ConfigError, match="dt_s = an integer of 401 digits: too large for a C double"):
        core.fill_struct(p, {"dt_s": 10**400})


# ------------------------------------------------------------------ mutations of the shipped files

def _mutations(paths):
    docs = {p: tomllib.loads(p.read_text(encoding="utf-8")) for p in paths}
    return st.sampled_from(paths).flatmap(
        lambda p: st.tuples(st.just(p), st.sampled_from(leaves(docs[p])), st.one_of(HOSTILE_VALUES, NESTED)))


@FUZZ
@given(_mutations(LABS))
def test_mutated_lab_files(case):
    path, where, value = case
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    set_path(data, where, value)
    try:
        cfg = validate_lab_config(data, str(path))
    except LabConfigError as exc:
        assert_one_line_problems(exc)
        return
    assert_lab_builds(cfg)


@FUZZ
@given(_mutations(SCENARIOS))
def test_mutated_scenarios(case):
    path, where, value = case
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    data.pop("extends", None)
    set_path(data, where, value)
    try:
        scn = validate_scenario(data, str(path))
        check_with_core(scn, source=str(path))
    except ScenarioError as exc:
        assert_one_line_problems(exc)
        return
    assert_scenario_runs_check(scn)


@FUZZ
@given(_mutations(LABS + SCENARIOS))
def test_mutations_through_set(case):
    path, where, value = case
    try:
        item = ".".join(where) + "=" + toml_literal(value)
    except ValueError:   # an integer beyond the int-string limit has no literal here
        return
    if path in LABS:
        load_lab_or_problems(path, [item])
    else:
        load_scenario_or_problems(path, [item])


@FUZZ
@given(st.sampled_from(LABS), st.floats(0.05, 20.0), st.floats(0.2, 8.0), st.floats(2.0, 400.0),
       st.sampled_from(["euler", "rk4", "zoh", "sampled"]), st.floats(20.0, 1000.0), st.floats(0.1, 100.0))
def test_physical_ranges_load_only_when_the_core_accepts(path, mass, zeta, wn, method, hz, k1):
    overrides = [f"outer_loop.mass_kg={mass!r}", f"outer_loop.observer.x.zeta={zeta!r}",
                 f"outer_loop.observer.z.wn={wn!r}", f'outer_loop.observer_method="{method}"', f"rates.loop_hz={hz!r}",
                 f"outer_loop.period_s={1.0 / hz!r}", f"outer_loop.gains.k1z={k1!r}",
                 f"outer_loop.gains.k0z={k1 * k1 / 4!r}"]
    load_lab_or_problems(path, overrides)


# ------------------------------------------------------------------ the checks at load (LAB.toml)

#: The paper's observer design on every axis (examples/lab-sitl.toml may tune its own).
PAPER_OBSERVERS = [f"outer_loop.observer.{a}={{zeta = 4.0, wn = 35.0}}" for a in "xyz"]


def _problems(path, overrides):
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(path, overrides)
    assert_one_line_problems(exc.value)
    return exc.value.problems


def test_ten_times_the_mass_is_refused_against_the_stick_map():
    problems = _problems(SITL, ["outer_loop.mass_kg=4.5"])
    assert problems == ["outer_loop.mass_kg = 4.5: hover thrust 44.15 N is 241 % of the stick map's full-throttle "
                        "18.35 N; allowed: at most 80 % so the controller keeps authority; check outer_loop.mass_kg "
                        "and the stick map's thrust (stick_map.thrust)"]


def test_hover_margin_thresholds():
    full = 18.35392
    below = labconfig.HOVER_FRACTION_WARN * full * 0.99 / 9.81
    between = (labconfig.HOVER_FRACTION_WARN + labconfig.HOVER_FRACTION_MAX) / 2 * full / 9.81
    above = labconfig.HOVER_FRACTION_MAX * full * 1.01 / 9.81
    assert not any("hover thrust" in w for w in load_lab_config(SITL, [f"outer_loop.mass_kg={below!r}"]).warnings)
    warned = load_lab_config(SITL, [f"outer_loop.mass_kg={between!r}"]).warnings
    assert any(w.startswith("outer_loop.mass_kg = ") and "little margin" in w for w in warned), warned
    assert _problems(SITL, [f"outer_loop.mass_kg={above!r}"])[0].startswith("outer_loop.mass_kg = ")
    # the hover thrust the supervisor uses is named when it is the one given
    assert _problems(SITL, ["limits.hover_thrust_n=17.0"])[0].startswith("limits.hover_thrust_n = 17: hover thrust")
    assert _problems(SITL, ["limits.hover_thrust_n=0.2"])[0].startswith(
        "limits.hover_thrust_n = 0.2: hover thrust 0.2 N is at or below the thrust at min_check_us")


def test_controller_thrust_limit_beyond_the_stick_map():
    assert _problems(SITL, ["outer_loop.thrust_max_n=30.0"]) == [
        "outer_loop.thrust_max_n = 30: beyond what the stick map can send; allowed: <= 18.3539 N (thrust at full throttle)"]


def test_observer_beyond_nyquist_and_refused_by_the_core_name_the_user_field():
    assert _problems(SITL, [*PAPER_OBSERVERS, "outer_loop.observer.y.wn=3500"]) == [
        "outer_loop.observer.y.wn = 3500: the fastest observer pole 2.756e+04 rad/s is beyond the Nyquist rate "
        "π / outer_loop.period_s = 628.3 rad/s; lower the observer bandwidth or shorten the period"]
    problems = _problems(PAPER, ["outer_loop.observer.x.wn=75"])        # rk4 unstable at 5 ms
    assert len(problems) == 1 and problems[0].startswith(
        "outer_loop.observer.x.wn = 75: refused by the core: the discretized observer is unstable at "
        "outer_loop.period_s = 0.005 with outer_loop.observer_method = 'rk4'")
    assert "obs" not in problems[0].replace("observer", "") and "lambda" not in problems[0]


def test_controller_poles_against_the_loop_period_and_the_observer():
    assert _problems(SITL, [*PAPER_OBSERVERS, "outer_loop.gains.k1z=600", "outer_loop.gains.k0z=90000"]) == [
        "outer_loop.gains.k1z = 600, outer_loop.gains.k0z = 90000: the closed-loop pole 300 rad/s × dt = 1.5 exceeds "
        "1 at outer_loop.period_s = 0.005; lower the gains or shorten the period"]
    warned = load_lab_config(SITL, [*PAPER_OBSERVERS, "outer_loop.gains.k1z=30", "outer_loop.gains.k0z=225"]).warnings
    assert warned == ("outer_loop.gains.k1z = 30, outer_loop.gains.k0z = 225: the closed-loop pole 15 rad/s is "
                      "faster than the slowest observer pole 4.446 rad/s (outer_loop.observer); the estimates lag "
                      "the loop they feed — raise the observer bandwidth or lower the gains",)


def test_paper_lab_loads_with_the_hold_bias_warning_and_sitl_without():
    paper = load_lab_config(PAPER)     # no [reference]: the 1 m climb in 3 s (0.867 m/s at most)
    assert paper.warnings == ("outer_loop.observer_method = 'rk4': at outer_loop.period_s = 0.005 the held "
                              "measurement biases the z disturbance estimate by 0.143 m/s² per m/s, 0.124 m/s² at "
                              "the reference's 0.867 m/s (a steady error of about 1.4 cm), above "
                              "outer_loop.hold_bias_max_mps2 = 0.02; observer_method = 'sampled' has no such bias",)
    assert load_lab_config(SITL).warnings == ()
    zoh = load_lab_config(SITL, [*PAPER_OBSERVERS, 'outer_loop.observer_method="zoh"',
                                 'outer_loop.hold_bias="warn"']).warnings
    # x is fastest on the spiral onto the circle (radial + tangential: 0.319 m/s), y on the circle
    assert zoh == ("outer_loop.observer_method = 'zoh': at outer_loop.period_s = 0.005 the held measurement biases "
                   "the x disturbance estimate by 0.0862 m/s² per m/s, 0.0275 m/s² at the reference's 0.319 m/s "
                   "(a steady error of about 1.2 cm), above outer_loop.hold_bias_max_mps2 = 0.02; observer_method = "
                   "'sampled' has no such bias",
                   "outer_loop.observer_method = 'zoh': at outer_loop.period_s = 0.005 the held measurement biases "
                   "the y disturbance estimate by 0.0862 m/s² per m/s, 0.0271 m/s² at the reference's 0.314 m/s "
                   "(a steady error of about 1.2 cm), above outer_loop.hold_bias_max_mps2 = 0.02; observer_method = "
                   "'sampled' has no such bias",
                   "outer_loop.observer_method = 'zoh': at outer_loop.period_s = 0.005 the held measurement biases "
                   "the z disturbance estimate by 0.0862 m/s² per m/s, 0.0747 m/s² at the reference's 0.867 m/s "
                   "(a steady error of about 0.83 cm), above outer_loop.hold_bias_max_mps2 = 0.02; observer_method "
                   "= 'sampled' has no such bias")
    refused = _problems(SITL, [*PAPER_OBSERVERS, 'outer_loop.observer_method="zoh"'])   # default: "refuse"
    assert [p.endswith("(or set outer_loop.hold_bias = 'warn')") for p in refused] == [True, True, True]
    assert load_lab_config(SITL, ['outer_loop.observer_method="zoh"', 'outer_loop.hold_bias="off"']).warnings == ()


@pytest.mark.parametrize("method", ["euler", "rk4", "zoh", "sampled"])
def test_hold_bias_matches_a_long_ramp_through_the_core(method):
    """Oracle: step the core's observer along a 1 m/s ramp until it settles and read ξ̂."""
    lam = core.gpio_gains_hurwitz(1, 4.0, 35.0, None)
    dt = 0.005
    gpio = core.GPIO(lam, dt, method)
    gpio.state = [0.0, 1.0, 0.0]
    for k in range(1, 4001):          # 20 s: the slowest pole (4.45 rad/s) has settled to 1e-38
        x = gpio.step(k * dt, 0.0)
    assert labconfig.hold_bias_per_speed(lam, dt, method) == pytest.approx(x[2], abs=1e-9)
    expected = {"euler": 0.0, "sampled": 0.0, "rk4": -0.1429, "zoh": -0.0862}[method]
    assert x[2] == pytest.approx(expected, abs=1e-4)            # README: 0.29 m/s² at 2 m/s (rk4)


def test_observer_poles_are_the_design():
    cfg = load_lab_config(SITL, PAPER_OBSERVERS)
    poles = labconfig.observer_poles(cfg)          # (s + 35)(s² + 280 s + 1225)
    root = 35.0 * math.sqrt(15.0)
    assert poles == pytest.approx(sorted([140.0 - root, 35.0, 140.0 + root]))


# ------------------------------------------------------------------ addresses, new fields

def test_ipv6_literals():
    cfg = load_lab_config(SITL, ['fc.address="[::1]:5761"'])
    assert (cfg.fc.host, cfg.fc.port_number, cfg.fc.is_ipv6) == ("::1", 5761, True)
    family = socket.getaddrinfo(cfg.fc.host, cfg.fc.port_number, type=socket.SOCK_STREAM)[0][0]
    assert family == socket.AF_INET6     # what TcpTransport's create_connection will open
    assert _problems(SITL, ['fc.address="::1:5761"']) == [
        "fc.address = '::1:5761': an IPv6 address needs brackets, e.g. '[::1]:5761'"]
    assert _problems(SITL, ['fc.address="[::g]:5761"'])[0].startswith("fc.address = '[::g]:5761': [::g] is not an IPv6")
    assert _problems(SITL, ['fc.address="[::1]5761"'])[0].startswith("fc.address = '[::1]5761': must be HOST:PORT")
    assert _problems(SITL, ['fc.kind="udp"', 'fc.address="[::1]:8888"']) == [
        "fc.address = '[::1]:8888': IPv6 is not supported by the UDP link (an IPv4 socket); give an IPv4 address "
        "or host name, or use kind = 'tcp'"]
    assert load_lab_config(SITL, ['pose.bind="::1"']).pose.bind_host == "::1"
    assert load_lab_config(SITL, ['pose.bind="[::1]"']).pose.bind_host == "::1"
    assert _problems(SITL, ['pose.bind="[::g]"'])[0].startswith("pose.bind = '[::g]': [::g] is not an IPv6")
    assert _problems(SITL, ['fc.address="192.168.4.300:8888"'])[0].startswith(
        "fc.address = '192.168.4.300:8888': 192.168.4.300 is not an IPv4 address")
    assert _problems(SITL, ['fc.address="bad host:1"'])[0].startswith("fc.address = 'bad host:1': 'bad host' is not")
    assert load_lab_config(SITL, ['fc.address="sitl.local:5761"']).fc.host == "sitl.local"


def test_max_payload_bytes():
    assert load_lab_config(SITL).fc.max_payload_bytes == 320
    assert load_lab_config(PAPER, ["fc.max_payload_bytes=64"]).fc.max_payload_bytes == 64
    assert _problems(SITL, ["fc.max_payload_bytes=4097"]) == [
        "fc.max_payload_bytes = 4097: input should be less than or equal to 4096"]
    assert _problems(PAPER, ["fc.max_payload_bytes=63"]) == [
        "fc.max_payload_bytes = 63: input should be greater than or equal to 64"]
    assert _problems(SITL, ['fc.max_payload_bytes="512"'])[0].startswith("fc.max_payload_bytes = '512': input should")


def test_pose_formats():
    assert load_lab_config(SITL).pose.format == "qap1"          # the bridge sends QAP1
    assert load_lab_config(SITL, ["pose.format='json'"]).pose.format == "json"
    assert load_lab_config(SITL, ["pose.format='doubles'"]).pose.format == "doubles"
    problems = _problems(SITL, ["pose.format='QAP2'"])
    assert problems[0].startswith("pose.format = 'QAP2': input should be 'json', 'doubles' or 'qap1'")


def test_format_value_never_raises_on_big_or_deep_values():
    from quadadrc.validation import format_value

    assert format_value(10**5000) == "an integer of 5001 digits"
    assert format_value(list(range(10**5))).startswith("[0, 1, 2")
    deep = []
    for _ in range(5000):
        deep = [deep]
    assert format_value(deep) == "(a list)"
    assert format_value(np.float64(0.5)) == "0.5" and format_value(np.int32(7)) == "7"


# ------------------------------------------------------------------ the checks at load (scenarios)

def test_flight_sections_refused_as_a_whole_name_the_field():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["inner_loop.pidsum_limit=0.5"])
    assert exc.value.problems == ["inner_loop.pidsum_limit = 0.5: refused by the core: a parameter is out of its "
                                  "allowed range"]
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["inner_loop.sticks.us_max=1200.0"])
    assert exc.value.problems[0].startswith("inner_loop.sticks.us_max = 1200.0: input should be greater than or "
                                            "equal to 1750")   # StickMapSpec's bound (the receiver range)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["inner_loop.sticks.us_min=1250", "inner_loop.sticks.us_mid=1260"])
    assert exc.value.problems == ["inner_loop.sticks.us_min = 1250.0: refused by the core: a parameter is out of its "
                                  "allowed range"]


def test_unstable_observer_names_the_scenario_fields():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["outer_loop.observer.z.wn=80"])
    assert exc.value.problems == [
        "outer_loop.observer.z.wn = 80: the fastest observer pole 629.8 rad/s is beyond the Nyquist rate "
        "π / outer_loop.period_s = 628.3 rad/s; lower the observer bandwidth or shorten the period"]
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["outer_loop.observer.z.wn=75"])
    assert exc.value.problems == [
        "outer_loop.observer.z.wn = 75: refused by the core: the discretized observer is unstable at "
        "outer_loop.period_s = 0.005 with outer_loop.observer_method = 'rk4'; lower the observer bandwidth, "
        "shorten the period or use observer_method = 'sampled'"]


def test_mocap_latency_beyond_the_ring_names_latency():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(PAPER_FLIGHT, ["sensing.mocap.latency_s=0.5"])
    assert exc.value.problems == ["sensing.mocap.latency_s = 0.5: refused by the core: holds more than 62 frames "
                                  "(its ring) at rate_hz = 200; allowed: latency_s + jitter_s <= 0.31 s"]


def test_a_file_name_with_a_newline_stays_on_one_line(tmp_path):
    path = tmp_path / "a\nb.toml"
    path.mkdir()
    with pytest.raises(LabConfigError) as exc:
        load_lab_config(path)
    assert exc.value.problems == [f"{str(path)!r} is a directory, not a regular file"]


def test_thrust_limit_below_weight_and_tilt_command_beyond_the_breach():
    assert _problems(SITL, ["outer_loop.thrust_max_n=4.0"]) == [
        "outer_loop.thrust_max_n = 4: at or below m g = 4.415 N (outer_loop.mass_kg × g); the controller could not "
        "hold hover; allowed: > 4.415 N"]
    with pytest.raises(ScenarioError) as exc:        # the paper model: the laws use the plant's mass
        load_scenario(PAPER_SIM, ["plant.mass_kg=5.0"])
    assert exc.value.problems == ["plant.mass_kg = 5: m g = 49.05 N (the mass the laws use × g) is at or above "
                                  "outer_loop.thrust_max_n = 40; the controller could not hold hover"]
    warned = load_lab_config(PAPER, ["outer_loop.angle_max_rad=0.8"]).warnings
    assert warned[0] == ("outer_loop.angle_max_rad = 0.8: the controller may command a tilt at or beyond "
                         "limits.tilt_limit_rad = 0.7, which the supervisor treats as a breach (descend); keep "
                         "angle_max_rad below it")
    warned = load_lab_config(SITL, ["stick_map.angle_limit_deg=20.0", "outer_loop.angle_max_rad=0.4"]).warnings
    assert warned == ("outer_loop.angle_max_rad = 0.4: beyond stick_map.angle_limit_deg = 20° (0.349 rad); the stick "
                      "map clips the command",)
