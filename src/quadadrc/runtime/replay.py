"""``quadadrc replay``: re-run the outer loop on a flight log's recorded poses."""
from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any, Mapping

from quadadrc.core import OuterLoop
from quadadrc.runtime.flightlog import FlightLogWriter
from quadadrc.runtime.loop import EXIT_CONFIG, EXIT_OK, RUNTIME_FIELDS, default_outer_params
from quadadrc.runtime.safety import STATE_CODES
from quadadrc.runtime.types import FlightState

__all__ = ["run_replay"]

log = logging.getLogger(__name__)

_AIRBORNE = (FlightState.FLYING, FlightState.HOLD, FlightState.DESCEND)


def run_replay(log_path: str | Path, *, out_path: str | Path | None = None,
               outer_params: Mapping[str, Any] | None = None, quiet: bool = False) -> int:
    """``quadadrc replay LOG``: re-run the outer loop on a flight log's recorded poses.

    Feeds the logged poses (with their fresh flags) and references to a fresh
    :class:`~quadadrc.core.OuterLoop` with the logged controller parameters (or
    ``outer_params``), re-initialised wherever the log enters FLYING, as fast as
    possible; reports the largest difference from the logged setpoints and, with
    ``out_path``, writes a new log of the replayed commands.

    Returns
    -------
    int
        0 when the replay reproduces the logged setpoints to 1e-9 (same controller),
        3 when it differs (e.g. other gains), 2 when the log cannot be used.
    """
    from quadadrc.runtime.flightlog import read_flight_log

    try:
        header, rec, _ = read_flight_log(log_path)
        params = dict(outer_params or header.get("config", {}).get("outer_params") or default_outer_params())
        names = rec.dtype.names
        need = ("pose_x_m", "ref_x_m", "state_code", "setpoint_thrust_n")
        missing = [n for n in need if n not in names]
        if missing:
            raise ValueError(f"log lacks fields {missing}")
    except (OSError, ValueError, KeyError) as exc:
        log.error("cannot replay %s: %s", log_path, exc)
        return EXIT_CONFIG
    flying = STATE_CODES[FlightState.FLYING]
    airborne = {STATE_CODES[s] for s in _AIRBORNE}
    writer = None
    if out_path is not None:
        writer = FlightLogWriter(out_path, RUNTIME_FIELDS, config={"replay_of": str(log_path), "outer_params": params},
                                 overwrite=True, clock=lambda: 0.0)
    outer = None
    worst = 0.0
    n = 0
    prev_state = None
    fresh_col = "pose_accepted" if "pose_accepted" in names else "pose_fresh"
    for r in rec:
        st = r["state_code"]
        if st == flying and prev_state != flying:
            outer = OuterLoop(params, pos=(r["pose_x_m"], r["pose_y_m"], r["pose_z_m"]))
        prev_state = st
        if outer is None or st not in airborne or not math.isfinite(r["ref_x_m"]):
            continue
        ref = {"pos": (r["ref_x_m"], r["ref_y_m"], r["ref_z_m"]),
               "vel": (r["ref_vx_mps"], r["ref_vy_mps"], r["ref_vz_mps"]),
               "acc": (r["ref_ax_mps2"], r["ref_ay_mps2"], r["ref_az_mps2"]), "yaw": r["ref_psi_rad"]}
        pose = (r["pose_x_m"], r["pose_y_m"], r["pose_z_m"], r["pose_psi_rad"], r["pose_theta_rad"],
                r["pose_phi_rad"])
        out = outer.step(pose, ref, fresh=bool(r[fresh_col]))
        n += 1
        if r["use_controller"] == 1.0:
            worst = max(worst, abs(out.thrust_n - r["setpoint_thrust_n"]),
                        abs(out.theta_ref - r["setpoint_pitch_rad"]), abs(out.phi_ref - r["setpoint_roll_rad"]))
        if writer is not None:
            writer.append_named({"t_s": r["t_s"], "pose_x_m": pose[0], "pose_y_m": pose[1], "pose_z_m": pose[2],
                                 "pose_psi_rad": pose[3], "pose_theta_rad": pose[4], "pose_phi_rad": pose[5],
                                 "setpoint_roll_rad": out.phi_ref, "setpoint_pitch_rad": out.theta_ref,
                                 "setpoint_yaw_rate_radps": out.yaw_rate_cmd, "setpoint_thrust_n": out.thrust_n,
                                 "state_code": st, **{f"est_{a}_m": out.pos_hat[k] for k, a in enumerate("xyz")}})
    if writer is not None:
        writer.close()
    if not quiet:
        print(f"replayed {n} airborne iterations of {log_path}; largest setpoint difference {worst:.3g}")
    return EXIT_OK if worst <= 1e-9 else 3
