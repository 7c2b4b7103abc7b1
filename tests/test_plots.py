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


def _diverged(sig, keep):
    """The run cut to ``keep`` samples, its last one blown up (inf and NaN)."""
    out = {k: v[:keep].copy() for k, v in sig.items()}
    if keep > 1:
        out["z_m"][-1], out["thrust_n"][-1] = float("inf"), float("nan")
    return out


@pytest.mark.parametrize("keep", [1, 2, 50])
def test_figures_of_a_run_that_diverged_at_once_are_still_written(runs, tmp_path, keep):
    sig, _ = runs
    bad = {"adrc": sig["adrc"], "ct": _diverged(sig["ct"], keep)}
    ser = {c: controller_indices(s, 1.0, 1.0, 5.0, 0.05)[0] for c, s in bad.items()}
    files = plots.write_figures(bad, ser, tmp_path / "f", run_id="r-1")
    assert len(files) == 12 and all(f.stat().st_size > 1000 for f in files)
    assert all(b"quadadrc run r-1" in f.read_bytes() for f in files)
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == sorted(f.name for f in files)  # no temporaries
    assert len(plots.write_overlay_figures(bad, ser, tmp_path / "o")) == 2 * len(plots.OVERLAY_FIGURES)
