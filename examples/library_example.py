# The outer ADRC loop on your own plant: a point mass whose attitude follows the commanded
# angles with a 40 ms lag (the inner loop), 11 % heavier than the controller believes, in wind.
import numpy as np
from quadadrc import Controller, Pose, ReferenceSample
from quadadrc.core import Reference

dt, mass, g, lag_s = 0.005, 0.5, 9.81, 0.04
wind = np.array([0.5, -0.3, 0.0])                                  # m/s², unknown to the controller
ctrl = Controller(mass_kg=0.45, period_s=dt, thrust_to_weight=2.0,
                  observer_bandwidth_rad_s=40.0, control_bandwidth_rad_s={"z": 3.0, "xy": 1.5})
circle = Reference([{"kind": "circle", "p0": [0.0, 0.0, 1.0], "radius": 1.0, "omega": 2 * np.pi * 0.2}])
pos, vel, att = np.array([1.0, 0.0, 1.0]), np.zeros(3), np.zeros(3)   # att: roll, pitch, yaw
errors = []
for k in range(int(30.0 / dt)):
    ref = ReferenceSample.from_core(circle(k * dt))
    out = ctrl.step(k * dt, Pose(*pos, *att), ref)
    errors.append(np.linalg.norm(pos - ref.pos))
    # the plant: attitude lag, thrust along R_z(yaw) R_y(pitch) R_x(roll) e3, gravity, wind
    att += dt / lag_s * (np.array([out.roll_ref, out.pitch_ref, out.yaw_ref]) - att)
    (cr, cp, cy), (sr, sp, sy) = np.cos(att), np.sin(att)
    thrust_axis = np.array([cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr])
    vel += dt * (out.thrust_n / mass * thrust_axis - [0.0, 0.0, g] + wind)
    pos += dt * vel
rms = np.sqrt(np.mean(np.square(errors[int(10.0 / dt):])))        # after 10 s
print(f"RMS tracking error over 10-30 s: {100 * rms:.2f} cm")
