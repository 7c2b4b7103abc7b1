"""quadadrc sweep / tune and quadadrc.study: the dataset, seeding independent of chunks and
workers, resume after SIGKILL, equality on a Dask LocalCluster, and a short tune."""
from __future__ import annotations

import json
import os
import signal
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
from quadadrc.study import sweep
from quadadrc.study.spec import StudySpec, parse_grid, parse_random
from quadadrc.study.runner import run_study

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "scenarios" / "paper-sim.toml")
FLIGHT = str(ROOT / "scenarios" / "paper-flight.toml")
SHORT = ["run.duration_s=2", "run.transient_s=1", "outer_loop.nominal_mass_kg=1"]
GRID = ["plant.mass_kg=0.7:1.3:3", "disturbances.x.sines.0.amp=0,1"]
DRAW = ["disturbances.y.sines.0.amp=uniform(0, 0.5)"]


def _spec(chunk: int = 4, n: int = 2, fixed=SHORT) -> StudySpec:
    return StudySpec.from_file(PAPER, fixed=list(fixed), axes=[parse_grid(g) for g in GRID],
                               draws=[parse_random(d) for d in DRAW], n=n, seed=5, chunk=chunk)


def _cli_args(out: Path, *extra: str) -> list[str]:
    args = ["sweep", PAPER, "--out", str(out), "--n", "2", "--seed", "5", "--quiet"]
    for g in GRID:
        args += ["--grid", g]
    for d in DRAW:
        args += ["--random", d]
    for s in SHORT:
        args += ["--set", s]
    return args + list(extra)


def test_sweep_writes_one_row_per_run_with_parameters_indices_flags_and_seed(tmp_path):
    out = tmp_path / "study"
    assert main(_cli_args(out, "--chunk", "4", "--workers", "2")) == 0
    df = pd.read_parquet(out / "runs.parquet")
    assert len(df) == 12 and list(df["run"]) == list(range(12))
    assert sorted(df["plant.mass_kg"].unique()) == [0.7, 1.0, 1.3]
    assert set(df["disturbances.x.sines.0.amp"]) == {0.0, 1.0}
    assert df["disturbances.y.sines.0.amp"].between(0, 0.5).all() and df["disturbances.y.sines.0.amp"].nunique() == 12
    assert df["seed"].nunique() == 12 and (df["status"] == "ok").all() and df["stable"].all()
    for col in ("position_error_rms_m", "max_position_error_m", "orientation_error_rms_rad", "thrust_rms_n",
                "torque_rms", "thrust_saturated_steps", "angle_saturated_steps", "diverged", "saturated"):
        assert col in df
    assert (df["position_error_rms_m"] > 0).all()
    # the mass error shows: the index differs across the mass axis at fixed disturbance
    by_mass = df.groupby("plant.mass_kg")["max_position_error_m"].mean()
    assert by_mass.nunique() == 3
    manifest = json.loads((out / "study.json").read_text())
    assert manifest["runs"] == 12 and manifest["chunks"] == 3 and len(list((out / "parts").iterdir())) == 3
    assert (out / "figures" / "heatmap_position_error_rms_m.png").stat().st_size > 1000
    assert (out / "figures" / "stability.png").exists() and (out / "figures" / "pareto.png").exists()


def test_a_run_is_the_same_whatever_the_chunking_and_the_api_matches_the_cli(tmp_path):
    a = run_study(_spec(chunk=5), tmp_path / "a", workers=1).to_pandas()
    b = run_study(_spec(chunk=12), tmp_path / "b", workers=2).to_pandas()
    pd.testing.assert_frame_equal(a, b)
    c = sweep(PAPER, grid=GRID, random=DRAW, n=2, seed=5, set=SHORT, chunk=3, workers=1)
    pd.testing.assert_frame_equal(a, c)
    # another seed draws other values
    d = run_study(StudySpec.from_file(PAPER, fixed=SHORT, axes=[parse_grid(g) for g in GRID],
                                      draws=[parse_random(x) for x in DRAW], n=2, seed=6, chunk=12),
                  tmp_path / "d", workers=1).to_pandas()
    assert not np.array_equal(a["disturbances.y.sines.0.amp"], d["disturbances.y.sines.0.amp"])


def test_the_simulated_index_matches_a_single_simulate_of_the_same_scenario(tmp_path):
    from quadadrc import core
    from quadadrc.scenario import core_config, load_scenario

    df = run_study(_spec(chunk=12), tmp_path / "s", workers=1).to_pandas()
    row = df.iloc[7]
    scn = load_scenario(PAPER, SHORT + [f"plant.mass_kg={float(row['plant.mass_kg'])!r}",
                                        f"disturbances.x.sines.0.amp={float(row['disturbances.x.sines.0.amp'])!r}",
                                        f"disturbances.y.sines.0.amp={float(row['disturbances.y.sines.0.amp'])!r}"])
    res = core.simulate(core_config(scn, "adrc"), log=False)
    assert res.summary["position_error_rms_m"] == pytest.approx(row["position_error_rms_m"], rel=1e-9)


@pytest.mark.parametrize("bad, where", [
    (["--grid", "plant.mas_kg=1:2:2"], "mas_kg"),
    (["--random", "plant.mass_kg=gauss(1, 2)"], "plant.mass_kg"),
    (["--grid", "plant.mass_kg=1:2"], "plant.mass_kg"),
    (["--set", "run.duration_s=-1"], "run.duration_s"),
    (["--grid", "plant.mass_kg=-1,1"], "plant.mass_kg"),
])
def test_a_bad_key_or_value_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, bad, where):
    out = tmp_path / "bad"
    assert main(["sweep", PAPER, "--out", str(out), "--quiet", "--set", "run.duration_s=1",
                 "--set", "run.transient_s=0.5", *bad]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and where in err and len(err.splitlines()) <= 2
    assert not out.exists()


def test_another_study_in_the_same_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "study"
    run_study(_spec(chunk=12, n=1), out, workers=1)
    assert main(_cli_args(out, "--chunk", "12")) == 2
    assert "another study" in capsys.readouterr().err


def test_a_sweep_killed_with_sigkill_resumes_without_recomputing_and_equals_an_uninterrupted_one(tmp_path):
    slow = ["run.duration_s=6", "run.transient_s=1", "outer_loop.nominal_mass_kg=1"]
    args = ["sweep", PAPER, "--n", "2", "--seed", "5", "--quiet", "--chunk", "1", "--workers", "1"]
    for g in GRID:
        args += ["--grid", g]
    for d in DRAW:
        args += ["--random", d]
    for s in slow:
        args += ["--set", s]
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "quadadrc.cli", *args, "--out", str(killed)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    parts = killed / "parts"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not parts.exists() or len(list(parts.glob("part-*.parquet"))) < 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")}
    assert 3 <= len(before) < 12 and not (killed / "runs.parquet").exists()
    assert main([*args, "--out", str(killed)]) == 0
    after = {p.name: p.stat().st_mtime_ns for p in parts.glob("part-*.parquet")}
    assert len(after) == 12 and all(after[k] == v for k, v in before.items())  # nothing recomputed
    whole = tmp_path / "whole"
    assert main([*args, "--out", str(whole)]) == 0
    a, b = pq.read_table(killed / "runs.parquet"), pq.read_table(whole / "runs.parquet")
    assert a.equals(b)
    pd.testing.assert_frame_equal(a.to_pandas(), b.to_pandas())
    assert not [p for p in parts.iterdir() if p.name.startswith(".")]


def test_a_dask_local_cluster_gives_the_local_result(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = run_study(_spec(chunk=4), tmp_path / "local", workers=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp",
                                  dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        remote = run_study(_spec(chunk=4), tmp_path / "dask", scheduler=client)
        # the command line, given the scheduler's tcp:// address
        address = cl.scheduler_address
        assert main(_cli_args(tmp_path / "cli", "--chunk", "4", "--scheduler", address)) == 0
    assert local.equals(remote)
    assert local.equals(pq.read_table(tmp_path / "cli" / "runs.parquet"))
    assert address.startswith("tcp://")


def test_a_flight_scenario_sweeps_through_simulate_flight_with_seeds_per_run(tmp_path):
    df = sweep(FLIGHT, grid={"plant.mass_kg": [0.4, 0.5]}, set=["run.duration_s=1.5", "run.transient_s=0.5"], n=1, seed=3, workers=1)
    assert len(df) == 2 and (df["status"] == "ok").all()
    assert "mocap_captured" in df and (df["mocap_captured"] > 0).all()
    assert df["seed"].nunique() == 2


def test_grid_and_distribution_parsing():
    assert parse_grid("run.log_every=1:3:3").values == (1, 2, 3)
    assert parse_grid("plant.mass_kg=1:2:3").values == (1.0, 1.5, 2.0)
    assert parse_grid("plant.mass_kg=0.7:1.3:7").values == (0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3)
    assert parse_grid("plant.mass_kg=0.5,0.7").values == (0.5, 0.7)
    for bad in ("plant.mass_kg=1:2:0", "plant.mass_kg=1,1", "plant.mass_kg=a:b:2", "=1:2:3"):
        with pytest.raises(ScenarioError):
            parse_grid(bad)
    for bad in ("k=normal(1)", "k=uniform(2, 1)", "k=loguniform(0, 1)", "k=normal(0, -1)", "k=beta(1, 2)"):
        with pytest.raises(ScenarioError):
            parse_random(bad)
    rng = np.random.default_rng(0)
    draws = [parse_random("k=loguniform(0.1, 10)").sample(rng) for _ in range(200)]
    assert min(draws) >= 0.1 and max(draws) <= 10 and np.median(draws) < 3
    assert parse_random("k=choice(1, 2.5)").sample(rng) in (1, 2.5)


def test_a_short_tune_improves_a_deliberately_poor_start_on_held_out_seeds(tmp_path, capsys):
    pytest.importorskip("optuna")
    out = tmp_path / "tune"
    args = ["tune", PAPER, "--out", str(out), "--objective", "position_error_rms_m", "--robust", "2",
            "--trials", "10", "--held-out", "3", "--seed", "1",
            "--set", "run.duration_s=3", "--set", "run.transient_s=1", "--set", "outer_loop.nominal_mass_kg=1",
            "--set", "controller.adrc.position.k0xy=0.3", "--set", "controller.adrc.position.k1xy=0.6",
            "--random", "plant.mass_kg=uniform(0.8, 1.2)",
            "--param", "controller.adrc.position.k0xy=0.2:40", "--param", "controller.adrc.position.k1xy=0.2:20"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "improvement" in text
    rep = json.loads((out / "tune.json").read_text())
    assert rep["trials"] == 10 and rep["feasible_trials"] >= 1
    assert rep["start"]["gains"]["controller.adrc.position.k0xy"] == 0.3
    assert rep["tuned"]["mean"] < 0.7 * rep["start"]["mean"] and rep["improvement"] > 0.3
    assert all(v <= 0 for v in rep["tuned"]["margins"].values())  # the design constraints hold
    assert rep["tuned"]["saturated_runs"] == 0 and rep["tuned"]["stable"] == 1.0
    held = pd.read_parquet(out / "heldout.parquet")
    assert len(held) == 6 and set(held["gains"]) == {"start", "tuned"}
    assert (out / "figures" / "tuning_history.png").exists()
    # resuming: asking for 12 trials adds two, the ten stay
    args[args.index("--trials") + 1] = "12"
    assert main([*args, "--workers", "2"]) == 0  # two processes evaluate a batch of two trials
    resumed = json.loads((out / "tune.json").read_text())
    assert resumed["trials"] == 12 and resumed["batch"] == 2
    assert resumed["best_value"] <= rep["best_value"]  # the ensemble objective can only improve


def test_tune_constraints_flag_an_observer_slower_than_the_controller():
    from quadadrc.study.tuning import constraints

    spec = StudySpec.from_file(PAPER, fixed=["controller.adrc.observer.x.wn=5", "controller.adrc.position.k0xy=9"])
    c = constraints(spec.base(), margin=3.0, reach=0.5)
    assert c["observer_margin_x"] > 0 and c["observer_margin_z"] <= 0 and c["pole_reach"] <= 0
    c = constraints(StudySpec.from_file(PAPER, fixed=["controller.adrc.observer.z.wn=600"]).base(), 3.0, 0.5)
    assert c["pole_reach"] > 0


def test_tune_with_cma_es_runs_and_reports_from_the_api(tmp_path):
    pytest.importorskip("cmaes")
    from quadadrc.study import tune

    rep = tune(PAPER, tmp_path / "cma", params={"controller.adrc.position.k0xy": (0.5, 20),
                                                "controller.adrc.position.k1xy": (0.5, 20)},
               robust=2, trials=4, held_out=2, sampler="cmaes", seed=3,
               set=["run.duration_s=2", "run.transient_s=1"], random=["plant.mass_kg=uniform(0.9, 1.1)"])
    assert rep["trials"] == 4 and len(rep["trials_frame"]) == 4 and rep["sampler"] == "cmaes"
    assert set(rep["held_out_frame"]["gains"]) <= {"start", "tuned"} and "start" in rep


def test_the_api_names_stay_functions_once_every_study_module_is_loaded():
    import quadadrc.study as study
    import quadadrc.study.figures  # noqa: F401
    import quadadrc.study.runner  # noqa: F401
    import quadadrc.study.tuning  # noqa: F401

    assert callable(study.sweep) and callable(study.tune) and callable(study.load)


def test_a_temporary_part_left_by_a_dead_writer_is_removed_on_resume(tmp_path):
    """kill -9 between a part's write and its rename leaves `.part-….tmp`: the next run
    removes it (its writer is gone) and recomputes that chunk; a live writer's is kept."""
    import subprocess as sp

    from quadadrc.study.runner import open_study

    spec = _spec(chunk=4)
    out = tmp_path / "s"
    open_study(spec, out)
    dead = sp.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = out / "parts" / f".part-000001.parquet.{dead.pid}.0123abcd.tmp"
    live = out / "parts" / f".part-000002.parquet.{os.getpid()}.0123abcd.tmp"
    stale.write_bytes(b"half a parquet")
    live.write_bytes(b"being written")
    todo = open_study(spec, out)
    assert not stale.exists() and live.exists() and 1 in todo
