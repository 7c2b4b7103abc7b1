"""Plain data passed between the real-time runtime's parts (pose sources, safety
supervisor, controller, setpoint sinks, flight log). Frozen dataclasses; no behaviour.

Conventions: world frame z up, body FLU, Euler ZYX η = (ψ, θ, φ) in radians with positive θ
accelerating +x (EQUATIONS.md eq. (1)); times in seconds on the monotonic clock.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass


@dataclass(frozen=True)
class Pose:
    """One motion-capture sample of the rigid body.

    Attributes
    ----------
    t_s : float
        Monotonic time the sample was received by this process.
    position_m : tuple of 3 float
        (x, y, z) in the world frame.
    euler_rad : tuple of 3 float
        (ψ, θ, φ) = (yaw, pitch, roll), ZYX.
    frame : int or None
        Source frame counter (increasing per source; gaps mean dropped frames), None when
        the source has none. The supervisor rejects a sample whose counter is not newer.
    source_time_s : float or None
        The source's own timestamp (any epoch), None when it gives none. The supervisor
        rejects a sample whose timestamp is not newer, and uses the receive − source
        difference to detect a stream that falls behind.
    """

    t_s: float
    position_m: tuple
    euler_rad: tuple
    frame: int | None = None
    source_time_s: float | None = None


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the outer loop asks of the flight controller's angle-mode inner loop."""

    roll_rad: float
    pitch_rad: float
    yaw_rate_rad_s: float
    thrust_n: float


@dataclass(frozen=True)
class RcFrame:
    """RC channel values in microseconds, Betaflight's default AETR order then AUX1….

    ``channels_us[0:4]`` = roll, pitch, throttle, yaw; ``channels_us[4]`` = AUX1 (ARM),
    ``channels_us[5]`` = AUX2 (ANGLE), further AUX as configured.
    """

    channels_us: tuple


class FlightState(enum.Enum):
    """States of the safety supervisor."""

    PREFLIGHT = "preflight"    # checks running, disarmed, throttle low
    ARMING = "arming"          # ARM asserted, waiting for the FC to report armed
    FLYING = "flying"          # outer loop in command
    HOLD = "hold"              # pose lost: attitude level at hover thrust
    DESCEND = "descend"        # controlled descent (pose lost too long, or commanded land)
    DISARMED = "disarmed"      # motors off; terminal for a session
    KILLED = "killed"          # operator kill / Ctrl-C: immediate disarm; terminal


@dataclass(frozen=True)
class SafetyDecision:
    """What the supervisor allows this iteration.

    Attributes
    ----------
    state : FlightState
    arm : bool
        Whether the ARM channel is asserted.
    use_controller : bool
        True when the outer loop's setpoint is sent; otherwise ``override`` is sent.
    override : AttitudeSetpoint or None
        The supervisor's own setpoint (level hold, descent, idle).
    reason : str or None
        Why the state changed this iteration (None when it did not).
    """

    state: FlightState
    arm: bool
    use_controller: bool
    override: AttitudeSetpoint | None = None
    reason: str | None = None
