"""One closed-loop flight against Betaflight SITL: the runner the SITL tests and
``benchmarks/bench_sitl.py`` share.

A :class:`SitlFlight` starts Betaflight 4.6 SITL (:class:`~quadadrc.sitl.process.SitlProcess`:
fresh working directory, private network namespace), configures it over its CLI with the
lines ``quadadrc betaflight-config LAB.toml`` prints (plus :data:`SITL_EXTRA_CLI` and the
caller's), then runs in SITL's namespace

* the flight-dynamics bridge (``python -m quadadrc.sitl.bridge``: our rigid body, the pose
  as motion capture, optionally late: ``pose_latency_s`` ± ``pose_jitter_s``; start
  heading ``yaw_deg``; a pose cut ``cut_after_airborne_s`` after take-off), and
* ``quadadrc fly LAB.toml --set …`` (the LAB.toml with the caller's overrides),

waits for ``fly`` to end, reads MSP_STATUS once more, and keeps the flight log, the
bridge's truth log and the console outputs for the asserts (:meth:`SitlFlight.metrics`).
Facts behind it: docs/betaflight-sitl.md §9–10.
"""
from __future__ import annotations

import math
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from quadadrc.sitl.errors import SitlError
from quadadrc.sitl.process import SitlProcess, realtime_priority_prefix

__all__ = ["SitlFlight", "FlightError", "SitlHostError", "FIRMWARE_STARTS", "FIRMWARE_CHECK_S",
           "setpoint_rate_refusal", "SITL_EXTRA_CLI", "sitl_cli_lines", "msp_status", "read_truth",
           "FLY_TIMEOUT_S", "load_lab", "compensation_overrides", "measured_latency_supported",
           "SITL_INPUT_LATENCY_S", "STEADY_AFTER_S"]

MSP_STATUS = 101

#: Lines on top of ``quadadrc betaflight-config`` (aux modes, serial rate, linear ACTUAL
#: rates 67/67/0, angle_limit 60). Betaflight's default PIDs (roll 45/80/40, pitch
#: 47/84/46, yaw 45/80/0, angle P 50) fly the bridge's plant as they are.
SITL_EXTRA_CLI = ("set pwr_on_arm_grace = 0",)   # no 5 s BOOTGRACE after every start

#: Start of the "steady" circle window, s after the reference's jump onto the circle
#: (about three time constants of the paper's x–y gains, a double pole at 1.5 rad/s).
STEADY_AFTER_S = 5.0

#: Longest ``quadadrc fly`` run (the examples' timeline is 24 s of flight + arming, landing).
FLY_TIMEOUT_S = 60.0


#: Firmware starts tried before a flight when the started one cannot apply setpoints at the
#: loop rate (:meth:`SitlFlight.firmware_check`); each failed start is killed and restarted.
FIRMWARE_STARTS = 3
#: Length of that check's measured window (fly's preflight: 1 s; a lagging firmware shows a
#: queue of 85-400 ms, far beyond the 50 ms it may have, within half a second).
FIRMWARE_CHECK_S = 0.6


class FlightError(AssertionError):
    """The flight could not be run or did not end (the message has the processes' tails)."""


class SitlHostError(FlightError):
    """The firmware could not keep up on this host, measured with our controller not flying:
    before the flight on every one of :data:`FIRMWARE_STARTS` starts, or after it (then the
    flight's own results are suspect). Betaflight SITL runs on the host's clock; on a shared
    2-core machine a started firmware sometimes applies only 170-185 of 200 setpoints a
    second with the newest 85-170 ms old (docs/betaflight-sitl.md §10.2). ``checks``: the
    one-line verdicts, oldest first."""

    def __init__(self, message: str, checks: Sequence[str] = ()):
        super().__init__(message)
        self.checks = list(checks)


def unavailable_reason() -> str | None:
    """Why Betaflight SITL cannot fly here (None: it can): it runs in a private network
    namespace (root), and building it needs gcc and make unless a build is cached."""
    import os
    import shutil

    from quadadrc.sitl.launcher import _binary_in, default_cache_dir, netns_unavailable_reason

    if os.geteuid() != 0:
        return "Betaflight SITL runs in a private network namespace, which needs root"
    reason = netns_unavailable_reason()
    if reason is not None:
        return f"cannot create a network namespace for SITL: {reason}"
    if (shutil.which("gcc") is None or shutil.which("make") is None) and \
            not _binary_in(default_cache_dir() / "site").is_file():
        return "building Betaflight SITL needs gcc and make on PATH"
    return None


def load_lab(path: str | Path, overrides: Sequence[str] = ()) -> Any:
    """The LAB.toml as ``quadadrc fly --set …`` would load it."""
    from quadadrc.runtime.labconfig import load_lab_config

    return load_lab_config(path, list(overrides)) if overrides else load_lab_config(path)


def sitl_cli_lines(cfg: Any, extra: Sequence[str] = SITL_EXTRA_CLI) -> list[str]:
    """``quadadrc betaflight-config`` for the LAB.toml, without comments and ``save``
    (``configure`` saves), plus ``extra``."""
    from quadadrc.runtime.betaflight_cli import betaflight_cli_lines

    lines = [ln for ln in betaflight_cli_lines(cfg) if ln and not ln.startswith("#") and ln != "save"]
    return lines + list(extra)


def _rt_prefix(priority: int) -> list[str]:
    prefix = realtime_priority_prefix()
    return [prefix[0], "-f", str(priority)] if prefix else []


def msp_status(sitl: SitlProcess, timeout_s: float = 3.0) -> tuple[bool, int]:
    """(armed, arming-disable flags) from one MSP_STATUS on a fresh connection."""
    from quadadrc.sitl.launcher import _msp_v1_encode, _MspV1Reader

    sock = sitl.open_msp(timeout_s=timeout_s)
    try:
        sock.settimeout(0.2)
        reader = _MspV1Reader()
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_send:
                sock.sendall(_msp_v1_encode(MSP_STATUS))
                next_send = time.monotonic() + 0.5
            try:
                data = sock.recv(4096)
            except socket.timeout:
                continue
            if not data:
                break
            for cmd, payload, _err in reader.feed(data):
                if cmd == MSP_STATUS and len(payload) >= 21:
                    modes = struct.unpack_from("<I", payload, 6)[0]
                    extra = payload[15]
                    flags = struct.unpack_from("<I", payload, 17 + extra)[0]
                    return bool(modes & 1), flags
        raise FlightError(f"no MSP_STATUS reply within {timeout_s} s after the flight")
    finally:
        sock.close()


def read_truth(path: Path) -> tuple[np.ndarray, float | None]:
    """The bridge's truth CSV (``bridge.TRUTH_COLUMNS``) and the time of a pose cut."""
    cut = None
    rows = []
    for line in path.read_text().splitlines():
        if line.startswith("# pose stream cut at t = "):
            cut = float(line.split("=")[1].split("(")[0])
        elif line and not line.startswith("#") and not line.startswith("t,"):
            rows.append([float(v) for v in line.split(",")])
    arr = np.array(rows) if rows else np.zeros((0, 15))
    return arr, cut


def setpoint_rate_refusal(fly_rc: int | None, fly_out: str, logged: bool) -> str | None:
    """``fly``'s preflight refusal of a firmware that does not apply the loop's setpoints
    (exit 2, no flight log, the ``cannot fly: preflight refused: the flight controller
    applies …`` or ``… did not apply the test setpoints …`` line), without ``cannot fly: ``;
    None for any other outcome (a configuration error, a flight)."""
    if fly_rc != 2 or logged:
        return None
    for line in fly_out.splitlines():
        if line.startswith("cannot fly: preflight") and (
                "the flight controller applies" in line or "did not apply the test setpoints" in line):
            return line[len("cannot fly: "):]
    return None


class SitlFlight:
    """One SITL session: configure, bridge, ``quadadrc fly``; results for the asserts.

    Parameters
    ----------
    binary : path
        The SITL binary (:func:`quadadrc.sitl.install_betaflight_sitl`).
    lab_path : path
        The LAB.toml ``fly`` flies.
    workdir : path
        Where SITL's directory, the logs and the outputs go (kept).
    lab_set : sequence of str
        ``KEY=VALUE`` overrides of the LAB.toml (``quadadrc fly --set``; also used for
        the CLI lines).
    extra_cli : sequence of str
        Betaflight CLI lines after the configuration's.
    pose_latency_s, pose_jitter_s, pose_seed : float, float, int
        The bridge's injected pose latency.
    yaw_deg : float
        The heading the body starts with.
    cut_after_airborne_s : float, optional
        Cut the pose stream this long after first rising above 0.5 m.
    flies : bool
        False when ``fly`` is expected to refuse (no flight log then; no firmware check).
    fly_timeout_s : float

    Before ``fly`` starts, and again after it ends, the firmware itself is checked with
    ``fly``'s own preflight measurement (:meth:`firmware_check`): a start that cannot apply
    setpoints at the loop rate is restarted (up to :data:`FIRMWARE_STARTS` starts), so that
    a refusal by ``fly`` is ``fly``'s finding and not the host's; a failed check after the
    flight raises :class:`SitlHostError` (the outputs are kept). ``firmware_checks`` lists
    every verdict.
    """

    def __init__(self, binary: Path, lab_path: Path, workdir: Path, *, lab_set: Sequence[str] = (),
                 extra_cli: Sequence[str] = (), pose_latency_s: float = 0.0, pose_jitter_s: float = 0.0,
                 pose_seed: int = 1, yaw_deg: float = 0.0, cut_after_airborne_s: float | None = None,
                 flies: bool = True, fly_timeout_s: float = FLY_TIMEOUT_S):
        self.binary, self.lab_path, self.dir = Path(binary), Path(lab_path), Path(workdir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.lab_set = list(lab_set)
        self.cfg = load_lab(self.lab_path, self.lab_set)
        self.extra_cli = list(extra_cli)
        self.pose_latency_s, self.pose_jitter_s, self.pose_seed = pose_latency_s, pose_jitter_s, pose_seed
        self.yaw_deg = yaw_deg
        self.cut_after_airborne_s = cut_after_airborne_s
        self.flies = flies
        self.fly_timeout_s = fly_timeout_s
        self.log_path = self.dir / "flight.qalog"
        self.truth_path = self.dir / "truth.csv"
        self.timings: dict[str, float] = {}
        self.sitl: SitlProcess | None = None
        self.firmware_checks: list[str] = []
        self.firmware_tasks: str = ""

    def run(self) -> "SitlFlight":
        from quadadrc.runtime.flightlog import read_flight_log

        t0 = time.monotonic()
        with SitlProcess(self.binary, self.dir / "sitl", keep_workdir=True) as sitl:
            self.sitl = sitl
            try:
                sitl.configure(sitl_cli_lines(self.cfg) + self.extra_cli)
            except SitlError as exc:
                raise FlightError(f"SITL rejected the configuration: {exc}") from None
            self.timings["configured"] = time.monotonic() - t0
            bridge_cmd = [*_rt_prefix(5), sys.executable, "-m", "quadadrc.sitl.bridge",
                          "--truth", str(self.truth_path), "--pose-port", str(self.cfg.pose.port),
                          "--duration", str(self.fly_timeout_s + 30), "--yaw-deg", repr(float(self.yaw_deg))]
            if self.pose_latency_s > 0:
                bridge_cmd += ["--pose-latency", repr(float(self.pose_latency_s)),
                               "--pose-jitter", repr(float(self.pose_jitter_s)), "--pose-seed", str(self.pose_seed)]
            if self.cut_after_airborne_s is not None:
                bridge_cmd += ["--cut-after-airborne", str(self.cut_after_airborne_s)]
            fly_cmd = [*_rt_prefix(5), sys.executable, "-m", "quadadrc.cli", "fly", str(self.lab_path),
                       "--log", str(self.log_path)]
            for item in self.lab_set:
                fly_cmd += ["--set", item]
            with open(self.dir / "bridge.err", "wb") as berr, open(self.dir / "fly.out", "wb") as fout:
                bridge = sitl.popen(bridge_cmd, stdout=subprocess.DEVNULL, stderr=berr, cwd=self.dir)
                fly = None
                after = None
                try:
                    self._wait(lambda: self.truth_path.exists() and self.truth_path.stat().st_size > 200,
                               10.0, "the bridge to start streaming (truth log rows)", bridge)
                    if self.flies:
                        self._healthy_firmware(sitl, bridge)
                    self.timings["checked"] = time.monotonic() - t0
                    fly = sitl.popen(fly_cmd, stdout=fout, stderr=subprocess.STDOUT, cwd=self.dir)
                    try:
                        self.fly_rc = fly.wait(timeout=self.fly_timeout_s)
                    except subprocess.TimeoutExpired:
                        fly.terminate()
                        fly.wait(5)
                        raise FlightError(f"quadadrc fly did not end within {self.fly_timeout_s:.0f} s\n"
                                          f"{self.describe()}") from None
                    self.timings["flown"] = time.monotonic() - t0
                    if self.flies and bridge.poll() is None:
                        after = self._verdict(sitl, "after the flight")
                finally:
                    for proc in (fly, bridge):
                        if proc is not None and proc.poll() is None:
                            proc.terminate()
                            try:
                                proc.wait(5)
                            except subprocess.TimeoutExpired:
                                proc.kill()
                                proc.wait(5)
            if bridge.returncode != 0:
                raise FlightError(f"bridge failed ({bridge.returncode})\n{self.describe()}")
            self.fc_armed, self.fc_flags = msp_status(sitl)
            self.sitl_diag = sitl.diagnostics(max_chars=1500)
        self.timings["total"] = time.monotonic() - t0
        self.fly_out = (self.dir / "fly.out").read_text(errors="replace")
        self.bridge_err = (self.dir / "bridge.err").read_text(errors="replace")
        self.truth, self.cut_t = read_truth(self.truth_path)
        if self.flies:
            refusal = setpoint_rate_refusal(self.fly_rc, self.fly_out, self.log_path.is_file())
            if refusal is not None:
                # the same measurement as firmware_check, made by fly seconds later: the
                # firmware lagged before our controller flew
                self.firmware_checks.append(f"fly's preflight: {refusal}")
                raise SitlHostError(f"quadadrc fly refused the firmware at preflight (it lagged after the "
                                    f"runner's check passed)\n{self.describe()}", self.firmware_checks)
            if not self.log_path.is_file():
                raise FlightError(f"quadadrc fly exited {self.fly_rc} without a flight log\n{self.describe()}")
            self.header, self.rec, self.events = read_flight_log(self.log_path)
        if after is False:
            raise SitlHostError(f"the firmware could not keep up after the flight (the flight's results "
                                f"are suspect): {self.firmware_checks[-1]}\n{self.describe()}", self.firmware_checks)
        return self

    def firmware_check(self, sitl: SitlProcess) -> Any:
        """``fly``'s preflight measurement of the firmware (idle frames at the loop rate, a
        counter on roll, read back with ``MSP_RC``: :meth:`MspSetpointSink.check_setpoint_rate
        <quadadrc.runtime.sink.MspSetpointSink.check_setpoint_rate>`) on a connection of its
        own, our controller not running; closed (and UART1 free again) when it returns."""
        from quadadrc.msp.transport import TcpTransport
        from quadadrc.runtime import labconfig
        from quadadrc.runtime.loop import make_sink
        from quadadrc.sticks import StickMap

        sink = make_sink(self.cfg, StickMap(labconfig.stick_map(self.cfg)), setup=False,
                         transport=TcpTransport.from_socket(sitl.open_msp(timeout_s=5.0)))
        try:
            sink.setup(1.0)
            return sink.check_setpoint_rate(self.cfg.rates.loop_hz, duration_s=FIRMWARE_CHECK_S, refuse=False)
        finally:
            sink.close()
            sitl.wait_uart1_free()

    def _verdict(self, sitl: SitlProcess, when: str) -> bool:
        """:meth:`firmware_check`, kept as a line in ``firmware_checks`` and in
        ``firmware-checks.txt`` beside the other outputs; a firmware that does not answer
        the check fails it."""
        try:
            check = self.firmware_check(sitl)
            ok, line = check.ok is not False, check.reason     # None: not measurable (msp_override)
        except (SitlError, TimeoutError, OSError, ValueError) as exc:
            ok, line = False, f"no answer to the check: {str(exc).splitlines()[0]}"
        self.firmware_checks.append(f"{when}: {line}")
        with open(self.dir / "firmware-checks.txt", "a") as f:
            f.write(f"{when}: {line}\n")
        return ok

    def _healthy_firmware(self, sitl: SitlProcess, bridge: subprocess.Popen) -> None:
        """Restart the firmware until :meth:`firmware_check` passes (at most
        :data:`FIRMWARE_STARTS` starts, the bridge streaming throughout); else
        :class:`SitlHostError` with each verdict and the firmware's task table."""
        for start in range(1, FIRMWARE_STARTS + 1):
            if self._verdict(sitl, f"start {start}"):
                return
            try:
                text = sitl.cli(["tasks"])
                lines = text.splitlines()
                first = next((i for i, ln in enumerate(lines) if ln.startswith("Task list")), 0)
                last = next((i for i, ln in enumerate(lines) if ln.startswith("Total")), len(lines) - 1)
                self.firmware_tasks = "\n".join(lines[first:last + 1])
            except SitlError as exc:
                self.firmware_tasks = f"(CLI tasks failed: {str(exc).splitlines()[0]})"
            (self.dir / f"firmware-tasks.{start}.txt").write_text(self.firmware_tasks + "\n")
            if bridge.poll() is not None:
                break
            if start < FIRMWARE_STARTS:
                sitl.restart()
        raise SitlHostError(f"the firmware could not keep up on this host on {len(self.firmware_checks)} "
                            f"starts (our controller not flying):\n  " + "\n  ".join(self.firmware_checks)
                            + f"\nthe last start's CLI tasks:\n{self.firmware_tasks}", self.firmware_checks)

    def _wait(self, pred, timeout_s, what, proc):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred():
                return
            if proc.poll() is not None:
                raise FlightError(f"bridge exited ({proc.returncode}) while waiting for {what}\n{self.describe()}")
            time.sleep(0.05)
        raise FlightError(f"timed out after {timeout_s:.0f} s waiting for {what}\n{self.describe()}")

    def describe(self) -> str:
        out = []
        if self.firmware_checks:
            out.append("--- firmware checks\n" + "\n".join(self.firmware_checks))
        for name in ("fly.out", "bridge.err"):
            p = self.dir / name
            if p.exists():
                out.append(f"--- {name} (tail)\n" + "\n".join(p.read_text(errors="replace").splitlines()[-25:]))
        try:
            if self.sitl is not None:
                out.append(self.sitl.diagnostics(max_chars=1000))
        except Exception:  # noqa: BLE001
            pass
        return "\n".join(out)

    # --------------------------------------------------------------- analysis
    def transitions(self) -> list[tuple[float, str, str, str]]:
        return [(e["t_s"], e.get("from_state"), e.get("to_state"), e.get("message", ""))
                for e in self.events if e.get("kind") == "transition"]

    def event_names(self) -> list[tuple[str, str]]:
        return [(a, b) for _t, a, b, _m in self.transitions()]

    def events_of(self, kind: str) -> list[dict]:
        return [e for e in self.events if e.get("kind") == kind]

    def t_takeoff(self) -> float:
        for t, _a, b, _m in self.transitions():
            if b == "flying":
                return t
        raise FlightError(f"never FLYING: {self.transitions()}\n{self.describe()}")

    def errors(self, t_from: float, t_to: float, measured: bool = False) -> np.ndarray:
        """|position − reference| (m) at the loop's ticks between two times from take-off.

        The position is the body's true one at the tick (the bridge's truth log, on the
        same monotonic clock, interpolated: 100 Hz), as the in-silico indices use. With
        ``measured`` it is the pose the loop last received instead, which is as old as its
        latency: a drone on the reference shows v × latency there (0.31 m/s × 30 ms = 0.9 cm
        on the paper circle), and a loop that tracks its late pose looks that much better
        than it flies."""
        r = self.rec
        t = r["t_s"] - self.t_takeoff()
        sel = (t >= t_from) & (t < t_to) & np.isfinite(r["ref_x_m"])
        if measured:
            sel &= np.isfinite(r["pose_x_m"])
            pos = np.stack([r[f"pose_{a}_m"][sel] for a in "xyz"], axis=1)
        else:
            tr = self.truth
            if tr.shape[0] < 2:
                return np.zeros(0)
            sel &= (r["t_s"] >= tr[0, 0]) & (r["t_s"] <= tr[-1, 0])
            pos = np.stack([np.interp(r["t_s"][sel], tr[:, 0], tr[:, 1 + i]) for i in range(3)], axis=1)
        ref = np.stack([r[f"ref_{a}_m"][sel] for a in "xyz"], axis=1)
        return np.linalg.norm(pos - ref, axis=1)

    def breaches(self) -> list[str]:
        """Reasons FLYING was left other than the planned landing (tilt, geofence, pose …)."""
        return [m for _t, a, b, m in self.transitions()
                if a == "flying" and b != "flying" and m != "operator land"] + \
            [m for _t, _a, b, m in self.transitions() if b == "killed"]

    def true_tilt_deg(self, t_from: float, t_to: float) -> np.ndarray:
        """The body's true tilt acos(cos θ cos φ) (bridge truth) between two times from take-off."""
        tr = self.truth
        t = tr[:, 0] - self.t_takeoff()
        sel = (t >= t_from) & (t < t_to)
        return np.degrees(np.arccos(np.clip(np.cos(tr[sel, 8]) * np.cos(tr[sel, 9]), -1.0, 1.0)))

    def metrics(self, steady_after_s: float = STEADY_AFTER_S) -> dict:
        """Hover and circle errors, the largest true tilt in flight (take-off to the
        landing), breaches, the latency event.

        ``circle_rms_m`` / ``circle_max_m``: the window of tests/test_sitl_flight.py and
        issue 10, the whole manoeuvre (leaving the hover point to being back at it); with
        ``circle_entry = "jump"`` from 2 s after the reference's jump onto the circle (with
        the paper's gains, a critically damped pair at 1.5 rad/s, that window still holds the
        jump's transient: about 10 cm at 2 s after a 0.5 m jump) to the jump back.
        ``circle_steady_rms_m`` / ``_max_m``: the laps on the full circle (after a jump from
        ``steady_after_s`` after it: the tracking itself); ``tilt_steady_max_deg`` over the
        same window. Every error is the true position's (:meth:`errors`);
        ``circle_steady_rms_measured_m`` is the laps' error of the pose the loop saw."""
        ph = self.cfg.reference.phases()
        out: dict[str, Any] = {"breaches": self.breaches()}
        hover = self.errors(ph["hover"] + 2.0, ph["circle"] if ph["circle"] is not None else ph["hover"] + 5.0)
        if hover.size:
            out.update(hover_max_m=float(hover.max()), hover_rms_m=float(np.sqrt(np.mean(hover ** 2))))
        if ph["circle"] is not None:
            jump = self.cfg.reference.circle_entry == "jump"
            circle = self.errors(ph["circle"] + (2.0 if jump else 0.0), ph["circle_end"])
            if circle.size:
                out.update(circle_max_m=float(circle.max()), circle_rms_m=float(np.sqrt(np.mean(circle ** 2))),
                           circle_samples=int(circle.size))
            steady_from = ph["laps"] + (steady_after_s if jump else 0.0)
            steady = self.errors(steady_from, ph["laps_end"])
            if steady.size:
                tilt = self.true_tilt_deg(steady_from, ph["laps_end"])
                out.update(circle_steady_rms_m=float(np.sqrt(np.mean(steady ** 2))),
                           circle_steady_max_m=float(steady.max()),
                           tilt_steady_max_deg=float(tilt.max()) if tilt.size else math.nan)
            seen = self.errors(steady_from, ph["laps_end"], measured=True)
            if seen.size:
                out["circle_steady_rms_measured_m"] = float(np.sqrt(np.mean(seen ** 2)))
        end = ph["land"] if ph["land"] is not None else math.inf
        tilt = self.true_tilt_deg(0.0, end)
        out["tilt_max_deg"] = float(tilt.max()) if tilt.size else math.nan
        lat = self.events_of("latency")
        if lat:
            out["latency"] = {k: lat[0].get(k) for k in ("pose_latency_s", "input_latency_s", "delay_samples",
                                                         "pose_source", "input_source")}
        acc = self.rec["pose_accepted"] == 1
        ages = (self.rec["t_s"] - self.rec["pose_source_t_s"])[acc]
        ages = ages[np.isfinite(ages)]
        if ages.size:
            out["pose_age_median_s"] = float(np.median(ages))
        lags = self.setpoint_lags()
        if lags.size:
            out.update(setpoint_lag_median_s=float(np.median(lags)), setpoint_lag_max_s=float(lags.max()),
                       setpoint_lag_samples=int(lags.size))
        return out

    def setpoint_lags(self) -> np.ndarray:
        """The FC's read-back lag (``setpoint_lag_s``: how old the setpoint it held was) at
        each new read-back while airborne (FLYING, HOLD, DESCEND)."""
        from quadadrc.runtime.safety import STATE_CODES
        from quadadrc.runtime.types import FlightState

        r = self.rec
        if "setpoint_lag_s" not in r.dtype.names:
            return np.zeros(0)
        air = np.isin(r["state_code"], [STATE_CODES[s] for s in (FlightState.FLYING, FlightState.HOLD,
                                                                    FlightState.DESCEND)])
        lag = r["setpoint_lag_s"]
        new = np.isfinite(lag) & np.concatenate([[True], lag[1:] != lag[:-1]])   # one per read-back
        return lag[air & new]


#: Input latency of the SITL link when it is not measured: half the ~10 ms MSP round trip
#: (the firmware's TCP poll) + one 500 Hz serial task period (docs/betaflight-sitl.md §10).
SITL_INPUT_LATENCY_S = 0.007


def measured_latency_supported(lab_path: str | Path | None = None) -> bool:
    """Whether the LAB.toml schema takes ``pose_latency_s = "measured"``."""
    lab = lab_path or Path(__file__).resolve().parents[3] / "examples" / "lab-sitl.toml"
    try:
        load_lab(lab, ['outer_loop.pose_latency_s="measured"', 'outer_loop.input_latency_s="measured"'])
        return True
    except Exception:  # noqa: BLE001 - refused by the schema
        return False


def compensation_overrides(pose_latency_s: float, lab_path: str | Path | None = None) -> tuple[list[str], bool]:
    """``fly --set`` items that turn latency compensation on: ``"measured"`` when the
    schema takes it (the runtime measures both on the ground), else the injected pose
    latency and :data:`SITL_INPUT_LATENCY_S`. Returns (items, measured)."""
    if measured_latency_supported(lab_path):
        return ['outer_loop.pose_latency_s="measured"', 'outer_loop.input_latency_s="measured"'], True
    return [f"outer_loop.pose_latency_s={pose_latency_s!r}", f"outer_loop.input_latency_s={SITL_INPUT_LATENCY_S!r}"], False
