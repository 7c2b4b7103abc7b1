"""Figures 2–7 render without a display and produce non-empty PNG and PDF files."""
from pathlib import Path

import matplotlib
import pytest

from quadadrc import plots
from quadadrc.core import simulate
from quadadrc.metrics import controller_indices
from quadadrc.scenario import core_config, load_scenario

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper-sim.toml"


@pytest.fixture(scope="module")
def runs():
    scn = load_scenario(PAPER, ["run.duration_s=2", "run.transient_s=1"])
    sig = {c: simulate(core_config(scn, c)).signals for c in ("adrc", "ct")}
    ser = {c: controller_indices(s, 1.0, 1.0, 5.0, 0.05)[0] for c, s in sig.items()}
    return sig, ser


def test_backend_is_agg():
    assert matplotlib.get_backend().lower() == "agg"


def test_write_figures_png_and_pdf(runs, tmp_path):
    sig, ser = runs
    files = plots.write_figures(sig, ser, tmp_path / "figures")
    assert len(files) == 2 * len(plots.FIGURES) == 12
    for f in files:
        head = f.read_bytes()[:8]
        assert f.stat().st_size > 1000
        assert head.startswith(b"\x89PNG") if f.suffix == ".png" else head.startswith(b"%PDF")


@pytest.mark.parametrize("stem", sorted(plots.FIGURES))
def test_each_figure_has_labelled_axes_and_controller_colours(runs, stem):
    sig, ser = runs
    build, needs = plots.FIGURES[stem]
    fig = build(sig, ser) if needs else build(sig)
    axes = fig.get_axes()
    assert axes and all(ax.get_ylabel() for ax in axes)
    assert any("(s)" in ax.get_xlabel() or "(m)" in ax.get_xlabel() for ax in axes)
    colours = {matplotlib.colors.to_hex(line.get_color()) for ax in axes for line in ax.get_lines()}
    assert plots.colour("adrc") in colours and plots.colour("ct") in colours
    assert any(ax.get_legend() is not None for ax in axes)
    matplotlib.pyplot.close(fig)


def test_colours_are_fixed_per_controller():
    assert plots.colour("adrc") != plots.colour("ct") != plots.colour("pid")
    assert plots.colour("someone-else") == plots.colour("someone-else")
