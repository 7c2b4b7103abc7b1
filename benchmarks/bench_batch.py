"""Batch cost of the paper closed loop: scalar batch, data-parallel batch and NumPy, side by side.

Scenario: the paper's simulation (§7): paper model + ADRC position loop + attitude ADRC,
forward Euler, dt = Ts = 1 ms. Prints nanoseconds per vehicle-step, all measured in this
one process, for

* ``qa_sim_run_batch``: the scalar stepper, one vehicle after the other,
* ``qa_sim_run_batch_simd``: the data-parallel stepper (core/src/sim_batch.c, 16 vehicles
  per block) as the core builds it (SSE2, the x86-64 baseline), the same code built for
  AVX2 and for AVX-512 (``qa_host_sim_batch_level``, src/quadadrc/_batch_host.c), and
  ``qa_host_sim_batch``: the widest of those the CPU runs, chosen at run time, which
  ``simulate_batch(..., log=False)`` calls,
* the same equations as a NumPy step loop vectorised over the vehicles (bench_core.py),
* the data-parallel batch on two cores: two threads on disjoint halves of the vehicles
  (cffi releases the GIL during the call) and two processes, in wall time, and the
  threads' own CPU time (what two free cores would take: a shared machine's other load
  shows in wall time only),
* the rigid-body flight chain (``qa_flight_run``, paper-flight.toml: Betaflight-like loop at
  4 kHz, RK4 rigid body, outer ADRC every 5 ms), one vehicle after the other, per vehicle
  and inner step and per vehicle and outer tick; one and two threads,

with the ratios, and the largest relative difference of the batch summaries from the scalar
ones. The machine may be shared: each figure is the best of --repeat rounds, a round running
every figure once (so that a burst of load elsewhere hits them alike).
Issue 11 targets: <= 50 ns per vehicle-step on one core, >= 10x the NumPy loop.

Usage: ``.venv/bin/python benchmarks/bench_batch.py [--batch 1000] [--seconds 4] [--repeat 3]``
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_core import best_of, numpy_loop  # noqa: E402
from paper_config import paper_sim_config  # noqa: E402

from quadadrc.core import ffi, lib, new_sim_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("position_error_rms_m", "max_position_error_m", "orientation_error_rms_rad", "thrust_rms_n",
          "torque_rms")


def paper(seconds: float) -> dict:
    """The §7 configuration for `seconds`, statistics over its last three quarters (at most
    from 15 s, the paper's transient)."""
    return paper_sim_config("adrc", "adrc", duration_s=seconds, transient_s=min(15.0, seconds / 4))


def config_array(cfg: dict, n: int):
    one = new_sim_config(cfg)
    arr = ffi.new("qa_sim_config[]", n)
    for i in range(n):
        arr[i] = one[0]
    return arr


def run_threads(fn, arr, sums, n: int, threads: int) -> None:
    """fn(arr + lo, count, sums + lo) on `threads` disjoint ranges at once."""
    cuts = [n * k // threads for k in range(threads + 1)]
    work = [threading.Thread(target=fn, args=(arr + lo, hi - lo, sums + lo))
            for lo, hi in zip(cuts[:-1], cuts[1:])]
    for t in work:
        t.start()
    for t in work:
        t.join()


def thread_cpu(fn, arr, sums, n: int, threads: int) -> float:
    """The largest CPU time (time.thread_time) of `threads` threads running fn on disjoint
    ranges: the wall time two free cores would take, whatever else the machine runs."""
    cuts = [n * k // threads for k in range(threads + 1)]
    cpu = [0.0] * threads

    def part(k: int, lo: int, hi: int) -> None:
        t0 = time.thread_time()
        fn(arr + lo, hi - lo, sums + lo)
        cpu[k] = time.thread_time() - t0

    work = [threading.Thread(target=part, args=(k, lo, hi)) for k, (lo, hi) in enumerate(zip(cuts[:-1], cuts[1:]))]
    for t in work:
        t.start()
    for t in work:
        t.join()
    return max(cpu)


def _process_part(seconds: float, n: int, barrier, out) -> None:
    """One of the two processes: its half of the vehicles, timed from a common start (a
    barrier) on CLOCK_MONOTONIC, one clock for every process."""
    arr = config_array(paper(seconds), n)
    sums = ffi.new("qa_sim_summary[]", n)
    lib.qa_host_sim_batch(arr, min(n, 2 * lib.QA_SIM_BLOCK), sums)  # warm up (pages, clocks)
    barrier.wait()
    t0 = time.perf_counter()
    lib.qa_host_sim_batch(arr, n, sums)
    out.put((t0, time.perf_counter()))


def two_processes(seconds: float, n: int) -> float:
    """Wall time of two processes on disjoint halves, from the common start to the last end."""
    barrier, out = multiprocessing.Barrier(2), multiprocessing.Queue()
    procs = [multiprocessing.Process(target=_process_part, args=(seconds, k, barrier, out))
             for k in (n // 2, n - n // 2)]
    for p in procs:
        p.start()
    spans = [out.get() for _ in procs]
    for p in procs:
        p.join()
    return max(e for _, e in spans) - min(b for b, _ in spans)


LEVELS = {0: "baseline (SSE2)", 1: "AVX2", 2: "AVX-512"}


def flight_figures(n: int, seconds: float, repeat: int) -> tuple[float, float, float, int]:
    from quadadrc.flight import new_flight_config
    from quadadrc.scenario import flight_config, load_scenario
    cfg = flight_config(load_scenario(ROOT / "scenarios" / "paper-flight.toml", check=False))
    cfg["duration_s"] = seconds
    one = new_flight_config(cfg)
    arr = ffi.new("qa_flight_config[]", n)
    for i in range(n):
        arr[i] = one[0]
    sums = ffi.new("qa_flight_summary[]", n)

    def run(a, count, s):
        for i in range(count):
            lib.qa_flight_run(a + i, ffi.NULL, 0, s + i)

    t1 = best_of(lambda: run(arr, n, sums), repeat)
    t2 = best_of(lambda: run_threads(run, arr, sums, n, 2), repeat)
    return t1, t2, sums[0].inner_steps, sums[0].steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=1000, help="vehicles (default 1000)")
    ap.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per vehicle (default 4)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    ap.add_argument("--flight-batch", type=int, default=16, help="vehicles of the flight chain (default 16)")
    args = ap.parse_args()
    n, rep = args.batch, args.repeat
    cfg = paper(args.seconds)
    steps = int(round(args.seconds / cfg["dt_s"]))
    arr = config_array(cfg, n)
    s_scalar = ffi.new("qa_sim_summary[]", n)
    s_simd = ffi.new("qa_sim_summary[]", n)

    top = lib.qa_host_simd_level()
    np_steps = 500
    # every figure once per round, the rounds repeated: each sees the machine's load alike
    runs = {
        "scalar": lambda: lib.qa_sim_run_batch(arr, n, ffi.NULL, 0, s_scalar),
        "scalar2": lambda: run_threads(lambda a, c, s: lib.qa_sim_run_batch(a, c, ffi.NULL, 0, s),
                                       arr, s_scalar, n, 2),
        **{lv: (lambda lv=lv: lib.qa_host_sim_batch_level(arr, n, s_simd, lv)) for lv in range(top + 1)},
        "host": lambda: lib.qa_host_sim_batch(arr, n, s_simd),
        "host2": lambda: run_threads(lib.qa_host_sim_batch, arr, s_simd, n, 2),
        "numpy": lambda: numpy_loop(cfg, n, np_steps),
    }
    best = {k: float("inf") for k in list(runs) + ["proc2", "cpu1", "cpu2", "np_cpu"]
            + [("cpu", lv) for lv in range(top + 1)]}
    for _ in range(rep):
        for key, fn in runs.items():
            best[key] = min(best[key], best_of(fn, 1))
        best["cpu1"] = min(best["cpu1"], thread_cpu(lib.qa_host_sim_batch, arr, s_simd, n, 1))
        for lv in range(top + 1):
            best["cpu", lv] = min(best["cpu", lv], thread_cpu(
                lambda a, c, sm, lv=lv: lib.qa_host_sim_batch_level(a, c, sm, lv), arr, s_simd, n, 1))
        best["cpu2"] = min(best["cpu2"], thread_cpu(lib.qa_host_sim_batch, arr, s_simd, n, 2))
        t0 = time.process_time()  # every thread of the process (a BLAS pool included)
        numpy_loop(cfg, n, np_steps)
        best["np_cpu"] = min(best["np_cpu"], time.process_time() - t0)
        best["proc2"] = min(best["proc2"], two_processes(args.seconds, n))
    t_scalar, t_scalar2, t_simd, t_simd2, t_np, t_proc2 = (best[k] for k in ("scalar", "scalar2", "host", "host2",
                                                                              "numpy", "proc2"))
    t_level = {lv: best[lv] for lv in range(top + 1)}
    same = True
    for lv in range(top + 1):
        s_lv = ffi.new("qa_sim_summary[]", n)
        lib.qa_host_sim_batch_level(arr, n, s_lv, lv)
        same = same and bytes(ffi.buffer(s_lv)) == bytes(ffi.buffer(s_simd))
    worst = max(abs(getattr(s_simd[i], f) - getattr(s_scalar[i], f)) / abs(getattr(s_scalar[i], f))
                for i in range(n) for f in FIELDS if getattr(s_scalar[i], f))
    counts = all(getattr(s_simd[i], f) == getattr(s_scalar[i], f) for i in range(n)
                 for f in ("steps", "diverged", "thrust_saturated_steps", "angle_saturated_steps",
                           "torque_saturated_steps"))
    t_fl1, t_fl2, inner, outer = flight_figures(args.flight_batch, min(args.seconds, 4.0), rep)

    per = steps * n
    host = f"SIMD batch, widest ({LEVELS[top]}), 1 core"
    ns = {"scalar batch (qa_sim_run_batch), 1 core": t_scalar / per,
          "scalar batch, 2 threads": t_scalar2 / per}
    ns.update({f"SIMD batch, {LEVELS[lv]} build, 1 core": t / per for lv, t in t_level.items()})
    ns.update({
        host: t_simd / per,
        "SIMD batch, widest, 2 threads": t_simd2 / per,
        "SIMD batch, widest, 2 processes": t_proc2 / per,
        f"numpy loop vectorised over {n}": t_np / (np_steps * n),
    })
    print(f"paper scenario, ADRC + attitude ADRC, Euler, dt = 1 ms, {n} vehicles x {steps} steps,"
          f" best of {rep}; {os.cpu_count()} CPUs; QA_SIM_BLOCK = {lib.QA_SIM_BLOCK}")
    for name, sec in ns.items():
        print(f"  {name:<46s} {sec * 1e9:9.1f} ns / vehicle-step")
    s1, s2 = ns[host], ns["SIMD batch, widest, 2 threads"]
    t_numpy = ns[f"numpy loop vectorised over {n}"]
    print(f"ratio scalar batch / SIMD batch:      {ns['scalar batch (qa_sim_run_batch), 1 core'] / s1:6.1f}x")
    for lv in range(top + 1):
        print(f"ratio numpy / SIMD {LEVELS[lv]:<16s}    {t_numpy / ns[f'SIMD batch, {LEVELS[lv]} build, 1 core']:6.1f}x"
              " (1 core)")
    print(f"ratio numpy / scalar batch (1 core):  {t_numpy / ns['scalar batch (qa_sim_run_batch), 1 core']:6.1f}x")
    print(f"2-core scaling of the SIMD batch:     threads {s1 / s2:4.2f}x, processes "
          f"{s1 / ns['SIMD batch, widest, 2 processes']:4.2f}x (ideal 2; wall time, less on a busy machine)")
    print(f"  from CPU time per thread:           {best['cpu1'] / best['cpu2']:4.2f}x "
          f"({best['cpu1'] / per * 1e9:.1f} ns per vehicle-step on one thread, {best['cpu2'] / per * 1e9:.1f} ns"
          " on two: the wall time when each gets a core of its own)")
    print(f"SIMD vs scalar summaries: largest relative difference {worst:.1e}; step and saturation counts "
          f"{'equal' if counts else 'DIFFER'}; every vector build {'bit-identical' if same else 'DIFFERS'}")
    print(f"rigid-body flight chain (qa_flight_run, {args.flight_batch} vehicles, {inner} inner steps at 4 kHz,"
          f" {outer} outer ticks each):")
    for label, t in (("1 core", t_fl1), ("2 threads", t_fl2)):
        print(f"  {label:<10s} {t / (args.flight_batch * inner) * 1e9:8.1f} ns / vehicle inner step,"
              f" {t / (args.flight_batch * outer) * 1e6:7.2f} us / vehicle outer tick,"
              f" {t / (args.flight_batch * inner / 4) * 1e9:8.1f} ns / vehicle-ms")
    c1, c_np = best["cpu1"] / per, best["np_cpu"] / (np_steps * n)
    print(f"in CPU time (the machine's other load left out), numpy {c_np * 1e9:.1f} ns per vehicle-step:")
    for lv in range(top + 1):
        c_lv = best["cpu", lv] / per
        print(f"  SIMD {LEVELS[lv]:<16s} {c_lv * 1e9:6.1f} ns / vehicle-step, numpy / SIMD {c_np / c_lv:5.1f}x")
    print(f"target <= 50 ns / vehicle-step on one core: {'met' if s1 <= 50e-9 else 'MISSED'} (wall),"
          f" {'met' if c1 <= 50e-9 else 'MISSED'} (CPU time); >= 10x numpy: {'met' if t_numpy / s1 >= 10 else 'MISSED'}"
          f" (wall), {'met' if c_np / c1 >= 10 else 'MISSED'} (CPU time); {LEVELS[top]}")


if __name__ == "__main__":
    main()
