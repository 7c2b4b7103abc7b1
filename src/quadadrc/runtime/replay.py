"""``quadadrc replay``: re-run the outer loop on a flight log's recorded poses."""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from quadadrc.core import OuterLoop
from quadadrc.runtime.flightlog import FlightLogError, FlightLogWriter, read_flight_log
from quadadrc.interrupts import Interrupted, abort_on_signals
from quadadrc.files import atomic_file
from quadadrc.runtime.logtools import OutputError, check_output_file
from quadadrc.runtime.loop import RUNTIME_FIELDS, default_outer_params
from quadadrc.runtime.safety import STATE_CODES
from quadadrc.runtime.types import FlightState

__all__ = ["run_replay", "ReplayCheck", "replay_log", "EXIT_REPRODUCED", "EXIT_WRITE_FAILED", "EXIT_UNUSABLE",
           "EXIT_DIFFERS", "EXIT_UNCHECKED"]

EXIT_REPRODUCED = 0    # every airborne iteration was checked and reproduced to TOLERANCE
EXIT_WRITE_FAILED = 1  # --out could not be written (I/O error; the output is absent)
EXIT_UNUSABLE = 2      # the log or the --out location cannot be used (nothing written)
EXIT_DIFFERS = 3       # a checked iteration differs (e.g. other gains)
EXIT_UNCHECKED = 4     # no difference found, but part of the flight could not be checked
TOLERANCE = 1e-9

_AIRBORNE = (FlightState.FLYING, FlightState.HOLD, FlightState.DESCEND)
_NEED = ("seq", "t_s", "pose_x_m", "pose_y_m", "pose_z_m", "pose_psi_rad", "pose_theta_rad", "pose_phi_rad",
         "ref_x_m", "ref_y_m", "ref_z_m", "ref_vx_mps", "ref_vy_mps", "ref_vz_mps", "ref_ax_mps2", "ref_ay_mps2",
         "ref_az_mps2", "ref_psi_rad", "state_code", "use_controller", "setpoint_roll_rad", "setpoint_pitch_rad",
         "setpoint_thrust_n")


@dataclass
class ReplayCheck:
    """What a replay could and could not check.

    ``checked``: airborne iterations re-run; ``compared``: those of them whose logged
    setpoint was the controller's (``use_controller`` = 1; 0 is a supervisor override);
    ``unchecked``: airborne iterations that could not be re-run or compared (after a gap
    in the log, until the next entry into FLYING re-initialises the controller; a
    ``use_controller`` that is neither 0 nor 1); ``worst``: largest setpoint difference
    (inf for a non-finite mismatch); ``problems``: the reader's problems with the log.
    """

    checked: int = 0
    compared: int = 0
    unchecked: int = 0
    worst: float = 0.0
    problems: list = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        if self.worst > TOLERANCE:
            return EXIT_DIFFERS
        if self.problems or self.unchecked or not self.compared:
            return EXIT_UNCHECKED
        return EXIT_REPRODUCED


def _difference(replayed: float, logged: float) -> float:
    if math.isnan(replayed) and math.isnan(logged):
        return 0.0
    d = abs(replayed - logged)
    return d if math.isfinite(d) else math.inf


def replay_log(rec: np.ndarray, params: Mapping[str, Any], writer: FlightLogWriter | None = None) -> ReplayCheck:
    """Re-run the outer loop over the records ``rec`` (fields :data:`_NEED`), compare, and
    append the replayed commands to ``writer``.

    The controller is re-initialised at each entry into FLYING, as the fly loop does. A
    gap in ``seq`` (records the reader could not recover) leaves the controller state
    unknown: airborne iterations are then counted as unchecked until the next entry
    into FLYING seen on both sides.
    """
    flying = STATE_CODES[FlightState.FLYING]
    airborne = {STATE_CODES[s] for s in _AIRBORNE}
    fresh_col = "pose_accepted" if "pose_accepted" in rec.dtype.names else "pose_fresh"
    check = ReplayCheck()
    outer, prev_state, expected_seq = None, None, 0
    for r in rec:
        if r["seq"] != expected_seq:
            outer, prev_state = None, flying      # unknown: no re-initialisation until FLYING is left
        expected_seq = r["seq"] + 1
        st = r["state_code"]
        if st == flying and prev_state != flying:
            outer = _start(params, r)
        prev_state = st
        if st not in airborne or not math.isfinite(r["ref_x_m"]):
            continue
        if outer is None:
            check.unchecked += 1
            continue
        out = _step(outer, r, fresh_col)
        check.checked += 1
        if r["use_controller"] not in (0.0, 1.0):
            check.unchecked += 1
        elif r["use_controller"] == 1.0:
            check.compared += 1
            check.worst = max(check.worst, _difference(out.thrust_n, r["setpoint_thrust_n"]),
                              _difference(out.theta_ref, r["setpoint_pitch_rad"]),
                              _difference(out.phi_ref, r["setpoint_roll_rad"]))
        if writer is not None:
            writer.append_named({"t_s": r["t_s"], "pose_x_m": r["pose_x_m"], "pose_y_m": r["pose_y_m"],
                                 "pose_z_m": r["pose_z_m"], "pose_psi_rad": r["pose_psi_rad"],
                                 "pose_theta_rad": r["pose_theta_rad"], "pose_phi_rad": r["pose_phi_rad"],
                                 "setpoint_roll_rad": out.phi_ref, "setpoint_pitch_rad": out.theta_ref,
                                 "setpoint_yaw_rate_radps": out.yaw_rate_cmd, "setpoint_thrust_n": out.thrust_n,
                                 "state_code": st, **{f"est_{a}_m": out.pos_hat[k] for k, a in enumerate("xyz")}})
    return check


def _start(params: Mapping[str, Any], r: np.void) -> OuterLoop | None:
    try:
        return OuterLoop(params, pos=(r["pose_x_m"], r["pose_y_m"], r["pose_z_m"]))
    except Exception:  # noqa: BLE001 - the core refuses a non-finite initial pose: unchecked
        return None


def _step(outer: OuterLoop, r: np.void, fresh_col: str):
    ref = {"pos": (r["ref_x_m"], r["ref_y_m"], r["ref_z_m"]),
           "vel": (r["ref_vx_mps"], r["ref_vy_mps"], r["ref_vz_mps"]),
           "acc": (r["ref_ax_mps2"], r["ref_ay_mps2"], r["ref_az_mps2"]), "yaw": r["ref_psi_rad"]}
    pose = (r["pose_x_m"], r["pose_y_m"], r["pose_z_m"], r["pose_psi_rad"], r["pose_theta_rad"], r["pose_phi_rad"])
    return outer.step(pose, ref, fresh=r[fresh_col] == 1.0)


def _load(log_path: str | Path, outer_params: Mapping[str, Any] | None) -> tuple[dict, np.ndarray, dict]:
    """Header, records and controller parameters; raises ValueError (FlightLogError included)."""
    header, rec, _ = read_flight_log(log_path)
    missing = [n for n in _NEED if n not in rec.dtype.names]
    if missing:
        raise ValueError(f"{log_path}: log lacks fields {missing}")
    params = outer_params or header.get("config", {}).get("outer_params") or default_outer_params()
    if not isinstance(params, Mapping):
        raise ValueError(f"{log_path}: the logged outer_params is not a table")
    try:
        OuterLoop(params)
    except Exception as exc:  # noqa: BLE001 - the C core's refusals and malformed logged values alike
        raise ValueError(f"{log_path}: the controller parameters cannot be used ({exc})") from None
    return header, rec, dict(params)


def _report(check: ReplayCheck, log_path: Any, code: int) -> None:
    print(f"replayed {check.checked} airborne iterations of {log_path} ({check.compared} compared); largest "
          f"setpoint difference {check.worst:.3g}")
    if code == EXIT_REPRODUCED:
        print("reproduced: every airborne iteration matches the logged setpoints")
        return
    if code == EXIT_DIFFERS:
        print(f"differs: a replayed setpoint is {check.worst:.3g} from the logged one (tolerance {TOLERANCE:g})")
    if not check.checked and not check.unchecked:
        print("NOT checked: no airborne iteration in the log")
    elif not check.compared:
        print("NOT checked: no airborne iteration sent the controller's setpoint")
    elif check.unchecked:
        print(f"NOT fully checked: {check.unchecked} airborne iterations could not be checked "
              "(after a gap in the log, until the next entry into FLYING)")
    if check.problems:
        print(f"NOT fully checked: the log is damaged ({len(check.problems)} problems); what its damaged "
              "parts held was not checked")
        for p in check.problems:
            print(f"  log problem: {p}")


def run_replay(log_path: str | Path, *, out_path: str | Path | None = None,
               outer_params: Mapping[str, Any] | None = None, quiet: bool = False, force: bool = False) -> int:
    """``quadadrc replay LOG``: re-run the outer loop on a flight log's recorded poses.

    Feeds the logged poses (with their fresh flags) and references to a fresh
    :class:`~quadadrc.core.OuterLoop` with the logged controller parameters (or
    ``outer_params``), re-initialised wherever the log enters FLYING, as fast as
    possible; reports the largest difference from the logged setpoints and, with
    ``out_path``, writes a new log of the replayed commands.

    ``out_path`` is checked before the log is read: never the input itself (same path,
    symbolic or hard link), an existing file only with ``force``; it is written to a
    temporary file beside it, fsynced and renamed, so it is complete or absent. SIGINT
    and SIGTERM stop the replay with the output absent (or complete, if the rename had
    happened).

    Returns
    -------
    int
        0 every airborne iteration was checked and reproduces the logged setpoints to
        1e-9; 3 a checked iteration differs (e.g. other gains); 4 nothing differs but
        not everything could be checked (the reader found truncation, CRC failures or
        gaps, or no airborne iteration); 2 the log or the output location cannot be used
        (nothing written); 1 the output could not be written (I/O error, nothing written);
        130 / 143 interrupted by SIGINT / SIGTERM.
    """
    try:
        with abort_on_signals():
            return _run(log_path, out_path, outer_params, quiet, force)
    except Interrupted as exc:
        _error(f"replay interrupted by {exc}; --out, if given, is absent or complete")
        return exc.exit_code


def _error(msg: str) -> None:
    sys.stderr.write(msg.replace("\n", " ") + "\n")


def _run(log_path, out_path, outer_params, quiet, force) -> int:
    try:
        out = check_output_file(out_path, (log_path,), force) if out_path is not None else None
        header, rec, params = _load(log_path, outer_params)
    except (OutputError, FlightLogError, ValueError) as exc:
        _error(f"cannot replay: {exc}")
        return EXIT_UNUSABLE
    if out is None:
        check = replay_log(rec, params)
    else:
        try:
            check = _replay_to(out, log_path, rec, params, header)
        except OSError as exc:
            _error(f"cannot write {out}: {exc.strerror or exc} (no output written)")
            return EXIT_WRITE_FAILED
    check.problems = list(header["reader"]["problems"])
    code = check.exit_code
    if not quiet:
        _report(check, log_path, code)
    return code


def _replay_to(out: Path, log_path: Any, rec: np.ndarray, params: dict, header: dict) -> ReplayCheck:
    config = {"replay_of": str(log_path), "outer_params": params, "source_reader": header["reader"]}
    with atomic_file(out) as tmp:
        writer = FlightLogWriter(tmp, RUNTIME_FIELDS, config=config, clock=lambda: 0.0, thread=False)
        try:
            check = replay_log(rec, params, writer)
        finally:
            writer.close()
        if not writer.ok:
            raise OSError(f"the replayed log lost data ({writer.last_error})")
    return check
