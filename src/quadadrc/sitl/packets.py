"""SITL's UDP packets: the flight-dynamics state in, motor outputs out, RC in; its ports.

Layouts from Betaflight 4.6.0's ``src/platform/SIMULATOR/target/SITL/target.h`` and
``sitl.c``; the conventions measured in ``docs/betaflight-sitl.md``.
"""

from __future__ import annotations

import struct
from typing import Sequence

__all__ = [
    "SITL_UART1_TCP_PORT", "SITL_PWM_RAW_UDP_PORT", "SITL_PWM_UDP_PORT", "SITL_STATE_UDP_PORT",
    "SITL_RC_UDP_PORT", "FDM_PACKET_SIZE", "MOTOR_PACKET_SIZE", "STANDARD_GRAVITY_M_S2",
    "FDM_TIMESTAMP_STEP_S", "pack_fdm_state", "unpack_motor_packet", "pack_rc_packet",
]

SITL_UART1_TCP_PORT = 5761
"""UART1 (MSP and CLI by default) as a TCP server; UARTn listens on 5760 + n when enabled."""
SITL_PWM_RAW_UDP_PORT = 9001
"""SITL sends raw PWM (RealFlight bridge) to 127.0.0.1:9001 (not used here)."""
SITL_PWM_UDP_PORT = 9002
"""SITL sends the 4-float motor packet to 127.0.0.1:9002: bind a UDP socket there."""
SITL_STATE_UDP_PORT = 9003
"""SITL receives the 18-double flight-dynamics state packet on UDP 9003."""
SITL_RC_UDP_PORT = 9004
"""SITL receives RC on UDP 9004; the first valid packet switches its receiver to UDP."""

_FDM_STRUCT = struct.Struct("<18d")
FDM_PACKET_SIZE = _FDM_STRUCT.size  # 144
_MOTOR_STRUCT = struct.Struct("<4f")
MOTOR_PACKET_SIZE = _MOTOR_STRUCT.size  # 16
_RC_CHANNELS = 16
_RC_STRUCT = struct.Struct("<d16H")  # 40 bytes
STANDARD_GRAVITY_M_S2 = 9.80665
FDM_TIMESTAMP_STEP_S = 0.025
"""Timestamp step per state packet that pins SITL's clock to wall time.

SITL rescales its clock by ``Δtimestamp / Δarrival`` of consecutive packets,
but only when ``Δtimestamp < 20 ms``.  Real timestamps make that ratio follow
the arrival jitter, and the firmware clock then runs fast (measured: 56 s of
firmware uptime in 20 s wall on a loaded 2-core machine).  Stamping packet
``n`` with ``n * FDM_TIMESTAMP_STEP_S`` (any step >= 20 ms) never updates the
ratio, which stays 1.0, whatever the real packet rate.
"""




def pack_fdm_state(
    timestamp_s: float,
    gyro_rad_s: Sequence[float] = (0.0, 0.0, 0.0),
    accel_m_s2: Sequence[float] = (0.0, 0.0, -STANDARD_GRAVITY_M_S2),
    quat_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    velocity_m_s: Sequence[float] = (0.0, 0.0, 0.0),
    position_m: Sequence[float] = (0.0, 0.0, 0.0),
    pressure_pa: float = 101325.0,
) -> bytes:
    """Pack SITL's ``fdm_packet`` (UDP 9003): 18 little-endian doubles, 144 bytes.

    Byte offsets: 0 timestamp; 8, 16, 24 gyro; 32, 40, 48 accelerometer;
    56, 64, 72, 80 quaternion w, x, y, z; 88, 96, 104 velocity; 112, 120, 128
    position; 136 pressure.  Values are packed as given; no frame conversion
    happens here.  The conventions Betaflight 4.6.0 SITL expects, measured
    by the experiments in ``docs/betaflight-sitl.md``:

    Parameters
    ----------
    timestamp_s : float
        Must increase (older packets are dropped).  SITL scales its clock by
        the ratio of timestamp steps to arrival steps between packets whose
        timestamps are less than 20 ms apart; pass ``n * FDM_TIMESTAMP_STEP_S``
        for packet ``n`` to keep the firmware on wall time (see
        :data:`FDM_TIMESTAMP_STEP_S`).
    gyro_rad_s : 3 floats
        Body rates in FRD (x forward, y right, z down): roll-right, nose-up,
        nose-right positive, rad/s.  The firmware negates y and z into its own
        forward-left-up sensor frame.
    accel_m_s2 : 3 floats
        ``(-f_x, f_y, f_z)`` where ``f`` is the specific force (what an
        accelerometer measures) in FRD, m/s²; equivalently the negated specific
        force in FLU.  At rest and level: ``(0, 0, -9.80665)``, which the
        firmware negates to +1 g (256 LSB) on its z.  With the SITL build's
        attitude taken straight from the quaternion, only z matters in practice.
    quat_wxyz : 4 floats
        Attitude, the rotation from body FRD to world NED (Hamilton, w first).
        A +10° rotation about x reads as roll +10 (right side down), about y
        as pitch -10 in ``MSP_ATTITUDE`` (nose up; Betaflight's pitch is
        positive nose down), about z as heading +10°.
    velocity_m_s, position_m : 3 floats
        Only read by the virtual GPS, which this build leaves unavailable.
    pressure_pa : float
        Virtual barometer, Pa.

    Returns
    -------
    bytes
        144 bytes.
    """
    values = (float(timestamp_s), *_three(gyro_rad_s, "gyro_rad_s"),
              *_three(accel_m_s2, "accel_m_s2"), *_n(quat_wxyz, 4, "quat_wxyz"),
              *_three(velocity_m_s, "velocity_m_s"), *_three(position_m, "position_m"),
              float(pressure_pa))
    return _FDM_STRUCT.pack(*values)


def _three(v, name):
    return _n(v, 3, name)


def _n(v, n, name):
    out = tuple(float(x) for x in v)
    if len(out) != n:
        raise ValueError(f"{name} needs {n} values, got {len(out)}")
    return out


def unpack_motor_packet(data: bytes) -> tuple[float, float, float, float]:
    """Unpack SITL's motor packet (UDP 9002): 4 little-endian floats, 16 bytes.

    Each value is ``(motor_output_us - 1000) / 1000``: 0.0 disarmed, about
    0.055 armed at idle (``dshot_idle_value`` 550 → 1055 µs), 0.999 at full
    throttle.  One packet is sent per received state packet, no more.

    The order is SITL's remap for the Gazebo/ArduCopter plugin:
    ``(m2, m3, m4, m1)`` in Betaflight QUADX numbering (1 rear-right,
    2 front-right, 3 rear-left, 4 front-left), i.e. front-right, rear-left,
    front-left, rear-right.  Measured: see ``docs/betaflight-sitl.md``.

    Returns
    -------
    tuple of 4 float
        In packet order (not Betaflight order).
    """
    if len(data) != MOTOR_PACKET_SIZE:
        raise ValueError(f"motor packet must be {MOTOR_PACKET_SIZE} bytes, got {len(data)}")
    return _MOTOR_STRUCT.unpack(data)


def pack_rc_packet(timestamp_s: float, channels_us: Sequence[int]) -> bytes:
    """Pack SITL's ``rc_packet`` (UDP 9004): double timestamp then 16 u16 µs, 40 bytes.

    Missing channels are filled with 1500 (sticks) / 1000 (beyond AETR).
    Caution: the first such packet switches SITL's receiver to UDP for the rest
    of the run, so MSP_SET_RAW_RC is then ignored.
    """
    ch = [int(c) for c in channels_us][:_RC_CHANNELS]
    while len(ch) < _RC_CHANNELS:
        ch.append(1500 if len(ch) < 4 else 1000)
    return _RC_STRUCT.pack(float(timestamp_s), *ch)
