"""The safety supervisor: a pure, clock-injected state machine over :class:`FlightState`.

It owns the decision "may the outer loop command the drone this iteration, and if not,
what is sent instead". It does no I/O and never raises for bad inputs: a NaN pose, a
malformed status, time going backwards all become logged notes or transitions.

State machine (every arrow carries a reason string, recorded in ``events``)::

                 arm cmd, all preflight checks pass
    PREFLIGHT ─────────────────────────────────────▶ ARMING ──FC reports armed──▶ FLYING
        │                                              │                      │  ▲
        │ land / link lost                             │ timeout, link lost,  │  │ pose back
        ▼                                              │ pose lost, land,     │  │ (resume_on_pose_back)
    DISARMED ◀─────────────────────────────────────────┘ throttle high        │  │
        ▲  ▲                                                                  │  │
        │  │                                           pose lost > timeout    ▼  │
        │  │                                        ┌───────────────────────  HOLD
        │  │ landed / descent time over /           │   hold_duration_s over,    │
        │  │ link lost / FC disarmed                ▼   pose still lost          │
        │  └──────────────────────────────────── DESCEND ◀──────────────────────┘
        │                                           ▲
        │   geofence / tilt breach:                 │ land cmd, breach (breach_action="descend")
        └── breach_action="disarm", link lost,      │
            FC reports disarmed (from FLYING/HOLD)  FLYING / HOLD

    any state except DISARMED ──kill / Ctrl-C──▶ KILLED (immediate disarm, terminal)
    DISARMED and KILLED are terminal for a session.

Defaults worth knowing: a geofence or tilt breach goes to DESCEND (``breach_action =
"descend"``): a controlled, level descent is safer indoors than dropping a drone from
2 m onto people or equipment; set ``"disarm"`` for cages where a drop is harmless.
Pose back during HOLD resumes FLYING (``resume_on_pose_back = True``) after
``pose_back_samples`` consecutive good samples.

Horizontal, in HOLD and DESCEND (the supervisor's own law, not the outer loop's): a PD
(``descent_kp``, ``descent_kd``) of the best position and velocity estimate to a hold
point, the commanded acceleration bounded by ``brake_accel_mps2`` (tilt atan(a / g) through
the core's angle references (24)–(25): ≤ 8.7° with the default 1.5 m/s²), by more only to
stop inside the geofence, never beyond ``hold_tilt_max_rad``.

* The estimate: with pose, the accepted sample's position and the outer loop's velocity
  estimate v̂ (``update(…, estimate=)``: the observers, once they have had 0.1 s of
  samples; finite differences of the samples otherwise). Without pose, the last estimate
  predicted on with the acceleration known to have been commanded, through the inner
  loop's lag ``attitude_lag_s``: in FLYING the outer loop's own input u, in HOLD /
  DESCEND (13) of the attitude the supervisor sent. Not the outer loop's own prediction:
  after FLYING its inputs are no longer the ones applied, and with the held-measurement
  discretizations (Euler, RK4, ZOH) a dropout is not innovation-free (measured: v̂
  0.36 → 0.08 m/s in the 100 ms before HOLD while the drone kept 0.37 m/s).
* The hold point: where the estimate stops when braked at ``brake_accel_mps2``
  (p + v |v| / 2a), moved inside the geofence shrunk by ``hold_fence_margin_m``; a hold
  or a descent only ever pulls towards it, so it never heads out of the fence.
* Blind, the prediction drifts with what the model does not know (an attitude trim
  error δ drifts ½ g δ t², a velocity error e by e t), so it is trusted for
  ``prediction_horizon_s`` beyond ``pose_timeout_s``: enough to brake the circle's
  0.38 m/s (0.25 s) and settle on the hold point. Past it the position term is dropped:
  the predicted velocity is still damped (the brake left), which levels the attitude
  as it decays; what is left drifts at the prediction's velocity error (measured in the
  virtual flights: a few cm/s, landing 0.03–0.07 m from the hold point).
* The attitude never snaps: every setpoint the supervisor sends in HOLD / DESCEND (and
  its failsafe sink) moves at most ``setpoint_rate_rad_s`` · Δt per axis from the one
  sent the iteration before (``update(…, last_setpoint=)``, the controller's in FLYING),
  so FLYING → HOLD / DESCEND, HOLD → DESCEND and a land command ramp from the last
  command; on HOLD → FLYING the fly loop ramps the controller's setpoints the same way
  (:meth:`SafetySupervisor.ramped`) until they meet. Thrust is ``thrust / (cos θ cos φ)`` of the attitude actually sent.

Descent: zero yaw rate. With pose (fresh samples), thrust is closed on
z around a ramp ``z_ref = z0 − v t`` (m (k_p e + k_d ė) + hover thrust); without
pose it is open-loop: ``hover − m a`` for ``v / a`` seconds (accelerating to the
descent rate ``v``), then hover thrust (constant-velocity coast) until the expected
height ``landed_height_m`` is reached from the last known height, then minimum thrust
for ``spool_down_s``, then DISARMED. A descent never lasts longer than
``max_descent_s``.
"""
from __future__ import annotations

import collections
import dataclasses
import enum
import math
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Literal, Sequence

from quadadrc.core import G_MPS2, angle_references, xy_accel_from_angles
from quadadrc.runtime.types import AttitudeSetpoint, FlightState, Pose, SafetyDecision

__all__ = [
    "SafetyLimits", "SafetySupervisor", "FcStatus", "OperatorCommand", "PreflightCheck",
    "SafetyEvent", "STATE_CODES", "state_from_code", "IDLE_SETPOINT", "limits_from_mapping", "PoseStatus",
]


#: Numeric code of each state, for the flight log's ``state_code`` column (stable order).
STATE_CODES: dict[FlightState, int] = {s: i for i, s in enumerate(FlightState)}


def state_from_code(code: float) -> FlightState | None:
    """The :class:`FlightState` for a logged ``state_code`` (None if unknown)."""
    try:
        return list(FlightState)[int(code)]
    except (ValueError, IndexError, TypeError, OverflowError):
        return None


class PoseStatus(enum.IntEnum):
    """What the supervisor did with an iteration's pose sample (the log's ``pose_status``)."""

    NONE = 0          # no sample arrived
    ACCEPTED = 1
    MALFORMED = 2     # wrong shape or a non-finite value
    JUMP = 3          # farther from the last accepted sample than the vehicle can move
    STALE = 4         # received too late after its source timestamp, or held too long
    REPEATED = 5      # frame counter or source timestamp not newer than the last one seen
    FROZEN = 6        # in the air, bit-identical to the previous samples
    UNPREDICTED = 7   # after a loss, outside the gate around the predicted position


#: Motors at minimum, level, no yaw rate: what is sent whenever the supervisor is not flying.
IDLE_SETPOINT = AttitudeSetpoint(roll_rad=0.0, pitch_rad=0.0, yaw_rate_rad_s=0.0, thrust_n=0.0)


@dataclass
class SafetyLimits:
    """Every threshold the supervisor uses (SI units; LAB.toml ``[limits]`` has the same names).

    Attributes
    ----------
    geofence_min_m, geofence_max_m : tuple of 3 float
        Box (x, y, z) in the motion-capture world frame the drone must stay inside.
    tilt_limit_rad : float
        Largest tilt acos(cosθ cosφ) allowed in flight.
    pose_timeout_s : float
        Pose loss longer than this in FLYING → HOLD (default 0.1 s).
    hold_duration_s : float
        Time in HOLD with the pose still lost before DESCEND.
    descent_rate_mps : float
        Target descent speed.
    descent_accel_mps2 : float
        Open-loop acceleration used to reach the descent speed.
    landed_height_m : float
        Height at (or below) which the drone counts as landed.
    spool_down_s : float
        Time at minimum thrust after the (open-loop) descent before DISARMED.
    max_descent_s : float
        Hard cap on any descent.
    descent_kp, descent_kd : float
        Gains of s² + kd s + kp of the supervisor's own position hold: z during the
        descent, x and y in HOLD and DESCEND (back to where the failsafe began).
    brake_accel_mps2 : float
        Largest horizontal acceleration HOLD and DESCEND command (tilt atan(a / g), the
        limit of the commanded tilt), and the deceleration the hold point is placed for.
    setpoint_rate_rad_s : float
        Largest rate of change of the roll and pitch setpoints the supervisor sends (each
        axis, from the setpoint sent the iteration before; default 1.0 rad/s ≈ 57°/s).
        Betaflight's angle mode turns the angle error into a rate setpoint with a P of
        angle_p_gain / 10 = 5 1/s (4.6 default 50): a first-order loop of 0.2 s (the
        issue's SITL measured 0.15 s of pitch lag). It follows a 1 rad/s ramp 0.2 rad
        behind with a steady rate demand of 1 rad/s, far inside the rate loop's range,
        where a snap of 0.4 rad demands 2 rad/s at once on top of the motion the
        airframe already has (the issue: 65° of tilt after a snap to level); the largest
        change the outer loop can leave the supervisor (its angle limit 0.35–0.5 rad back
        to level) still takes at most 0.5 s. Measured on SITL with the pose cut
        mid-circle: true tilt ≤ 5.7° after the cut.
    prediction_horizon_s : float
        Without pose, how long beyond ``pose_timeout_s`` the predicted position is held
        (default 1.0 s: the 0.38 m/s of a lab circle brakes in 0.25 s and the hold point
        settles in about 1 s); then only the predicted velocity is damped (levelling).
    hold_fence_margin_m : float
        The hold point is kept this far inside the geofence (x, y; default 0.3 m, above
        the 0.07 m a blind landing was measured to miss its hold point by, and the
        0.2 m a drone braked from the circle's 0.38 m/s travels past where the pose was
        lost); a box narrower than twice the margin holds at its centre line.
    hold_tilt_max_rad : float
        Hard limit of the tilt HOLD and DESCEND command (default 20°; never above
        ``tilt_limit_rad``): reached only when braking at ``brake_accel_mps2`` would
        not stop the drone inside the geofence (less half the margin).
    attitude_lag_s : float
        Time constant of the inner loop's attitude response (first order) the blind
        prediction puts between the commanded acceleration and the drone's (default
        0.2 s: Betaflight's angle P of 5 1/s; the simulated Betaflight-like loop reaches
        63 % of a 5° step in 0.18 s; in the virtual flights 0.2 s drifted least, 0.15 s
        and 0.3 s more); 0: the command's acceleration at once.
    max_jump_m, max_jump_rad : float
        Measurement allowance of the jump test: a sample Δt after the last accepted one
        (Δt ≤ ``pose_timeout_s``) may differ by at most ``max_jump_m + max_speed_mps·Δt``
        and ``max_jump_rad + max_rate_rad_s·Δt`` (Δt at least one nominal period).
    jump_reanchor_samples : int
        On the ground only (PREFLIGHT, ARMING): after this many consecutive, mutually
        consistent samples all rejected as a jump, the new position is accepted (the old
        one was wrong). In the air a jump is never re-anchored.
    pose_rate_hz : float
        Nominal pose rate (the shortest Δt of the jump test).
    max_speed_mps, max_rate_rad_s : float
        Fastest the vehicle can move and turn: the physical part of the jump bound.
    reacquire_accel_mps2, reacquire_max_m : float
        After a pose loss (no accepted sample for more than ``pose_timeout_s``), a sample
        is accepted only within ``min(reacquire_max_m, max_jump_m + ½ a Δt²)`` of the
        prediction from the last accepted position and velocity: the gate grows with the
        gap as an unknown acceleration ``a`` would, and never beyond ``reacquire_max_m``.
    pose_max_lag_s : float
        Staleness: a sample whose receive time lags its source timestamp by more than this
        beyond the stream's own latency floor (the smallest lag seen, forgetting at
        1 ms/s for clock drift), or that was received more than ``pose_timeout_s`` before
        it is used, counts as lost.
    frozen_samples : int
        In the air, this many consecutive bit-identical samples mark a frozen stream
        (real motion capture always has noise); they count as lost until the values move.
        "In the air": airborne states above ``landed_height_m``, or at any height when
        the source's samples differed from each other before arming.
    hover_thrust_n : float
        Thrust that holds the drone (m g); used by HOLD and DESCEND.
    link_timeout_s : float
        Flight-controller link down longer than this → DISARMED (the FC's own
        failsafe is then in charge).
    arm_timeout_s : float
        Time allowed for the FC to report armed after ARM is asserted.
    preflight_samples : int
        Consecutive valid pose samples needed before arming.
    throttle_low_us : float
        Throttle at or below this counts as low (Betaflight ``min_check``).
    breach_action : {"descend", "disarm"}
        What a geofence or tilt breach does (default "descend", see module docs).
    resume_on_pose_back : bool
        Pose back during HOLD → FLYING (True) or → DESCEND (False).
    pose_back_samples : int
        Consecutive good samples that count as "pose back".
    fc_status_timeout_s : float
        A status older than this no longer counts as "FC answering".
    """

    geofence_min_m: tuple = (-2.0, -2.0, -0.2)
    geofence_max_m: tuple = (2.0, 2.0, 2.5)
    tilt_limit_rad: float = math.radians(45.0)
    pose_timeout_s: float = 0.1
    hold_duration_s: float = 1.0
    descent_rate_mps: float = 0.3
    descent_accel_mps2: float = 1.0
    landed_height_m: float = 0.08
    spool_down_s: float = 0.5
    max_descent_s: float = 15.0
    descent_kp: float = 4.0
    descent_kd: float = 4.0
    brake_accel_mps2: float = 1.5
    setpoint_rate_rad_s: float = 1.0
    prediction_horizon_s: float = 1.0
    hold_fence_margin_m: float = 0.3
    hold_tilt_max_rad: float = math.radians(20.0)
    attitude_lag_s: float = 0.2
    max_jump_m: float = 0.1
    max_jump_rad: float = 0.35
    jump_reanchor_samples: int = 10
    pose_rate_hz: float = 200.0
    max_speed_mps: float = 3.0
    max_rate_rad_s: float = 20.0
    reacquire_accel_mps2: float = 3.0
    reacquire_max_m: float = 0.5
    pose_max_lag_s: float = 0.05
    frozen_samples: int = 5
    hover_thrust_n: float = 0.45 * G_MPS2
    link_timeout_s: float = 0.5
    arm_timeout_s: float = 2.0
    preflight_samples: int = 20
    throttle_low_us: float = 1050.0
    breach_action: Literal["descend", "disarm"] = "descend"
    resume_on_pose_back: bool = True
    pose_back_samples: int = 3
    fc_status_timeout_s: float = 1.0

    def __post_init__(self):
        self.geofence_min_m = tuple(float(v) for v in self.geofence_min_m)
        self.geofence_max_m = tuple(float(v) for v in self.geofence_max_m)
        problems = []
        if len(self.geofence_min_m) != 3 or len(self.geofence_max_m) != 3:
            problems.append("geofence_min_m and geofence_max_m need 3 values each")
        elif any(not (lo < hi) for lo, hi in zip(self.geofence_min_m, self.geofence_max_m)):
            problems.append(f"geofence_min_m {self.geofence_min_m} must be below geofence_max_m "
                            f"{self.geofence_max_m} on every axis")
        for name in ("pose_timeout_s", "descent_rate_mps", "descent_accel_mps2", "max_jump_m",
                     "max_jump_rad", "pose_rate_hz", "max_speed_mps", "brake_accel_mps2", "max_rate_rad_s",
                     "reacquire_accel_mps2", "reacquire_max_m", "pose_max_lag_s", "hover_thrust_n", "link_timeout_s",
                     "arm_timeout_s", "tilt_limit_rad", "max_descent_s", "descent_kp", "descent_kd",
                     "fc_status_timeout_s", "setpoint_rate_rad_s", "hold_tilt_max_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                problems.append(f"{name} = {v!r}: must be a finite number > 0")
        for name in ("hold_duration_s", "landed_height_m", "spool_down_s", "prediction_horizon_s",
                     "hold_fence_margin_m", "attitude_lag_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                problems.append(f"{name} = {v!r}: must be a finite number >= 0")
        for name in ("preflight_samples", "pose_back_samples", "jump_reanchor_samples", "frozen_samples"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                problems.append(f"{name} = {v!r}: must be an integer >= 1")
        if self.breach_action not in ("descend", "disarm"):
            problems.append(f"breach_action = {self.breach_action!r}: must be 'descend' or 'disarm'")
        if problems:
            raise ValueError("invalid SafetyLimits: " + "; ".join(problems))

    @property
    def mass_kg(self) -> float:
        """Mass implied by the hover thrust (hover / g)."""
        return self.hover_thrust_n / G_MPS2


@dataclass(frozen=True)
class FcStatus:
    """What the flight controller last told us (from MSP_STATUS and, optionally, MSP_RC).

    Attributes
    ----------
    armed : bool
        The FC's armed flag (``quadadrc.msp.commands.Status.armed``).
    t_s : float or None
        Monotonic time the reply was received (None: "now").
    throttle_us : float or None
        Throttle channel the FC sees (MSP_RC channel 2), when read back.
    arming_disable_names : tuple of str
        Names of the set arming-disable flags, for the arming-timeout reason.
    """

    armed: bool
    t_s: float | None = None
    throttle_us: float | None = None
    arming_disable_names: tuple = ()

    @classmethod
    def from_msp(cls, status: Any, t_s: float | None = None, rc_us: Sequence[int] | None = None) -> "FcStatus":
        """Build from a decoded ``MSP_STATUS`` (:class:`quadadrc.msp.commands.Status`) and ``MSP_RC``."""
        names = ()
        try:
            names = tuple(status.arming_disable_names())
        except Exception:  # noqa: BLE001 - informational only
            pass
        thr = float(rc_us[2]) if rc_us is not None and len(rc_us) > 2 else None
        return cls(armed=bool(status.armed), t_s=t_s, throttle_us=thr, arming_disable_names=names)


class OperatorCommand(str, enum.Enum):
    """Operator commands; plain strings with these values are accepted too."""

    ARM = "arm"
    LAND = "land"
    KILL = "kill"


@dataclass(frozen=True)
class PreflightCheck:
    """One line of :meth:`SafetySupervisor.preflight_report`."""

    name: str
    ok: bool
    reason: str


@dataclass(frozen=True)
class SafetyEvent:
    """One state transition."""

    t_s: float
    from_state: FlightState
    to_state: FlightState
    reason: str


_TERMINAL = (FlightState.DISARMED, FlightState.KILLED)
_AIRBORNE = (FlightState.FLYING, FlightState.HOLD, FlightState.DESCEND)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class SafetySupervisor:
    """The failsafe state machine (see the module docstring for the diagram).

    Parameters
    ----------
    limits : SafetyLimits
    clock : callable, optional
        Monotonic clock returning seconds; used only where ``update`` is not given a time
        (e.g. :meth:`kill` from a signal handler). Tests pass a fake clock.
    max_notes : int
        Bound on :attr:`notes` (older notes are dropped; counters keep counting).

    Attributes
    ----------
    state : FlightState
    events : list of SafetyEvent
        Every transition (time, from, to, reason).
    notes : collections.deque of (t_s, kind, message)
        Non-transition happenings: rejected samples, refused commands, ignored inputs.
    rejected_samples, missing_samples : int
        Samples rejected (NaN, malformed, jump, stale, frozen …) and iterations without a
        usable sample.
    rejected_by_status : dict
        Rejected samples per :class:`PoseStatus`.
    pose_status : PoseStatus
        What happened to this iteration's sample (the log's ``pose_status`` column).
    note_count : int
        Notes ever written (``notes`` keeps only the newest ``max_notes``).
    internal_errors : int
        Exceptions caught inside :meth:`update` (each answered with a descent, or idle on
        the ground); ``last_internal_error`` and ``last_internal_traceback`` say what the
        last one was.
    controller_failed : str or None
        Why the outer loop was taken out of command (:meth:`controller_fault`); FLYING is
        never resumed after that.
    """

    def __init__(self, limits: SafetyLimits | None = None, clock: Callable[[], float] | None = None,
                 max_notes: int = 1000):
        import time
        self.limits = limits if limits is not None else SafetyLimits()
        self.clock = clock if clock is not None else time.monotonic
        self.state = FlightState.PREFLIGHT
        self.events: list[SafetyEvent] = []
        self.notes: collections.deque = collections.deque(maxlen=max_notes)
        self.rejected_samples = 0
        self.missing_samples = 0
        self.rejected_by_status: dict[PoseStatus, int] = {}
        self.pose_status = PoseStatus.NONE
        self.note_count = 0
        self.controller_failed: str | None = None
        self.internal_errors = 0
        self.last_internal_error: str | None = None
        self.last_internal_traceback: str | None = None
        self._failing_since: float | None = None    # first of the current run of internal errors
        self._history: collections.deque = collections.deque(maxlen=64)  # accepted (t, position)
        self._seen_frame: int | None = None        # newest frame counter received
        self._seen_source_t: float | None = None   # newest source timestamp received
        self._lag_floor: float | None = None       # smallest receive − source time seen
        self._lag_floor_t = -math.inf
        self._same_values: tuple | None = None     # values of the current run of identical samples
        self._same_run = 0
        self._source_noisy = False                 # consecutive samples differed before arming
        self._now = -math.inf
        self._state_t = None            # time the current state was entered
        self._last_pose: Pose | None = None   # last accepted sample
        self._last_pose_t = -math.inf   # when it was accepted (our clock)
        self._prev_pose: Pose | None = None   # the one before (for a velocity estimate)
        self._prev_pose_t = -math.inf
        self._good_run = 0              # consecutive accepted samples
        self._jump_run: list[Pose] = []
        self._last_link_ok_t = None
        self._fc: FcStatus | None = None
        self._fc_t = -math.inf
        self._pending_kill: str | None = None
        self._descent: dict | None = None
        self._hold: dict | None = None              # the hold point of HOLD / DESCEND (_start_hold)
        # horizontal estimate (x, y) advanced every update (_advance_estimate)
        self._est_p: tuple | None = None           # position
        self._est_v: tuple = (0.0, 0.0)            # velocity
        self._est_a: tuple = (0.0, 0.0)            # acceleration (the inner loop's lagged response)
        self._est_psi = 0.0                        # heading (last accepted sample)
        self._est_t: float | None = None           # time of the estimate
        self._est_obj: Any = None                  # the last outer-loop output taken
        self._est_run = 0                          # consecutive outer-loop outputs computed with a sample
        self._prev_accepted = False                # the previous update accepted a sample
        # attitude rate limit: the setpoint sent the iteration before, and when
        self._sent_att: tuple = (0.0, 0.0)
        self._sent_t = -math.inf
        self._own_att: tuple | None = None         # roll, pitch of the last override computed
        self._last_decision: SafetyDecision | None = None

    # ----------------------------------------------------------------- public API

    def update(self, now_s: float, pose: Pose | None = None, fc_status: Any = None, link_ok: bool = True,
               operator_cmd: Any = None, *, estimate: Any = None,
               last_setpoint: AttitudeSetpoint | None = None) -> SafetyDecision:
        """Advance the state machine by one loop iteration.

        Parameters
        ----------
        now_s : float
            Monotonic time of this iteration (non-finite or decreasing values are replaced
            by the last good time, with a note).
        pose : Pose or None
            The sample that arrived since the last iteration (None: none arrived).
        fc_status : FcStatus, msp Status or None
            A status reply that arrived this iteration (None: no news; the last one is
            kept). Pass each reply once, or give ``FcStatus.t_s``: a status passed again
            without a time counts as new, so a stale "disarmed" would read as fresh.
        link_ok : bool
            Whether the FC transport is healthy this iteration.
        operator_cmd : OperatorCommand, str or None
            "arm", "land" or "kill".
        estimate : OuterOutput, optional
            The outer loop's output of the previous iteration (``pos_hat``, ``vel_hat``,
            ``xi_hat``, ``u``, ``phi_ref``, ``theta_ref``): the observers' estimates HOLD
            and DESCEND start from. The same object passed again counts as no news.
        last_setpoint : AttitudeSetpoint, optional
            The setpoint sent the iteration before (the controller's in FLYING): where
            the supervisor's own setpoint ramps from. Default: the supervisor's own last
            override, or the estimate's angle references in FLYING, or level.

        Returns
        -------
        SafetyDecision
        """
        try:
            decision = self._update(now_s, pose, fc_status, link_ok, operator_cmd, estimate, last_setpoint)
            self._failing_since = None
            return decision
        except Exception as exc:  # noqa: BLE001 - the supervisor must never raise in the loop
            return self._internal_error(exc, now_s)

    def kill(self, reason: str = "operator kill (Ctrl-C)") -> None:
        """Request KILLED from outside the loop (e.g. a SIGINT handler); applied at the next update
        and reflected in :attr:`state` immediately."""
        self._pending_kill = reason
        if self.state is not FlightState.KILLED and self.state is not FlightState.DISARMED:
            self._transition(self._time_or_clock(), FlightState.KILLED, reason)

    def controller_fault(self, now_s: float, reason: str) -> SafetyDecision:
        """Take the outer loop out of command: it failed (raised, or gave a non-finite
        setpoint). FLYING → HOLD (hover thrust, the supervisor's own position hold) →
        after ``hold_duration_s`` DESCEND with its own z law → DISARMED on landing; FLYING is never
        resumed. Outside FLYING nothing changes but the flag. Returns the decision to
        send instead of the controller's setpoint this iteration. Never raises.
        """
        try:
            t = self._clean_time(now_s)
            if self.controller_failed is None:
                self.controller_failed = str(reason)
            self._note(t, "fault", f"controller fault: {reason}")
            self._transition_reason = None
            if self.state is FlightState.FLYING:
                self._transition(t, FlightState.HOLD, f"controller fault ({reason}): hold at hover thrust, "
                                                      "then descend")
            return self._decide(t, None)
        except Exception as exc:  # noqa: BLE001
            return self._internal_error(exc, now_s)

    def preflight_report(self, now_s: float | None = None) -> list[PreflightCheck]:
        """Each preflight check with pass/fail and a reason (uses the inputs seen so far)."""
        now = self._time_or_clock() if now_s is None else float(now_s)
        lim = self.limits
        out = []
        age = now - self._last_pose_t
        if self._last_pose is None:
            out.append(PreflightCheck("pose_stream", False, "no valid pose sample received"))
        elif age > lim.pose_timeout_s:
            out.append(PreflightCheck("pose_stream", False, f"last valid pose {age * 1e3:.0f} ms ago "
                                                           f"(> {lim.pose_timeout_s * 1e3:.0f} ms)"))
        elif self._good_run < lim.preflight_samples:
            out.append(PreflightCheck("pose_stream", False, f"{self._good_run} consecutive valid samples, "
                                                           f"need {lim.preflight_samples}"))
        else:
            out.append(PreflightCheck("pose_stream", True, f"{self._good_run} consecutive valid samples, "
                                                          f"last {age * 1e3:.0f} ms ago"))
        if self._last_pose is None:
            out.append(PreflightCheck("pose_plausible", False, "no pose to check"))
        else:
            why = self._breach(self._last_pose)
            out.append(PreflightCheck("pose_plausible", why is None,
                                      why or f"inside geofence, tilt {math.degrees(self._tilt(self._last_pose)):.1f}°"))
        link_fresh = self._last_link_ok_t is not None and now - self._last_link_ok_t <= lim.link_timeout_s
        if self._fc is None:
            out.append(PreflightCheck("fc_answering", False, "no status from the flight controller yet"))
        elif now - self._fc_t > lim.fc_status_timeout_s:
            out.append(PreflightCheck("fc_answering", False, f"last FC status {now - self._fc_t:.2f} s ago"))
        elif not link_fresh:
            out.append(PreflightCheck("fc_answering", False, "FC link down"))
        else:
            out.append(PreflightCheck("fc_answering", True, f"status {(now - self._fc_t) * 1e3:.0f} ms ago"))
        if self._fc is None:
            out.append(PreflightCheck("fc_disarmed", False, "FC state unknown"))
        else:
            out.append(PreflightCheck("fc_disarmed", not self._fc.armed,
                                      "FC reports armed (disarm it first)" if self._fc.armed else "FC reports disarmed"))
            # Betaflight latches ARM_SWITCH if ARM is asserted while any other flag is up
            # (e.g. CALIB for ~1 s after boot, RXLOSS until RC flows): wait for none
            blocking = tuple(self._fc.arming_disable_names)
            out.append(PreflightCheck("fc_arming_allowed", not blocking,
                                      "arming disabled by: " + ", ".join(blocking) if blocking
                                      else "FC reports no arming-disable flags"))
        out.append(PreflightCheck("controller", self.controller_failed is None,
                                  "outer loop ready" if self.controller_failed is None
                                  else f"controller fault: {self.controller_failed}"))
        thr = None if self._fc is None else self._fc.throttle_us
        if thr is None:
            out.append(PreflightCheck("throttle_low", True, "no RC read-back; commanded throttle is minimum"))
        elif thr <= lim.throttle_low_us:
            out.append(PreflightCheck("throttle_low", True, f"throttle {thr:.0f} µs <= {lim.throttle_low_us:.0f} µs"))
        else:
            out.append(PreflightCheck("throttle_low", False, f"throttle {thr:.0f} µs > {lim.throttle_low_us:.0f} µs"))
        return out

    def preflight_ok(self, now_s: float | None = None) -> bool:
        """Whether every preflight check passes."""
        return all(c.ok for c in self.preflight_report(now_s))

    @property
    def last_pose(self) -> Pose | None:
        """The last accepted pose sample."""
        return self._last_pose

    # ----------------------------------------------------------------- internals

    def _time_or_clock(self) -> float:
        if math.isfinite(self._now):
            return self._now
        try:
            t = float(self.clock())
            return t if math.isfinite(t) else 0.0
        except Exception:  # noqa: BLE001
            return 0.0

    def _note(self, t: float, kind: str, msg: str) -> None:
        self.notes.append((t, kind, msg))
        self.note_count += 1

    def _transition(self, t: float, to: FlightState, reason: str) -> None:
        frm = self.state
        if to is frm:
            return
        self.events.append(SafetyEvent(t, frm, to, reason))
        self.state = to
        self._state_t = t
        self._transition_reason = reason
        if to is FlightState.FLYING:
            self._est_run = 0           # the fly loop starts a fresh outer loop on entering FLYING
        if to in (FlightState.HOLD, FlightState.DESCEND) and frm not in (FlightState.HOLD, FlightState.DESCEND):
            self._start_hold(t)
        if to is FlightState.DESCEND:
            self._start_descent(t)

    def _internal_error(self, exc: Exception, now_s: Any = None) -> SafetyDecision:
        """The answer to an exception inside the supervisor: descend in the air (idle on
        the ground); still failing after ``max_descent_s``, disarm."""
        t = self._time_or_clock()
        try:
            given = float(now_s)
            if math.isfinite(given) and given >= t:
                t = self._now = given
        except (TypeError, ValueError):
            pass
        msg = f"internal error in the supervisor: {type(exc).__name__}: {exc}"
        self.internal_errors += 1
        self.last_internal_error = msg
        self.last_internal_traceback = traceback.format_exc()
        lim = self.limits
        try:
            self._note(t, "error", msg)
            if self._failing_since is None:
                self._failing_since = t
            if self.state in _AIRBORNE and t - self._failing_since > lim.max_descent_s:
                self._transition(t, FlightState.DISARMED, f"supervisor failing for {t - self._failing_since:.1f} s "
                                                          f"(> max_descent_s): {msg}")
            elif self.state in (FlightState.FLYING, FlightState.HOLD):
                self._transition(t, FlightState.DESCEND, msg)
            elif self.state in (FlightState.PREFLIGHT, FlightState.ARMING):
                self._transition(t, FlightState.DISARMED, msg)
        except Exception:  # noqa: BLE001
            pass
        if self.state in _AIRBORNE:
            # open loop, from nothing but a limit: a slow sink at 90 % of hover thrust,
            # levelling at the setpoint rate from the last setpoint sent
            roll = pitch = 0.0
            try:
                roll, pitch = self._rate_limited(t, 0.0, 0.0)
                c = math.cos(roll) * math.cos(pitch)
                thrust = min(0.9 * lim.hover_thrust_n / c, 2.0 * lim.hover_thrust_n)
                if not (math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(thrust)):
                    raise ValueError("non-finite")
            except Exception:  # noqa: BLE001 - the last resort must not fail
                roll = pitch = 0.0
                thrust = 0.9 * lim.hover_thrust_n
            dec = SafetyDecision(self.state, True, False, AttitudeSetpoint(roll, pitch, 0.0, thrust), msg)
        else:
            dec = SafetyDecision(self.state, False, False, IDLE_SETPOINT, msg)
        self._last_decision = dec
        self._own_att = (dec.override.roll_rad, dec.override.pitch_rad)
        # _update may never get as far as taking the setpoint sent: ramp on from this one
        self._sent_att, self._sent_t = self._own_att, t
        return dec

    def _clean_time(self, now_s: Any) -> float:
        try:
            t = float(now_s)
        except (TypeError, ValueError):
            t = math.nan
        if not math.isfinite(t) or t < self._now:
            good = self._now if math.isfinite(self._now) else self._time_or_clock()
            self._note(good, "input", f"bad or decreasing time {now_s!r}; using {good:.6f}")
            t = good
        return t

    @staticmethod
    def _command(cmd: Any) -> OperatorCommand | None:
        if cmd is None:
            return None
        if isinstance(cmd, OperatorCommand):
            return cmd
        try:
            return OperatorCommand(str(cmd).strip().lower())
        except ValueError:
            return None

    def _coerce_fc(self, s: Any, t: float) -> FcStatus | None:
        if s is None:
            return None
        if isinstance(s, FcStatus):
            return s
        armed = getattr(s, "armed", None)
        if isinstance(armed, bool):
            return FcStatus.from_msp(s, t)
        return None

    def _update(self, now_s, pose, fc_status, link_ok, operator_cmd, estimate=None,
                last_setpoint=None) -> SafetyDecision:
        t = self._clean_time(now_s)
        self._take_sent(last_setpoint, estimate)
        self._now = t
        if self._state_t is None:
            self._state_t = t
        lim = self.limits
        self._transition_reason = None

        # --- inputs
        if link_ok is True:
            self._last_link_ok_t = t
        elif link_ok is not False:
            self._note(t, "input", f"link_ok = {link_ok!r} is not a bool; treated as False")
        fc = self._coerce_fc(fc_status, t)
        if fc is not None:
            self._fc = fc
            self._fc_t = t if fc.t_s is None or not math.isfinite(fc.t_s) or fc.t_s > t else fc.t_s
        elif fc_status is not None:
            self._note(t, "input", f"unusable fc_status {type(fc_status).__name__}; ignored")
        fresh = self._take_pose(t, pose)
        self._advance_estimate(t, fresh, self._take_estimate(t, estimate))
        cmd = self._command(operator_cmd)
        if operator_cmd is not None and cmd is None:
            self._note(t, "command", f"unknown operator command {operator_cmd!r}; ignored")

        link_down_s = (t - self._last_link_ok_t) if self._last_link_ok_t is not None else math.inf
        pose_age = t - self._last_pose_t
        st = self.state

        # --- kill first, from anywhere but the terminal states
        if self._pending_kill is not None or cmd is OperatorCommand.KILL:
            reason = self._pending_kill or "operator kill"
            self._pending_kill = None
            if st not in _TERMINAL:
                self._transition(t, FlightState.KILLED, reason)
            elif st is FlightState.DISARMED:
                self._note(t, "command", "kill while DISARMED: already disarmed")
            return self._decide(t, fresh)

        if st is FlightState.PREFLIGHT:
            if cmd is OperatorCommand.LAND:
                self._transition(t, FlightState.DISARMED, "land commanded before arming: session ended")
            elif cmd is OperatorCommand.ARM:
                report = self.preflight_report(t)
                failed = [c for c in report if not c.ok]
                if failed:
                    self._note(t, "command", "arm refused: " + "; ".join(f"{c.name}: {c.reason}" for c in failed))
                else:
                    self._transition(t, FlightState.ARMING, "operator arm; preflight passed (" +
                                     "; ".join(f"{c.name}: {c.reason}" for c in report) + ")")
        elif st is FlightState.ARMING:
            waited = t - self._state_t
            thr = None if self._fc is None else self._fc.throttle_us
            if cmd is OperatorCommand.LAND:
                self._transition(t, FlightState.DISARMED, "land commanded while arming: arming aborted")
            elif self.controller_failed is not None:
                self._transition(t, FlightState.DISARMED, f"controller fault while arming ({self.controller_failed})")
            elif link_down_s > lim.link_timeout_s:
                self._transition(t, FlightState.DISARMED, f"FC link down {link_down_s:.2f} s while arming")
            elif thr is not None and thr > lim.throttle_low_us:
                self._transition(t, FlightState.DISARMED, f"throttle {thr:.0f} µs high while arming")
            elif pose_age > lim.pose_timeout_s:
                self._transition(t, FlightState.DISARMED, f"pose lost {pose_age * 1e3:.0f} ms while arming")
            elif fresh is not None and self._breach(fresh) is not None:
                self._transition(t, FlightState.DISARMED, f"{self._breach(fresh)} while arming")
            elif self._fc is not None and self._fc.armed and self._fc_t >= self._state_t:
                self._transition(t, FlightState.FLYING, f"FC reports armed after {waited:.2f} s")
            elif waited > lim.arm_timeout_s:
                why = ""
                if self._fc is not None and self._fc.arming_disable_names:
                    why = "; arming disabled by: " + ", ".join(self._fc.arming_disable_names)
                self._transition(t, FlightState.DISARMED,
                                 f"FC did not report armed within {lim.arm_timeout_s:.2f} s{why}")
        elif st in _AIRBORNE:
            self._airborne(t, st, cmd, fresh, link_down_s, pose_age)
        return self._decide(t, fresh)

    def _airborne(self, t, st, cmd, fresh, link_down_s, pose_age) -> None:
        lim = self.limits
        if link_down_s > lim.link_timeout_s:
            self._transition(t, FlightState.DISARMED, f"FC link down {link_down_s:.2f} s "
                                                      f"(> {lim.link_timeout_s:.2f} s); FC failsafe in charge")
            return
        if self._fc is not None and not self._fc.armed and self._fc_t > self._state_t_armed():
            self._transition(t, FlightState.DISARMED, "FC reports disarmed (its failsafe or the pilot)")
            return
        if fresh is not None:
            why = self._breach(fresh)
            if why is not None:
                if lim.breach_action == "disarm":
                    self._transition(t, FlightState.DISARMED, f"{why}: disarm (breach_action)")
                    return
                if st is not FlightState.DESCEND:
                    self._transition(t, FlightState.DESCEND, f"{why}: descend (breach_action)")
                    return
        if st is FlightState.FLYING:
            if cmd is OperatorCommand.LAND:
                self._transition(t, FlightState.DESCEND, "operator land")
            elif self.controller_failed is not None:
                self._transition(t, FlightState.HOLD, f"controller out of command ({self.controller_failed}): "
                                                      "hold at hover thrust, then descend")
            elif pose_age > lim.pose_timeout_s:
                self._transition(t, FlightState.HOLD, f"pose lost {pose_age * 1e3:.0f} ms "
                                                      f"(> {lim.pose_timeout_s * 1e3:.0f} ms): brake, then hold level "
                                                      "at hover thrust")
        elif st is FlightState.HOLD:
            held = t - self._state_t
            if cmd is OperatorCommand.LAND:
                self._transition(t, FlightState.DESCEND, "operator land")
            elif self.controller_failed is not None:
                if held >= lim.hold_duration_s:
                    self._transition(t, FlightState.DESCEND, f"controller out of command "
                                                             f"({self.controller_failed}): descend")
            elif fresh is not None and self._good_run >= lim.pose_back_samples:
                if lim.resume_on_pose_back:
                    self._transition(t, FlightState.FLYING, f"pose back after {held:.2f} s in hold")
                else:
                    self._transition(t, FlightState.DESCEND, f"pose back after {held:.2f} s in hold; "
                                                             "resume disabled: descend")
            elif held >= lim.hold_duration_s:
                self._transition(t, FlightState.DESCEND, f"pose still lost after {held:.2f} s in hold")
        elif st is FlightState.DESCEND:
            d = self._descent
            elapsed = t - d["t0"]
            if fresh is not None and fresh.position_m[2] <= lim.landed_height_m:
                self._transition(t, FlightState.DISARMED, f"landed: z = {fresh.position_m[2]:.3f} m "
                                                          f"<= {lim.landed_height_m:.3f} m")
            elif elapsed >= d["t_end"]:
                self._transition(t, FlightState.DISARMED, f"descent time over ({elapsed:.2f} s)")

    def _state_t_armed(self) -> float:
        """Time the drone was confirmed armed (the ARMING → FLYING transition)."""
        for e in reversed(self.events):
            if e.from_state is FlightState.ARMING and e.to_state is FlightState.FLYING:
                return e.t_s
        return -math.inf

    # --- pose handling

    def _take_pose(self, t: float, pose: Any) -> Pose | None:
        """Validate one sample; returns it when accepted, else None (counted as missing).

        Checks in order: shape and finiteness; ordering (frame counter, source
        timestamp); staleness; a frozen stream (in the air); then the jump test against
        the last accepted sample, or after a loss the gate around the prediction.
        """
        lim = self.limits
        if t - self._last_pose_t > lim.pose_timeout_s:
            self._good_run = 0          # the stream was interrupted: start counting again
        if pose is None:
            self.pose_status = PoseStatus.NONE
            self.missing_samples += 1
            return None
        status, why, p, e = self._screen(t, pose)
        if status is PoseStatus.ACCEPTED and self._last_pose is not None:
            status, why = self._continuity(t, pose, p, e)
        if status is not PoseStatus.ACCEPTED:
            self.pose_status = status
            self.rejected_samples += 1
            self.rejected_by_status[status] = self.rejected_by_status.get(status, 0) + 1
            self.missing_samples += 1
            self._good_run = 0
            self._note(t, "pose", f"sample rejected ({status.name.lower()}): {why}")
            return None
        self.pose_status = PoseStatus.ACCEPTED
        self._jump_run.clear()
        frame = getattr(pose, "frame", None)
        source_t = getattr(pose, "source_time_s", None)
        t_recv = getattr(pose, "t_s", t)
        clean = Pose(t_s=t_recv if isinstance(t_recv, float) and math.isfinite(t_recv) else t, position_m=p,
                     euler_rad=e, frame=frame, source_time_s=source_t)
        self._prev_pose, self._prev_pose_t = self._last_pose, self._last_pose_t
        self._last_pose, self._last_pose_t = clean, t
        self._history.append((t, p))
        self._good_run += 1
        return clean

    def _screen(self, t: float, pose: Any) -> tuple:
        """Shape, ordering, staleness and frozen-stream checks: (status, why, p, e)."""
        lim = self.limits
        try:
            p = tuple(float(v) for v in pose.position_m)
            e = tuple(float(v) for v in pose.euler_rad)
        except Exception as exc:  # noqa: BLE001
            return PoseStatus.MALFORMED, f"{type(exc).__name__}: {exc}", None, None
        if len(p) != 3 or len(e) != 3:
            return PoseStatus.MALFORMED, f"{len(p)} position and {len(e)} angle values", p, e
        if not all(math.isfinite(v) for v in p + e):
            return PoseStatus.MALFORMED, f"non-finite value (position {p}, angles {e})", p, e
        why = self._ordering(getattr(pose, "frame", None), getattr(pose, "source_time_s", None))
        if why is not None:
            return PoseStatus.REPEATED, why, p, e
        why = self._staleness(t, getattr(pose, "t_s", None), getattr(pose, "source_time_s", None))
        if why is not None:
            return PoseStatus.STALE, why, p, e
        values = p + e
        if values == self._same_values:
            self._same_run += 1
        else:
            if self._same_values is not None and self.state is FlightState.PREFLIGHT:
                self._source_noisy = True
            self._same_values, self._same_run = values, 1
        if self._same_run >= lim.frozen_samples and self._frozen_matters(p):
            return PoseStatus.FROZEN, f"{self._same_run} bit-identical samples in a row (stream frozen)", p, e
        return PoseStatus.ACCEPTED, None, p, e

    def _frozen_matters(self, p: tuple) -> bool:
        """Identical samples are a frozen stream in the air, and also on the ground once
        the source showed noise before arming (a noiseless simulator resting on the
        ground legitimately repeats itself)."""
        if self.state not in _AIRBORNE:
            return False
        return self._source_noisy or p[2] > self.limits.landed_height_m

    def _ordering(self, frame: Any, source_t: Any) -> str | None:
        """A sample must be newer than the last one received (counter and timestamp)."""
        why = None
        if isinstance(frame, int) and not isinstance(frame, bool):
            last = self._seen_frame
            if last is not None:
                back = last - frame
                if back == 0:
                    why = f"frame counter {frame} repeated"
                elif 0 < back < 2 ** 31:     # a u32 counter wrapping moves back by more
                    why = f"frame counter {frame} older than {last}"
            self._seen_frame = frame
        if isinstance(source_t, (int, float)) and not isinstance(source_t, bool) and math.isfinite(source_t):
            last_t = self._seen_source_t
            if why is None and last_t is not None and source_t <= last_t:
                why = f"source timestamp {source_t:.6f} s not after {last_t:.6f} s"
            if last_t is not None and source_t < last_t:
                self._lag_floor = None       # the sender's clock went back: learn its offset again
            self._seen_source_t = source_t
        return why

    def _staleness(self, t: float, t_recv: Any, source_t: Any) -> str | None:
        lim = self.limits
        if not (isinstance(t_recv, (int, float)) and math.isfinite(t_recv)):
            return None
        held = t - t_recv
        if held > lim.pose_timeout_s:
            return f"received {held * 1e3:.0f} ms before use (> {lim.pose_timeout_s * 1e3:.0f} ms)"
        if not (isinstance(source_t, (int, float)) and not isinstance(source_t, bool) and math.isfinite(source_t)):
            return None
        lag = t_recv - source_t
        floor = self._lag_floor
        if floor is not None:
            floor += 1e-3 * max(0.0, t - self._lag_floor_t)   # forgets at 1 ms/s (clock drift)
        if floor is None or lag < floor:
            floor = lag
        self._lag_floor, self._lag_floor_t = floor, t
        if lag - floor > lim.pose_max_lag_s:
            return (f"{(lag - floor) * 1e3:.0f} ms later than the stream's latency floor "
                    f"(> {lim.pose_max_lag_s * 1e3:.0f} ms)")
        return None

    def _continuity(self, t: float, pose: Any, p: tuple, e: tuple) -> tuple:
        """Jump test (tracking) or prediction gate (after a loss); ground-only re-anchoring."""
        lim = self.limits
        gap = t - self._last_pose_t
        if gap <= lim.pose_timeout_s:
            why, status = self._jump(self._last_pose, p, e, gap), PoseStatus.JUMP
        else:
            why, status = self._unpredicted(p, e, gap), PoseStatus.UNPREDICTED
        if why is None:
            return PoseStatus.ACCEPTED, None
        run = self._jump_run
        if run and self._jump(run[-1], p, e, 0.0) is None:
            run.append(pose)
        else:
            run[:] = [pose]
        if self.state in (FlightState.PREFLIGHT, FlightState.ARMING):
            if len(run) >= lim.jump_reanchor_samples:
                self._note(t, "pose", f"re-anchored on the ground after {len(run)} consistent samples ({why})")
                run.clear()
                self._history.clear()
                return PoseStatus.ACCEPTED, None
        elif len(run) == lim.jump_reanchor_samples:
            why += f"; {len(run)} consistent samples agree with each other: not re-anchored in the air"
        return status, why

    def _velocity(self) -> tuple:
        """Velocity from the accepted samples of the last 0.1 s (zero with too few)."""
        hist = self._history
        if len(hist) < 2:
            return (0.0, 0.0, 0.0)
        t1, p1 = hist[-1]
        t0, p0 = hist[0]
        for tk, pk in reversed(hist):
            if t1 - tk > 0.1:
                break
            t0, p0 = tk, pk
        dt = t1 - t0
        if dt < 0.02:
            return (0.0, 0.0, 0.0)
        return tuple((b - a) / dt for a, b in zip(p0, p1))

    def _unpredicted(self, p: tuple, e: tuple, gap: float) -> str | None:
        lim = self.limits
        v = self._velocity()
        pred = tuple(a + vk * gap for a, vk in zip(self._last_pose.position_m, v))
        gate = min(lim.reacquire_max_m, lim.max_jump_m + 0.5 * lim.reacquire_accel_mps2 * gap * gap)
        miss = math.dist(pred, p)
        if miss > gate:
            return (f"{miss:.3f} m from the position predicted after {gap * 1e3:.0f} ms without pose "
                    f"(gate {gate:.3f} m)")
        return self._jump(self._last_pose, pred, e, lim.pose_timeout_s, angles_only=True)

    def _jump(self, ref: Pose, p, e, dt: float, angles_only: bool = False) -> str | None:
        lim = self.limits
        dt = max(dt, 1.0 / lim.pose_rate_hz)
        if not angles_only:
            dp = math.dist(ref.position_m, p)
            allowed = lim.max_jump_m + lim.max_speed_mps * dt
            if dp > allowed:
                return f"position jump {dp:.3f} m in {dt * 1e3:.0f} ms > {allowed:.3f} m"
        da = max(abs(_wrap(a - b)) for a, b in zip(e, ref.euler_rad))
        allowed = lim.max_jump_rad + lim.max_rate_rad_s * dt
        if da > allowed:
            return f"angle jump {da:.3f} rad in {dt * 1e3:.0f} ms > {allowed:.3f} rad"
        return None

    @staticmethod
    def _tilt(pose: Pose) -> float:
        _, th, ph = pose.euler_rad
        c = max(-1.0, min(1.0, math.cos(th) * math.cos(ph)))
        return math.acos(c)

    def _breach(self, pose: Pose) -> str | None:
        lim = self.limits
        for i, axis in enumerate("xyz"):
            v = pose.position_m[i]
            if not (lim.geofence_min_m[i] <= v <= lim.geofence_max_m[i]):
                return (f"geofence breach: {axis} = {v:.3f} m outside "
                        f"[{lim.geofence_min_m[i]:.3f}, {lim.geofence_max_m[i]:.3f}] m")
        tilt = self._tilt(pose)
        if tilt > lim.tilt_limit_rad:
            return f"tilt breach: {math.degrees(tilt):.1f}° > {math.degrees(lim.tilt_limit_rad):.1f}°"
        return None

    # --- descent

    def _start_descent(self, t: float) -> None:
        lim = self.limits
        z0 = self._last_pose.position_m[2] if self._last_pose is not None else lim.geofence_max_m[2]
        z0 = min(max(z0, lim.landed_height_m), lim.geofence_max_m[2])
        t_acc = lim.descent_rate_mps / lim.descent_accel_mps2
        # distance covered while accelerating: ½ v t_acc; the rest at constant v
        d = max(0.0, z0 - lim.landed_height_m)
        t_coast = max(0.0, (d - 0.5 * lim.descent_rate_mps * t_acc) / lim.descent_rate_mps)
        t_land = t_acc + t_coast
        self._descent = {"t0": t, "z0": z0, "t_acc": t_acc, "t_land": t_land,
                         "t_end": min(lim.max_descent_s, t_land + lim.spool_down_s)}

    def _vz(self) -> float:
        if self._prev_pose is None or self._last_pose is None:
            return 0.0
        dt = self._last_pose_t - self._prev_pose_t
        if not (dt > 0):
            return 0.0
        return (self._last_pose.position_m[2] - self._prev_pose.position_m[2]) / dt

    def _safe_thrust(self, f: float) -> float:
        hi = 2.0 * self.limits.hover_thrust_n
        return 0.0 if not math.isfinite(f) else min(max(f, 0.0), hi)

    def _descent_thrust(self, t: float) -> float:
        lim, d = self.limits, self._descent
        tau = t - d["t0"]
        hover, m, v = lim.hover_thrust_n, lim.mass_kg, lim.descent_rate_mps
        pose_age = t - self._last_pose_t
        if pose_age <= lim.pose_timeout_s and tau < d["t_land"] + lim.spool_down_s:
            # closed on z around the ramp z0 - v tau (velocity ramps in over t_acc)
            if tau < d["t_acc"]:
                z_ref = d["z0"] - 0.5 * lim.descent_accel_mps2 * tau * tau
                vz_ref = -lim.descent_accel_mps2 * tau
            else:
                z_ref = d["z0"] - 0.5 * v * d["t_acc"] - v * (tau - d["t_acc"])
                vz_ref = -v
            z_ref = max(z_ref, lim.landed_height_m - 0.2)
            e, ed = z_ref - self._last_pose.position_m[2], vz_ref - self._vz()
            return self._safe_thrust(hover + m * (lim.descent_kp * e + lim.descent_kd * ed))
        if tau < d["t_acc"]:
            return self._safe_thrust(hover - m * lim.descent_accel_mps2)
        if tau < d["t_land"]:
            return self._safe_thrust(hover)
        return 0.0

    # --- horizontal estimate

    def velocity_estimate(self) -> tuple[float, float, float]:
        """The best velocity estimate (m/s): horizontally the one HOLD and DESCEND use (the
        observers' while they had samples, predicted while blind, corrected by the samples
        since), vertically the samples' over the last 0.1 s. What a fresh outer loop starts
        from when FLYING resumes (zero would make its first setpoints jump)."""
        vx, vy = self._est_v
        vz = self._velocity()[2]
        out = (float(vx), float(vy), float(vz))
        return out if all(math.isfinite(v) for v in out) else (0.0, 0.0, 0.0)

    def _take_sent(self, last_setpoint: Any, estimate: Any) -> None:
        """Where this iteration's supervisor setpoint ramps from: the setpoint sent the
        iteration before (``last_setpoint``), else the supervisor's own override then,
        else in FLYING the controller's angle references (the estimate), else level."""
        att = None
        if last_setpoint is not None:
            try:
                att = (float(last_setpoint.roll_rad), float(last_setpoint.pitch_rad))
            except (AttributeError, TypeError, ValueError):
                att = None
        dec = self._last_decision
        if att is None and dec is not None and not dec.use_controller:
            att = self._own_att
        if att is None and estimate is not None and estimate is not self._est_obj:
            try:
                att = (float(estimate.phi_ref), float(estimate.theta_ref))
            except (AttributeError, TypeError, ValueError):
                att = None
        if att is None or not all(math.isfinite(x) for x in att):
            att = (0.0, 0.0)
        self._sent_att = att
        self._sent_t = self._now

    def ramped(self, t: float, roll: float, pitch: float) -> tuple[float, float]:
        """(roll, pitch) moved at most ``setpoint_rate_rad_s`` · Δt from the setpoint sent
        the iteration before (the one given to this iteration's :meth:`update`): the fly
        loop passes the controller's first setpoints through it when FLYING resumes after
        a HOLD, until they meet. Non-finite input: the last setpoint sent."""
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            return self._sent_att
        return self._rate_limited(t, roll, pitch)

    def _rate_limited(self, t: float, roll: float, pitch: float) -> tuple[float, float]:
        """(roll, pitch) moved at most ``setpoint_rate_rad_s`` · Δt from the last one sent
        (Δt since the iteration it was sent in, at most 50 ms: a stalled loop does not
        earn a jump)."""
        dt = t - self._sent_t
        dt = 0.05 if not math.isfinite(dt) else min(max(dt, 0.0), 0.05)
        step = self.limits.setpoint_rate_rad_s * dt
        r0, p0 = self._sent_att
        return (r0 + min(max(roll - r0, -step), step), p0 + min(max(pitch - p0, -step), step))

    def _take_estimate(self, t: float, estimate: Any) -> dict | None:
        """The outer loop's output of the previous iteration, when it is a new one with
        finite values (else None)."""
        if estimate is None or estimate is self._est_obj:
            return None
        self._est_obj = estimate
        try:
            est = {"pos": tuple(float(v) for v in estimate.pos_hat[:2]),
                   "vel": tuple(float(v) for v in estimate.vel_hat[:2]),
                   "xi": tuple(float(v) for v in estimate.xi_hat[:2]),
                   "u": tuple(float(v) for v in estimate.u[:2])}
        except Exception as exc:  # noqa: BLE001 - an input, never a crash
            self._note(t, "input", f"unusable outer-loop estimate ({type(exc).__name__}: {exc}); ignored")
            return None
        if not all(len(v) == 2 and all(math.isfinite(x) for x in v) for v in est.values()):
            self._note(t, "input", "non-finite outer-loop estimate; ignored")
            return None
        return est

    def _applied_accel(self, est: dict | None, dt: float) -> tuple[float, float]:
        """Mean horizontal acceleration over the ``dt`` since the previous update.

        Commanded: in FLYING the outer loop's input u (the acceleration its angle
        references ask for), in HOLD / DESCEND (13) of the attitude sent (level thrust:
        u_z = g). The drone's acceleration follows the command through the inner loop's
        lag ``attitude_lag_s`` (first order, exact over the step), run all through the
        flight. The observers' ξ̂ is not used: with the paper's ζ = 4 one observer pole
        sits at 4.5 rad/s and ξ̂ lags the circle's accelerations (measured: starting
        the prediction from u + ξ̂ left 0.09 m/s of velocity error 0.15 s after a loss,
        and a landing 0.27 m beyond the fence; the lag model alone, 0.26 m inside it);
        in a lab without wind ξ̂ is that lag, drag (∝ speed) and noise.
        """
        if self.state not in _AIRBORNE:
            self._est_a = (0.0, 0.0)
            return self._est_a
        if self.state is FlightState.FLYING and est is not None:
            cmd = est["u"]
        else:
            roll, pitch = self._sent_att
            cmd = xy_accel_from_angles(pitch, roll, self._est_psi, G_MPS2)
            if not all(math.isfinite(c) for c in cmd):
                cmd = (0.0, 0.0)
        tau = self.limits.attitude_lag_s
        if tau <= 0 or dt <= 0:
            self._est_a = tuple(cmd)
            return self._est_a
        # a' = (c - a) / tau: a(dt) = c + (a0 - c) e, mean over dt c + (a0 - c) (1 - e) tau / dt
        e = math.exp(-dt / tau)
        m = (1.0 - e) * tau / dt
        a0 = self._est_a
        self._est_a = (cmd[0] + (a0[0] - cmd[0]) * e, cmd[1] + (a0[1] - cmd[1]) * e)
        return cmd[0] + (a0[0] - cmd[0]) * m, cmd[1] + (a0[1] - cmd[1]) * m

    def _advance_estimate(self, t: float, fresh: Pose | None, est: dict | None) -> None:
        """The horizontal position and velocity HOLD and DESCEND work with: the last one
        predicted with the acceleration applied since, then corrected by an accepted
        sample (its position; the observers' velocity once they have had 0.1 s of
        samples, else finite differences of the samples, else the prediction's)."""
        trusted = est is not None and self._prev_accepted   # the outer loop stepped with a sample
        self._est_run = self._est_run + 1 if trusted else 0
        observed = trusted and self._est_run >= 20
        if self._est_p is not None and self._est_t is not None:
            dt = min(max(t - self._est_t, 0.0), 1.0)
            a = self._applied_accel(est, dt)
            p = self._est_p
            v = est["vel"] if observed else self._est_v     # observers: the velocity at the previous update
            self._est_p = (p[0] + v[0] * dt + 0.5 * a[0] * dt * dt, p[1] + v[1] * dt + 0.5 * a[1] * dt * dt)
            self._est_v = (v[0] + a[0] * dt, v[1] + a[1] * dt)
        if fresh is not None:
            self._est_p = (fresh.position_m[0], fresh.position_m[1])
            self._est_psi = fresh.euler_rad[0]
            if not observed and (self._good_run >= 6 or self._est_t is None):
                self._est_v = self._velocity()[:2]
        self._est_t = t if self._est_p is not None else None
        self._prev_accepted = fresh is not None

    # --- horizontal hold

    def _start_hold(self, t: float) -> None:
        """The hold point: where the estimate stops braked at ``brake_accel_mps2``, moved
        inside the geofence (less ``hold_fence_margin_m``)."""
        if self._est_p is None:
            self._hold = None
            return
        lim = self.limits
        (px, py), (vx, vy) = self._est_p, self._est_v
        speed = math.hypot(vx, vy)
        k = speed / (2.0 * lim.brake_accel_mps2)
        stop = (px + vx * k, py + vy * k)
        self._hold = {"t0": t, "p0": tuple(self._inside_fence(stop[i], i) for i in range(2)), "stop": stop}

    def _inside_fence(self, v: float, i: int) -> float:
        lim = self.limits
        lo, hi = lim.geofence_min_m[i] + lim.hold_fence_margin_m, lim.geofence_max_m[i] - lim.hold_fence_margin_m
        if lo > hi:
            return 0.5 * (lim.geofence_min_m[i] + lim.geofence_max_m[i])
        return min(max(v, lo), hi)

    def _hold_accel(self, t: float) -> tuple[float, float]:
        """Horizontal acceleration of HOLD and DESCEND: PD of the estimate to the hold point
        (velocity damping only once blind beyond the prediction horizon), bounded by
        ``brake_accel_mps2``."""
        h, lim = self._hold, self.limits
        if h is None or self._est_p is None:
            return 0.0, 0.0
        p, v = self._est_p, self._est_v
        kp = lim.descent_kp
        if t - self._last_pose_t > lim.pose_timeout_s + lim.prediction_horizon_s:
            kp = 0.0      # the predicted position drifts: keep only the brake on the predicted velocity
        a = [kp * (h["p0"][i] - p[i]) - lim.descent_kd * v[i] for i in range(2)]
        norm = math.hypot(a[0], a[1])
        if not math.isfinite(norm):
            return 0.0, 0.0
        bound = min(max(lim.brake_accel_mps2, self._fence_brake(p, v)),
                    G_MPS2 * math.tan(min(lim.hold_tilt_max_rad, lim.tilt_limit_rad)))
        if norm > bound:
            a = [ak * bound / norm for ak in a]
        return a[0], a[1]

    def _fence_brake(self, p: tuple, v: tuple) -> float:
        """Deceleration that stops the estimate before the geofence less half the margin
        (x, y), for the axes heading out; 0 when none is."""
        lim = self.limits
        need = [0.0, 0.0]
        for i in range(2):
            half = 0.5 * lim.hold_fence_margin_m
            if v[i] > 0:
                d = lim.geofence_max_m[i] - half - p[i]
            elif v[i] < 0:
                d = p[i] - lim.geofence_min_m[i] - half
            else:
                continue
            need[i] = v[i] * v[i] / (2.0 * max(d, 0.05))
        return math.hypot(need[0], need[1])

    def _hold_attitude(self, t: float) -> tuple[float, float]:
        """(roll, pitch) of HOLD and DESCEND (see the module docs), rate-limited from the
        setpoint sent before."""
        ax, ay = self._hold_accel(t)
        theta, phi = angle_references(ax, ay, G_MPS2, self._est_psi)
        if not (math.isfinite(theta) and math.isfinite(phi)):
            theta = phi = 0.0
        return self._rate_limited(t, phi, theta)

    def _hold_setpoint(self, t: float, thrust_n: float) -> AttitudeSetpoint:
        roll, pitch = self._hold_attitude(t)
        tilt_cos = math.cos(roll) * math.cos(pitch)
        return AttitudeSetpoint(roll, pitch, 0.0, self._safe_thrust(thrust_n / tilt_cos if thrust_n > 0 else 0.0))

    # --- output

    def _decide(self, t: float, fresh: Pose | None) -> SafetyDecision:
        st = self.state
        reason = self._transition_reason
        if st is FlightState.FLYING:
            dec = SafetyDecision(st, True, True, None, reason)
        elif st is FlightState.ARMING:
            dec = SafetyDecision(st, True, False, IDLE_SETPOINT, reason)
        elif st is FlightState.HOLD:
            dec = SafetyDecision(st, True, False, self._hold_setpoint(t, self.limits.hover_thrust_n), reason)
        elif st is FlightState.DESCEND:
            dec = SafetyDecision(st, True, False, self._hold_setpoint(t, self._descent_thrust(t)), reason)
        else:
            dec = SafetyDecision(st, False, False, IDLE_SETPOINT, reason)
        self._last_decision = dec
        self._own_att = None if dec.override is None else (dec.override.roll_rad, dec.override.pitch_rad)
        return dec


def limits_from_mapping(values: dict) -> SafetyLimits:
    """A :class:`SafetyLimits` from a mapping of its field names (unknown keys are an error)."""
    names = {f.name for f in dataclasses.fields(SafetyLimits)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown SafetyLimits fields: {', '.join(unknown)}")
    return SafetyLimits(**values)

