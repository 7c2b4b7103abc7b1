"""The core on an emulated Cortex-M4F (QEMU mps2-an386, single precision) against the
host's double build.

``make -C core mcu-run`` builds the bare-metal image (core/mcu/) and runs it: the C unit
tests in float, the paper scenario's closed loop (40 s at 1 ms, ADRC outer and attitude
laws, paper plant, every 5th controller sample logged) and the 200 Hz firmware example
(examples/firmware/) on the poses of that run. Its output, the bit patterns of every
float, is compared here with :func:`quadadrc.core.simulate` and
:class:`quadadrc.core.OuterLoop` in double.

Bound on the position traces (derived, not fitted). In single precision every stored
state is rounded to within u = eps/2 of its exact value, eps = 2⁻²³ = 1.19e-7, and each
controller step rounds at least two position-like quantities: the plant's position
q ← q + dt·q̇ and the observer's estimate q̂. Each rounding is a position perturbation
of at most u·max|q| injected at one step. The closed loop returns a position
perturbation to the reference through the controller's double pole, (s + ω)² =
s² + k1 s + k0 with ω = √k0 (ω = 3 rad/s for z, 2 rad/s for x, y: k0z = 9, k0xy = 4 of
the scenario), whose impulse response (1 + ωt)e^{−ωt} has the ℓ1 norm 2/ω seconds, that
is (2/ω)/dt steps. A bounded per-step injection therefore moves the trace by at most
    bound_axis = 2 · u · max|q_axis| · (2/ω_axis)/dt = eps · max|q_axis| · 2/(ω_axis dt)
i.e. float eps × the loop's sensitivity 2/(ω dt) (667 steps for z, 1000 for x, y) ×
the position scale. For the paper run: 1.2e-4 m on each axis (max|z| = 1.5 m, max|x|, max|y| = 1 m).

RMS indices: for two traces a, b over the same window, |RMS(a) − RMS(b)| ≤ RMS(a − b)
≤ max|a − b| (Minkowski), so every receding-horizon index of the position error and
its steady-state value lie within the same bound, with no extra tolerance. The core's
own summary RMS is accumulated in float over n samples, which adds at most n·u relative
(a sum of n floats), so it is compared with bound + n·u·RMS.
"""
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from paper_config import paper_scenario, paper_sim_config
from quadadrc import metrics
from quadadrc.core import SIGNALS, OuterLoop, Reference, simulate

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "core" / "build" / "mcu" / "qemu.out"
LOG_EVERY = 5              # core/Makefile generates the MCU's configuration with log_every = 5
EPS32 = float(np.finfo(np.float32).eps)
U32 = EPS32 / 2


def _floats(words):
    return np.array([int(w, 16) for w in words], dtype=np.uint32).view(np.float32).astype(float)


@pytest.fixture(scope="module")
def mcu():
    """The parsed output of the QEMU run (built and run by make when missing)."""
    if not OUT.exists():
        missing = [t for t in ("arm-none-eabi-gcc", "qemu-system-arm") if shutil.which(t) is None]
        if missing:
            pytest.skip(f"{' and '.join(missing)} not installed (make test-mcu installs them with apt-get)")
        subprocess.run(["make", "-C", str(ROOT / "core"), "mcu-run", f"PYTHON={sys.executable}"], check=True,
                       stdout=subprocess.DEVNULL)
    lines = OUT.read_text().splitlines()
    rows = np.array([_floats(line.split()[1:]) for line in lines if line.startswith("R ")])
    fw = [line.split()[1:] for line in lines if line.startswith("F ")]
    return {
        "lines": lines,
        "signals": {name: rows[:, i] for i, name in enumerate(SIGNALS)},
        "summary": _floats(next(line for line in lines if line.startswith("PAPER_SUMMARY")).split()[1:]),
        "fw": np.array([_floats(f[:4]) for f in fw]),
        "fw_sat": np.array([int(f[4]) for f in fw]),
    }


@pytest.fixture(scope="module")
def host():
    return simulate(paper_sim_config("adrc", "adrc", log_every=LOG_EVERY))


def position_bounds(host):
    """bound_axis = eps · max|q_axis| · 2/(ω_axis dt), ω = √k0 of each axis (module docstring)."""
    cfg = paper_sim_config("adrc", "adrc")
    ol = cfg["outer_loop"]
    k0 = {"x_m": ol["xy"]["k0"][0], "y_m": ol["xy"]["k0"][1], "z_m": ol["z"]["k0z"]}
    return {ax: EPS32 * float(np.max(np.abs(host[ax]))) * 2.0 / (math.sqrt(k0[ax]) * cfg["dt_s"]) for ax in k0}


def test_every_c_unit_test_suite_passes_in_single_precision_on_the_m4f(mcu):
    suites = [line.split() for line in mcu["lines"] if line.startswith("SUITE ")]
    expected = subprocess.run(["make", "-s", "--no-print-directory", "-C", str(ROOT / "core"), "mcu-suites"],
                              capture_output=True, text=True, check=True).stdout.split()
    assert len(expected) >= 7 and set(expected) <= {p.stem for p in (ROOT / "core" / "tests").glob("test_*.c")}
    assert [name for _, name, _ in suites] == expected
    assert all(verdict == "PASS" for _, _, verdict in suites), suites
    assert mcu["lines"][-1] == "RESULT PASS"


def test_position_traces_stay_within_the_float_rounding_bound_of_the_double_run(mcu, host):
    sig = mcu["signals"]
    assert len(sig["t_s"]) == len(host["t_s"]) == 8001
    # the MCU's sample instants are k·Ts in float: Ts rounded once, the product once
    assert np.max(np.abs(sig["t_s"] - host["t_s"])) <= 2 * U32 * host["t_s"][-1]
    bounds = position_bounds(host)
    for ax, bound in bounds.items():
        diff = float(np.max(np.abs(sig[ax] - host[ax])))
        print(f"{ax}: max |float − double| = {diff:.3g} m, bound {bound:.3g} m")
        assert diff <= bound, (ax, diff, bound)
    # not a vacuous bound: the float run does differ from the double one, by more than one rounding
    assert max(np.max(np.abs(sig[ax] - host[ax])) for ax in bounds) > U32


def test_rms_indices_agree_within_the_trace_bound(mcu, host):
    metric = paper_scenario().metrics
    sig = dict(mcu["signals"], t_s=host["t_s"])  # same instants (checked above), double time stamps
    args = (metric.rms_window_s, paper_scenario().run.transient_s, metric.hf_cutoff_hz, metric.settle_fraction)
    series_mcu, _ = metrics.controller_indices(sig, *args)
    series_host, _ = metrics.controller_indices(host.signals, *args)
    bound = math.sqrt(sum(b * b for b in position_bounds(host).values()))  # ‖Δq‖ ≤ √Σ bound_axis²
    diff = np.nanmax(np.abs(series_mcu["rms_position_error_m"] - series_host["rms_position_error_m"]))
    print(f"receding-horizon position RMS index: max difference {diff:.3g} m, tolerance {bound:.3g} m")
    assert diff <= bound
    steady = host["t_s"] >= paper_scenario().run.transient_s
    e_mcu = math.sqrt(np.mean(np.sum(metrics.position_error(sig)[steady] ** 2, axis=1)))
    e_host = math.sqrt(np.mean(np.sum(metrics.position_error(host.signals)[steady] ** 2, axis=1)))
    print(f"steady position RMS: M4F {e_mcu:.7g} m, host {e_host:.7g} m")
    assert abs(e_mcu - e_host) <= bound
    # the core's own summary, accumulated in float on the M4F over n samples
    n = round((paper_scenario().run.duration_s - paper_scenario().run.transient_s) / 0.001) + 1
    rms_c = mcu["summary"][0]
    ref = host.summary["position_error_rms_m"]
    print(f"summary position RMS: M4F {rms_c:.7g} m, host {ref:.7g} m")
    assert abs(rms_c - ref) <= bound + n * U32 * ref


def test_firmware_example_gives_the_double_outer_loops_setpoints_on_the_same_poses(mcu):
    """The 200 Hz task on the M4F against OuterLoop in double, fed the identical (float)
    poses and reference instants. The setpoints leave the firmware as RC channels of
    1 µs in 1000 µs (the stick map), so a difference below 10⁻³ of each setpoint's full
    scale (angle limit, yaw-rate limit, thrust limit) cannot reach the flight controller:
    that is the tolerance. It still fails on a wrong pose order, sign, unit or gain."""
    cfg = paper_sim_config("adrc", "adrc")
    params = {**cfg["outer_loop"], "period_s": 0.005, "k_psi": 2.0, "yaw_rate_max": 3.0}
    sig = mcu["signals"]
    poses = np.column_stack([sig[n] for n in ("x_m", "y_m", "z_m", "psi_rad", "theta_rad", "phi_rad")])
    ref = Reference(cfg["reference"])
    loop = OuterLoop(params, pos=poses[0, :3])
    want = []
    for pose, t in zip(poses, sig["t_s"]):
        out = loop.step(pose, ref(float(t)))
        want.append((out.phi_ref, out.theta_ref, out.yaw_rate_cmd, out.thrust_n))
    want = np.array(want)
    got = mcu["fw"]
    assert got.shape == want.shape == (8001, 4)
    full_scale = (params["xy"]["angle_max_rad"], params["xy"]["angle_max_rad"], params["yaw_rate_max"],
                  params["z"]["thrust_max_n"])
    for col, name in enumerate(("roll", "pitch", "yaw rate", "thrust")):
        diff = float(np.max(np.abs(got[:, col] - want[:, col])))
        print(f"firmware {name}: max |M4F − host| = {diff:.3g}, tolerance {1e-3 * full_scale[col]:.3g}")
        assert diff <= 1e-3 * full_scale[col], (name, diff)
    # the run exercised the loop: it tilts and changes thrust
    assert np.ptp(want[:, 0]) > 0.1 and np.ptp(want[:, 3]) > 1.0
