"""The §7 numbers of EQUATIONS.md as a core configuration, for the core tests.

The product's copy of these numbers is ``scenarios/paper-sim.toml``; the tests that
need a full scenario load that file through the scenario loader once it exists.
"""
import math

from quadadrc.core import gpio_gains_hurwitz


def dist(constant=0.0, drag=0.0, sines=()):
    amp = [a for a, _, _ in sines] + [0.0] * (2 - len(sines))
    freq = [w for _, w, _ in sines] + [0.0] * (2 - len(sines))
    phase = [p for _, _, p in sines] + [0.0] * (2 - len(sines))
    return {"constant": constant, "drag": drag, "amp": amp, "freq": freq, "phase": phase}


def ct(L, nu_max, out_max):
    return {"k1": 7 * L ** (2 / 3), "k2": 5 * L ** 0.5, "k3": 2.3 * L, "k4": 1.1 * L,
            "nu_max": nu_max, "out_max": out_max}


def paper_sim_config(outer="adrc", attitude="adrc", **over):
    obs = lambda wn: {"r": 1, "lambda": list(gpio_gains_hurwitz(1, 1.0, wn))}  # noqa: E731
    cfg = {
        "plant": {
            "mass_kg": 1.0, "ixx": 0.0142, "iyy": 0.0142, "izz": 0.0071, "g": 9.81, "gyroscopic": 1,
            "dist": [
                dist(drag=0.1, sines=[(0.2, 0.5, 0.0)]),
                dist(drag=0.1, sines=[(0.2, 0.5, math.pi / 2)]),
                dist(drag=0.1, sines=[(0.1, 1.0, 0.0)]),
                dist(sines=[(0.1, 1.0, 0.0)]), dist(sines=[(0.1, 1.0, 0.0)]), dist(sines=[(0.1, 1.0, 0.0)]),
            ],
        },
        "reference": [{"kind": "lissajous", "amp": [1.0, 1.0, 0.5], "freq": [0.3, 0.6, 0.3],
                       "offset": [0.0, 0.0, 1.0]}],
        "x0": [0.2, -0.2, 0.0] + [0.0] * 9,
        "dt_s": 1e-3, "ts_s": 1e-3, "duration_s": 40.0, "integrator": "euler", "transient_s": 15.0,
        "outer": outer, "attitude": attitude,
        "z": {"mass_kg": 1.0, "k0z": 9.0, "k1z": 6.0, "thrust_min_n": 0.0, "thrust_max_n": 40.0,
              "tilt_cos_min": 0.2},
        "xy": {"k0": [4.0, 4.0], "k1": [4.0, 4.0], "angle_max_rad": 0.6, "u_z_min": 1.0},
        "observer_method": "euler",
        "obs_pos": [obs(20.0), obs(20.0), obs(30.0)],
        "obs_att": [obs(60.0)] * 3,
        "att": [{"k0": 400.0, "k1": 40.0, "tau_max": 200.0}] * 3,
        "observer_init_from_state": 1,
        "ct_pos": [ct(0.5, 2.5, 30.0)] * 3,
        "ct_att": [ct(100.0, 300.0, 500.0)] * 3,
        "ct_rate_source": "red", "red_L_pos": 20.0, "red_L_att": 3000.0,
        "pid_pos": [{"kp": 4.0, "ki": 1.0, "kd": 4.0, "i_limit": 2.0, "out_limit": 20.0, "d_cutoff_hz": 20.0}] * 3,
        "pid_att": [{"kp_angle": 20.0, "rate_max": 10.0,
                     "rate": {"kp": 40.0, "ki": 20.0, "kd": 0.0, "i_limit": 20.0, "out_limit": 200.0,
                              "d_cutoff_hz": 0.0}}] * 3,
    }
    cfg.update(over)
    return cfg
