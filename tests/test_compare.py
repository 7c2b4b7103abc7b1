"""`quadadrc compare DIR_A DIR_B`: overlays two runs (flight or paper model) and prints their
indices side by side."""
from pathlib import Path

import pytest

from quadadrc.cli import main

ROOT = Path(__file__).resolve().parents[1]
WIND = str(ROOT / "scenarios" / "paper-flight-wind.toml")
PAPER = str(ROOT / "scenarios" / "paper-sim.toml")


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    base = tmp_path_factory.mktemp("cmp")
    assert main(["simulate", WIND, "--out", str(base / "pfw"), "-q", "--set", "run.duration_s=4",
                 "--set", "run.transient_s=1"]) == 0
    assert main(["simulate", PAPER, "-c", "adrc", "--out", str(base / "ps"), "-q", "--set", "run.duration_s=2",
                 "--set", "run.transient_s=1"]) == 0
    return base


def test_compare_two_flight_runs(outputs, capsys):
    out = outputs / "c1"
    code = main(["compare", str(outputs / "pfw" / "wind"), str(outputs / "pfw" / "no_wind"), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "wind" in text and "no_wind" in text and "ξ̂x RMS" in text
    md = (out / "comparison.md").read_text()
    assert md.startswith("# comparison") and "| index | wind | no_wind |" in md
    row = next(line for line in md.splitlines() if line.startswith("| ξ̂x RMS"))
    a, b = (float(c) for c in row.strip("|").split("|")[1:3])
    assert a > b                                                   # the fan shows in the index
    stems = sorted({p.stem for p in (out / "figures").iterdir()})
    assert stems == ["disturbances", "errors", "rms_controls", "rms_disturbances", "tracking"]
    assert all(p.stat().st_size > 5000 for p in (out / "figures").iterdir())


def test_compare_paper_model_with_flight_as_markdown(outputs, capsys):
    out = outputs / "c2"
    assert main(["compare", str(outputs / "ps"), str(outputs / "pfw" / "no_wind"), "--out", str(out),
                 "--markdown"]) == 0
    text = capsys.readouterr().out
    assert "| index | ps/adrc | no_wind |" in text
    assert "‖τ‖ RMS" in text and "inner-loop steps" in text   # rows of either kind, "–" where absent
    assert (out / "figures" / "tracking.png").exists()


def test_same_names_on_both_sides_are_told_apart(outputs):
    out = outputs / "c3"
    assert main(["compare", str(outputs / "pfw"), str(outputs / "pfw"), "--out", str(out), "-q"]) == 0
    md = (out / "comparison.md").read_text()
    assert "A: pfw/no_wind" in md and "B: pfw/wind" in md


def test_missing_directory_exit_2(tmp_path, capsys):
    assert main(["compare", str(tmp_path / "nope"), str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "DIR_A" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_hand_edited_summary_values_of_any_type_show_as_text(outputs, tmp_path, capsys):
    import json
    import shutil

    run = tmp_path / "edited"
    shutil.copytree(outputs / "ps" / "adrc", run)
    s = json.loads((run / "summary.json").read_text())
    s.update(steps="many | lines\nhere", thrust_rms_n=[1, 2], diverged="maybe", position_error_rms_m=10**400)
    (run / "summary.json").write_text(json.dumps(s))
    assert main(["compare", str(outputs / "ps" / "adrc"), str(run), "--out", str(tmp_path / "c"), "--markdown"]) == 0
    md = (tmp_path / "c" / "comparison.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| controller steps"))
    assert "many \\| lines here" in row and row.count(" | ") == 2
    assert "[1, 2]" in md and "maybe" in md and "…" in md
