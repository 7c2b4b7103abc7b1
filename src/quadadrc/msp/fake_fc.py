"""A fake Betaflight flight controller that serves MSP over any Transport.

It answers the handful of commands the real-time side uses, with Betaflight
4.x payload layouts, and models the arming rules that matter for a runtime
sending ``MSP_SET_RAW_RC`` with ``feature RX_MSP``:

* The RX_MSP stream is *alive* while ``MSP_SET_RAW_RC`` frames keep coming
  less than ``rx_timeout_s`` (200 ms) apart; otherwise ``RX_FAILSAFE`` is set.
* It arms when the ARM channel (AUX1, index 4, by default) is in
  ``arm_range_us``, the throttle channel (index 2, AETR) is below
  ``min_check_us`` and no arming-disable flag is set.
* It disarms when the stream stops for more than ``rx_timeout_s``, the ARM
  channel leaves its range, or ``MSP_SET_ARMING_DISABLED`` disables arming.
* Like Betaflight, the ARM switch must be seen *off* before it can arm: if
  it is on while arming is blocked (``ARM_SWITCH`` flag), or when the stream
  (re)starts (``BAD_RX_RECOVERY``), arming stays disabled until it goes low.

Everything received is recorded with a receive timestamp, so tests can
measure setpoint rates. Run it stepped (call :meth:`FakeFlightController.service`)
or in a background thread (:meth:`FakeFlightController.start` / ``stop``).

Its own input is parsed like Betaflight's: a request announcing more than
``MSP_PORT_INBUF_SIZE`` (192) payload bytes is dropped at its header, and a
partial request pending longer than ``stale_request_s`` is given up, so
noise on the host side cannot make it withhold the setpoints behind it.

A slow flight controller: with ``serial_update_rate_hz`` it handles, like Betaflight,
one request per serial task run at that rate (``msp_serial.c`` processes one command
and breaks); the others wait in its input, so replies and applied setpoints fall behind.

Fault injection (FC to host direction), for tests of the host side:
:meth:`FakeFlightController.inject_bytes` puts raw bytes (line noise, a bogus
header, a truncated frame) on the wire at the next :meth:`service`, before
that call's replies; ``reply_filter`` rewrites (corrupts, truncates, drops)
each encoded reply.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

from quadadrc.msp import commands as msp
from quadadrc.msp.codec import Decoder, Frame, encode_v1, encode_v2
from quadadrc.msp.transport import Transport

__all__ = ["FakeFlightController", "MSP_PORT_INBUF_SIZE", "ReceivedFrame"]

MSP_PORT_INBUF_SIZE = 192
"""Betaflight's request buffer (``msp_serial.h``): longer requests are dropped."""

_DEFAULT_CHANNELS_US = (1500, 1500, 1000, 1500, 1000, 1000, 1000, 1000)


def msp_rc_order(channels_aetr):
    """Channels as Betaflight's ``MSP_RC`` reports them: ``rcData`` in its internal order
    roll, pitch, yaw, throttle, then AUX (not AETR; measured on 4.6.0 SITL,
    docs/betaflight-sitl.md), from AETR channels (default channel map)."""
    c = tuple(channels_aetr)
    return c[:2] + c[3:4] + c[2:3] + c[4:] if len(c) >= 4 else c
_ARM_SWITCH_BIT = len(msp.ARMING_DISABLE_FLAG_NAMES_4_5) - 1
ARMING_DISABLED_ARM_SWITCH = 1 << _ARM_SWITCH_BIT


@dataclasses.dataclass(frozen=True)
class ReceivedFrame:
    """A frame the fake flight controller received.

    Attributes
    ----------
    receive_time_s : float
        Clock reading when the frame was decoded.
    frame : Frame
        The frame.
    """

    receive_time_s: float
    frame: Frame


class FakeFlightController:
    """MSP server emulating the parts of Betaflight 4.5 the runtime needs.

    Parameters
    ----------
    transport : Transport
        Link to the client (e.g. one end of ``os.openpty``, or an accepted
        TCP connection).
    clock : callable, optional
        Monotonic clock in seconds (inject a fake one for stepped tests).
    arm_channel_index : int, optional
        Channel carrying the ARM switch (default 4, AUX1).
    arm_range_us : tuple of int, optional
        Inclusive range in which the ARM switch counts as on.
    throttle_channel_index : int, optional
        Throttle channel (default 2, AETR map).
    min_check_us : int, optional
        Throttle must be below this to arm (Betaflight ``min_check``).
    angle_channel_index : int or None, optional
        Channel for ANGLE mode (default 5, AUX2); None disables it.
    rx_timeout_s : float, optional
        Largest gap between ``MSP_SET_RAW_RC`` frames for the stream to stay alive.
    api_version : tuple of int, optional
        ``(protocol, major, minor)`` for ``MSP_API_VERSION``.
    fc_version : tuple of int, optional
        ``(major, minor, patch)`` for ``MSP_FC_VERSION``.
    stale_request_s : float, optional
        A partial request pending this long (by ``clock``) is given up.
    reply_filter : callable, optional
        ``reply_filter(request, wire_bytes) -> bytes`` rewrites every encoded reply
        before it is written (return ``b""`` to drop it); settable attribute.
    serial_update_rate_hz : float or None, optional
        Betaflight's ``serial_update_rate_hz``: at most one request handled per
        ``1 / serial_update_rate_hz`` of ``clock`` (None: every request at once).

    Attributes
    ----------
    bytes_injected : int
        Bytes written by :meth:`inject_bytes` so far.
    service_errors : int
        Transport errors survived by the background thread.
    """

    #: Permanent box ids reported by MSP_BOXIDS: ARM first (bit 0), then ANGLE.
    BOX_PERMANENT_IDS = (msp.BOX_PERMANENT_ID_ARM, msp.BOX_PERMANENT_ID_ANGLE)
    BOX_NAMES = "ARM;ANGLE;"

    def __init__(
        self,
        transport: Transport,
        clock: Callable[[], float] = time.monotonic,
        *,
        arm_channel_index: int = 4,
        arm_range_us: tuple[int, int] = (1700, 2100),
        throttle_channel_index: int = 2,
        min_check_us: int = 1050,
        angle_channel_index: int | None = 5,
        rx_timeout_s: float = 0.2,
        api_version: tuple[int, int, int] = (0, 1, 46),
        fc_version: tuple[int, int, int] = (4, 5, 1),
        stale_request_s: float = 0.1,
        reply_filter: Callable[[Frame, bytes], bytes] | None = None,
        serial_update_rate_hz: float | None = None,
    ) -> None:
        self.transport = transport
        self.clock = clock
        self.arm_channel_index = arm_channel_index
        self.arm_range_us = arm_range_us
        self.throttle_channel_index = throttle_channel_index
        self.min_check_us = min_check_us
        self.angle_channel_index = angle_channel_index
        self.rx_timeout_s = rx_timeout_s
        self.api_version = api_version
        self.fc_version = fc_version
        self.decoder = Decoder(MSP_PORT_INBUF_SIZE)
        self.stale_request_s = stale_request_s
        self.reply_filter = reply_filter
        self.serial_update_rate_hz = serial_update_rate_hz
        self._pending_requests: list[Frame] = []
        self._next_serial_run_s: float | None = None
        self.bytes_injected = 0
        self.service_errors = 0
        self._injections: list[bytes] = []
        self.received: list[ReceivedFrame] = []
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._channels_us: tuple[int, ...] = ()
        self._last_rc_time_s: float | None = None
        self._stream_alive = False
        self._armed = False
        self._arm_switch_latched = False
        self._bad_rx_recovery_latched = False
        self._msp_arming_disabled = False
        self._attitude = (0.0, 0.0, 0.0)
        self.frames_answered = 0

    # ----------------------------------------------------------- state access

    def set_attitude(self, roll_deg: float, pitch_deg: float, yaw_deg: float) -> None:
        """Set the attitude reported by ``MSP_ATTITUDE``."""
        with self._lock:
            self._attitude = (float(roll_deg), float(pitch_deg), float(yaw_deg))

    @property
    def rc_channels_us(self) -> tuple[int, ...]:
        """Channels of the last ``MSP_SET_RAW_RC`` (empty before the first)."""
        with self._lock:
            return self._channels_us

    @property
    def armed(self) -> bool:
        """Armed state after the last :meth:`service`."""
        with self._lock:
            self._update_arming(self.clock())
            return self._armed

    @property
    def arming_disable_flags(self) -> int:
        """Arming-disable bits as ``MSP_STATUS`` would report them now."""
        with self._lock:
            now = self.clock()
            self._update_arming(now)
            return self._compute_disable_flags(now)

    def inject_bytes(self, data: bytes) -> None:
        """Write ``data`` raw into the FC-to-host stream at the next :meth:`service`.

        The bytes go out in one write before that call's replies, unframed and
        never dropped by the transport queue: line noise, a bogus header
        (``b"$X>\\x00\\x01\\x00\\xff\\xff"``), a truncated frame
        (``encode_v1(...)[:-2]``). Several calls before one service are written in
        order. Thread-safe.
        """
        data = bytes(data)
        with self._lock:
            self._injections.append(data)

    def received_frames(self, cmd: int | None = None) -> list[ReceivedFrame]:
        """Copy of the receive log, optionally only frames of command ``cmd``."""
        with self._lock:
            return [r for r in self.received if cmd is None or r.frame.cmd == cmd]

    def receive_times_s(self, cmd: int) -> list[float]:
        """Receive timestamps of every frame of command ``cmd``."""
        return [r.receive_time_s for r in self.received_frames(cmd)]

    # --------------------------------------------------------------- serving

    def service(self) -> int:
        """Read what has arrived, answer every request, update arming.

        Returns
        -------
        int
            Number of frames received in this call.
        """
        with self._lock:
            self._write_injections()
            data = self.transport.read_available()
            now = self.clock()
            frames = self.decoder.feed(data, now)
            frames += self.decoder.expire(now, self.stale_request_s)
            for frame in frames:
                now = self.clock()
                self.received.append(ReceivedFrame(now, frame))
                if frame.is_request:
                    self._pending_requests.append(frame)
            self._answer_pending(self.clock())
            self._update_arming(self.clock())
            return len(frames)

    def start(self, poll_interval_s: float = 0.002) -> None:
        """Serve from a background thread until :meth:`stop`."""
        if self._thread is not None:
            raise RuntimeError("FakeFlightController already started")
        self._stop_event.clear()

        def run() -> None:
            while not self._stop_event.is_set():
                try:
                    self.service()
                except (OSError, ValueError):
                    if self.transport.closed or self.transport.peer_closed:
                        return
                    self.service_errors += 1  # like firmware: survive, try again
                self.transport.wait_readable(poll_interval_s)

        self._thread = threading.Thread(target=run, name="fake-fc", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the background thread (no-op if not started)."""
        if self._thread is None:
            return
        self._stop_event.set()
        self._thread.join(timeout_s)
        self._thread = None

    def __enter__(self) -> FakeFlightController:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # ------------------------------------------------------------- internals

    def _write_injections(self) -> None:
        injections, self._injections = self._injections, []
        for data in injections:
            if data and not self.transport.closed:
                self.transport.write(data, droppable=False)
                self.bytes_injected += len(data)

    def _answer_pending(self, now: float) -> None:
        rate = self.serial_update_rate_hz
        if not rate:
            pending, self._pending_requests = self._pending_requests, []
            for frame in pending:
                self._answer(frame, self.clock())
            return
        period = 1.0 / rate
        if self._next_serial_run_s is None:
            self._next_serial_run_s = now
        while self._pending_requests and self._next_serial_run_s <= now:
            self._answer(self._pending_requests.pop(0), self._next_serial_run_s)
            self._next_serial_run_s += period
        if not self._pending_requests and self._next_serial_run_s < now:
            self._next_serial_run_s = now      # idle task runs: the next request goes at once

    def _reply(self, request: Frame, payload: bytes = b"", error: bool = False) -> None:
        direction = "!" if error else ">"
        if request.version == 2:
            data = encode_v2(request.cmd, payload, request.flags, direction)
        else:
            data = encode_v1(request.cmd, payload, direction)
        if self.reply_filter is not None:
            data = bytes(self.reply_filter(request, data))
        # Droppable, like Betaflight, which skips a reply its TX buffer cannot take
        # (msp_serial.c): a host that stops reading cannot grow this queue.
        self.transport.write(data, droppable=True)
        self.frames_answered += 1

    def _answer(self, request: Frame, now: float) -> None:
        cmd = request.cmd
        if cmd == msp.MSP_API_VERSION:
            self._reply(request, msp.pack_api_version(*self.api_version))
        elif cmd == msp.MSP_FC_VARIANT:
            self._reply(request, msp.pack_fc_variant("BTFL"))
        elif cmd == msp.MSP_FC_VERSION:
            self._reply(request, msp.pack_fc_version(*self.fc_version))
        elif cmd in (msp.MSP_STATUS, msp.MSP_STATUS_EX):
            self._update_arming(now)
            self._reply(request, self._status_payload(now, extended=cmd == msp.MSP_STATUS_EX))
        elif cmd == msp.MSP_RC:
            channels = self._channels_us or _DEFAULT_CHANNELS_US
            self._reply(request, msp.pack_rc(msp_rc_order(channels)))
        elif cmd == msp.MSP_ATTITUDE:
            self._reply(request, msp.pack_attitude(*self._attitude))
        elif cmd == msp.MSP_BOXIDS:
            self._reply(request, msp.pack_boxids(self.BOX_PERMANENT_IDS))
        elif cmd == msp.MSP_BOXNAMES:
            self._reply(request, self.BOX_NAMES.encode("ascii"))
        elif cmd == msp.MSP_SET_RAW_RC:
            channels = msp.unpack_set_raw_rc(request.payload)
            if len(channels) > msp.MAX_RC_CHANNELS:
                self._reply(request, error=True)
                return
            self._channels_us = channels
            self._last_rc_time_s = now
            self._update_arming(now)
            self._reply(request)
        elif cmd == msp.MSP_SET_ARMING_DISABLED:
            disable = bool(request.payload[0]) if request.payload else False
            self._msp_arming_disabled = disable
            self._update_arming(now)
            self._reply(request)
        else:
            self._reply(request, error=True)

    def _channel(self, index: int | None) -> int | None:
        if index is None or index >= len(self._channels_us):
            return None
        return self._channels_us[index]

    def _arm_switch_on(self) -> bool:
        value = self._channel(self.arm_channel_index)
        low, high = self.arm_range_us
        return value is not None and low <= value <= high

    def _throttle_low(self) -> bool:
        value = self._channel(self.throttle_channel_index)
        return value is None or value < self.min_check_us

    def _compute_blocking_flags(self) -> int:
        flags = 0
        if not self._stream_alive:
            flags |= msp.ARMING_DISABLED_RX_FAILSAFE
        if self._bad_rx_recovery_latched:
            flags |= msp.ARMING_DISABLED_BAD_RX_RECOVERY
        if not self._armed and not self._throttle_low():
            flags |= msp.ARMING_DISABLED_THROTTLE
        if self._msp_arming_disabled:
            flags |= msp.ARMING_DISABLED_MSP
        return flags

    def _compute_disable_flags(self, now: float) -> int:
        flags = self._compute_blocking_flags()
        if self._arm_switch_latched:
            flags |= ARMING_DISABLED_ARM_SWITCH
        return flags

    def _update_arming(self, now: float) -> None:
        was_alive = self._stream_alive
        self._stream_alive = (
            self._last_rc_time_s is not None and now - self._last_rc_time_s <= self.rx_timeout_s
        )
        switch_on = self._arm_switch_on()
        if self._stream_alive and not was_alive and switch_on:
            self._bad_rx_recovery_latched = True  # link came back with ARM on
        if not switch_on:
            self._bad_rx_recovery_latched = False
            self._arm_switch_latched = False
        if self._armed:
            if not self._stream_alive or not switch_on or self._msp_arming_disabled:
                self._armed = False
        blocking = self._compute_blocking_flags()
        if not self._armed and switch_on:
            if blocking:
                self._arm_switch_latched = True
            elif not self._arm_switch_latched:
                self._armed = True

    def _status_payload(self, now: float, extended: bool) -> bytes:
        flight_modes = 0
        if self._armed:
            flight_modes |= 1 << 0
        angle = self._channel(self.angle_channel_index)
        if angle is not None and angle >= self.arm_range_us[0]:
            flight_modes |= 1 << 1
        return msp.pack_status(
            flight_mode_flags=flight_modes,
            arming_disable_flag_count=len(msp.ARMING_DISABLE_FLAG_NAMES_4_5),
            arming_disable_flags=self._compute_disable_flags(now),
            extended=extended,
        )
