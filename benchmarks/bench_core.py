"""Closed-loop step cost of the C core against a plain-NumPy loop of the same equations.

Scenario: the paper's simulation (§7): paper model + ADRC position loop + attitude ADRC,
forward Euler, dt = Ts = 1 ms. Prints nanoseconds per vehicle-step for

* the core, one vehicle (full logging and summary only),
* the core, a batch of 1,000 vehicles in one call (summary only),
* a plain-NumPy loop of the same equations, one vehicle and vectorised over 1,000,

and the ratios, all measured in this one process. Targets (issue 2): ≤ 1 µs per
vehicle-step single, ≤ 300 ns batched.

Usage: ``.venv/bin/python benchmarks/bench_core.py [--batch 1000] [--seconds 40]``
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from paper_config import paper_sim_config  # noqa: E402

from quadadrc.core import GPIO, new_sim_config, simulate, simulate_batch  # noqa: E402


def best_of(fn, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def numpy_loop(cfg: dict, n_vehicles: int, n_steps: int) -> np.ndarray:
    """The same closed loop written as a NumPy step loop vectorised over vehicles."""
    dt = cfg["dt_s"]
    g = cfg["plant"]["g"]
    m = cfg["plant"]["mass_kg"]
    ixx, iyy, izz = (cfg["plant"][k] for k in ("ixx", "iyy", "izz"))
    dist = cfg["plant"]["dist"]
    ref = cfg["reference"][0]
    amp, frq, off = (np.array(ref[k]) for k in ("amp", "freq", "offset"))
    ol = cfg["outer_loop"]
    obs_mats = []
    for o in ol["obs"] + cfg["obs_att"]:
        gp = GPIO(o["lambda"], dt, ol["observer_method"])
        obs_mats.append((gp.transition, np.array([gp._o.bd[i] for i in range(3)]),
                         np.array([gp._o.ld[i] for i in range(3)])))
    k0z, k1z = ol["z"]["k0z"], ol["z"]["k1z"]
    k0, k1 = np.array(ol["xy"]["k0"]), np.array(ol["xy"]["k1"])
    amax, fmax = ol["xy"]["angle_max_rad"], ol["z"]["thrust_max_n"]
    att = cfg["att"]
    s = np.tile(np.array(cfg["x0"], dtype=float), (n_vehicles, 1))  # (N, 12)
    xo = np.zeros((6, n_vehicles, 3))
    for i in range(3):
        xo[i, :, 0] = s[:, i]
    xo[2, :, 2] = -g
    for k in range(n_steps):
        t = k * dt
        ph = frq * t
        rp, rv, ra = off + amp * np.sin(ph), amp * frq * np.cos(ph), -amp * frq**2 * np.sin(ph)
        th, phi, psi = s[:, 4], s[:, 5], s[:, 3]
        c = np.maximum(np.cos(th) * np.cos(phi), ol["z"]["tilt_cos_min"])
        uz = ra[2] - k1z * (xo[2, :, 1] - rv[2]) - k0z * (s[:, 2] - rp[2]) - xo[2, :, 2]
        F = np.clip(m * uz / c, ol["z"]["thrust_min_n"], fmax)
        uza = np.maximum(c * F / m, ol["xy"]["u_z_min"])
        ux = ra[0] - k1[0] * (xo[0, :, 1] - rv[0]) - k0[0] * (s[:, 0] - rp[0]) - xo[0, :, 2]
        uy = ra[1] - k1[1] * (xo[1, :, 1] - rv[1]) - k0[1] * (s[:, 1] - rp[1]) - xo[1, :, 2]
        cp, sp = np.cos(psi), np.sin(psi)
        thr = np.clip(np.arctan((ux * cp + uy * sp) / uza), -amax, amax)
        phr = np.clip(np.arctan(np.cos(thr) * (ux * sp - uy * cp) / uza), -amax, amax)
        a, b = np.tan(thr), np.tan(phr) / np.cos(thr)
        uxa, uya = uza * (cp * a + sp * b), uza * (sp * a - cp * b)
        eta_ref = np.stack([np.zeros(n_vehicles), thr, phr], axis=1)
        e = s[:, 3:6] - eta_ref
        tau = np.empty((n_vehicles, 3))
        for i in range(3):
            tau[:, i] = np.clip(-att[i]["k1"] * xo[3 + i, :, 1] - att[i]["k0"] * e[:, i] - xo[3 + i, :, 2],
                                -att[i]["tau_max"], att[i]["tau_max"])
        for i, (y, u) in enumerate(((s[:, 0], uxa), (s[:, 1], uya), (s[:, 2], c * F / m),
                                    (e[:, 0], tau[:, 0]), (e[:, 1], tau[:, 1]), (e[:, 2], tau[:, 2]))):
            ad, bd, ld = obs_mats[i]
            xo[i] = xo[i] @ ad.T + np.outer(u, bd) + np.outer(y, ld)
        # plant, eqs. (1)–(4), Euler
        v = s[:, 6:12]
        xi = np.empty((n_vehicles, 6))
        for ch in range(6):
            d = dist[ch]
            xi[:, ch] = d["constant"] - d["drag"] * v[:, ch] + sum(
                a_ * np.sin(w_ * t + p_) for a_, w_, p_ in zip(d["amp"], d["freq"], d["phase"]) if a_)
        xi[:, 2] -= g
        dps, dth, dph = v[:, 3], v[:, 4], v[:, 5]
        xi[:, 3] += dth * dph * (ixx - iyy) / izz
        xi[:, 4] += dph * dps * (izz - ixx) / iyy
        xi[:, 5] += dth * dps * (iyy - izz) / ixx
        cps, sps, cth, sth, cph, sph = np.cos(psi), np.sin(psi), np.cos(th), np.sin(th), np.cos(phi), np.sin(phi)
        acc = np.stack([F / m * (cps * sth * cph + sps * sph), F / m * (sps * sth * cph - cps * sph),
                        F / m * cth * cph], axis=1) + xi[:, :3]
        s = s + dt * np.concatenate([v, acc, tau + xi[:, 3:]], axis=1)
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=1000, help="vehicles in the batched runs (default 1000)")
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per core run (default 40)")
    args = ap.parse_args()
    cfg = paper_sim_config("adrc", "adrc", duration_s=args.seconds)
    steps = int(round(args.seconds / cfg["dt_s"]))
    ccfg = new_sim_config(cfg)
    t_log = best_of(lambda: simulate(ccfg, log=True))
    t_nolog = best_of(lambda: simulate(ccfg, log=False))
    batch_cfgs = [ccfg] * args.batch
    t_batch = best_of(lambda: simulate_batch(batch_cfgs), repeat=1)
    # the NumPy peer is slow: time fewer steps and scale per step
    np_steps = 2000
    t_np1 = best_of(lambda: numpy_loop(cfg, 1, np_steps), repeat=2)
    t_npb = best_of(lambda: numpy_loop(cfg, args.batch, np_steps // 4), repeat=1)
    # same equations → same final state (sanity check of the peer)
    res = simulate(new_sim_config(paper_sim_config("adrc", "adrc", duration_s=np_steps * cfg["dt_s"])))
    s_np = numpy_loop(cfg, 1, np_steps)[0]
    drift = max(abs(res["x_m"][-1] - s_np[0]), abs(res["z_m"][-1] - s_np[2]))

    rows = [
        ("core, 1 vehicle, full log", t_log / steps),
        ("core, 1 vehicle, summary only", t_nolog / steps),
        (f"core, batch of {args.batch}", t_batch / (steps * args.batch)),
        ("numpy loop, 1 vehicle", t_np1 / np_steps),
        (f"numpy loop, vectorised over {args.batch}", t_npb / ((np_steps // 4) * args.batch)),
    ]
    print(f"paper scenario, ADRC + attitude ADRC, Euler, dt = 1 ms, {steps} steps per core run")
    print(f"peer check: core and numpy final positions agree to {drift:.2e} m after {np_steps} steps")
    for name, sec in rows:
        print(f"  {name:<40s} {sec * 1e9:12.1f} ns / vehicle-step")
    print(f"  40 s scenario, 1 vehicle, full log: {t_log * 40 / args.seconds * 1e3:.1f} ms")
    print(f"ratio numpy/core single:  {rows[3][1] / rows[1][1]:8.1f}x")
    print(f"ratio numpy/core batched: {rows[4][1] / rows[2][1]:8.1f}x")
    print(f"target single <= 1000 ns: {'met' if rows[1][1] <= 1e-6 else 'MISSED'};"
          f" batched <= 300 ns: {'met' if rows[2][1] <= 3e-7 else 'MISSED'}")


if __name__ == "__main__":
    main()
