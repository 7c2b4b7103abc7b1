"""`quadadrc simulate` on the flight scenarios end to end: the wind run and its no-wind twin,
time series, summaries, figures 10–17, the fan's effect on ξ̂x, and the refusals."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from quadadrc.cli import main
from quadadrc.flight import FLIGHT_SIGNALS
from quadadrc.outputs import MANIFEST

ROOT = Path(__file__).resolve().parents[1]
FLIGHT = str(ROOT / "scenarios" / "paper-flight.toml")
WIND = str(ROOT / "scenarios" / "paper-flight-wind.toml")
# through take-off, hover and half the circle: the drone passes x = −0.5 m (nearest the
# fan at x = −3 m) at t = 25 s
SHORT = ["--set", "run.duration_s=26", "--set", "run.transient_s=2"]
G = 9.81


@pytest.fixture(scope="module")
def wind_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("flight") / "pfw"
    code = main(["simulate", WIND, "--out", str(out), "--quiet", *SHORT])
    return code, out


def test_exit_code_and_files(wind_run):
    code, out = wind_run
    assert code == 0
    for run in ("wind", "no_wind"):
        for f in ("timeseries.parquet", "timeseries.csv", "summary.json"):
            assert (out / run / f).stat().st_size > 0
    assert (out / "comparison.md").read_text().startswith("# paper-flight-wind")
    figs = sorted(p.name for p in (out / "figures").iterdir())
    stems = sorted({Path(f).stem for f in figs})
    assert stems == ["fig10_tracking", "fig11_errors", "fig12_disturbances", "fig13_tracking_wind",
                     "fig14_errors_wind", "fig15_disturbances_wind", "fig16_rms_controls", "fig17_rms_disturbances"]
    assert len(figs) == 16
    for f in (out / "figures").iterdir():
        assert f.stat().st_size > 5000, f.name
        head = f.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if f.suffix == ".png" else head.startswith(b"%PDF")


@pytest.mark.parametrize("run", ["wind", "no_wind"])
def test_timeseries_parse(wind_run, run):
    _, out = wind_run
    df = pd.read_parquet(out / run / "timeseries.parquet")
    csv = pd.read_csv(out / run / "timeseries.csv")
    assert list(df.columns) == list(csv.columns)
    assert set(FLIGHT_SIGNALS) <= set(df.columns)
    for k in ("rms_thrust_n", "rms_theta_ref_rad", "rms_xi_x_hat_mps2", "rms_xi_z_hat_mps2"):
        assert k in df.columns
    assert len(df) == 26 * 200 + 1 and df["t_s"].iloc[-1] == pytest.approx(26.0)
    np.testing.assert_allclose(csv["x_m"], df["x_m"], rtol=1e-12)
    hover = (df["t_s"] > 12) & (df["t_s"] < 20)
    assert df.loc[hover, "xi_z_hat_mps2"].mean() == pytest.approx(-G, abs=0.1)     # z near −g at hover
    assert df.loc[hover, "z_m"].mean() == pytest.approx(1.0, abs=0.02)


def test_summaries(wind_run):
    _, out = wind_run
    s = {r: json.loads((out / r / "summary.json").read_text()) for r in ("wind", "no_wind")}
    for r, d in s.items():
        assert d["run"] == r and d["kind"] == "flight" and d["diverged"] is False
        assert d["steps"] == 26 * 200 and d["inner_steps"] == 26 * 4000
        for k in ("position_error_rms_m", "thrust_rms_n", "aux_controls_rms_rad", "xi_x_hat_rms_mps2",
                  "xi_z_hat_mean_mps2", "fan_closest_m", "xi_x_hat_near_fan_mps2", "wall_time_s",
                  "real_time_factor", "orientation_error_rms_rad"):
            assert d[k] is not None, (r, k)
        assert d["scenario"]["run"]["duration_s"] == 26.0 and d["scenario"]["plant"]["model"] == "rigid"
        assert 0.4 * G < d["thrust_rms_n"] < 0.5 * G
    assert s["wind"]["wind"] is True and s["no_wind"]["wind"] is False
    assert s["wind"]["scenario"]["wind"]["fan"]["enabled"] is True
    # the fan pushes: the x-disturbance estimate grows nearest the fan, not in still air
    assert s["wind"]["fan_closest_m"] == pytest.approx(2.5, abs=0.1)
    assert s["wind"]["xi_x_hat_near_fan_mps2"] > s["no_wind"]["xi_x_hat_near_fan_mps2"] + 0.2
    assert s["wind"]["xi_x_hat_rms_mps2"] > s["no_wind"]["xi_x_hat_rms_mps2"]


def test_x_disturbance_larger_than_the_twin_nearest_the_fan(wind_run):
    _, out = wind_run
    w, n = (pd.read_parquet(out / r / "timeseries.parquet") for r in ("wind", "no_wind"))
    near = ((w["t_s"] > 22) & (w["x_m"] < -0.4)).to_numpy()   # the circle's side facing the fan
    assert near.sum() > 50
    assert w["xi_x_hat_mps2"][near].mean() > n["xi_x_hat_mps2"][near].mean() + 0.2
    assert w["wind_x_mps"][near].mean() > 2.5 and n["wind_x_mps"].abs().max() == 0


def test_no_wind_scenario_writes_figures_10_to_12_and_16_17(tmp_path, capsys):
    out = tmp_path / "pf"
    assert main(["simulate", FLIGHT, "--out", str(out), "--set", "run.duration_s=3", "--set", "run.transient_s=1"]) == 0
    text = capsys.readouterr().out
    assert "without wind" in text and "position error RMS" in text
    assert sorted(p.name for p in out.iterdir()) == sorted(["comparison.md", "figures", "no_wind", MANIFEST])
    stems = sorted({p.stem for p in (out / "figures").iterdir()})
    assert stems == ["fig10_tracking", "fig11_errors", "fig12_disturbances", "fig16_rms_controls",
                     "fig17_rms_disturbances"]


BAD = {
    "unknown key": (["--set", "inner_loop.loophz=4000"], "inner_loop.loophz"),
    "period not a multiple": (["--set", "outer_loop.period_s=0.0051"], "outer_loop.period_s"),
    "non-Hurwitz": (["--set", "outer_loop.gains.k1z=0"], "outer_loop.gains.k1z"),
    "core refusal": (["--set", "outer_loop.observer.y.wn=3000"], "outer_loop.observer.y"),
    "controller": (["--controller", "ct"], "--controller ct"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_invalid_flight_scenario_exit_2_writes_nothing(case, tmp_path, capsys):
    args, needle = BAD[case]
    out = tmp_path / "never"
    assert main(["simulate", WIND, "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not out.exists()
