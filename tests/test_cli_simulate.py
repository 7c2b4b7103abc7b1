"""`quadadrc simulate` end to end on a short scenario, its help, and its refusals."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from quadadrc.cli import main
from quadadrc.core import SIGNALS

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "scenarios" / "paper-sim.toml")
SHORT = ["--set", "run.duration_s=3", "--set", "run.transient_s=1.5"]
QUADADRC = Path(sys.executable).with_name("quadadrc")


@pytest.fixture(scope="module")
def run_all(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "paper"
    code = main(["simulate", PAPER, "--controller", "all", "--out", str(out), "--quiet", *SHORT])
    return code, out


def test_exit_code_and_files(run_all):
    code, out = run_all
    assert code == 0
    for c in ("adrc", "ct", "pid"):
        for f in ("timeseries.parquet", "timeseries.csv", "summary.json"):
            assert (out / c / f).stat().st_size > 0
    assert (out / "comparison.md").read_text().startswith("# paper-sim")
    figs = sorted(p.name for p in (out / "figures").iterdir())
    assert len(figs) == 12 and "fig2_trajectory_3d.png" in figs and "fig7_rms_errors.pdf" in figs


@pytest.mark.parametrize("controller", ["adrc", "ct", "pid"])
def test_timeseries_parse_and_hold_sane_numbers(run_all, controller):
    _, out = run_all
    df = pd.read_parquet(out / controller / "timeseries.parquet")
    csv = pd.read_csv(out / controller / "timeseries.csv")
    assert list(df.columns) == list(csv.columns)
    assert set(SIGNALS) <= set(df.columns) and "rms_position_error_m" in df.columns
    assert len(df) == 3001 and df["t_s"].iloc[-1] == pytest.approx(3.0)
    np.testing.assert_allclose(csv["x_m"], df["x_m"], rtol=1e-12)
    # the vehicle climbs from z = 0 towards z* ≈ 1 m, hover thrust near m g
    assert df["z_m"].iloc[-1] == pytest.approx(df["z_ref_m"].iloc[-1], abs=0.3)
    assert df["z_m"].iloc[-1] > 0.5
    assert 5.0 < df["thrust_n"].iloc[-1000:].mean() < 15.0
    assert np.isfinite(df[["x_m", "y_m", "z_m", "thrust_n"]].to_numpy()).all()
    assert pq.read_schema(out / controller / "timeseries.parquet").field("t_s").type == "double"


@pytest.mark.parametrize("controller", ["adrc", "ct", "pid"])
def test_summary_json(run_all, controller):
    _, out = run_all
    s = json.loads((out / controller / "summary.json").read_text())
    for key in ("position_error_rms_m", "max_position_error_m", "orientation_error_rms_rad", "thrust_rms_n",
                "torque_rms", "steps", "wall_time_s", "thrust_hf_fraction", "torque_hf_fraction",
                "thrust_tv_n_per_s", "torque_tv_radps2_per_s"):
        assert key in s, key
    assert s["steps"] == 3000 and s["diverged"] is False and s["controller"] == controller
    assert 0 <= s["position_error_rms_m"] <= s["max_position_error_m"] < 0.5
    assert 8.0 < s["thrust_rms_n"] < 13.0 and 0 <= s["thrust_hf_fraction"] <= 1 and s["wall_time_s"] > 0
    assert s["scenario"]["name"] == "paper-sim" and s["scenario"]["run"]["duration_s"] == 3.0


def test_ct_chatters_more_than_adrc_by_number(run_all):
    _, out = run_all
    adrc, ct = (json.loads((out / c / "summary.json").read_text()) for c in ("adrc", "ct"))
    assert ct["torque_tv_radps2_per_s"] > 10 * adrc["torque_tv_radps2_per_s"]


def test_table_printed_and_single_controller(tmp_path, capsys):
    out = tmp_path / "one"
    assert main(["simulate", PAPER, "-c", "adrc", "--out", str(out), "--set", "run.duration_s=1",
                 "--set", "run.transient_s=0.5"]) == 0
    text = capsys.readouterr().out
    assert "position error RMS" in text and "adrc" in text and "figures" in text
    assert sorted(p.name for p in out.iterdir()) == ["adrc", "comparison.md", "figures", "runset.json"]


def test_default_output_directory_is_out_scenario_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", PAPER, "-c", "pid", "-q", "--set", "run.duration_s=1", "--set", "run.transient_s=0"]) == 0
    assert (tmp_path / "out" / "paper-sim" / "pid" / "summary.json").exists()


def test_help_is_complete_with_examples():
    for argv in (["--help"], ["simulate", "--help"]):
        r = subprocess.run([str(QUADADRC), *argv], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and "example" in r.stdout
    r = subprocess.run([str(QUADADRC), "simulate", "--help"], capture_output=True, text=True, timeout=60)
    for word in ("--controller", "--out", "--set", "--quiet", "timeseries.parquet", "summary.json"):
        assert word in r.stdout


# overrides → a needle the message must contain (the dotted field)
BAD = {
    "unknown key": (["--set", "run.dtt=1"], "run.dtt"),
    "wrong type": (["--set", "run.duration_s='long'"], "run.duration_s"),
    "non-positive dt": (["--set", "run.dt_s=0"], "run.dt_s"),
    "dt above period": (["--set", "run.dt_s=0.002"], "run.dt_s"),
    "duration not multiple": (["--set", "run.duration_s=3.0005"], "run.duration_s"),
    "duration not multiple of period": (["--set", "run.controller_period_s=0.003"], "run.duration_s"),
    "non-Hurwitz zeta": (["--set", "controller.adrc.observer.x.zeta=0"], "controller.adrc.observer.x.zeta"),
    "negative k": (["--set", "controller.adrc.position.k1xy=-4"], "controller.adrc.position.k1xy"),
    "unknown controller in file": (["--set", "run.controllers=['mpc']"], "run.controllers.0"),
    "core refusal": (["--set", "controller.adrc.observer.theta.wn=5000"], "controller.adrc.observer.theta"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_invalid_scenario_exit_2_names_field_writes_nothing(case, tmp_path, capsys):
    overrides, field = BAD[case]
    out = tmp_path / "never"
    code = main(["simulate", PAPER, "--out", str(out), "--set", "run.transient_s=1", *overrides])
    err = capsys.readouterr().err
    assert code == 2
    assert field in err and "Traceback" not in err
    assert not out.exists()


def test_unknown_controller_option_exit_2(tmp_path):
    out = tmp_path / "never"
    r = subprocess.run([str(QUADADRC), "simulate", PAPER, "--controller", "lqr", "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--controller" in r.stderr and "lqr" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_controller_not_in_scenario_exit_2(tmp_path):
    text = Path(PAPER).read_text()
    cut = text.index("# ---------------------------------------------------------------- PID baseline")
    end = text.index("# ---------------------------------------------------------------- run")
    f = tmp_path / "no-pid.toml"
    f.write_text(text[:cut] + text[end:].replace('controllers = ["adrc", "ct", "pid"]', 'controllers = ["adrc"]'))
    out = tmp_path / "never"
    r = subprocess.run([str(QUADADRC), "simulate", str(f), "-c", "pid", "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "controller.pid" in r.stderr and "defined: adrc" in r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_missing_file_exit_2(tmp_path):
    assert main(["simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
