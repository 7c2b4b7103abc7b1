"""Runs inside rotorpy's own environment (made by bench_rotorpy.py); prints JSON timings.

The work: rotorpy's default quadrotor (rigid body with rotors, rotor drag and body drag
enabled: ``aero=True``) under its SE3 controller following a circle of radius 1 m at
0.2 Hz at 1 m height for ``--seconds`` simulated seconds at a fixed step ``--step``.
"""
import argparse
import json
import time

import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.environments import Environment
from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
from rotorpy.vehicles.crazyflie_params import quad_params
from rotorpy.vehicles.multirotor import Multirotor

ap = argparse.ArgumentParser()
ap.add_argument("--step", type=float, required=True)
ap.add_argument("--seconds", type=float, default=10.0)
args = ap.parse_args()

traj = ThreeDCircularTraj(center=np.array([0.0, 0.0, 1.0]), radius=np.array([1.0, 1.0, 0.0]),
                          freq=np.array([0.2, 0.2, 0.0]))
x0 = traj.update(0.0)["x"]
init = {"x": x0, "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3), "wind": np.zeros(3),
        "rotor_speeds": np.full(4, 1788.53)}
env = Environment(vehicle=Multirotor(quad_params, initial_state=init, aero=True), controller=SE3Control(quad_params),
                  trajectory=traj, sim_rate=int(round(1.0 / args.step)))
t0 = time.perf_counter()
result = env.run(t_final=args.seconds, use_mocap=False, terminate=False, plot=False, animate_bool=False, verbose=False)
wall = time.perf_counter() - t0
state, flat = result["state"], result["flat"]
err = np.linalg.norm(state["x"] - flat["x"], axis=1)
print(json.dumps({"wall_s": wall, "sim_s": args.seconds, "steps": int(len(result["time"])),
                  "rms_error_m": float(np.sqrt(np.mean(err[len(err) // 2:] ** 2)))}))
