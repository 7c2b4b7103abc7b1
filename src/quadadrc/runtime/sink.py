"""Setpoints to a Betaflight flight controller over MSP, never blocking the loop.

:class:`MspSetpointSink` turns an :class:`~quadadrc.runtime.types.AttitudeSetpoint` into
RC microseconds with the shared C stick map (:class:`quadadrc.sticks.StickMap`) and
streams them as ``MSP_SET_RAW_RC`` once per loop iteration; it requests ``MSP_STATUS``,
``MSP_ATTITUDE`` and ``MSP_RC`` round-robin at a lower rate and parses whatever replies
have arrived on each call. Writes go through the transport's bounded drop-oldest queue,
so a stalled port sheds stale setpoints instead of stalling control; reads are
non-blocking. Link health is the age of the newest reply of any kind (Betaflight
acknowledges every ``MSP_SET_RAW_RC`` with an empty reply, so at loop rate).

Modes
-----
``"rx_msp"`` (bench; ``feature RX_MSP``)
    MSP is the receiver: every frame carries AETR + AUX1 (ARM) + AUX2 (ANGLE) (+ further
    AUX at their low value). The sink arms and disarms with AUX1.
``"msp_override"`` (flight; ``msp_override_channels_mask``, MSP OVERRIDE mode)
    The pilot's radio is the receiver, arms and holds the override switch; the sink
    sends only the overridden channels (AETR, mask ``0b1111`` = 15, plus ANGLE with
    ``override_angle``; Betaflight maps MSP channel i to RC channel i) and reads
    from ``MSP_STATUS`` whether the MSP OVERRIDE box is active (``override_active``).
    When frames stop, Betaflight falls back to the pilot's sticks. The sink cannot arm;
    :meth:`MspSetpointSink.send_disarm` sends minimum throttle and
    ``MSP_SET_ARMING_DISABLED`` (which disarms an armed Betaflight).
"""
from __future__ import annotations

import collections
import logging
import time
from dataclasses import dataclass
from typing import Any, Callable, Literal

from quadadrc.msp import commands as msp
from quadadrc.msp.codec import Frame
from quadadrc.msp.transport import MspClient, Transport
from quadadrc.runtime.ratelimit import RateLimitedLog
from quadadrc.runtime.types import AttitudeSetpoint, RcFrame

__all__ = ["MspSetpointSink", "RateLimitedLog", "SinkTelemetry", "SinkStats", "BOX_PERMANENT_ID_MSP_OVERRIDE",
           "SetpointRateCheck", "SetpointRateError"]

log = logging.getLogger(__name__)

#: Betaflight's permanent box id of MSP OVERRIDE (``msp_box.c``).
BOX_PERMANENT_ID_MSP_OVERRIDE = 50

_TELEMETRY_CMDS = (msp.MSP_STATUS, msp.MSP_ATTITUDE, msp.MSP_RC)

#: While the FC is disarmed, its arming-disable flags are printed by Betaflight's own names
#: (``msp.arming_disable_flag_labels``) when the set changes (at most every
#: ``ARMING_REPORT_MIN_INTERVAL_S``) and again every ``ARMING_REPORT_REPEAT_S`` while it holds.
ARMING_REPORT_MIN_INTERVAL_S = 0.5
ARMING_REPORT_REPEAT_S = 5.0

#: Setpoint-rate check (:meth:`MspSetpointSink.check_setpoint_rate`): the roll channel of the
#: idle frames carries a frame counter modulo ``_RATE_CODE_SPAN`` as 1500 ± 32 µs (disarmed,
#: centre sticks: no stick command or motor output can come of it), read back with MSP_RC.
_RATE_CODE_SPAN = 64
#: Refused below this fraction of the sent rate, or when setpoints reach the FC later than
#: ``SETPOINT_LAG_MAX_S`` at the end of the check (a queue that grows: a slow FC on TCP or
#: USB buffers what it cannot handle, so the lag only grows during a flight).
SETPOINT_RATE_MIN_FRACTION = 0.95
SETPOINT_LAG_MAX_S = 0.05
#: Sent frames kept (at most this long, and at most ``_SENT_HISTORY_MAX`` of them) to tell how
#: old the frame is that an ``MSP_RC`` read-back shows (:attr:`SinkTelemetry.setpoint_lag_s`).
SETPOINT_HISTORY_S = 1.0
_SENT_HISTORY_MAX = 1024
#: A read-back's lag is reported when the frames with its sticks span at most this (one
#: run of consecutive frames): the lag is then known to within it.
SETPOINT_LAG_RESOLUTION_S = 0.05


class SetpointRateError(ValueError):
    """The FC applies fewer setpoints per second than the loop sends (the message names
    Betaflight's ``serial_update_rate_hz``)."""


@dataclass(frozen=True)
class SetpointRateCheck:
    """Outcome of :meth:`MspSetpointSink.check_setpoint_rate`.

    Attributes
    ----------
    ok : bool or None
        True: the FC keeps up; False: it does not; None: not measured (see ``reason``).
    sent_hz, applied_hz : float
        Setpoint frames sent per second, and applied per second by the FC (its ``MSP_RC``
        read-back advancing through the frame counter), over the measured window.
    lag_s : float
        Age of the newest applied frame at the last read-back (queueing plus round trip).
    samples : int
        ``MSP_RC`` read-backs used.
    window_s : float
    reason : str
        One line.
    """

    ok: bool | None
    sent_hz: float
    applied_hz: float
    lag_s: float
    samples: int
    window_s: float
    reason: str


@dataclass
class SinkStats:
    """Counters of a sink.

    Attributes
    ----------
    setpoints_sent : int
        ``MSP_SET_RAW_RC`` frames written.
    requests_sent : int
        Telemetry requests written.
    replies : int
        Frames received (any command).
    error_replies : int
        MSP error frames received.
    bad_payloads : int
        Replies whose payload did not decode.
    write_errors : int
        Writes (setpoints, telemetry requests, disarm frames) that raised ``OSError``
        (a closed transport included); the frame is lost, the loop goes on.
    read_errors : int
        Reads / decodes that raised ``OSError`` or ``ValueError``.
    encode_errors : int
        Frames that could not be built (``ValueError`` from the stick map or packer);
        nothing is sent for them.
    readbacks_unmatched : int
        ``MSP_RC`` read-backs whose sticks match no frame sent in the last
        :data:`SETPOINT_HISTORY_S` (older, or not ours: the pilot's radio in
        ``msp_override`` mode with the box off).
    readbacks_ambiguous : int
        ``MSP_RC`` read-backs whose sticks were sent more than once, apart or over longer
        than :data:`SETPOINT_LAG_RESOLUTION_S` (no lag then).
    """

    setpoints_sent: int = 0
    requests_sent: int = 0
    replies: int = 0
    error_replies: int = 0
    bad_payloads: int = 0
    write_errors: int = 0
    read_errors: int = 0
    encode_errors: int = 0
    readbacks_unmatched: int = 0
    readbacks_ambiguous: int = 0


@dataclass
class SinkTelemetry:
    """The newest read-back from the flight controller (None until received).

    Attributes
    ----------
    status : quadadrc.msp.commands.Status or None
    status_t_s : float or None
        When it arrived.
    attitude : quadadrc.msp.commands.Attitude or None
    attitude_t_s : float or None
    rc_us : tuple of int or None
        Channels the FC sees (``MSP_RC``), reordered to AETR (Betaflight replies roll,
        pitch, yaw, throttle).
    rc_t_s : float or None
    setpoint_lag_s : float or None
        How old, when ``rc_us`` arrived, the newest sent frame was whose roll, pitch, yaw
        and throttle it shows: the time a setpoint takes to reach the FC's receiver (the
        queue in front of its serial task) plus the reply's way back. Only when the frames
        of the last :data:`SETPOINT_HISTORY_S` that had those sticks are one run spanning
        at most :data:`SETPOINT_LAG_RESOLUTION_S` (in flight mostly; on the ground or
        with a held stick, None: which one the FC holds cannot be told); None too when
        none had them.
    last_reply_t_s : float or None
        Newest reply of any kind.
    """

    status: msp.Status | None = None
    status_t_s: float | None = None
    attitude: msp.Attitude | None = None
    attitude_t_s: float | None = None
    rc_us: tuple | None = None
    rc_t_s: float | None = None
    setpoint_lag_s: float | None = None
    last_reply_t_s: float | None = None


class MspSetpointSink:
    """Streams setpoints as ``MSP_SET_RAW_RC`` and reads telemetry back, non-blocking.

    Parameters
    ----------
    client : MspClient or Transport
        The MSP link (a Transport is wrapped in a new :class:`MspClient`).
    stick_map : quadadrc.sticks.StickMap
        The shared stick map (same calibration as the simulator and the FC's rates).
    mode : {"rx_msp", "msp_override"}
        See the module docstring.
    channel_count : int, optional
        Channels per frame in ``rx_msp`` mode (≥ 6: AETR, AUX1 ARM, AUX2 ANGLE, …).
    arm_us, disarm_us : int, optional
        AUX1 values for ARM on / off (Betaflight ``aux`` range must contain ``arm_us``
        and exclude ``disarm_us``).
    angle_us : int, optional
        AUX2 value that holds ANGLE mode on.
    aux_low_us : int, optional
        Value of further AUX channels.
    arm_channel, angle_channel : int, optional
        Channel indices of ARM and ANGLE (default 4 = AUX1, 5 = AUX2).
    override_angle : bool, optional
        In ``msp_override`` mode also send ANGLE on (frame up to ``angle_channel``; the
        override mask must include it); default: AETR only.
    telemetry_rate_hz : float, optional
        Rate of telemetry requests (one command per request, round-robin STATUS,
        ATTITUDE, RC; 0 disables).
    link_timeout_s : float, optional
        Reply age beyond which :meth:`link_ok` is False; also how long an I/O error
        keeps it False.
    clock : callable, optional
        Monotonic clock (injectable).
    max_payload_bytes : int, optional
        Largest reply payload the MSP decoder waits for (LAB.toml ``fc.max_payload_bytes``;
        default :data:`quadadrc.msp.codec.DEFAULT_MAX_PAYLOAD_BYTES`, 320). With an
        :class:`MspClient` given, it is applied to the client's decoder.

    Notes
    -----
    :meth:`send`, :meth:`service`, :meth:`poll` and :meth:`send_disarm` never raise
    ``OSError`` (a closed transport included) or ``ValueError``: each is counted in
    :attr:`stats` (``write_errors``, ``read_errors``, ``encode_errors``), logged at most
    once a second per kind, and makes :meth:`link_ok` False for ``link_timeout_s``.
    """

    def __init__(self, client: MspClient | Transport, stick_map: Any, *,
                 mode: Literal["rx_msp", "msp_override"] = "rx_msp", channel_count: int = 8,
                 arm_us: int = 2000, disarm_us: int = 1000, angle_us: int = 2000, aux_low_us: int = 1000,
                 arm_channel: int = 4, angle_channel: int = 5, override_angle: bool = False,
                 telemetry_rate_hz: float = 30.0,
                 link_timeout_s: float = 0.2, clock: Callable[[], float] = time.monotonic,
                 max_payload_bytes: int | None = None):
        if mode not in ("rx_msp", "msp_override"):
            raise ValueError(f"mode must be 'rx_msp' or 'msp_override', got {mode!r}")
        if mode == "rx_msp" and not 6 <= channel_count <= msp.MAX_RC_CHANNELS:
            raise ValueError(f"channel_count must be 6..{msp.MAX_RC_CHANNELS} in rx_msp mode, got {channel_count}")
        if arm_channel == angle_channel or min(arm_channel, angle_channel) < 4 or \
                max(arm_channel, angle_channel) >= msp.MAX_RC_CHANNELS:
            raise ValueError(f"arm_channel {arm_channel} and angle_channel {angle_channel} must differ and be "
                             f"AUX channels (index 4..{msp.MAX_RC_CHANNELS - 1})")
        if mode == "rx_msp" and max(arm_channel, angle_channel) >= channel_count:
            raise ValueError(f"channel_count {channel_count} does not reach the ARM/ANGLE channels")
        if isinstance(client, MspClient):
            if max_payload_bytes is not None:
                client.decoder.max_payload_bytes = max_payload_bytes
            self.client = client
        else:
            self.client = MspClient(client, clock=clock, max_payload_bytes=max_payload_bytes)
        self.sticks = stick_map
        self.mode = mode
        self.channel_count = int(channel_count)
        self.arm_us, self.disarm_us, self.angle_us, self.aux_low_us = arm_us, disarm_us, angle_us, aux_low_us
        self.arm_channel, self.angle_channel = int(arm_channel), int(angle_channel)
        self.override_angle = bool(override_angle)
        self.telemetry_period_s = 1.0 / telemetry_rate_hz if telemetry_rate_hz > 0 else float("inf")
        self.link_timeout_s = float(link_timeout_s)
        self.clock = clock
        self.stats = SinkStats()
        self.telemetry = SinkTelemetry()
        #: Flight-mode bit index of each permanent box id (from MSP_BOXIDS, see :meth:`setup`).
        self.box_index: dict[int, int] = {msp.BOX_PERMANENT_ID_ARM: 0}
        self._next_request_s = -float("inf")
        self._rr = 0
        self.last_frame: RcFrame | None = None
        self.last_sent_t_s: float | None = None
        self._sent_sticks: collections.deque = collections.deque(maxlen=_SENT_HISTORY_MAX)  # (t, AETR)
        self._opened_t_s = clock()
        self._last_io_error_t_s: float | None = None
        #: Rate-limited logger of link and payload errors (one line per second per kind).
        self.log = RateLimitedLog(log, clock)
        self._arming_reported: tuple | None = None
        self._arming_report_t_s = -float("inf")
        self._disarm_sent = False
        for arm in (False, True):  # the fixed channels must be sendable: fail here, not in flight
            try:
                msp.pack_set_raw_rc(self.channels_for(None, arm))
            except ValueError as error:
                raise ValueError(f"MspSetpointSink: ARM/ANGLE/AUX values cannot be sent: {error}") from None

    # ------------------------------------------------------------------ setup

    def setup(self, timeout_s: float = 1.0, *, setpoint_rate_hz: float | None = None) -> dict:
        """Setup-time handshake (blocking, bounded): API version, box ids, arming enabled.

        Reads ``MSP_API_VERSION`` and ``MSP_BOXIDS`` (to find the ANGLE and MSP OVERRIDE
        flight-mode bits) and, in ``rx_msp`` mode, clears an MSP arming block left by a
        previous :meth:`send_disarm` (``MSP_SET_ARMING_DISABLED`` 0). With
        ``setpoint_rate_hz`` (the loop rate), then :meth:`check_setpoint_rate`.

        Returns
        -------
        dict
            ``api_version``, ``box_ids`` and (with ``setpoint_rate_hz``) ``setpoint_rate``
            (:class:`SetpointRateCheck`).

        Raises
        ------
        TimeoutError
            If the flight controller does not answer (the message names the command).
        SetpointRateError
            If the FC cannot apply setpoints at ``setpoint_rate_hz``.
        """
        api = msp.unpack_api_version(self.client.request(msp.MSP_API_VERSION, timeout_s=timeout_s).payload)
        ids = msp.unpack_boxids(self.client.request(msp.MSP_BOXIDS, timeout_s=timeout_s).payload)
        self.box_index = {pid: i for i, pid in enumerate(ids)}
        if self.mode == "rx_msp":
            self.client.request(msp.MSP_SET_ARMING_DISABLED, msp.pack_set_arming_disabled(False),
                                timeout_s=timeout_s)
        self.telemetry.last_reply_t_s = self.clock()
        info = {"api_version": api, "box_ids": ids}
        if setpoint_rate_hz is not None:
            info["setpoint_rate"] = self.check_setpoint_rate(setpoint_rate_hz, timeout_s=timeout_s)
        return info

    def check_setpoint_rate(self, rate_hz: float, *, duration_s: float = 1.0, warmup_s: float = 0.25,
                            timeout_s: float = 1.0, refuse: bool = True) -> SetpointRateCheck:
        """Preflight (blocking, about ``warmup_s + duration_s``): does the FC apply setpoints
        as fast as the loop will send them?

        Sends disarmed idle frames at ``rate_hz`` whose roll channel carries a frame counter
        (1500 ± 32 µs), reads them back with ``MSP_RC`` at ``max(telemetry rate, rate_hz/16)``
        (at least the telemetry load of a flight) and follows the counter. Betaflight
        handles one MSP command per serial task run, at ``serial_update_rate_hz`` (default
        100): below the rate of setpoints plus telemetry it falls behind, and on TCP or USB
        the frames it has not handled wait in a queue that only grows (measured on 4.6 SITL
        at 100 Hz with 200 Hz setpoints: the acknowledgements keep the link green while
        setpoints reach the motors about 140 ms late).

        Refused (``refuse``: :class:`SetpointRateError`) when the applied rate is below
        ``SETPOINT_RATE_MIN_FRACTION`` of the sent one or the newest applied frame is older
        than ``SETPOINT_LAG_MAX_S`` at the end. In ``msp_override`` mode it is measured only
        while the MSP OVERRIDE box is active (otherwise the pilot's radio is the receiver
        and nothing is measured: ``ok`` None, logged as a warning).
        """
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        if self.mode == "msp_override":
            status = msp.unpack_status(self.client.request(msp.MSP_STATUS, timeout_s=timeout_s).payload)
            idx = self.box_index.get(BOX_PERMANENT_ID_MSP_OVERRIDE)
            if idx is None or not status.box_active(idx):
                result = SetpointRateCheck(None, 0.0, 0.0, float("nan"), 0, 0.0,
                                           "setpoint rate not measured: MSP OVERRIDE is not active (the pilot's "
                                           "radio is the receiver); check serial_update_rate_hz yourself")
                log.warning("preflight: %s", result.reason)
                return result
        period = 1.0 / rate_hz
        readback_period = max(period, min(self.telemetry_period_s, 16.0 * period, 0.1))
        base = list(self.channels_for(None, False))
        half = _RATE_CODE_SPAN // 2
        sent = 0                                   # frames written so far (the counter)
        applied: int | None = None                 # unwrapped counter of the newest applied frame
        samples: list[tuple[float, int, int]] = []  # (t, applied counter, frames sent by then)
        t0 = time.monotonic()
        t_end = t0 + warmup_s + duration_s
        next_send, next_read = t0, t0
        while True:
            now = time.monotonic()
            if now >= t_end:
                break
            if now >= next_send:
                base[0] = self.sticks.us_mid - half + sent % _RATE_CODE_SPAN
                if self._write(msp.MSP_SET_RAW_RC, msp.pack_set_raw_rc(base), self.clock()):
                    self.stats.setpoints_sent += 1
                sent += 1
                next_send += period
                if next_send < now - 10 * period:   # this process was descheduled: do not burst
                    next_send = now
            if now >= next_read:
                if self._write(msp.MSP_RC, b"", self.clock()):
                    self.stats.requests_sent += 1
                next_read += readback_period
            try:
                frames = self.client.poll()
            except (OSError, ValueError) as error:
                self.stats.read_errors += 1
                self.log.log(logging.WARNING, "read", "MSP read failed: %r", error)
                frames = []
            t_rx = time.monotonic()
            for f in frames:
                self._handle(f, self.clock())
                if f.cmd != msp.MSP_RC or f.is_error or f.direction != ">" or self.telemetry.rc_us is None:
                    continue
                code = self.telemetry.rc_us[0] - (self.sticks.us_mid - half)
                if not 0 <= code < _RATE_CODE_SPAN or sent == 0:
                    continue                       # not one of ours (yet)
                if applied is None:                # start: the queue is short, so lag < span
                    applied = (sent - 1) - ((sent - 1 - code) % _RATE_CODE_SPAN)
                else:
                    applied += (code - applied) % _RATE_CODE_SPAN
                if t_rx - t0 >= warmup_s:
                    samples.append((t_rx, applied, sent))
            time.sleep(max(0.0, min(next_send, next_read, t_end) - time.monotonic()))
        # leave the FC with a plain idle frame (roll centred)
        self._write(msp.MSP_SET_RAW_RC, msp.pack_set_raw_rc(self.channels_for(None, False)), self.clock())
        result = self._rate_verdict(rate_hz, samples)
        if result.ok is False and refuse:
            raise SetpointRateError(result.reason)
        (log.info if result.ok else log.warning)("preflight: %s", result.reason)
        return result

    @staticmethod
    def _rate_verdict(rate_hz: float, samples: list) -> SetpointRateCheck:
        if len(samples) < 3 or samples[-1][0] - samples[0][0] <= 0:
            return SetpointRateCheck(False, 0.0, 0.0, float("nan"), len(samples), 0.0,
                                     f"preflight: the flight controller did not apply the test setpoints "
                                     f"(MSP_SET_RAW_RC at {rate_hz:g} Hz, roll read back with MSP_RC: "
                                     f"{len(samples)} usable read-backs); is MSP its receiver? If it answers "
                                     f"but is slow, raise Betaflight's serial_update_rate_hz")
        (ta, aa, sa), (tb, ab, sb) = samples[0], samples[-1]
        window = tb - ta
        sent_hz, applied_hz = (sb - sa) / window, (ab - aa) / window
        lag_s = (sb - 1 - ab) / max(sent_hz, 1e-9)
        ok = applied_hz >= SETPOINT_RATE_MIN_FRACTION * sent_hz and lag_s <= SETPOINT_LAG_MAX_S
        what = (f"the flight controller applies {applied_hz:.0f} of the {sent_hz:.0f} setpoints sent per second "
                f"(MSP_SET_RAW_RC read back with MSP_RC over {window:.2f} s; the newest applied one was "
                f"{lag_s * 1e3:.0f} ms old)")
        if ok:
            return SetpointRateCheck(True, sent_hz, applied_hz, lag_s, len(samples), window,
                                     f"setpoint rate: {what}")
        try:
            from quadadrc.runtime.betaflight_cli import serial_update_rate_hz

            fix = (f"set serial_update_rate_hz = {serial_update_rate_hz(rate_hz)} in the Betaflight CLI, then "
                   f"save (`quadadrc betaflight-config` prints it)")
        except Exception:  # noqa: BLE001 - only the advice's number is lost
            fix = "raise serial_update_rate_hz in the Betaflight CLI, then save"
        return SetpointRateCheck(False, sent_hz, applied_hz, lag_s, len(samples), window,
                                 f"preflight refused: {what}, it cannot keep up with the {rate_hz:g} Hz loop. "
                                 f"Betaflight handles one MSP command per serial task run at "
                                 f"serial_update_rate_hz (default 100): {fix}")

    # ---------------------------------------------------------------- sending

    def channels_for(self, setpoint: AttitudeSetpoint | None, arm: bool) -> tuple[int, ...]:
        """The channel values (µs) a frame would carry; no I/O.

        ``setpoint`` None (or ``arm`` False) gives centre sticks and minimum throttle.
        """
        sm = self.sticks
        if setpoint is None or not arm:
            mid = sm.us_mid
            aetr = (mid, mid, sm.us_min, mid)
        else:
            aetr = sm.to_rc(setpoint)
        if self.mode == "msp_override":
            if not self.override_angle:
                return aetr
            # AETR + AUX up to ANGLE; the ARM slot says "off" (ignored unless the
            # override mask wrongly includes it, which then fails safe: no arming)
            ch = [*aetr] + [self.aux_low_us] * (self.angle_channel + 1 - 4)
            ch[self.angle_channel] = self.angle_us
            if self.arm_channel < len(ch):
                ch[self.arm_channel] = self.disarm_us
            return tuple(ch)
        ch = [*aetr] + [self.aux_low_us] * (self.channel_count - 4)
        ch[self.arm_channel] = self.arm_us if arm else self.disarm_us
        ch[self.angle_channel] = self.angle_us
        return tuple(ch)

    def send(self, setpoint: AttitudeSetpoint | None, arm: bool, now_s: float | None = None, *,
             poll: bool = True) -> RcFrame:
        """Map and send one setpoint frame (never blocks); also poll and request telemetry.

        Parameters
        ----------
        setpoint : AttitudeSetpoint or None
            What to fly (None: idle sticks).
        arm : bool
            AUX1 ARM asserted (``rx_msp``; ignored in ``msp_override``).
        now_s : float, optional
            Current time (default: the clock).
        poll : bool, optional
            Also parse the replies that arrived (False when the caller just did).

        Returns
        -------
        RcFrame
            The channels sent (or, if the write failed, meant to be sent). A setpoint
            the stick map or packer rejects (``ValueError``) sends nothing and returns
            the idle frame's channels.
        """
        now = self.clock() if now_s is None else now_s
        try:
            channels = self.channels_for(setpoint, arm)
            payload = msp.pack_set_raw_rc(channels)
        except ValueError as error:
            self.stats.encode_errors += 1
            self.log.log(logging.ERROR, "encode", "MSP_SET_RAW_RC not sent, bad setpoint %r: %s", setpoint, error)
            self.service(now, poll=poll)
            return RcFrame(self.channels_for(None, False))
        frame = RcFrame(channels)
        if self._write(msp.MSP_SET_RAW_RC, payload, now):
            self.stats.setpoints_sent += 1
            self.last_frame, self.last_sent_t_s = frame, now
            self._remember(channels, now)
        self.service(now, poll=poll)
        return frame

    def _remember(self, channels: Any, now: float) -> None:
        """Keep a sent frame's sticks for the read-back lag (bounded in time and count)."""
        sent = self._sent_sticks
        sent.append((now, tuple(channels[:4])))
        while sent and sent[0][0] < now - SETPOINT_HISTORY_S:
            sent.popleft()

    def _setpoint_lag(self, sticks: tuple, now: float) -> float | None:
        """Age of the newest sent frame with these sticks, when the frames that had them
        are one run of consecutive frames spanning at most :data:`SETPOINT_LAG_RESOLUTION_S`
        (the FC holds one of them: the age is known to that much). None when no frame had
        them (counted), or several runs or a longer one did (on the ground, a held stick)."""
        first = last = None
        count = 0
        for k, (t, sent) in enumerate(self._sent_sticks):
            if sent == sticks:
                first = k if first is None else first
                last = k
                count += 1
        if first is None:
            self.stats.readbacks_unmatched += 1
            return None
        t_first, t_last = self._sent_sticks[first][0], self._sent_sticks[last][0]
        if count != last - first + 1 or t_last - t_first > SETPOINT_LAG_RESOLUTION_S:
            self.stats.readbacks_ambiguous += 1
            return None
        return max(0.0, now - t_last)

    def _write(self, cmd: int, payload: bytes, now: float) -> bool:
        """Send one request; an ``OSError``/``ValueError`` is counted, logged and returns False."""
        try:
            self.client.send(cmd, payload)
        except (OSError, ValueError) as error:
            self.stats.write_errors += 1
            self._last_io_error_t_s = now
            self.log.log(logging.WARNING, "write", "MSP write of %s failed: %r", msp.command_name(cmd), error)
            return False
        return True

    def service(self, now_s: float | None = None, *, poll: bool = True) -> int:
        """Parse replies that arrived (unless ``poll`` is False) and send a telemetry
        request when one is due.

        Returns the number of frames parsed.
        """
        now = self.clock() if now_s is None else now_s
        n = self.poll(now) if poll else 0
        if now >= self._next_request_s and self.telemetry_period_s != float("inf"):
            cmd = _TELEMETRY_CMDS[self._rr % len(_TELEMETRY_CMDS)]
            self._rr += 1
            if self._write(cmd, b"", now):
                self.stats.requests_sent += 1
            if self._next_request_s == -float("inf"):
                self._next_request_s = now
            self._next_request_s += self.telemetry_period_s
            if self._next_request_s < now:  # fell behind (stall): re-anchor, do not burst
                self._next_request_s = now + self.telemetry_period_s
        return n

    def poll(self, now_s: float | None = None) -> int:
        """Parse every frame that arrived (non-blocking); returns how many."""
        now = self.clock() if now_s is None else now_s
        try:
            frames = self.client.poll()
        except (OSError, ValueError) as error:
            self.stats.read_errors += 1
            self._last_io_error_t_s = now
            self.log.log(logging.WARNING, "read", "MSP read failed: %r", error)
            return 0
        for f in frames:
            self._handle(f, now)
        return len(frames)

    def _handle(self, f: Frame, now: float) -> None:
        if f.direction not in (">", "!"):
            return
        tel = self.telemetry
        self.stats.replies += 1
        tel.last_reply_t_s = now
        if f.is_error:
            self.stats.error_replies += 1
            return
        try:
            if f.cmd == msp.MSP_STATUS:
                tel.status, tel.status_t_s = msp.unpack_status(f.payload), now
                self._report_arming_flags(tel.status, now)
            elif f.cmd == msp.MSP_STATUS_EX:
                tel.status, tel.status_t_s = msp.unpack_status(f.payload, extended=True), now
                self._report_arming_flags(tel.status, now)
            elif f.cmd == msp.MSP_ATTITUDE:
                tel.attitude, tel.attitude_t_s = msp.unpack_attitude(f.payload), now
            elif f.cmd == msp.MSP_RC:
                # Betaflight reports rcData in its internal order roll, pitch, yaw, throttle
                # (measured on 4.6.0 SITL): back to AETR, the order everything here uses
                ch = msp.unpack_rc(f.payload)
                if len(ch) >= 4:
                    ch = ch[:2] + ch[3:4] + ch[2:3] + ch[4:]
                tel.rc_us, tel.rc_t_s = ch, now
                tel.setpoint_lag_s = self._setpoint_lag(tuple(ch[:4]), now) if len(ch) >= 4 else None
        except ValueError as error:
            self.stats.bad_payloads += 1
            self.log.log(logging.WARNING, "payload", "bad %s payload: %s", msp.command_name(f.cmd), error)

    def _report_arming_flags(self, status: msp.Status, now: float) -> None:
        """While disarmed (and before :meth:`send_disarm`), print what holds arming, by
        Betaflight's own flag names: on a change (rate-limited) and every few seconds."""
        if self._disarm_sent or status.armed or status.arming_disable_flags is None:
            return
        labels = tuple(status.arming_disable_labels())
        since = now - self._arming_report_t_s
        if labels == self._arming_reported:
            if not labels or since < ARMING_REPORT_REPEAT_S:
                return
        elif since < ARMING_REPORT_MIN_INTERVAL_S:
            return
        if labels:
            log.info("FC arming disabled by %s (MSP_STATUS arming-disable flags 0x%08X)",
                     ", ".join(labels), status.arming_disable_flags)
        else:
            log.info("FC reports no arming-disable flags")
        self._arming_reported, self._arming_report_t_s = labels, now

    def send_disarm(self, repeats: int = 3, flush_timeout_s: float = 0.05) -> None:
        """Disarm now: ARM off + minimum throttle frames, then ``MSP_SET_ARMING_DISABLED``.

        The frames are the newest in the transport's queue (so never dropped by it); the
        queue is flushed for at most ``flush_timeout_s`` (the one bounded wait, used on
        exit and Ctrl-C). In ``msp_override`` mode the frames carry minimum throttle on
        the overridden channels and ``MSP_SET_ARMING_DISABLED`` does the disarming.
        """
        self._disarm_sent = True
        channels = self.channels_for(None, False)
        payload = msp.pack_set_raw_rc(channels)
        transport = self.client.transport
        now = self.clock()
        sent = 0
        for _ in range(max(1, repeats)):
            if self._write(msp.MSP_SET_RAW_RC, payload, now):
                self.stats.setpoints_sent += 1
                sent += 1
        self._write(msp.MSP_SET_ARMING_DISABLED, msp.pack_set_arming_disabled(True), now)
        if sent:
            self.last_frame, self.last_sent_t_s = RcFrame(channels), now
            self._remember(channels, now)
        deadline = time.monotonic() + flush_timeout_s
        try:
            while transport.queued_bytes and not transport.closed and time.monotonic() < deadline:
                transport.flush()
                time.sleep(0.0005)
        except (OSError, ValueError) as error:  # the link is gone: nothing more we can do from here
            self.stats.write_errors += 1
            self._last_io_error_t_s = now
            self.log.log(logging.ERROR, "disarm", "could not flush disarm frames: %r", error)

    # -------------------------------------------------------------- telemetry

    def reply_age_s(self, now_s: float | None = None) -> float:
        """Seconds since the newest reply (since construction if none yet)."""
        now = self.clock() if now_s is None else now_s
        last = self.telemetry.last_reply_t_s
        return now - (self._opened_t_s if last is None else last)

    def link_ok(self, now_s: float | None = None) -> bool:
        """Reply age below ``link_timeout_s``, the transport open, and no I/O error in the
        last ``link_timeout_s``."""
        now = self.clock() if now_s is None else now_s
        t = self.client.transport
        if t.closed or t.peer_closed or self.reply_age_s(now) > self.link_timeout_s:
            return False
        error_t = self._last_io_error_t_s
        return error_t is None or now - error_t > self.link_timeout_s

    @property
    def fc_armed(self) -> bool | None:
        """The FC's armed flag from the newest ``MSP_STATUS`` (None: not yet known)."""
        s = self.telemetry.status
        return None if s is None else s.armed

    def box_active(self, permanent_id: int) -> bool | None:
        """Whether a box (by permanent id) is active per the newest status (None: unknown)."""
        s = self.telemetry.status
        idx = self.box_index.get(permanent_id)
        if s is None or idx is None:
            return None
        return s.box_active(idx)

    @property
    def override_active(self) -> bool | None:
        """MSP OVERRIDE active (pilot's switch on), per the newest status; None if unknown."""
        return self.box_active(BOX_PERMANENT_ID_MSP_OVERRIDE)

    @property
    def angle_active(self) -> bool | None:
        """ANGLE mode active, per the newest status; None if unknown."""
        return self.box_active(msp.BOX_PERMANENT_ID_ANGLE)

    def close(self) -> None:
        """Close the link."""
        self.client.close()
