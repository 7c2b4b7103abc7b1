"""Motion capture with a jittered delivery in the flight in silico (``[sensing.mocap]
jitter_s``: delivered latency_s + U[0, jitter_s) after capture, order kept) and the logged
pose age (``pose_age_s``), which the SITL bridge's jitter has in SITL."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from quadadrc import flight, metrics
from quadadrc.config.flight import flight_config
from quadadrc.config.scenario import ScenarioError, load_scenario

IMPROVED = Path(__file__).resolve().parents[1] / "scenarios" / "paper-flight-improved.toml"
JITTERED = ["sensing.mocap.latency_s=0.025", "sensing.mocap.jitter_s=0.010"]


def test_pose_age_of_a_jittered_stream():
    """25 ms + U[0, 10 ms), read at the outer loop's 5 ms ticks (captures on the same
    clock): ages 30–45 ms in whole periods (a frame due at 25–35 ms is read at the next
    tick; one that waited for a later predecessor comes later still); the frames arrive in
    capture order; without jitter every fresh frame is the latency old."""
    res = flight.simulate_flight(flight_config(load_scenario(IMPROVED, JITTERED)))
    t, age = res["t_s"], res["pose_age_s"]
    a = age[t > 1.0]
    assert np.all(np.isfinite(a))
    assert a.min() >= 0.025 - 1e-9 and a.max() <= 0.035 + 2 * 0.005 + 1e-9, (a.min(), a.max())
    share = {ms: float(np.mean(np.isclose(a, ms * 1e-3))) for ms in (30, 35, 40, 45)}
    assert share[30] > 0.3 and share[35] > 0.3 and sum(share.values()) == pytest.approx(1.0), share
    captured = (t - age)[t > 1.0]
    assert np.all(np.diff(captured) >= -1e-9)            # the held frame is never an older one
    steady = flight.simulate_flight(flight_config(load_scenario(IMPROVED, ["sensing.mocap.latency_s=0.025"])))
    b = steady["pose_age_s"][steady["t_s"] > 1.0]
    fresh = steady["mocap_fresh"][steady["t_s"] > 1.0] == 1
    assert np.allclose(b[fresh], 0.025, atol=1e-9)      # a frame captured 25 ms before this tick


def test_measured_pose_latency_of_a_jittered_stream_is_its_mean_delay():
    scn = load_scenario(IMPROVED, [*JITTERED, 'outer_loop.pose_latency_s="measured"'])
    assert flight_config(scn)["outer_loop"]["pose_latency_s"] == pytest.approx(0.030)


def test_jitter_counts_in_the_cores_frame_capacity():
    with pytest.raises(ScenarioError) as exc:
        load_scenario(IMPROVED, ["sensing.mocap.latency_s=0.25", "sensing.mocap.jitter_s=0.1"])
    assert "latency_s + jitter_s <= 0.31 s" in str(exc.value)
    with pytest.raises(ScenarioError, match="jitter_s"):
        load_scenario(IMPROVED, ["sensing.mocap.jitter_s=-0.001"])


def test_a_compensated_loop_tracks_through_the_jitter():
    """30 ± 5 ms of pose latency (25 ms + U[0, 10 ms)), compensated at the measured mean:
    the paper circle (RMS 23–30 s) within 2× the unjittered 30 ms, and far better than not
    compensated."""
    def circle(extra):
        res = flight.simulate_flight(flight_config(load_scenario(IMPROVED, extra)))
        return metrics.rms(metrics.position_error(res), res["t_s"], 23.0, 30.0)

    comp = ['outer_loop.pose_latency_s="measured"', "outer_loop.input_latency_s=0.015"]
    jittered = circle([*JITTERED, *comp])
    fixed = circle(["sensing.mocap.latency_s=0.030", *comp])
    uncompensated = circle(JITTERED)
    print(f"\n30 ± 5 ms: compensated {100 * jittered:.2f} cm (fixed 30 ms {100 * fixed:.2f} cm), "
          f"not compensated {100 * uncompensated:.2f} cm")
    assert jittered < 2.0 * fixed and jittered < 0.6 * uncompensated
