"""quadadrc sweep / tune, second part: categorical grid axes (string fields), indices from the
logged signals, and tune on Dask (a LocalCluster gives the local trials; a killed tune
resumes to the trials of an uninterrupted one)."""
from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from quadadrc.cli import main
from quadadrc.scenario import ScenarioError
from quadadrc.study.spec import StudySpec, parse_grid, parse_random
from quadadrc.study.runner import run_study

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "scenarios" / "paper-sim.toml")
FLIGHT = str(ROOT / "scenarios" / "paper-flight.toml")
FLIGHT_SHORT = ["run.duration_s=2", "run.transient_s=0.5"]
OPTIONS = ["outer_loop.observer_method=rk4,sampled", "outer_loop.estimator_form=predictor,current"]


def test_parsing_words_booleans_and_refusing_mixed_kinds():
    a = parse_grid("outer_loop.observer_method=rk4, sampled")
    assert a.values == ("rk4", "sampled") and a.kind == "string"
    assert parse_grid("run.compare_without_wind=true,false").kind == "bool"
    assert parse_grid("plant.mass_kg=0.4,0.5").kind == "number"
    assert parse_grid("outer_loop.observer_method='zoh',\"euler\"").values == ("zoh", "euler")
    for bad in ("outer_loop.observer_method=1,rk4", "k=rk4,rk4", "k=a b", "k=rk4,true"):
        with pytest.raises(ScenarioError):
            parse_grid(bad)
    d = parse_random("outer_loop.observer_method=choice(rk4, sampled)")
    assert d.kind == "string" and d.sample(np.random.default_rng(0)) in ("rk4", "sampled")
    with pytest.raises(ScenarioError):
        parse_random("k=choice(1, rk4)")


def test_a_categorical_grid_on_a_flight_scenario_types_its_columns_and_draws_its_heatmap(tmp_path):
    out = tmp_path / "opt"
    args = ["sweep", FLIGHT, "--out", str(out), "--quiet", "--workers", "1", "--seed", "2",
            "--random", "plant.mass_kg=uniform(0.4, 0.5)", "--index", "tilt_max_deg",
            "--index", "position_rms_m@1:2", "--index", "max_rms_position_error_m"]
    for g in OPTIONS:
        args += ["--grid", g]
    for s in FLIGHT_SHORT:
        args += ["--set", s]
    assert main(args) == 0
    table = pq.read_table(out / "runs.parquet")
    assert str(table.schema.field("outer_loop.observer_method").type) == "string"
    assert str(table.schema.field("plant.mass_kg").type) == "double"
    df = table.to_pandas()
    # grid order, the last axis fastest
    assert list(df["outer_loop.observer_method"]) == ["rk4", "rk4", "sampled", "sampled"]
    assert list(df["outer_loop.estimator_form"]) == ["predictor", "current"] * 2
    assert (df["status"] == "ok").all() and df["stable"].all()
    for col in ("tilt_max_deg", "position_rms_m@1:2", "max_rms_position_error_m"):
        assert df[col].notna().all() and (df[col] > 0).all()
    assert df["position_rms_m@1:2"].nunique() == 4  # the options change the flight
    manifest = json.loads((out / "study.json").read_text())
    assert manifest["spec"]["axes"][0]["values"] == ["rk4", "sampled"]
    assert manifest["spec"]["indices"] == ["tilt_max_deg", "position_rms_m@1:2", "max_rms_position_error_m"]
    assert "tilt_max_deg" in manifest["columns"] and manifest["column_types"]["tilt_max_deg"] == "double"
    assert manifest["varied"] == {"outer_loop.observer_method": "string", "outer_loop.estimator_form": "string",
                                  "plant.mass_kg": "number"}
    assert manifest["column_types"]["outer_loop.estimator_form"] == "string"
    assert (out / "figures" / "heatmap_tilt_max_deg.png").stat().st_size > 1000
    # the figures keep the grid's order of a categorical axis
    from quadadrc.study.figures import axis_order

    assert axis_order(df, "outer_loop.estimator_form") == ["predictor", "current"]
    assert axis_order(df, "plant.mass_kg") == sorted(df["plant.mass_kg"])

    # each log index is what the same flight, simulated alone with its log, gives
    from quadadrc import metrics
    from quadadrc.flight import simulate_flight
    from quadadrc.scenario import flight_config

    spec = StudySpec.from_dict(manifest["spec"])
    row = df.iloc[2]
    values, seed = spec.run_values(2)
    assert values["outer_loop.observer_method"] == "sampled" and seed == row["seed"]
    scn = spec.scenario_for(values, seed)
    sig = simulate_flight(flight_config(scn)).signals
    t = sig["t_s"]
    w = (t >= 1) & (t < 2)
    e = np.sqrt(np.mean(sum((sig[f"{a}_m"][w] - sig[f"{a}_ref_m"][w]) ** 2 for a in "xyz")))
    assert row["position_rms_m@1:2"] == pytest.approx(e, rel=1e-12)
    tilt = np.degrees(np.hypot(sig["theta_rad"], sig["phi_rad"])[t >= 0.5].max())
    assert row["tilt_max_deg"] == pytest.approx(tilt, rel=1e-12)
    series, _ = metrics.controller_indices(sig, 1.0, 0.5, 5.0, 0.05)
    assert row["max_rms_position_error_m"] == pytest.approx(np.nanmax(series["rms_position_error_m"][t >= 0.5]), rel=1e-12)


@pytest.mark.parametrize("bad, where", [
    (["--grid", "outer_loop.observer_method=rk4,rk5"], "observer_method"),
    (["--grid", "outer_loop.observer_method=1,rk4"], "observer_method"),
    (["--index", "circle_rms_mm"], "circle_rms_mm"),
    (["--index", "position_rms_m@2:1"], "position_rms_m@2:1"),
])
def test_a_bad_word_or_index_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, bad, where):
    out = tmp_path / "bad"
    assert main(["sweep", FLIGHT, "--out", str(out), "--quiet", *sum((["--set", s] for s in FLIGHT_SHORT), []),
                 *bad]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and where in err and len(err.splitlines()) <= 2
    assert not out.exists()


def test_the_paper_models_circle_index_is_refused_and_log_indices_fit_the_memory_budget(tmp_path, monkeypatch, capsys):
    assert main(["sweep", PAPER, "--out", str(tmp_path / "c"), "--quiet", "--index", "circle_rms_m"]) == 2
    assert "no circle segment" in capsys.readouterr().err
    from quadadrc import core, metrics
    from quadadrc.scenario import core_config
    from quadadrc.study import indices, runner

    fixed = ["run.duration_s=2", "run.transient_s=1", "outer_loop.nominal_mass_kg=1"]
    names = ["max_rms_position_error_m", "final_rms_orientation_error_rad", "thrust_hf_fraction", "tilt_max_deg",
             "max_rms_torque_radps2"]

    def spec(chunk):
        return StudySpec.from_file(PAPER, fixed=fixed, axes=[parse_grid("plant.mass_kg=0.8:1.2:3")],
                                   draws=[parse_random("disturbances.x.sines.0.amp=uniform(0, 1)")], n=2, seed=4,
                                   chunk=chunk, indices=names)

    whole = run_study(spec(6), tmp_path / "whole", workers=1).to_pandas()
    calls = []
    real = core.simulate_batch
    monkeypatch.setattr(core, "simulate_batch", lambda cfgs, log=False, **kw: calls.append(len(cfgs)) or real(cfgs, log, **kw))
    monkeypatch.setattr(indices, "LOG_BUDGET_BYTES", 2 * 2001 * len(core.SIGNALS) * 8)  # two vehicles' logs
    split = run_study(spec(6), tmp_path / "split", workers=1).to_pandas()
    assert calls == [2, 2, 2]  # the batch went in pieces of two logs
    pd.testing.assert_frame_equal(whole, split)
    assert whole[names].notna().all().all()
    # a row's indices are those of the same run simulated alone
    row = whole.iloc[3]
    sp = spec(6)
    scn = sp.scenario_for(sp.run_values(3)[0])
    sig = real([core_config(scn, "adrc")], log=True)[0].signals
    series, scalars = metrics.controller_indices(sig, 1.0, 1.0, 5.0, 0.05)
    t = sig["t_s"]
    assert row["max_rms_position_error_m"] == pytest.approx(np.nanmax(series["rms_position_error_m"][t >= 1]), rel=1e-12)
    assert row["final_rms_orientation_error_rad"] == pytest.approx(series["rms_orientation_error_rad"][-1], rel=1e-12)
    assert row["thrust_hf_fraction"] == pytest.approx(scalars["thrust_hf_fraction"], rel=1e-12)
    assert runner.summary_columns(False)[0] in whole  # the summary stays


# --------------------------------------------------------------------------- tune

TUNE = ["--objective", "position_error_rms_m", "--robust", "2", "--held-out", "2", "--seed", "1",
        "--set", "run.duration_s=3", "--set", "run.transient_s=1", "--set", "outer_loop.nominal_mass_kg=1",
        "--set", "controller.adrc.position.k0xy=0.3", "--set", "controller.adrc.position.k1xy=0.6",
        "--random", "plant.mass_kg=uniform(0.8, 1.2)",
        "--param", "controller.adrc.position.k0xy=0.2:40", "--param", "controller.adrc.position.k1xy=0.2:20"]


def _trials(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "trials.parquet").sort_values("number").reset_index(drop=True)


def test_tune_on_a_dask_local_cluster_resumes_gives_the_local_trials_and_improves_a_poor_start(tmp_path):
    distributed = pytest.importorskip("distributed")
    pytest.importorskip("optuna")
    local = tmp_path / "local"
    assert main(["tune", PAPER, "--out", str(local), "--trials", "12", "--batch", "2", "--workers", "1",
                 "--quiet", *TUNE]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                                  dashboard_address=None) as cl:
        dask = tmp_path / "dask"
        # the cluster's two threads: a batch of two by default; six trials, then resumed to twelve
        for trials in ("6", "12"):
            assert main(["tune", PAPER, "--out", str(dask), "--trials", trials, "--scheduler", cl.scheduler_address,
                         "--quiet", *TUNE]) == 0
            assert len(_trials(dask)) == int(trials)
    a, b = _trials(local), _trials(dask)
    assert len(a) == 12 and list(a["number"]) == list(range(12))
    pd.testing.assert_frame_equal(a, b)
    ra, rb = (json.loads((d / "tune.json").read_text()) for d in (local, dask))
    assert ra["batch"] == rb["batch"] == 2 and ra["tuned"] == rb["tuned"]
    assert ra["start"]["gains"]["controller.adrc.position.k0xy"] == 0.3
    assert ra["tuned"]["mean"] < 0.7 * ra["start"]["mean"]  # the poor start is improved on held-out runs
    # a second driver of the same study is refused while the first holds the lock
    from quadadrc.study.tuning import TuneBusy, _lock

    held = _lock(local)
    try:
        with pytest.raises(TuneBusy):
            _lock(local)
    finally:
        held.close()


def test_a_tune_killed_with_sigkill_resumes_to_the_trials_of_an_uninterrupted_one(tmp_path):
    pytest.importorskip("optuna")
    slow = [a if a != "run.duration_s=3" else "run.duration_s=25" for a in TUNE]
    args = ["tune", PAPER, "--trials", "10", "--batch", "2", "--workers", "1", "--quiet", *slow]
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "quadadrc.cli", *args, "--out", str(killed)], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    db = killed / "tune.sqlite3"
    deadline, complete = time.monotonic() + 60, 0
    while time.monotonic() < deadline and complete < 3 and proc.poll() is None:
        time.sleep(0.05)
        if db.exists():
            try:
                with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=0.2) as con:
                    complete = con.execute("select count(*) from trials where state = 'COMPLETE'").fetchone()[0]
            except sqlite3.Error:
                pass
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 3 <= complete < 10 and not (killed / "tune.json").exists()
    assert main([*args, "--out", str(killed)]) == 0
    whole = tmp_path / "whole"
    assert main([*args, "--out", str(whole)]) == 0
    a, b = _trials(killed), _trials(whole)
    assert len(a) == 10
    pd.testing.assert_frame_equal(a, b)
    assert json.loads((killed / "tune.json").read_text())["tuned"] == json.loads((whole / "tune.json").read_text())["tuned"]


def test_tune_minimises_a_log_index_of_a_flight(tmp_path):
    pytest.importorskip("optuna")
    from quadadrc.study import tune

    rep = tune(FLIGHT, tmp_path / "flight", params={"outer_loop.gains.k0xy": (2, 20)}, objective="circle_rms_m",
               robust=1, trials=2, held_out=1, seed=2, set=["run.duration_s=24", "run.transient_s=1"])
    assert rep["objective"] == "circle_rms_m" and rep["trials"] == 2
    assert np.isfinite(rep["start"]["mean"]) and rep["start"]["mean"] > 0
    assert "circle_rms_m" in rep["held_out_frame"]


def test_one_categorical_axis_draws_the_index_against_it(tmp_path):
    out = tmp_path / "one"
    assert main(["sweep", PAPER, "--out", str(out), "--quiet", "--workers", "1", "--n", "2",
                 "--grid", "run.integrator=euler,rk4", "--random", "plant.mass_kg=uniform(0.9, 1.1)",
                 "--index", "max_rms_position_error_m", "--set", "run.duration_s=2", "--set", "run.transient_s=1",
                 "--set", "outer_loop.nominal_mass_kg=1"]) == 0
    df = pd.read_parquet(out / "runs.parquet")
    assert list(df["run.integrator"]) == ["euler", "euler", "rk4", "rk4"] and df["stable"].all()
    assert df.groupby("run.integrator")["max_rms_position_error_m"].mean().nunique() == 2
    assert (out / "figures" / "by_axis_max_rms_position_error_m.png").stat().st_size > 1000
    assert (out / "figures" / "pareto.png").exists()


def test_a_trial_left_running_without_its_values_is_completed_on_resume(tmp_path):
    """A driver killed inside Optuna's ask() leaves a RUNNING trial with values missing: the
    next driver draws them and evaluates it; the study goes on to its trial count."""
    pytest.importorskip("optuna")
    from quadadrc.study import tune
    from quadadrc.study.tuning import TuneSetup, _study

    kw = dict(params={"controller.adrc.position.k0xy": (0.5, 20), "controller.adrc.position.k1xy": (0.5, 20)},
              robust=1, held_out=1, seed=3, set=["run.duration_s=2", "run.transient_s=1"])
    out = tmp_path / "t"
    tune(PAPER, out, trials=2, **kw)
    base = StudySpec.from_file(PAPER, fixed=kw["set"], seed=3)
    setup = TuneSetup(base, [(k, float(a), float(b)) for k, (a, b) in kw["params"].items()], "position_error_rms_m", 1)
    study = _study(setup, out, "tpe", 0)
    from optuna.distributions import FloatDistribution

    half = study.ask({"controller.adrc.position.k0xy": FloatDistribution(0.5, 20, log=True)})  # k1xy never drawn
    assert half.number == 2
    rep = tune(PAPER, out, trials=4, **kw)
    frame = rep["trials_frame"]
    assert rep["trials"] == 4 and list(frame["number"]) == [0, 1, 2, 3]
    row = frame.set_index("number").loc[2]
    assert row["controller.adrc.position.k0xy"] == half.params["controller.adrc.position.k0xy"]
    assert 0.5 <= row["controller.adrc.position.k1xy"] <= 20
