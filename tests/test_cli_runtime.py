"""The real-time subcommands: fly, replay, plot, betaflight-config."""
import pytest

from quadadrc.cli import main
from test_runtime_loop import fly_virtual


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory):
    """A short virtual-time flight (take off, hover, land, disarm) against the fake FC."""
    tmp = tmp_path_factory.mktemp("flight")
    _, _, result = fly_virtual(tmp, 3.0)
    assert result.exit_code == 0, result.reason
    return tmp / "flight.qalog"


@pytest.mark.parametrize("cmd", ["fly", "replay", "plot", "betaflight-config"])
def test_help_is_complete_with_an_example(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and f"quadadrc {cmd}" in out


def test_betaflight_config_prints_the_cli_lines(capsys):
    assert main(["betaflight-config", "examples/lab-paper.toml"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "set serial_update_rate_hz = 500" in lines
    assert "aux 0 0 0 1700 2100 0 0" in lines           # ARM on AUX1
    assert lines[-1] == "save"


def test_fly_with_a_bad_config_exits_2_naming_the_field(tmp_path, capsys):
    assert main(["fly", "examples/lab-paper.toml", "--set", "rates.loop_hz=-3", "--log", str(tmp_path / "x.qalog")]) == 2
    err = capsys.readouterr().err
    assert "rates.loop_hz" in err and "greater than 0" in err
    assert not (tmp_path / "x.qalog").exists()
    assert main(["fly", "examples/lab-paper.toml", "--duration", "0"]) == 2
    assert main(["fly", "no/such/lab.toml"]) == 2


def test_replay_reproduces_and_plot_draws(flight_log, tmp_path, capsys):
    assert main(["replay", str(flight_log), "--quiet"]) == 0
    assert main(["plot", str(flight_log), "--out", str(tmp_path / "figs")]) == 0
    pngs = sorted((tmp_path / "figs").glob("*.png"))
    assert len(pngs) >= 4 and all(p.stat().st_size > 10_000 for p in pngs)
    assert main(["replay", str(tmp_path / "missing.qalog")]) == 2
    assert main(["plot", str(tmp_path / "missing.qalog")]) == 2


def test_replay_and_plot_epilogs_document_every_exit_code(capsys):
    from quadadrc.runtime import replay

    codes = {v for k, v in vars(replay).items() if k.startswith("EXIT_")}
    assert codes == {0, 1, 2, 3, 4}
    for cmd in ("replay", "plot"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "--force" in text and "130/143" in text
        for code in (codes if cmd == "replay" else {0, 1, 2}):
            assert f"{code} " in text.split("Exit codes:")[1], (cmd, code)


def test_replay_of_a_damaged_log_says_what_was_not_checked(flight_log, tmp_path, capsys):
    data = flight_log.read_bytes()
    cut = tmp_path / "cut.qalog"
    cut.write_bytes(data[:len(data) * 2 // 3])
    assert main(["replay", str(cut)]) == 4
    out = capsys.readouterr().out
    assert "NOT fully checked" in out and "log problem:" in out and "\nreproduced" not in out
    assert main(["replay", str(flight_log), "--out", str(tmp_path / "r.qalog"), "--quiet"]) == 0
    assert main(["replay", str(flight_log), "--out", str(tmp_path / "r.qalog"), "--quiet"]) == 2
    assert main(["replay", str(flight_log), "--out", str(tmp_path / "r.qalog"), "--quiet", "--force"]) == 0


def test_plot_default_directory_name_is_sanitised(tmp_path, capsys):
    from quadadrc.cli_runtime import _default_figure_dir

    assert _default_figure_dir(tmp_path / "to day\n$(x).qalog") == tmp_path / "to_day___x_-figures"
    assert _default_figure_dir(tmp_path / "..qalog").name == "flight-figures"
    assert main(["plot", str(tmp_path / "absent.qalog")]) == 2
    assert "cannot read" in capsys.readouterr().err
