"""The real-time fly loop: pose in, outer ADRC loop, safety, stick map, MSP out, log.

One iteration (every ``period_s``, drift-free, :mod:`quadadrc.runtime.scheduler`)::

    tick → pose_source.poll() → sink telemetry (MSP_STATUS / RC read back)
         → SafetySupervisor.update(now, pose, fc_status, link_ok, operator_cmd)
           (rejects NaN and jumps; the accepted sample is the outer loop's fresh flag)
         → Reference(t − t_takeoff) → OuterLoop.step(pose, ref, fresh)
         → setpoint = controller's (FLYING) or the supervisor's override
         → StickMap → MspSetpointSink.send (MSP_SET_RAW_RC, never blocking)
         → FlightLogWriter.append (pose, refs, estimates, setpoint, µs, timing, state)

The outer loop (observers + laws) is re-initialised at the measured pose each time the
supervisor enters FLYING, so observers never integrate inputs that were not applied on
the ground. Operator commands: ``arm`` is issued automatically once the supervisor's
preflight checks pass (``auto_arm``); ``land`` after ``duration_s`` of flight; SIGINT
(Ctrl-C) or SIGTERM → ``kill``: the supervisor goes KILLED and disarm frames are sent at
once (within one period), before the loop exits. SIGHUP (the terminal or SSH session
went away) → ``land``: a controlled descent, not a motor cut; a process started with
SIGHUP ignored (``nohup``) keeps it ignored and flies on. The log is closed (flushed,
fsynced) on every path; a ``kill -9`` loses at most the writer's flush interval (≤ 100 ms).

Faults never disarm in the air. Every component call is guarded: a pose source that
raises is a missing sample; a sink, telemetry or log call that raises is counted and
skipped; an outer loop (or reference) that raises or gives a non-finite setpoint is taken
out of command (:meth:`SafetySupervisor.controller_fault`: level hold at hover thrust,
then the supervisor's own descent, then disarm on the ground). An error anywhere else in
an iteration runs a minimal failsafe iteration built only from the supervisor and the
sink. Each fault is counted (``FlyLoop.fault_counts``) and logged as a ``fault`` event
(the first with its traceback, then at most one per component per second with the count
of the ones not logged); the supervisor's notes (rejected samples and why) are logged
the same way. Only the operator's kill, a landing, the FC link lost for longer than
``link_timeout_s`` (the FC's own failsafe is then in charge), or the failsafe iteration
itself failing for longer than hold + the longest descent ends a flight in the air.
"""
from __future__ import annotations

import contextlib
import logging
import math
import queue
import signal
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

from quadadrc.core import OuterLoop, Reference
from quadadrc.runtime.flightlog import FLIGHT_FIELDS, FlightLogWriter
from quadadrc.runtime.latency import LatencyPlan
from quadadrc.runtime.ratelimit import RateLimiter
from quadadrc.runtime.safety import IDLE_SETPOINT, STATE_CODES, FcStatus, OperatorCommand, SafetySupervisor
from quadadrc.runtime.scheduler import PeriodicScheduler, TimingStats
from quadadrc.runtime.types import AttitudeSetpoint, FlightState, Pose

__all__ = [
    "FlyLoop", "LoopResult", "RUNTIME_FIELDS", "default_outer_params", "run_fly",
    "build_fly_loop", "make_pose_source", "make_sink", "takeoff_reference", "lab_reference",
    "EXIT_OK", "EXIT_ERROR", "EXIT_CONFIG", "EXIT_KILLED",
]

log = logging.getLogger(__name__)

EXIT_OK = 0        # flew (or stayed disarmed) and ended DISARMED
EXIT_ERROR = 1     # a component failed during the run (the failsafe took over; see the log's faults)
EXIT_CONFIG = 2    # the configuration could not be used (nothing was sent)
EXIT_KILLED = 130  # Ctrl-C / kill: ended KILLED

#: The flight log's standard fields plus the runtime's own timing and link columns.
RUNTIME_FIELDS: tuple = (*FLIGHT_FIELDS,
    {"name": "period_error_s", "unit": "s", "doc": "actual period minus nominal (scheduler)"},
    {"name": "lateness_s", "unit": "s", "doc": "wake time minus deadline (scheduler)"},
    {"name": "pose_frame", "unit": "1", "doc": "pose source frame counter of the pose used"},
    {"name": "pose_source_t_s", "unit": "s", "doc": "the pose source's own timestamp of that pose (NaN: none)"},
    {"name": "pose_accepted", "unit": "1", "doc": "1: this iteration's sample passed the supervisor"},
    {"name": "link_age_s", "unit": "s", "doc": "age of the newest MSP reply"},
    {"name": "setpoint_lag_s", "unit": "s", "doc": "age of the sent frame the FC's MSP_RC read-back "
     "shows (SinkTelemetry.setpoint_lag_s; NaN: no read-back yet, or no unique match)"},
    {"name": "fc_armed", "unit": "1", "doc": "FC armed flag from MSP_STATUS (NaN: unknown)"},
    {"name": "pose_status", "unit": "1", "doc": "the supervisor's verdict on this iteration's sample "
     "(PoseStatus: 0 none, 1 accepted, 2 malformed, 3 jump, 4 stale, 5 repeated, 6 frozen, 7 unpredicted)"},
    {"name": "fault_count", "unit": "1", "doc": "component faults so far in the run (FlyLoop.fault_counts)"},
)

#: Least interval between two logged events of one kind (faults, supervisor notes).
EVENT_INTERVAL_S = 1.0

_TERMINAL = (FlightState.DISARMED, FlightState.KILLED)
_AIRBORNE = (FlightState.FLYING, FlightState.HOLD, FlightState.DESCEND)
_NAN = math.nan


def default_outer_params() -> dict:
    """``qa_outer_params`` from the flight experiment's documented defaults (C).

    Read from ``qa_flight_config_default`` (observers r = 1, ζ 4, ωn 35, RK4; m 0.45 kg,
    k1z 6, k0z 9, k1xy 3, k0xy 2.25; 5 ms; heading k_psi 1, |r*| ≤ 1 rad/s), so the
    runtime and the in-silico experiment start from the same numbers.
    """
    from quadadrc.flight import default_flight_config

    return default_flight_config()["outer_loop"]


@dataclass
class LoopResult:
    """How a run ended.

    Attributes
    ----------
    exit_code : int
        ``EXIT_OK``, ``EXIT_ERROR`` or ``EXIT_KILLED``.
    final_state : FlightState
    iterations : int
    timing : TimingStats
    reason : str
        Why the loop stopped.
    events : list
        The supervisor's transitions (SafetyEvent).
    latency_p50_s, latency_p99_s : float
        Pose receive → setpoint written, on iterations with a fresh pose.
    """

    exit_code: int
    final_state: FlightState
    iterations: int
    timing: TimingStats
    reason: str
    events: list = field(default_factory=list)
    latency_p50_s: float = _NAN
    latency_p99_s: float = _NAN
    log_path: Path | None = None


class FlyLoop:
    """The wired loop; see the module docstring.

    Parameters
    ----------
    pose_source : PoseSource
    sink : MspSetpointSink
        (or any object with ``send(setpoint, arm, now_s)``, ``poll(now_s)``,
        ``link_ok(now_s)``, ``reply_age_s(now_s)``, ``send_disarm()``, ``telemetry``.)
    outer_params : mapping
        ``qa_outer_params`` fields (see :func:`default_outer_params`); ``period_s`` is
        the loop period.
    reference : Reference or callable, optional
        ``reference(t)`` → sample dict (pos, vel, acc, yaw, yaw_rate), t from take-off.
    supervisor : SafetySupervisor
    reference_factory : callable, optional
        Instead of ``reference``: ``factory(takeoff_pose) -> reference``, called on the
        first entry into FLYING (e.g. :func:`takeoff_reference`).
    log : FlightLogWriter, optional
        Written with :data:`RUNTIME_FIELDS` (create it with ``fields=RUNTIME_FIELDS``).
    scheduler : PeriodicScheduler, optional
        Default: a real-time one at ``outer_params["period_s"]``.
    clock : callable, optional
        Monotonic clock (must be the scheduler's).
    auto_arm : bool, optional
        Send ``arm`` when the preflight checks pass.
    arm_delay_s : float, optional
        Least time after start before arming (lets telemetry and pose settle).
    operator : callable, optional
        ``operator(now_s, state) -> command or None`` for extra commands (a kill key …).
    live : object, optional
        A started live view (:class:`quadadrc.export.live.LiveView`): ``bind(index)`` once
        (name → position in the row),
        then every logged row and event goes to its non-blocking ``offer(t_s, row)`` /
        ``offer_event(t_s, kind, message, data)``, each call guarded like a component
        ("live" faults). Needs ``log`` (the row is the log's); the caller closes it.
    latency : LatencyPlan, optional
        The loop delay to compensate (:mod:`quadadrc.runtime.latency`); default: from
        ``outer_params`` (``pose_latency_s`` / ``input_latency_s``, numbers or
        ``"measured"``). Pose ages are collected in PREFLIGHT and ARMING and the values
        applied with ``OuterLoop.set_latency`` when FLYING is first entered (a
        ``latency`` event), never changed in the air.
    """

    def __init__(self, pose_source: Any, sink: Any, outer_params: Mapping[str, Any], reference: Any = None,
                 supervisor: SafetySupervisor | None = None, *,
                 reference_factory: Callable[[Pose], Any] | None = None, log: FlightLogWriter | None = None,
                 scheduler: PeriodicScheduler | None = None, clock: Callable[[], float] = time.monotonic,
                 auto_arm: bool = True, arm_delay_s: float = 0.2,
                 operator: Callable[[float, FlightState], Any] | None = None, live: Any = None,
                 latency: LatencyPlan | None = None):
        self.pose_source = pose_source
        self.sink = sink
        self.latency = latency if latency is not None else LatencyPlan.from_params(outer_params)
        self.outer_params = LatencyPlan.construction_params(outer_params)
        self.period_s = float(self.outer_params["period_s"])
        if (reference is None) == (reference_factory is None):
            raise ValueError("give exactly one of reference and reference_factory")
        if supervisor is None:
            raise ValueError("a SafetySupervisor is required")
        self.reference = reference
        self.reference_factory = reference_factory
        self.supervisor = supervisor
        self.log = log
        self.clock = clock
        self.scheduler = scheduler or PeriodicScheduler(self.period_s, clock=clock)
        if self.scheduler.pre_deadline is None:
            # telemetry replies are parsed in the slack before the deadline, off the critical path
            self.scheduler.pre_deadline = self._pre_deadline
        self.auto_arm = auto_arm
        self.arm_delay_s = arm_delay_s
        self.operator = operator
        self.outer: OuterLoop | None = None
        self.t_takeoff_s: float | None = None
        self._kill_reason: str | None = None
        self._land_requested = False
        self._status_seen_t: float | None = None
        self._events_logged = 0
        self.latencies: list[float] = []
        self.last_output = None
        self.last_setpoint: AttitudeSetpoint | None = None
        self._row: list[float] | None = None
        self._lix: dict[str, int] | None = None
        if log is not None:
            names = [f["name"] for f in RUNTIME_FIELDS]
            missing = [n for n in names if n not in log.index]
            if missing:
                logging.getLogger(__name__).warning("flight log lacks fields %s…; they are not logged",
                                                    ", ".join(missing[:5]))
            self._row = [_NAN] * (log.n_fields - 1)
            # a name the log's schema lacks goes to a scratch slot past the row's end
            scratch = len(self._row)
            self._lix = {n: log.index[n] - 1 if n in log.index else scratch for n in names}
            if missing:
                self._row.append(_NAN)
        self._polled_early = False
        self._hangup_pending = False
        self._resume_ramp = False          # FLYING re-entered: the controller's setpoints ramp in
        self.fault_counts: dict[str, int] = {}
        self._limiter = RateLimiter(EVENT_INTERVAL_S, clock)
        self._notes_seen = 0
        self._failsafe_failing_since: float | None = None
        lim = supervisor.limits
        self._failsafe_budget_s = lim.pose_timeout_s + lim.hold_duration_s + lim.max_descent_s
        self.live = live if self._lix is not None else None
        if live is not None and self.live is None:
            log.warning("live view needs the flight log's row: not started")
        if self.live is not None:
            try:
                self.live.bind(self._lix)
            except Exception as exc:  # noqa: BLE001 - the view is optional; the flight is not
                log.warning("live view not started: %s: %s", type(exc).__name__, exc)
                self.live = None

    # -------------------------------------------------------------- commands

    def request_kill(self, reason: str = "operator kill") -> None:
        """Kill from any thread or a signal handler: KILLED and disarm at the next tick."""
        self._kill_reason = reason
        self.supervisor.kill(reason)

    def request_land(self) -> None:
        """Ask for a controlled landing (the supervisor's DESCEND)."""
        self._land_requested = True

    def _hangup(self) -> None:
        self._land_requested = True
        self._hangup_pending = True

    # ------------------------------------------------------------------ run

    def run(self, duration_s: float | None = None, *, max_s: float | None = None,
            handle_signals: bool = True) -> LoopResult:
        """Fly until the supervisor ends the session (DISARMED / KILLED).

        Parameters
        ----------
        duration_s : float, optional
            Flight time (from FLYING) after which ``land`` is commanded.
        max_s : float, optional
            Hard bound on the whole run (then: kill, disarm, exit), e.g. for tests.
        handle_signals : bool
            Install SIGINT / SIGTERM handlers (only from the main thread).
        """
        installed = []
        if handle_signals and threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                name = signal.Signals(sig).name
                prev = signal.signal(sig, lambda s, f, n=name: self.request_kill(f"{n} (Ctrl-C / kill)"))
                installed.append((sig, prev))
            if hasattr(signal, "SIGHUP") and signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
                # the terminal went away (an SSH session dropped): nobody asked to cut the
                # motors, so land under control instead of dying with the default action.
                # Started with SIGHUP ignored (nohup): the operator asked to fly on; kept.
                installed.append((signal.SIGHUP, signal.signal(signal.SIGHUP, lambda s, f: self._hangup())))
        sched = self.scheduler
        sched.start()
        t_start = sched.anchor_s
        reason, code = "", EXIT_OK
        try:
            while True:
                tick = sched.wait_next()
                now = tick.wake_s
                if max_s is not None and now - t_start > max_s and self._kill_reason is None:
                    self.request_kill(f"run exceeded max_s = {max_s:g} s")
                state = self._iterate_safely(tick, now, duration_s)
                sched.end_iteration()
                if self._kill_reason is not None or state is FlightState.KILLED:
                    self._guard("sink", self.sink.send_disarm, now=now)
                    reason = self._kill_reason or "supervisor: KILLED"
                    code = EXIT_KILLED
                    break
                if state is FlightState.DISARMED:
                    self._guard("sink", self.sink.send_disarm, now=now)
                    ev = self.supervisor.events
                    reason = ev[-1].reason if ev else "disarmed"
                    self._guard("sink", self._confirm_disarm, now=now)
                    if self.fault_counts:
                        code = EXIT_ERROR
                        reason += " (after faults: " + ", ".join(f"{k} ×{n}" for k, n in self.fault_counts.items()) + ")"
                    break
                since = self._failsafe_failing_since
                if since is not None and now - since > self._failsafe_budget_s:
                    self._guard("sink", self.sink.send_disarm, now=now)
                    reason = (f"the loop's own failsafe failed for {now - since:.2f} s "
                              f"(> hold + longest descent {self._failsafe_budget_s:.2f} s): disarmed")
                    code = EXIT_ERROR
                    break
        except BaseException as exc:  # noqa: BLE001 - outside an iteration, or the operator's interrupt
            try:
                self.sink.send_disarm()
            except Exception:  # noqa: BLE001
                pass
            reason = f"{type(exc).__name__}: {exc}"
            code = EXIT_KILLED if isinstance(exc, KeyboardInterrupt) else EXIT_ERROR
            log.error("fly loop stopped by %s; disarm frames sent: %s", type(exc).__name__, reason)
            self._log_event(self.clock(), "error", reason, traceback=traceback.format_exc())
            if not isinstance(exc, Exception):
                raise
        finally:
            for sig, prev in installed:
                signal.signal(sig, prev)
            self._guard("log", self._log_new_events, now=None)
            timing = sched.stats()
            self._log_event(self.clock(), "end", reason, exit_code=code, timing=timing.__dict__,
                            faults=dict(self.fault_counts), pose_rejected={
                                k.name.lower(): n for k, n in self.supervisor.rejected_by_status.items()})
            if self.log is not None:
                self._guard("log", self.log.close, now=None)
                stats = getattr(self.log, "stats", None)
                if isinstance(stats, dict) and not stats.get("ok", True):
                    log.warning("flight log %s lost data: %s", self.log.path, {
                        k: v for k, v in stats.items() if v and k not in ("ok", "records_written",
                                                                           "events_written", "flushes")})
        lat = sorted(self.latencies)
        p50 = lat[len(lat) // 2] if lat else _NAN
        p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else _NAN
        return LoopResult(code, self.supervisor.state, sched.iterations, timing, reason,
                          list(self.supervisor.events), p50, p99,
                          None if self.log is None else self.log.path)

    def _confirm_disarm(self, timeout_s: float = 1.5) -> bool | None:
        """Keep sending disarmed frames until an ``MSP_STATUS`` newer than now says the FC
        is disarmed (bounded by ``timeout_s``; logged as a ``note`` event).

        Needed because the last frames can be lost when the link closes right after
        them (measured on Betaflight SITL: the FC stayed armed until its RX-loss
        failsafe), and Betaflight SITL ignores ``MSP_SET_ARMING_DISABLED``.
        Returns True (confirmed), False (still armed) or None (no status read-back).
        """
        sink = self.sink
        tel = getattr(sink, "telemetry", None)
        if tel is None or not hasattr(sink, "fc_armed"):
            return None
        t0 = self.clock()
        deadline = time.monotonic() + timeout_s  # wall time: the loop's clock may be virtual
        t_real = time.monotonic()
        result = None
        while time.monotonic() < deadline:
            sink.send(None, False)
            if tel.status is not None and tel.status_t_s is not None and tel.status_t_s > t0:
                result = not tel.status.armed
                if result:
                    break
            time.sleep(self.period_s)
        if self.log is not None:
            msg = {True: "FC confirmed disarmed (MSP_STATUS)", False: f"FC still reports armed after {timeout_s:g} s",
                   None: f"no MSP_STATUS within {timeout_s:g} s after disarming"}[result]
            self.log.event(self.clock(), "note", msg, fc_disarmed=result, after_s=time.monotonic() - t_real)
        if result is not True:
            log.warning("after disarming: %s", "FC still armed" if result is False else "no status read-back")
        return result

    # ------------------------------------------------------------ iteration

    def _pre_deadline(self) -> None:
        self._guard("sink", self.sink.poll, now=None)
        self._polled_early = True

    def _reference(self, t: float) -> Mapping[str, Any]:
        ref = self.reference
        return ref.sample(t) if isinstance(ref, Reference) else ref(t)

    # ---------------------------------------------------------------- faults

    def _guard(self, component: str, fn: Callable[..., Any], *args: Any, now: float | None,
               default: Any = None) -> Any:
        """``fn(*args)``, or ``default`` after counting and logging what it raised."""
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - no component may end the flight
            self._fault(component, exc, now)
            return default

    def _fault(self, component: str, exc: BaseException | str, now: float | None, tb: str | None = None) -> None:
        """Count a fault; log it (the first with its traceback, then rate-limited)."""
        n = self.fault_counts.get(component, 0) + 1
        self.fault_counts[component] = n
        what = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
        t = self.clock() if now is None else now
        allowed, suppressed = self._limiter.allow(("fault", component), t)
        if not allowed:
            return
        more = f" ({suppressed} more since the last report)" if suppressed else ""
        log.warning("%s fault #%d: %s%s", component, n, what, more)
        if tb is None and not isinstance(exc, str):
            tb = traceback.format_exc()
        extra = {"traceback": tb} if n == 1 and tb else {}
        self._log_event(t, "fault", f"{component}: {what}{more}", component=component, count=n,
                        suppressed=suppressed, **extra)

    def _log_event(self, t: float, kind: str, message: str, **data: Any) -> None:
        if self.live is not None and data.get("component") != "live":   # the view's own faults: log only
            self._guard("live", self.live.offer_event, t, kind, message, data, now=t)
        if self.log is not None:
            try:
                self.log.event(t, kind, message, **data)
            except Exception:  # noqa: BLE001 - a log that fails must not end the flight
                self.fault_counts["log"] = self.fault_counts.get("log", 0) + 1

    def _log_notes(self, now: float) -> None:
        """The supervisor's new notes as ``note`` events, at most one per kind of note per second."""
        sup = self.supervisor
        new = sup.note_count - self._notes_seen
        self._notes_seen = sup.note_count
        if new <= 0:
            return
        for t, kind, msg in list(sup.notes)[-min(new, len(sup.notes)):]:
            key = ("note", kind, msg.split(":", 1)[0])
            allowed, suppressed = self._limiter.allow(key, now)
            if allowed:
                more = f" ({suppressed} similar since the last report)" if suppressed else ""
                self._log_event(t, "note", msg + more, note_kind=kind, suppressed=suppressed)

    def _iterate_safely(self, tick: Any, now: float, duration_s: float | None) -> FlightState:
        """One iteration; on an unexpected error, the failsafe iteration instead."""
        try:
            state = self._iterate(tick, now, duration_s)
            self._failsafe_failing_since = None
            return state
        except Exception as exc:  # noqa: BLE001
            self._fault("loop", exc, now)
        try:
            state = self._failsafe_iteration(now)
            self._failsafe_failing_since = None
            return state
        except Exception as exc:  # noqa: BLE001
            self._fault("failsafe", exc, now)
            if self._failsafe_failing_since is None:
                self._failsafe_failing_since = now
            return self.supervisor.state

    def _failsafe_iteration(self, now: float) -> FlightState:
        """Supervisor and sink only: the outer loop out of command, the override sent."""
        sup = self.supervisor
        sup.controller_fault(now, "the fly loop's iteration failed")
        link_ok = self._guard("sink", self.sink.link_ok, now, now=now, default=False)
        cmd = OperatorCommand.KILL if self._kill_reason is not None else None
        decision = sup.update(now, None, None, link_ok is True, cmd)
        self.sink.send(decision.override or IDLE_SETPOINT, decision.arm, now, poll=False)
        self._guard("log", self._log_new_events, now=now)
        self._log_notes(now)
        return decision.state

    def _operator_command(self, now: float, state: FlightState, duration_s: float | None) -> Any:
        cmd = None
        if self.operator is not None:
            cmd = self._guard("operator", self.operator, now, state, now=now)
        if cmd is None:
            if self._kill_reason is not None:
                cmd = OperatorCommand.KILL
            elif state is FlightState.PREFLIGHT and self.auto_arm and \
                    now - self.scheduler.anchor_s >= self.arm_delay_s and self.supervisor.preflight_ok(now):
                cmd = OperatorCommand.ARM
            elif state in (FlightState.FLYING, FlightState.HOLD) and (
                    self._land_requested or (duration_s is not None and self.t_takeoff_s is not None
                                             and now - self.t_takeoff_s >= duration_s)):
                cmd = OperatorCommand.LAND
        return cmd

    def _fc_status(self) -> FcStatus | None:
        tel = self.sink.telemetry
        if tel.status is not None and tel.status_t_s != self._status_seen_t:
            self._status_seen_t = tel.status_t_s
            return FcStatus.from_msp(tel.status, tel.status_t_s, tel.rc_us)
        return None

    def _take_off(self, held: Pose, now: float) -> None:
        """Entering FLYING: a fresh outer loop at the measured pose and the supervisor's
        velocity estimate (resuming after a HOLD the drone is moving), and the reference."""
        self.outer = OuterLoop(self.outer_params, pos=held.position_m, vel=self.supervisor.velocity_estimate())
        first = self.latency.decision is None
        decided = self.latency.apply(self.outer)   # decided once, on the ground; the same on a re-entry
        if first:
            log.info("%s", decided.message)
            self._log_event(now, "latency", decided.message, **decided.data)
        if self.t_takeoff_s is None:
            self.t_takeoff_s = now
            if self.reference_factory is not None:
                self.reference = self.reference_factory(held)
        else:
            self._resume_ramp = True   # after a HOLD: from the hold's last setpoint, no snap

    def _control(self, held: Pose, accepted: bool, now: float) -> tuple:
        """Reference and outer-loop step: (ref, out); raises on a non-finite setpoint."""
        ref = self._reference(now - self.t_takeoff_s)
        p, e = held.position_m, held.euler_rad
        out = self.outer.step((p[0], p[1], p[2], e[0], e[1], e[2]), ref, fresh=accepted)
        sp = (out.phi_ref, out.theta_ref, out.yaw_rate_cmd, out.thrust_n)
        if not all(math.isfinite(v) for v in sp):
            raise FloatingPointError(f"non-finite setpoint (roll, pitch, yaw rate, thrust) = {sp}")
        return ref, out

    def _iterate(self, tick: Any, now: float, duration_s: float | None) -> FlightState:
        sup = self.supervisor
        sink = self.sink
        if self._hangup_pending:
            self._hangup_pending = False
            log.warning("SIGHUP (terminal closed): landing")
            self._log_event(now, "note", "SIGHUP (terminal closed): landing under control")
        pose = self._guard("pose source", self.pose_source.poll, now=now)
        if not self._polled_early:
            self._guard("sink", sink.poll, now, now=now)
        self._polled_early = False
        fc = self._guard("telemetry", self._fc_status, now=now)
        state = sup.state
        cmd = self._operator_command(now, state, duration_s)
        before = sup.last_pose
        link_ok = self._guard("sink", sink.link_ok, now, now=now, default=False)
        decision = sup.update(now, pose, fc, link_ok is True, cmd, estimate=self.last_output,
                              last_setpoint=self.last_setpoint)   # HOLD / DESCEND start from these
        if sup.internal_errors != self.fault_counts.get("supervisor", 0):
            self._fault("supervisor", sup.last_internal_error or "internal error", now,
                        tb=sup.last_internal_traceback)
        held = sup.last_pose
        accepted = pose is not None and held is not before
        st = decision.state
        if accepted and st in (FlightState.PREFLIGHT, FlightState.ARMING):
            self.latency.observe_pose(held)     # pose ages on the ground, for a measured latency
        if st is FlightState.FLYING and state is not FlightState.FLYING and held is not None:
            try:
                self._take_off(held, now)
            except Exception as exc:  # noqa: BLE001
                self._fault("controller", exc, now)
                self.outer = None
                decision = sup.controller_fault(now, f"outer loop could not start: {type(exc).__name__}: {exc}")
                st = decision.state
        out = None
        ref = None
        if self.outer is not None and held is not None and st in _AIRBORNE and sup.controller_failed is None:
            try:
                ref, out = self._control(held, accepted, now)
                self.last_output = out
            except Exception as exc:  # noqa: BLE001
                self._fault("controller", exc, now)
                decision = sup.controller_fault(now, f"{type(exc).__name__}: {exc}")
                st, ref, out = decision.state, None, None
        if decision.use_controller and out is None:
            decision = sup.controller_fault(now, "no outer-loop output in FLYING")
            st = decision.state
        if decision.use_controller:
            roll, pitch = out.phi_ref, out.theta_ref
            if self._resume_ramp:
                ramped = sup.ramped(now, roll, pitch)
                self._resume_ramp = max(abs(ramped[0] - roll), abs(ramped[1] - pitch)) > 1e-12
                roll, pitch = ramped
            setpoint = AttitudeSetpoint(roll, pitch, out.yaw_rate_cmd, out.thrust_n)
        else:
            setpoint = decision.override or IDLE_SETPOINT
        frame = self._guard("sink", lambda: sink.send(setpoint, decision.arm, now, poll=False), now=now)
        if frame is None and decision.use_controller:
            # the controller's setpoint could not be sent (stick map refused it?): the
            # supervisor's own setpoint goes instead from now on
            decision = sup.controller_fault(now, "its setpoint could not be sent")
            st, setpoint = decision.state, decision.override or IDLE_SETPOINT
            frame = self._guard("sink", lambda: sink.send(setpoint, decision.arm, now, poll=False), now=now)
        t_sent = self.clock()
        self.last_setpoint = setpoint
        latency = t_sent - held.t_s if held is not None else _NAN
        if accepted:
            self.latencies.append(latency)
        if self.log is not None:
            self._guard("log", self._log_row, tick, now, t_sent, held, accepted, pose is not None, ref, out,
                        setpoint, frame, latency, decision, now=now)
            if self.live is not None:
                self._guard("live", self.live.offer, now, self._row, now=now)
            self._log_notes(now)
        return st

    def _log_row(self, tick, now, t_sent, held, accepted, fresh, ref, out, sp, frame, latency, decision) -> None:
        row = self._row
        ix = self._lix
        for i in range(len(row)):
            row[i] = _NAN
        if held is not None:
            p, e = held.position_m, held.euler_rad
            row[ix["pose_t_s"]] = held.t_s
            row[ix["pose_x_m"]], row[ix["pose_y_m"]], row[ix["pose_z_m"]] = p
            row[ix["pose_psi_rad"]], row[ix["pose_theta_rad"]], row[ix["pose_phi_rad"]] = e
            if held.frame is not None:
                row[ix["pose_frame"]] = held.frame
            if held.source_time_s is not None:
                row[ix["pose_source_t_s"]] = held.source_time_s
        row[ix["t_s"]] = now
        row[ix["pose_fresh"]] = 1.0 if fresh else 0.0
        row[ix["pose_accepted"]] = 1.0 if accepted else 0.0
        if ref is not None:
            pos, vel, acc = ref["pos"], ref["vel"], ref["acc"]
            row[ix["ref_x_m"]], row[ix["ref_y_m"]], row[ix["ref_z_m"]] = pos[0], pos[1], pos[2]
            row[ix["ref_vx_mps"]], row[ix["ref_vy_mps"]], row[ix["ref_vz_mps"]] = vel[0], vel[1], vel[2]
            row[ix["ref_ax_mps2"]], row[ix["ref_ay_mps2"]], row[ix["ref_az_mps2"]] = acc[0], acc[1], acc[2]
            row[ix["ref_psi_rad"]] = ref.get("yaw", 0.0)
        if out is not None:
            row[ix["est_x_m"]], row[ix["est_y_m"]], row[ix["est_z_m"]] = out.pos_hat
            row[ix["est_vx_mps"]], row[ix["est_vy_mps"]], row[ix["est_vz_mps"]] = out.vel_hat
            row[ix["est_xi_x_mps2"]], row[ix["est_xi_y_mps2"]], row[ix["est_xi_z_mps2"]] = out.xi_hat
            row[ix["u_x_mps2"]], row[ix["u_y_mps2"]], row[ix["u_z_mps2"]] = out.u
        if sp is not None:
            row[ix["setpoint_roll_rad"]] = sp.roll_rad
            row[ix["setpoint_pitch_rad"]] = sp.pitch_rad
            row[ix["setpoint_yaw_rate_radps"]] = sp.yaw_rate_rad_s
            row[ix["setpoint_thrust_n"]] = sp.thrust_n
        if frame is not None:
            for k, us in enumerate(frame.channels_us[:8]):
                row[ix[f"rc_us_{k}"]] = us
        row[ix["period_s"]] = tick.period_error_s + self.period_s
        row[ix["period_error_s"]] = tick.period_error_s
        row[ix["lateness_s"]] = tick.lateness_s
        row[ix["latency_s"]] = latency
        row[ix["compute_s"]] = t_sent - tick.wake_s
        row[ix["state_code"]] = STATE_CODES[decision.state]
        row[ix["arm"]] = 1.0 if decision.arm else 0.0
        row[ix["use_controller"]] = 1.0 if decision.use_controller else 0.0
        row[ix["link_age_s"]] = self.sink.reply_age_s(now)
        lag = getattr(getattr(self.sink, "telemetry", None), "setpoint_lag_s", None)
        row[ix["setpoint_lag_s"]] = _NAN if lag is None else lag
        row[ix["pose_status"]] = int(self.supervisor.pose_status)
        row[ix["fault_count"]] = sum(self.fault_counts.values())
        armed = getattr(self.sink, "fc_armed", None)
        row[ix["fc_armed"]] = _NAN if armed is None else float(armed)
        self.log.append(row if len(row) == self.log.n_fields - 1 else row[:-1])
        if decision.reason is not None or len(self.supervisor.events) != self._events_logged:
            self._log_new_events()

    def _log_new_events(self) -> None:
        events = self.supervisor.events
        if self.log is not None:
            for ev in events[self._events_logged:]:
                self.log.transition(ev)
        for ev in events[self._events_logged:]:
            log.info("%.3f %s → %s: %s", ev.t_s, ev.from_state.value, ev.to_state.value, ev.reason)
            if self.live is not None:
                self._guard("live", self.live.offer_event, ev.t_s, "transition", ev.reason,
                            {"from_state": ev.from_state.value, "to_state": ev.to_state.value}, now=ev.t_s)
        self._events_logged = len(events)


# ------------------------------------------------------------------ entry points


class _DroppingQueueHandler(logging.Handler):
    """Hands records to a bounded queue without ever waiting; a full queue drops them."""

    def __init__(self, records: queue.Queue):
        super().__init__()
        self.records = records
        self.dropped = 0

    def emit(self, record: logging.LogRecord) -> None:
        try:
            record.msg, record.args = record.getMessage(), None   # format now, in the caller's state
            self.records.put_nowait(record)
        except queue.Full:
            self.dropped += 1
        except Exception:  # noqa: BLE001 - a record that cannot be formatted is dropped too
            self.dropped += 1


@contextlib.contextmanager
def console_logging_off_the_loop(max_records: int = 1000, drain_timeout_s: float = 1.0) -> Iterator[Any]:
    """Route the root logger's handlers through a bounded queue drained by a thread, so
    a terminal or pipe that stops reading (``fly … | less`` paused, a stuck ``tee``) can
    never block the fly loop: beyond ``max_records`` waiting lines, lines are dropped and
    counted. On exit the thread gets ``drain_timeout_s`` to write what is queued; the
    handlers are restored either way."""
    root = logging.getLogger()
    handlers = list(root.handlers)
    records: queue.Queue = queue.Queue(max_records)
    front = _DroppingQueueHandler(records)
    stop = threading.Event()

    def drain() -> None:
        while not (stop.is_set() and records.empty()):
            try:
                record = records.get(timeout=0.05)
            except queue.Empty:
                continue
            for h in handlers:
                if record.levelno >= h.level:
                    with contextlib.suppress(Exception):
                        h.handle(record)

    for h in handlers:
        root.removeHandler(h)
    root.addHandler(front)
    thread = threading.Thread(target=drain, name="console-log", daemon=True)
    thread.start()
    try:
        yield front
    finally:
        if front.dropped:   # through the queue too: a stuck console must not hold the exit either
            log.warning("%d console log lines were dropped during the flight (the terminal did not keep up); "
                        "the flight log has every transition and fault", front.dropped)
        root.removeHandler(front)
        stop.set()
        thread.join(drain_timeout_s)
        for h in handlers:
            root.addHandler(h)


def takeoff_reference(pose: Pose, height_m: float = 1.0, duration_s: float = 3.0) -> Reference:
    """Smooth climb from a pose to ``height_m`` above the world origin's floor, then hold.

    The default reference of ``quadadrc fly``: a quintic-smooth ``poly`` segment from
    the take-off position to (x0, y0, height_m) over ``duration_s``, holding the
    take-off heading, then a hold.
    """
    x, y, z = pose.position_m
    psi = pose.euler_rad[0]
    return Reference([
        {"kind": "poly", "p0": [x, y, z], "p1": [x, y, height_m], "duration": duration_s, "yaw0": psi},
        {"kind": "hold", "t_begin": duration_s, "p0": [x, y, height_m], "yaw0": psi},
    ])


def lab_reference(pose: Pose, spec: Any) -> Reference:
    """The reference of a LAB.toml ``[reference]`` section
    (:class:`~quadadrc.runtime.labconfig.ReferenceSpec`) from the take-off pose:
    climb, hover, optional circle (the paper's r = 0.5 m, ω = 2π/10), optional landing."""
    return Reference(spec.segments(pose.position_m, pose.euler_rad[0]))


def make_pose_source(cfg: Any, *, clock: Callable[[], float] = time.monotonic) -> Any:
    """A pose source from a LAB.toml ``[pose]`` section (:mod:`quadadrc.runtime.labconfig`)."""
    from quadadrc.runtime import pose as poses

    p = cfg.pose
    if p.kind == "motioncapture":
        return poses.MotionCaptureSource(p.system, p.body, p.hostname, clock=clock)
    if p.kind == "udp":
        try:
            return poses.UdpPoseSource(p.port, p.bind_host, format=p.format, clock=clock)
        except OSError as exc:
            why = exc.strerror if exc.strerror else str(exc)
            raise OSError(f"cannot listen for poses on UDP {p.bind} port {p.port}: {why} "
                          "(check pose.bind and pose.port; is another program on the port?)") from None
    if p.kind == "replay":
        return poses.ReplayPoseSource.from_file(p.log, clock=clock, speed=p.speed or 1.0, latency_s=p.latency_s,
                                                jitter_s=p.jitter_s, dropout_prob=p.dropout_prob,
                                                dropout_burst_s=p.dropout_burst_s, seed=p.seed)
    raise ValueError("pose.kind = 'sim' flies the simulator, which needs the flight controller's motor outputs: "
                     "use the SITL harness (quadadrc.sitl) or FlyLoop with SimPoseSource and a fake FC")


def make_sink(cfg: Any, sticks: Any, *, clock: Callable[[], float] = time.monotonic, setup: bool = True,
              transport: Any = None) -> Any:
    """An :class:`~quadadrc.runtime.sink.MspSetpointSink` from a LAB.toml (``[fc]``, ``mode``,
    ``[aux]``, ``[rates]``), set up (bounded handshake) unless ``setup`` is False.
    ``transport``: an open :class:`~quadadrc.msp.transport.Transport` to use instead of
    opening ``[fc]``'s (the SITL harness's firmware check); the sink owns it."""
    from quadadrc.msp.transport import SerialTransport, TcpTransport, UdpTransport
    from quadadrc.runtime.sink import MspSetpointSink

    fc = cfg.fc
    if transport is None:
        try:
            if fc.kind == "serial":
                transport = SerialTransport(fc.port, fc.baud)
            elif fc.kind == "tcp":
                transport = TcpTransport(fc.host, fc.port_number)
            else:
                transport = UdpTransport(fc.host, fc.port_number, fc.local_port)
        except OSError as exc:
            where = f"serial port {fc.port} (fc.port)" if fc.kind == "serial" else f"{fc.kind} {fc.address} (fc.address)"
            raise OSError(f"cannot open the flight-controller link, {where}: {exc.strerror or exc}") from None
    aux = cfg.aux
    arm_ch, angle_ch = aux.arm + 3, aux.angle + 3
    sink = MspSetpointSink(transport, sticks, mode=cfg.mode, channel_count=max(8, arm_ch + 1, angle_ch + 1),
                           arm_us=aux.on_us, disarm_us=aux.off_us, angle_us=aux.on_us, aux_low_us=aux.off_us,
                           arm_channel=arm_ch, angle_channel=angle_ch, override_angle=aux.override_angle,
                           telemetry_rate_hz=cfg.rates.telemetry_hz,
                           link_timeout_s=min(cfg.limits.link_timeout_s, 0.5), clock=clock,
                           max_payload_bytes=fc.max_payload_bytes)
    if setup:
        try:
            # and the setpoint-rate check: refuses a Betaflight whose serial_update_rate_hz
            # cannot apply setpoints at the loop rate (SetpointRateError, a ValueError)
            sink.setup(1.0, setpoint_rate_hz=cfg.rates.loop_hz)
        except BaseException:
            sink.close()
            raise
    return sink


def build_fly_loop(cfg: Any, *, log_path: str | Path | None = None, clock: Callable[[], float] = time.monotonic,
                   pose_source: Any = None, sink: Any = None, reference: Any = None,
                   height_m: float = 1.0, live: Any = None) -> FlyLoop:
    """A :class:`FlyLoop` from a validated :class:`~quadadrc.runtime.labconfig.LabConfig`.

    ``pose_source`` / ``sink`` / ``reference`` replace the configured ones (tests, SITL).
    Default reference: the LAB.toml's ``[reference]`` (:func:`lab_reference`) if it has one,
    else :func:`takeoff_reference` to ``height_m`` from the take-off pose.
    The flight log goes to ``log_path`` or ``<log_dir>/<name>-<UTC time>.qalog``.
    ``live``: a started :class:`~quadadrc.export.live.LiveView` (see :class:`FlyLoop`).
    """
    from quadadrc.runtime import labconfig
    from quadadrc.sticks import StickMap

    sticks = StickMap(labconfig.stick_map(cfg))
    outer = labconfig.outer_params(cfg)
    supervisor = SafetySupervisor(labconfig.safety_limits(cfg), clock)
    own = []
    try:
        if pose_source is None:
            pose_source = make_pose_source(cfg, clock=clock)
            own.append(pose_source)
        if sink is None:
            sink = make_sink(cfg, sticks, clock=clock)
            own.append(sink)
        sched = PeriodicScheduler(outer["period_s"], clock=clock, busy_wait_s=cfg.rates.busy_wait_s)
        if log_path is None:
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
            log_path = Path(cfg.log_dir) / f"{cfg.name}-{stamp}.qalog"
        writer = FlightLogWriter(log_path, RUNTIME_FIELDS, clock=clock,
                                 config={"lab": cfg.model_dump(mode="json"), "outer_params": outer})
    except BaseException:
        for thing in own:
            thing.close()
        raise
    latency = LatencyPlan.from_params(outer, loop_hz=cfg.rates.loop_hz)
    latency.measure_link(sink)   # round trips at setup, when input_latency_s = "measured"
    spec = getattr(cfg, "reference", None)
    if reference is not None:
        ref_kw = {"reference": reference}
    elif spec is not None:
        ref_kw = {"reference_factory": lambda pose: lab_reference(pose, spec)}
    else:
        ref_kw = {"reference_factory": lambda pose: takeoff_reference(pose, height_m)}
    return FlyLoop(pose_source, sink, outer, supervisor=supervisor, log=writer, scheduler=sched, clock=clock,
                   live=live, latency=latency, **ref_kw)


def run_fly(lab_config: Any, *, duration_s: float | None = None, quiet: bool = False,
            log_path: str | Path | None = None, live_port: int | None = None) -> int:
    """``quadadrc fly LAB.toml``: fly the outer loop in real time until disarmed.

    Parameters
    ----------
    lab_config : LabConfig or path
        A validated :class:`~quadadrc.runtime.labconfig.LabConfig`, or a LAB.toml path
        (loaded with :func:`~quadadrc.runtime.labconfig.load_lab_config`).
    duration_s : float, optional
        Flight time before an automatic landing (None: the end of the LAB.toml's
        ``[reference]`` when it has ``land = true``, else until Ctrl-C or a failsafe).
    quiet : bool
        Only warnings and errors on the console.
    log_path : path, optional
        Flight log file (default: the config's ``log.path``).
    live_port : int, optional
        Serve a live view (Foxglove WebSocket, loopback) on this port during the flight;
        a port that cannot be bound is a configuration error (nothing flown).

    Returns
    -------
    int
        Exit code: 0 ended disarmed, 1 ended disarmed after faults (or the loop itself
        failed; disarm sent), 2 bad configuration,
        130 killed (Ctrl-C).
    """
    if not quiet:
        logging.basicConfig(level=logging.INFO, format="%(message)s")
    from quadadrc.runtime.labconfig import LabConfigError, load_lab_config

    live = None
    try:
        if isinstance(lab_config, (str, Path)):
            lab_config = load_lab_config(lab_config)
        for line in getattr(lab_config, "warnings", ()):
            log.warning("warning: %s", line)
        if live_port is not None:
            from quadadrc.export.live import LiveView

            live = LiveView(live_port).start([f["name"] for f in RUNTIME_FIELDS])
            log.info("live view: %s (Foxglove: Open connection → Foxglove WebSocket)", live.url)
        loop = build_fly_loop(lab_config, log_path=log_path, live=live)
    except LabConfigError as exc:
        log.error("%s", exc)
        _close_live(live)
        return EXIT_CONFIG
    except (ValueError, ImportError, OSError, TimeoutError) as exc:
        log.error("cannot fly: %s", exc)
        _close_live(live)
        return EXIT_CONFIG
    spec = getattr(lab_config, "reference", None)
    if duration_s is None and spec is not None and spec.land:
        duration_s = spec.phases()["end"]
    try:
        with console_logging_off_the_loop():
            result = loop.run(duration_s)
    finally:
        loop.pose_source.close()
        loop.sink.close()
        _close_live(live)
    if not quiet:
        log.info("ended %s: %s", result.final_state.value, result.reason)
        log.info("timing: %s", result.timing.describe())
        if live is not None:
            log.info("live view: %s", live.describe())
        if result.log_path:
            log.info("flight log: %s", result.log_path)
    return result.exit_code


def _close_live(live: Any) -> None:
    if live is not None:
        try:
            live.close()
        except Exception as exc:  # noqa: BLE001 - after the flight: report, never raise
            log.warning("live view did not close cleanly: %s: %s", type(exc).__name__, exc)
