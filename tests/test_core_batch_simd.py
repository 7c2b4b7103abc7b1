"""The data-parallel batch (core/src/sim_batch.c) against the scalar stepper, per vehicle.

``simulate_batch(..., log=False)`` runs ADRC + attitude ADRC vehicles with Euler through
``qa_host_sim_batch`` (``qa_sim_run_batch_simd`` at the CPU's vector width); each summary must equal ``qa_sim_run``'s (``simulate``) to
round-off: the batch evaluates sin, cos and atan with its own polynomials (within a few
units in the last place of libm), and every other operation as the scalar path does.
"""
import math

from paper_config import paper_sim_config
from quadadrc.core import ffi, lib, new_sim_config, simulate, simulate_batch

#: relative tolerance of the RMS and maximum figures after 3,000 closed-loop steps
#: (measured: about 1e-13; ulp-level differences carried through a stable loop)
RTOL = 1e-9
FLOATS = ("position_error_rms_m", "max_position_error_m", "orientation_error_rms_rad",
          "thrust_rms_n", "torque_rms", "diverged_at_s")
EXACT = ("status", "samples", "steps", "diverged", "thrust_saturated_steps", "angle_saturated_steps")


def _fleet():
    """40 vehicles: with the vehicles the batch hands to the scalar path (other laws, RK4,
    observer order 2) at 5, 29–31 and 35, a partial block (0–4), a full block of
    QA_SIM_BLOCK = 16 (6–21) and partial ones, with per-vehicle model error, gains, initial
    states and disturbance phases, and a vehicle with its own reference in the full block."""
    out = []
    for i in range(40):
        cfg = paper_sim_config(duration_s=3.0, transient_s=1.0)
        cfg["plant"] = {**cfg["plant"], "mass_kg": 0.85 + 0.008 * i}
        cfg["x0"] = [0.2 - 0.01 * i, -0.2, 0.1 * (i % 3), 0.05 * (i % 4) if i != 6 else 3.1,
                     0.0, 0.0] + [0.0] * 6
        dist = [dict(d) for d in cfg["plant"]["dist"]]
        dist[2]["phase"] = [0.1 * i, 0.0]
        cfg["plant"]["dist"] = dist
        cfg["att"] = [{**a, "k0": 400.0 + 5 * i} for a in cfg["att"]]
        if i == 4:
            cfg["outer_loop"]["xy"] = {**cfg["outer_loop"]["xy"], "angle_max_rad": 0.05}   # angle saturation
        if i == 9:
            cfg["outer_loop"]["z"] = {**cfg["outer_loop"]["z"], "thrust_max_n": 10.5}      # thrust saturation
        if i == 11:
            cfg["reference"] = [{**cfg["reference"][0], "amp": [2.0, 1.0, 0.5]}]
        out.append(cfg)
    out[5] = paper_sim_config("ct", "ct", duration_s=3.0, transient_s=1.0)
    out[29] = paper_sim_config("pid", "adrc", duration_s=3.0, transient_s=1.0)
    out[30] = {**out[30], "integrator": "rk4"}
    out[31] = paper_sim_config("ct", "adrc", duration_s=3.0, transient_s=1.0)
    out[35]["obs_att"] = [{"r": 2, "lambda": [3.24e6, 216000.0, 5400.0, 60.0]}] * 3
    return out


#: shared by a whole block: a take-off (§8 polynomial), then a circle with a yaw sine
TAKEOFF_CIRCLE = [
    {"kind": "poly", "p0": [0.2, -0.2, 0.0], "p1": [1.0, 0.0, 1.0], "duration": 1.0},
    {"kind": "circle", "t_begin": 1.0, "p0": [0.0, 0.0, 1.0], "radius": 1.0, "omega": 1.2,
     "yaw_amp": 0.3, "yaw_freq": 0.7, "yaw_phase": 0.2},
]


def _assert_same(batch, scalar, where):
    for key in EXACT:
        assert batch[key] == scalar[key], f"{where}: {key}"
    for key in FLOATS:
        assert math.isclose(batch[key], scalar[key], rel_tol=RTOL, abs_tol=1e-300), (where, key)


def test_eligibility_follows_the_configuration():
    fleet = _fleet()
    ok = [bool(lib.qa_sim_simd_eligible(new_sim_config(c))) for c in fleet]
    assert ok[0] and ok[6] and ok[21] and ok[39]
    assert not any(ok[i] for i in (5, 29, 30, 31, 35))


def test_batch_summaries_equal_the_scalar_stepper_to_round_off():
    fleet = _fleet()
    batch = simulate_batch(fleet, log=False)
    worst = 0.0
    for i, cfg in enumerate(fleet):
        scalar = simulate(cfg, log=False).summary
        _assert_same(batch[i].summary, scalar, f"vehicle {i}")
        for key in FLOATS:
            if scalar[key]:
                worst = max(worst, abs(batch[i].summary[key] - scalar[key]) / abs(scalar[key]))
    assert batch[4].summary["angle_saturated_steps"] > 0
    assert batch[9].summary["thrust_saturated_steps"] > 0
    print(f"worst relative summary difference {worst:.2e}")


def test_a_shared_reference_of_other_kinds_and_sines_per_lane():
    """A block sharing a polynomial take-off then a circle with a yaw sine (the shared
    reference path of every kind), with disturbance sines whose frequency differs by lane."""
    fleet = []
    for i in range(lib.QA_SIM_BLOCK + 3):
        cfg = paper_sim_config(duration_s=2.5, transient_s=0.5, reference=TAKEOFF_CIRCLE)
        dist = [dict(d) for d in cfg["plant"]["dist"]]
        dist[0]["freq"] = [0.5 + 0.05 * i, 0.0]
        dist[4]["amp"] = [0.1, 0.05]
        dist[4]["freq"] = [1.0, 2.0 + 0.1 * i]
        cfg["plant"]["dist"] = dist
        fleet.append(cfg)
    batch = simulate_batch(fleet, log=False)
    for i, cfg in enumerate(fleet):
        _assert_same(batch[i].summary, simulate(cfg, log=False).summary, f"vehicle {i}")


def test_batch_equals_the_scalar_batch_and_the_logged_path():
    fleet = [paper_sim_config(duration_s=2.0, transient_s=0.5) for _ in range(3)]
    simd = simulate_batch(fleet, log=False)
    logged = simulate_batch(fleet, log=True)
    arr = ffi.new("qa_sim_config[]", 3)
    for i, c in enumerate(fleet):
        arr[i] = new_sim_config(c)[0]
    sums = ffi.new("qa_sim_summary[]", 3)
    assert lib.qa_sim_run_batch(arr, 3, ffi.NULL, 0, sums) == 0
    for i in range(3):
        ref = {k: getattr(sums[i], k) for k in FLOATS + EXACT}
        _assert_same(simd[i].summary, ref, f"vehicle {i}")
        for key in FLOATS:
            assert math.isclose(simd[i].summary[key], logged[i].summary[key], rel_tol=RTOL, abs_tol=1e-300)


def test_invalid_vehicle_reports_its_error_and_the_others_still_run():
    fleet = [paper_sim_config(duration_s=1.0, transient_s=0.0) for _ in range(3)]
    arr = ffi.new("qa_sim_config[]", 3)
    for i, c in enumerate(fleet):
        arr[i] = new_sim_config(c)[0]
    arr[1].dt_s = -1.0
    sums = ffi.new("qa_sim_summary[]", 3)
    assert lib.qa_sim_run_batch_simd(arr, 3, sums) == lib.QA_ERR_DT
    assert sums[1].status == lib.QA_ERR_DT
    assert sums[0].status == 0 and sums[2].status == 0 and sums[0].steps == sums[2].steps == 1000
    assert lib.qa_sim_run_batch_simd(ffi.NULL, 0, sums) == lib.QA_ERR_NULL


def test_the_cpu_dispatch_gives_the_baseline_build_bit_for_bit():
    """qa_host_sim_batch (AVX-512 or AVX2 where the CPU has it), each vector build this CPU
    runs, and the baseline build of the same code."""
    fleet = _fleet()[:24]
    arr = ffi.new("qa_sim_config[]", len(fleet))
    for i, c in enumerate(fleet):
        arr[i] = new_sim_config(c)[0]
    base = ffi.new("qa_sim_summary[]", len(fleet))
    assert lib.qa_sim_run_batch_simd(arr, len(fleet), base) == 0
    assert lib.qa_host_simd_level() in (0, 1, 2)
    assert lib.qa_host_simd_avx2() == (lib.qa_host_simd_level() >= 1)
    for level in range(lib.qa_host_simd_level() + 1):
        host = ffi.new("qa_sim_summary[]", len(fleet))
        assert lib.qa_host_sim_batch_level(arr, len(fleet), host, level) == 0
        assert bytes(ffi.buffer(base)) == bytes(ffi.buffer(host)), f"level {level}"
    host = ffi.new("qa_sim_summary[]", len(fleet))
    assert lib.qa_host_sim_batch(arr, len(fleet), host) == 0
    assert bytes(ffi.buffer(base)) == bytes(ffi.buffer(host))
