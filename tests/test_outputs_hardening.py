"""Every input boundary of `quadadrc simulate` and `quadadrc compare` (issue 8): output
locations checked before work, names checked, the run set replaced as a unit under
SIGINT/SIGTERM (old set or new set, never a mix), the memory budget, hostile runs in
compare, and summary.json fuzzed."""
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadadrc import core, outputs
from quadadrc.cli import main
from quadadrc.flight import FLIGHT_SIGNALS
from quadadrc.scenario import core_config, load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "scenarios" / "paper-sim.toml")
QUADADRC = Path(sys.executable).with_name("quadadrc")
CONTROLLERS = ("adrc", "ct", "pid")


def simulate_args(out: Path, duration: float, *extra: str) -> list[str]:
    return ["simulate", PAPER, "--out", str(out), "-q", "--set", f"run.duration_s={duration}",
            "--set", f"run.transient_s={duration / 2}", *extra]


def run_set_state(out: Path) -> tuple[str, float]:
    """(run id, duration) of a complete, self-consistent run set at ``out``; fails otherwise."""
    manifest = json.loads((out / outputs.MANIFEST).read_text())
    rid = manifest["run_id"]
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert on_disk == set(manifest["files"]) | {outputs.MANIFEST}, "files not in the manifest, or missing"
    for name, size in manifest["files"].items():
        assert (out / name).stat().st_size == size, name
    durations = set()
    for c in CONTROLLERS:
        summary = json.loads((out / c / "summary.json").read_text())
        table = pq.read_table(out / c / "timeseries.parquet")
        assert summary["run_id"] == rid
        assert table.schema.metadata[outputs.RUN_ID_KEY.encode()].decode() == rid
        csv = pacsv.read_csv(out / c / "timeseries.csv")
        assert csv.num_rows == table.num_rows == summary["samples"]
        durations.add(summary["scenario"]["run"]["duration_s"])
    assert len(durations) == 1
    figures = sorted((out / "figures").iterdir())
    assert len(figures) == 12
    for f in figures:
        assert f"quadadrc run {rid}".encode() in f.read_bytes(), f.name
    assert f"run id {rid}" in (out / "comparison.md").read_text()
    return rid, durations.pop()


# --------------------------------------------------------------------------- signals

@pytest.fixture(scope="module")
def old_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("old") / "paper"
    t0 = time.perf_counter()
    r = subprocess.run([str(QUADADRC), *simulate_args(out, 1.0)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return out, time.perf_counter() - t0


@pytest.mark.parametrize("seed", [8])
def test_a_signal_at_any_moment_leaves_the_old_set_or_the_new_one(old_set, tmp_path, seed):
    old, t_old = old_set
    old_id, _ = run_set_state(old)
    rng = random.Random(seed)
    t_new = 1.2 * t_old                       # the new run is 1.5 × as long; start-up and figures dominate
    moments = sorted(rng.uniform(0.15, 1.0) * t_new for _ in range(6)) + [120.0]   # the last one: never
    outcomes = []
    for i, when in enumerate(moments):
        sig = (signal.SIGTERM, signal.SIGINT)[i % 2]
        out = tmp_path / f"m{i}" / "paper"
        shutil.copytree(old, out)
        proc = subprocess.Popen([str(QUADADRC), *simulate_args(out, 1.5)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        try:
            proc.wait(timeout=when)           # finished first: the new set must be complete
        except subprocess.TimeoutExpired:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        rid, duration = run_set_state(out)
        label = f"moment {when:.2f} s, {sig.name}, exit {proc.returncode}"
        assert (rid, duration) == (old_id, 1.0) or (rid != old_id and duration == 1.5), label
        assert proc.returncode in (0, 128 + sig, -sig), label + err   # -sig: before the CLI took over
        assert "Traceback" not in err or proc.returncode == -sig, label + err
        assert sorted(p.name for p in out.parent.iterdir()) == ["paper"], label   # no temporary left
        outcomes.append(proc.returncode)
    # the moments spread over the run: some are caught by the CLI, which then keeps the old set;
    # the run left alone replaces it
    assert any(code == 128 + s for code, s in zip(outcomes, [signal.SIGTERM, signal.SIGINT] * 3)), outcomes
    assert outcomes[-1] == 0 and run_set_state(out)[0] != old_id


def test_kill_9_leaves_a_hidden_temporary_that_is_never_read_and_is_cleaned(old_set, tmp_path):
    old, t_old = old_set
    old_id, _ = run_set_state(old)
    out = tmp_path / "k" / "paper"
    shutil.copytree(old, out)
    proc = subprocess.Popen([str(QUADADRC), *simulate_args(out, 2.0)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not any(outputs.is_leftover(p) for p in out.parent.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3 * t_old)                   # inside the run, files being written
    proc.kill()
    proc.wait(timeout=30)
    leftovers = [p for p in out.parent.iterdir() if outputs.is_leftover(p)]
    assert leftovers and run_set_state(out)[0] == old_id
    assert outputs.find_runs(out.parent / "paper") == [out / c for c in CONTROLLERS]
    with pytest.raises(FileNotFoundError, match="temporary"):
        outputs.find_runs(leftovers[0])
    assert outputs.clean_leftovers(out) == leftovers and not any(p.exists() for p in leftovers)


def test_run_set_left_without_commit_changes_nothing(tmp_path):
    final = tmp_path / "set"
    final.mkdir()
    (final / "comparison.md").write_text("old")
    with pytest.raises(RuntimeError):
        with outputs.RunSet(final, "test") as rs:
            outputs.write_text(rs.dir / "comparison.md", "new")
            raise RuntimeError("a run failed")
    assert (final / "comparison.md").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]
    with outputs.RunSet(final, "test") as rs:
        outputs.write_text(rs.dir / "comparison.md", "new")
        rs.commit()
    assert (final / "comparison.md").read_text() == "new" and outputs.read_manifest(final)["run_id"] == rs.run_id
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"] and rs.swap_s < 1.0


def test_swap_without_renameat2_renames_twice(tmp_path, monkeypatch):
    monkeypatch.setattr(outputs, "_exchange", lambda a, b: False)
    final = tmp_path / "set"
    for text in ("first", "second"):
        with outputs.RunSet(final, "test") as rs:
            outputs.write_text(rs.dir / "comparison.md", text)
            rs.commit()
    assert (final / "comparison.md").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]


# --------------------------------------------------------------------------- hostile places and names

def _hostile_out(tmp: Path) -> dict:
    (tmp / "a_file").write_text("keep")
    (tmp / "foreign").mkdir()
    (tmp / "foreign" / "notes.txt").write_text("keep")
    return {
        "a file": (tmp / "a_file", "not a directory"),
        "under a file": (tmp / "a_file" / "x", "not a directory"),
        "current directory": (Path("."), "current directory"),
        "parent of it": (Path(".."), "current directory"),
        "root": (Path("/"), "root"),
        "foreign directory": (tmp / "foreign", "notes.txt"),
        "NUL in the path": (Path(str(tmp / "a\0b")), "usable"),
        "special file system": (Path("/proc/quadadrc-out"), "not writable"),
        "name too long": (tmp / ("x" * 250), "too long"),
    }


@pytest.mark.parametrize("case", ["a file", "under a file", "current directory", "parent of it", "root",
                                  "foreign directory", "NUL in the path", "special file system", "name too long"])
def test_hostile_out_paths_exit_2_before_any_work(case, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    out, needle = _hostile_out(tmp_path)[case]
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    t0 = time.perf_counter()
    code = main(simulate_args(out, 40.0))     # a full-length run: refused before it starts
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert time.perf_counter() - t0 < 5.0
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before
    assert (tmp_path / "a_file").read_text() == "keep"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only directory")
def test_unwritable_parent_exit_2(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    assert main(simulate_args(ro / "out", 1.0)) == 2 and "not writable" in capsys.readouterr().err


HOSTILE_NAMES = ["..", ".", "", "a/b", "a\\b", "a\0b", "a\nb", "\x1b[31mred", "-rf", "+x", ".hidden",
                 "x" * 65, "ünï", "a b", "/etc", "..."]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_hostile_names_are_refused(name):
    with pytest.raises(outputs.OutputError, match="cannot be a file name|must be a string"):
        outputs.check_name(name, "run name")


def test_good_names_pass():
    for name in ("adrc", "no_wind", "paper-sim", "wn40.v2", "a+b", "x" * 64):
        assert outputs.check_name(name, "run name") == name


@pytest.mark.parametrize("name", ["..", ".", "x" * 65])
def test_scenario_name_cannot_escape_the_out_folder(name, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = main(["simulate", PAPER, "-q", "--set", f"name={name!r}", "--set", "run.duration_s=1",
                 "--set", "run.transient_s=0.5"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err and "name" in err
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- memory budget

@pytest.mark.parametrize("overrides, needle", [
    (["run.duration_s=1e6"], "GiB"),                           # 1e9 rows of 58 signals for 3 runs
    (["run.duration_s=100", "run.memory_budget_gib=0.05"], "run.memory_budget_gib = 0.05 GiB"),
])
def test_oversize_run_is_refused_naming_the_fields_and_the_size(overrides, needle, tmp_path, capsys,
                                                                monkeypatch):
    def never(*a, **k):
        raise AssertionError("the run was started")

    monkeypatch.setattr(core, "simulate", never)   # refused before the core allocates or runs
    sets = [a for o in overrides for a in ("--set", o)]
    code = main(["simulate", PAPER, "--out", str(tmp_path / "o"), "-q", *sets])
    err = capsys.readouterr().err
    assert code == 2 and needle in err
    assert "run.duration_s" in err and "run.log_every" in err and "GiB" in err
    assert not (tmp_path / "o").exists()


def test_flight_oversize_run_is_refused_with_its_size(tmp_path, capsys):
    code = main(["simulate", str(ROOT / "scenarios" / "paper-flight-wind.toml"), "--out", str(tmp_path / "o"),
                 "-q", "--set", "run.duration_s=1e5"])
    err = capsys.readouterr().err
    need = outputs.run_set_bytes(round(1e5 / 0.005) + 1, len(FLIGHT_SIGNALS), 2) / 2**30   # wind + no_wind
    assert code == 2 and f"needs {need:.3g} GiB" in err and "run.log_every" in err
    assert need > 4 and not (tmp_path / "o").exists()


def test_the_budget_is_an_upper_estimate_of_a_short_run():
    # measured (ru_maxrss, 2 001 … 600 001 rows) within the estimate; here the formula's parts
    one = outputs.run_set_bytes(40001, len(core.SIGNALS), 1)
    three = outputs.run_set_bytes(40001, len(core.SIGNALS), 3)
    assert three - outputs.FIXED_BYTES == pytest.approx(3 * (one - outputs.FIXED_BYTES))
    assert one > 40001 * len(core.SIGNALS) * 8                 # at least the core's buffer


def test_core_refuses_a_log_buffer_over_its_budget_before_allocating():
    scn = load_scenario(PAPER, ["run.duration_s=2", "run.transient_s=1"])
    with pytest.raises(core.BudgetError, match="GiB"):
        core.simulate(core_config(scn, "adrc"), memory_budget_gib=1e-4)
    with pytest.raises(core.BudgetError, match="log_every"):
        core.simulate_batch([core_config(scn, "adrc")] * 2, log=True, memory_budget_gib=1e-4)
    assert core.simulate(core_config(scn, "adrc")).summary["steps"] == 2000


# --------------------------------------------------------------------------- early divergence

def test_a_run_that_diverges_at_once_is_reported_and_every_file_written(tmp_path, capsys):
    out = tmp_path / "div"
    code = main(simulate_args(out, 1.0, "--set", "initial_state.position_m=[0, 0, 2e6]"))
    captured = capsys.readouterr()
    assert code == 0 and "Traceback" not in captured.err
    rid, _ = run_set_state(out)
    md = (out / "comparison.md").read_text()
    assert "yes, t = 0.001 s" in md and "no index can be computed" in md
    s = json.loads((out / "adrc" / "summary.json").read_text())
    assert s["diverged"] is True and s["diverged_at_s"] == pytest.approx(0.001) and s["samples"] == 1
    assert s["position_index_settle_s"] is None and s["index_notes"]


# --------------------------------------------------------------------------- compare

@pytest.fixture(scope="module")
def one_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "ps"
    assert main(["simulate", PAPER, "-c", "adrc", "--out", str(out), "-q", "--set", "run.duration_s=1",
                 "--set", "run.transient_s=0.5"]) == 0
    return out / "adrc"


def _break_summary(d: Path, data: bytes) -> None:
    (d / "summary.json").write_bytes(data)


def _break_parquet(d: Path, table) -> None:
    pq.write_table(table, d / "timeseries.parquet")


def _table(d: Path) -> pa.Table:
    return pq.read_table(d / "timeseries.parquet")


HOSTILE_RUNS = {
    "summary not JSON": (lambda d: _break_summary(d, b"{not json"), "summary.json: not valid JSON"),
    "summary a list": (lambda d: _break_summary(d, b"[1, 2]"), "expected a JSON object, got list"),
    "summary not UTF-8": (lambda d: _break_summary(d, b'{"a": "\xff\xfe"}'), "not UTF-8"),
    "summary NaN token": (lambda d: _break_summary(d, b'{"rms_window_s": NaN}'), "not strict JSON"),
    "summary deep": (lambda d: _break_summary(d, b"[" * 100_000), "summary.json: not valid JSON"),
    "summary window a string": (lambda d: _break_summary(d, b'{"rms_window_s": "1"}'), "rms_window_s"),
    "summary window zero": (lambda d: _break_summary(d, b'{"rms_window_s": 0}'), "rms_window_s"),
    "summary a directory": (lambda d: (d / "summary.json").unlink() or (d / "summary.json").mkdir(),
                            "no run here"),
    "parquet garbage": (lambda d: (d / "timeseries.parquet").write_bytes(b"PAR1 garbage"), "not a readable Parquet"),
    "parquet truncated": (lambda d: (d / "timeseries.parquet").write_bytes(
        (d / "timeseries.parquet").read_bytes()[:5000]), "not a readable Parquet"),
    "signal missing": (lambda d: _break_parquet(d, _table(d).drop(["thrust_n"])), "missing the signals thrust_n"),
    "signal text": (lambda d: _break_parquet(d, _table(d).set_column(
        0, "t_s", pa.array(["x"] * _table(d).num_rows))), "not numbers"),
    "time not uniform": (lambda d: _break_parquet(d, _table(d).set_column(
        0, "t_s", pa.array(np.sort(np.random.default_rng(1).uniform(0, 1, _table(d).num_rows))))), "uniform"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE_RUNS))
def test_compare_refuses_a_hostile_run_in_one_line_naming_the_file(case, one_run, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(one_run, bad)
    breaker, needle = HOSTILE_RUNS[case]
    breaker(bad)
    out = tmp_path / "cmp"
    code = main(["compare", str(one_run), str(bad), "--out", str(out), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and str(bad) in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_directory_that_is_not_a_run_exit_2(one_run, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["compare", str(one_run), str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "no run here" in capsys.readouterr().err


def test_compare_never_overwrites_its_inputs_and_needs_force(one_run, tmp_path, capsys):
    assert main(["compare", str(one_run), str(one_run), "--out", str(one_run / "figs"), "-q"]) == 2
    assert main(["compare", str(one_run), str(one_run), "--out", str(one_run.parent), "-q"]) == 2
    assert capsys.readouterr().err.count("overlaps the input") == 2
    out = tmp_path / "c"
    assert main(["compare", str(one_run), str(one_run), "--out", str(out), "-q"]) == 0
    first = outputs.read_manifest(out)["run_id"]
    assert main(["compare", str(one_run), str(one_run), "--out", str(out), "-q"]) == 2
    assert "--force" in capsys.readouterr().err and outputs.read_manifest(out)["run_id"] == first
    assert main(["compare", str(one_run), str(one_run), "--out", str(out), "-q", "--force"]) == 0
    assert outputs.read_manifest(out)["run_id"] != first
    assert sorted(p.name for p in out.iterdir()) == ["comparison.md", "figures", "runset.json"]


def test_find_runs_skips_hidden_and_leftover_directories(one_run, tmp_path):
    root = tmp_path / "set"
    shutil.copytree(one_run, root / "adrc")
    shutil.copytree(one_run, root / ".set.quadadrc-tmp-999999999-abc" / "ghost")
    shutil.copytree(one_run, root / ".hidden")
    assert outputs.find_runs(root) == [root / "adrc"]


# --------------------------------------------------------------------------- fuzzing summary.json

def _read_or_documented_error(d: Path, data: bytes):
    (d / "summary.json").write_bytes(data)
    try:
        value = outputs.read_summary(d)
    except outputs.OutputError as exc:
        msg = str(exc)
        assert msg.startswith(str(d / "summary.json")) and "\n" not in msg
        return None
    assert isinstance(value, dict)
    return value


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=4),
    max_leaves=20)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300))
def test_fuzz_summary_bytes(tmp_path, data):
    _read_or_documented_error(tmp_path, data)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=json_values, keys=st.dictionaries(st.sampled_from(["rms_window_s", "hf_cutoff_hz", "transient_s"]),
                                                json_values, max_size=3))
def test_fuzz_summary_json_values(tmp_path, value, keys):
    doc = {**keys, "x": value} if keys else value
    got = _read_or_documented_error(tmp_path, json.dumps(doc).encode())
    if got is not None:
        assert isinstance(doc, dict)
        for k in keys:
            v = got[k]
            assert v is None or (not isinstance(v, bool) and isinstance(v, (int, float)) and v >= 0)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_the_swap_waits_until_the_new_set_is_in_place(tmp_path, monkeypatch, sig):
    from quadadrc.outputs import Interrupted, abort_on_signals

    final = tmp_path / "set"
    with outputs.RunSet(final, "test") as rs:
        outputs.write_text(rs.dir / "comparison.md", "old")
        rs.commit()
    real_swap = outputs.RunSet._swap

    def swap_signalled(self):
        os.kill(os.getpid(), sig)             # arrives between the two halves of the commit
        return real_swap(self)

    monkeypatch.setattr(outputs.RunSet, "_swap", swap_signalled)
    rs = outputs.RunSet(final, "test")
    with pytest.raises(Interrupted):
        with abort_on_signals(), rs:
            outputs.write_text(rs.dir / "comparison.md", "new")
            rs.commit()
    assert rs.committed and (final / "comparison.md").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["set"]


@pytest.mark.parametrize("library", ["replaces", "swallows"])
def test_a_signal_a_library_replaces_or_swallows_still_interrupts(tmp_path, library):
    """The handler's exception is raised wherever the main thread is: inside matplotlib's
    renderer (C++ calling back into Python) it came out as ``ValueError: Invalid bounding
    box`` and the CLI exited 1 with a traceback (make test, 2026-12-24). The job must end
    interrupted all the same, its unfinished set removed."""
    from quadadrc.outputs import Interrupted, abort_on_signals

    def library_call():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)                   # the handler raises here
        except KeyboardInterrupt:
            if library == "replaces":
                raise ValueError("Invalid bounding box") from None
            return                            # swallowed

    final = tmp_path / "set"
    with pytest.raises(Interrupted) as info:
        with abort_on_signals(), outputs.RunSet(final, "test") as rs:
            outputs.write_text(rs.dir / "comparison.md", "new")
            library_call()
            if library == "swallows":
                rs.commit()                   # the job went on and finished: the new set
    assert info.value.signum == signal.SIGTERM
    if library == "replaces":
        assert isinstance(info.value.__cause__, ValueError)
        assert not final.exists() and list(tmp_path.iterdir()) == []
    else:
        assert (final / "comparison.md").read_text() == "new"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_a_signal_while_writing_removes_the_unfinished_set(tmp_path):
    from quadadrc.outputs import Interrupted, abort_on_signals

    final = tmp_path / "set"
    with pytest.raises(Interrupted):
        with abort_on_signals(), outputs.RunSet(final, "test") as rs:
            outputs.write_text(rs.dir / "comparison.md", "new")
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)                   # the handler raises here
    assert not final.exists() and list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_a_flight_scenario_sets_its_own_budget(tmp_path, capsys):
    """run.memory_budget_gib works for flight scenarios too: 0.01 GiB refuses the 50 s
    paper flight (two runs of 10,001 rows; the estimate's fixed part alone is 128 MiB)."""
    scn = str(ROOT / "scenarios" / "paper-flight-wind.toml")
    code = main(["simulate", scn, "--out", str(tmp_path / "o"), "-q", "--set", "run.memory_budget_gib=0.01"])
    err = capsys.readouterr().err
    assert code == 2 and "run.memory_budget_gib = 0.01 GiB" in err and not (tmp_path / "o").exists()
