"""Sans-IO MSP v1 / v2 framing: encoders, CRC, and a streaming decoder.

Nothing here touches a socket, a file descriptor or a clock: bytes go in,
bytes or :class:`Frame` objects come out. Transports live in
:mod:`quadadrc.msp.transport`.

Wire formats (as Betaflight's ``msp_serial.c`` writes and parses them)
----------------------------------------------------------------------
MSP v1::

    '$' 'M' dir  size:u8  cmd:u8  payload[size]  xor:u8

``xor`` is the XOR of ``size``, ``cmd`` and every payload byte. A payload of
255 bytes or more uses the *jumbo* form: the size byte is 255 and a u16 LE
size follows the command byte::

    '$' 'M' dir  0xFF  cmd:u8  size:u16le  payload[size]  xor:u8

with ``xor`` taken over ``0xFF``, ``cmd``, both size bytes and the payload.
Betaflight only *sends* jumbo frames (e.g. long ``MSP_BOXNAMES`` replies); its
own parser drops any request longer than its input buffer (192 bytes in 4.x).

MSP v2 ("native")::

    '$' 'X' dir  flags:u8  cmd:u16le  size:u16le  payload[size]  crc:u8

``crc`` is CRC-8/DVB-S2 (polynomial 0xD5, init 0, no reflection, no final
XOR) over ``flags`` .. the last payload byte.

``dir`` is ``'<'`` for a request (to the flight controller), ``'>'`` for a
response and ``'!'`` for an error response.

v1 command 255 (``MSP_V2_FRAME_ID``) announces "MSPv2 over v1" in Betaflight.
This module neither produces nor unwraps that form: :func:`encode_v1`
rejects command 255, and the decoder hands such a frame over as a plain v1
frame with ``cmd == 255`` whose payload is the embedded v2 frame.
"""

from __future__ import annotations

import collections
import dataclasses
import struct
from collections.abc import Mapping
from types import MappingProxyType
from typing import Final, Literal

from quadadrc.msp.commands import RESPONSE_MAX_PAYLOAD_BYTES

__all__ = [
    "DIRECTION_ERROR",
    "DIRECTION_REQUEST",
    "DIRECTION_RESPONSE",
    "DEFAULT_MAX_PAYLOAD_BYTES",
    "Decoder",
    "DecoderStats",
    "Frame",
    "MSP_V1_JUMBO_SIZE_MARKER",
    "MSP_V2_FRAME_ID",
    "crc8_dvb_s2",
    "encode_v1",
    "encode_v2",
    "xor_checksum",
]

Direction = Literal["<", ">", "!"]

DIRECTION_REQUEST: Final = "<"
DIRECTION_RESPONSE: Final = ">"
DIRECTION_ERROR: Final = "!"
_DIRECTIONS: Final = (DIRECTION_REQUEST, DIRECTION_RESPONSE, DIRECTION_ERROR)
_DIRECTION_BYTES: Final = frozenset(d.encode("ascii")[0] for d in _DIRECTIONS)

MSP_V1_JUMBO_SIZE_MARKER: Final = 255
"""A v1 size byte of 255 means "a u16 LE size follows the command byte"."""

MSP_V2_FRAME_ID: Final = 255
"""v1 command id Betaflight reserves for MSPv2-over-v1 encapsulation."""

DEFAULT_MAX_PAYLOAD_BYTES: Final = 320
"""Default largest payload the :class:`Decoder` will wait for.

Betaflight's reply buffer ``MSP_PORT_OUTBUF_SIZE`` (``msp_serial.h``) is 320
bytes in builds without flash logging (sized for the 307-byte
``MSP_BOXNAMES`` page); with flash it grows to 4112 only for
``MSP_DATAFLASH_READ``, which the runtime never requests. Every reply on our
link therefore fits in 320 bytes.
"""

_MAX_U16: Final = 0xFFFF
_V1_HEADER_BYTES: Final = 5  # '$' 'M' dir size cmd
_V1_JUMBO_HEADER_BYTES: Final = 7  # ... plus u16 size
_V2_HEADER_BYTES: Final = 8  # '$' 'X' dir flags cmd16 size16
_START_BYTE: Final = ord("$")
_REQUEST_BYTE: Final = ord(DIRECTION_REQUEST)
_V1_MARKER: Final = ord("M")
_V2_MARKER: Final = ord("X")


def _make_crc8_dvb_s2_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0xD5) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_DVB_S2_TABLE: Final = _make_crc8_dvb_s2_table()


def crc8_dvb_s2(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-8/DVB-S2 of ``data``, continuing from ``crc``.

    Parameters
    ----------
    data : bytes-like
        Bytes to checksum.
    crc : int, optional
        Running CRC to continue from (0 to start a new one).

    Returns
    -------
    int
        The CRC, 0..255. ``crc8_dvb_s2(b"123456789") == 0xBC``.
    """
    table = _CRC8_DVB_S2_TABLE
    crc &= 0xFF
    for byte in bytes(data):
        crc = table[crc ^ byte]
    return crc


def xor_checksum(data: bytes | bytearray | memoryview, checksum: int = 0) -> int:
    """MSP v1 checksum: XOR of all bytes of ``data`` into ``checksum``."""
    checksum &= 0xFF
    for byte in bytes(data):
        checksum ^= byte
    return checksum


def _check_direction(direction: str) -> bytes:
    if not isinstance(direction, str) or direction not in _DIRECTIONS:
        raise ValueError(
            f"MSP direction must be '<' (request), '>' (response) or '!' (error), "
            f"got {direction!r}"
        )
    return direction.encode("ascii")


def _check_payload(payload: bytes | bytearray | memoryview) -> bytes:
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ValueError(
            f"MSP payload must be bytes-like, got {type(payload).__name__}"
        )
    payload = bytes(payload)
    if len(payload) > _MAX_U16:
        raise ValueError(
            f"MSP payload too long: {len(payload)} bytes, the maximum is {_MAX_U16}"
        )
    return payload


def _check_int(name: str, value: int, low: int, high: int, hint: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"MSP {name} must be an int, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"MSP {name} must be in {low}..{high}, got {value}{hint}")
    return value


def encode_v1(
    cmd: int, payload: bytes | bytearray | memoryview = b"", direction: Direction = "<"
) -> bytes:
    """Encode one MSP v1 frame.

    Parameters
    ----------
    cmd : int
        Command id, 0..254 (255 is Betaflight's MSPv2-over-v1 marker).
    payload : bytes-like, optional
        Up to 65535 bytes; 255 or more are sent in the jumbo form.
    direction : {'<', '>', '!'}, optional
        Request (default), response or error.

    Returns
    -------
    bytes
        The complete frame, starting with ``b"$M"``.

    Raises
    ------
    ValueError
        If ``cmd`` is out of range, ``payload`` is too long or not bytes, or
        ``direction`` is not one of the three markers.
    """
    direction_byte = _check_direction(direction)
    _check_int(
        "v1 command id", cmd, 0, 254,
        " (255 is reserved for MSPv2-over-v1; use encode_v2 for ids above 254)",
    )
    payload = _check_payload(payload)
    if len(payload) >= MSP_V1_JUMBO_SIZE_MARKER:
        size_fields = struct.pack("<BBH", MSP_V1_JUMBO_SIZE_MARKER, cmd, len(payload))
    else:
        size_fields = struct.pack("<BB", len(payload), cmd)
    checksum = xor_checksum(payload, xor_checksum(size_fields))
    return b"$M" + direction_byte + size_fields + payload + bytes((checksum,))


def encode_v2(
    cmd: int,
    payload: bytes | bytearray | memoryview = b"",
    flags: int = 0,
    direction: Direction = "<",
) -> bytes:
    """Encode one native MSP v2 frame.

    Parameters
    ----------
    cmd : int
        Command id, 0..65535.
    payload : bytes-like, optional
        Up to 65535 bytes.
    flags : int, optional
        The v2 flags byte, 0..255.
    direction : {'<', '>', '!'}, optional
        Request (default), response or error.

    Returns
    -------
    bytes
        The complete frame, starting with ``b"$X"``.

    Raises
    ------
    ValueError
        On an out-of-range ``cmd`` or ``flags``, an over-long or non-bytes
        ``payload``, or an unknown ``direction``.
    """
    direction_byte = _check_direction(direction)
    _check_int("v2 command id", cmd, 0, _MAX_U16)
    _check_int("v2 flags", flags, 0, 0xFF)
    payload = _check_payload(payload)
    header = struct.pack("<BHH", flags, cmd, len(payload))
    crc = crc8_dvb_s2(payload, crc8_dvb_s2(header))
    return b"$X" + direction_byte + header + payload + bytes((crc,))


@dataclasses.dataclass(frozen=True)
class Frame:
    """One decoded MSP frame.

    Attributes
    ----------
    version : int
        1 or 2.
    direction : str
        ``'<'`` request, ``'>'`` response, ``'!'`` error.
    cmd : int
        Command id (u8 for v1, u16 for v2).
    flags : int
        The v2 flags byte; always 0 for v1.
    payload : bytes
        The payload, without framing.
    """

    version: int
    direction: str
    cmd: int
    flags: int = 0
    payload: bytes = b""

    @property
    def is_error(self) -> bool:
        """True for an error response (``'!'``)."""
        return self.direction == DIRECTION_ERROR

    @property
    def is_request(self) -> bool:
        """True for a request (``'<'``)."""
        return self.direction == DIRECTION_REQUEST

    def encode(self) -> bytes:
        """Encode this frame back to wire bytes (v1 frames must have flags 0)."""
        if self.version == 1:
            if self.flags:
                raise ValueError(f"MSP v1 frames carry no flags, got flags={self.flags}")
            return encode_v1(self.cmd, self.payload, self.direction)  # type: ignore[arg-type]
        if self.version == 2:
            return encode_v2(self.cmd, self.payload, self.flags, self.direction)  # type: ignore[arg-type]
        raise ValueError(f"MSP version must be 1 or 2, got {self.version!r}")


@dataclasses.dataclass
class DecoderStats:
    """Counters kept by a :class:`Decoder`.

    Attributes
    ----------
    frames_ok : int
        Frames decoded with a good checksum / CRC.
    crc_errors : int
        Complete frames rejected for a bad v1 checksum or v2 CRC.
    oversize_frames : int
        Headers announcing more payload than ``max_payload_bytes``.
    implausible_frames : int
        Response headers announcing more payload than their command's bound in
        ``response_max_payload_bytes`` (but not more than ``max_payload_bytes``).
    lookahead_resyncs : int
        Candidates abandoned because a complete valid frame starts inside
        them (:class:`Decoder` rule 3), pending ones and complete ones alike.
    stale_resyncs : int
        Pending headers abandoned by :meth:`Decoder.expire` for their age.
    bytes_dropped : int
        Bytes discarded as not belonging to any good frame.
    """

    frames_ok: int = 0
    crc_errors: int = 0
    oversize_frames: int = 0
    implausible_frames: int = 0
    lookahead_resyncs: int = 0
    stale_resyncs: int = 0
    bytes_dropped: int = 0


class Decoder:
    """Streaming MSP v1/v2 decoder that never raises on input.

    Feed it arbitrary chunks of a byte stream; it returns every complete,
    checksum-valid frame in stream order and keeps any incomplete tail for
    the next call.

    A candidate frame starts at a ``'$'``. When a candidate turns out bad only
    its ``'$'`` is discarded and scanning resumes at the next byte, so a good
    frame hidden inside a bogus header's announced length is still found. A
    candidate is bad when

    1. its second or third byte is not a marker / direction, or (v1) a jumbo
       size below 255 is announced;
    2. its header announces a payload over its bound: ``max_payload_bytes``
       for every frame, and for a response or error response (``'>'``,
       ``'!'``) to a command in ``response_max_payload_bytes`` that command's
       bound. Such a header is rejected as soon as its size field is read,
       without waiting for the bytes it announces;
    3. (``lookahead``) a complete, checksum-valid frame starts after its
       ``'$'`` and ends within its announced length: while it still needs
       bytes, as soon as such a frame is buffered; once complete, before it is
       returned. A real frame is written in one piece by the flight
       controller, so a valid frame inside a pending one is evidence that the
       pending header is line noise; rejecting it at once delivers the inner
       frame with no added delay, however long the bogus header's announced
       length and however many bytes keep trickling in. Applying the rule to
       complete frames too makes the result independent of how the stream is
       split into reads. The one legitimate frame this rule loses is one whose
       payload itself contains a complete valid MSP frame; no reply on our
       link carries one (MSPv2-over-v1 embeds a v2 header without ``'$X'``),
       so that takes a coincidence of four header bytes and a checksum in
       telemetry data;
    4. its checksum / CRC fails once it is complete;
    5. it has been pending longer than a caller-chosen age
       (:meth:`expire`), measured from the arrival of its own ``'$'``, not
       from the newest input, so a trickle of later bytes cannot keep it
       alive.

    Memory is bounded: the pending candidate is always shorter than its own
    announced frame, so :attr:`pending_bytes` never exceeds
    ``max_payload_bytes + 8`` after a :meth:`feed`. Work per call is linear in
    the new bytes plus the number of ``'$'`` still pending, not in the
    buffered bytes.

    Parameters
    ----------
    max_payload_bytes : int, optional
        Largest payload accepted in any frame, 0..65535 (default 320, the
        reply buffer ``MSP_PORT_OUTBUF_SIZE`` of Betaflight builds without
        flash logging, which every reply but ``MSP_DATAFLASH_READ`` fits).
    response_max_payload_bytes : mapping of int to int, optional
        Per-command bound of response payloads (default:
        :data:`quadadrc.msp.commands.RESPONSE_MAX_PAYLOAD_BYTES`; ``{}``
        disables the per-command check).
    lookahead : bool, optional
        Apply rule 3 (default True).

    Attributes
    ----------
    stats : DecoderStats
        Running counters.
    """

    def __init__(
        self,
        max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES,
        *,
        response_max_payload_bytes: Mapping[int, int] | None = None,
        lookahead: bool = True,
    ) -> None:
        if response_max_payload_bytes is None:
            response_max_payload_bytes = RESPONSE_MAX_PAYLOAD_BYTES
        bounds = {}
        for cmd, bound in dict(response_max_payload_bytes).items():
            _check_int("response bound command id", cmd, 0, _MAX_U16)
            _check_int(f"response bound of command {cmd}", bound, 0, _MAX_U16)
            bounds[cmd] = bound
        self._response_bounds = bounds
        self.lookahead = bool(lookahead)
        self.stats = DecoderStats()
        self._buffer = bytearray()
        self._base = 0  # stream offset of self._buffer[0]
        # [stream offset of a chunk's first byte, its arrival time or None]
        self._arrivals: collections.deque[list] = collections.deque()
        self._max_payload_bytes = 0
        self.max_payload_bytes = max_payload_bytes
        self._clear_lookahead()

    @property
    def max_payload_bytes(self) -> int:
        """Largest payload accepted in any frame (settable, 0..65535)."""
        return self._max_payload_bytes

    @max_payload_bytes.setter
    def max_payload_bytes(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"max_payload_bytes must be an int, got {value!r}")
        if not 0 <= value <= _MAX_U16:
            raise ValueError(f"max_payload_bytes must be in 0..{_MAX_U16}, got {value}")
        self._max_payload_bytes = value
        self._clear_lookahead()

    @property
    def response_max_payload_bytes(self) -> Mapping[int, int]:
        """Per-command response payload bounds in use (read-only view)."""
        return MappingProxyType(self._response_bounds)

    @property
    def pending_bytes(self) -> int:
        """Bytes held back as the start of a frame not yet complete."""
        return len(self._buffer)

    def pending_age_s(self, now_s: float) -> float | None:
        """Seconds since the pending candidate's ``'$'`` arrived (None: nothing pending
        or its arrival time unknown because :meth:`feed` got no ``now_s``)."""
        if not self._buffer:
            return None
        arrived = self._arrivals[0][1]
        return None if arrived is None else now_s - arrived

    def reset(self) -> None:
        """Drop any buffered partial frame (counted in ``bytes_dropped``)."""
        self._discard(len(self._buffer), dropped=len(self._buffer))

    def resync(self) -> list[Frame]:
        """Give up on the pending partial frame and rescan after its ``'$'``.

        Returns
        -------
        list of Frame
            Frames recovered from the buffered bytes.
        """
        if not self._buffer:
            return []
        self._discard(1, dropped=1)
        return self._scan()

    def expire(self, now_s: float, max_age_s: float) -> list[Frame]:
        """Resynchronise past every pending candidate older than ``max_age_s``.

        The age of a candidate is ``now_s`` minus the ``now_s`` given to the
        :meth:`feed` that delivered its ``'$'`` (a candidate fed without a
        time is taken to arrive at its first :meth:`expire`). Choose
        ``max_age_s`` above the time the longest admitted frame takes on the
        wire (329 bytes: 29 ms at 115200 Bd), so only frames that will never
        complete are given up.

        Returns
        -------
        list of Frame
            Frames recovered from the bytes after the abandoned ``'$'``.
        """
        frames: list[Frame] = []
        while self._buffer:
            entry = self._arrivals[0]
            if entry[1] is None:
                entry[1] = now_s
            if not now_s - entry[1] > max_age_s:
                break
            self.stats.stale_resyncs += 1
            self._discard(1, dropped=1)
            frames.extend(self._scan())
        return frames

    def feed(
        self, data: bytes | bytearray | memoryview, now_s: float | None = None
    ) -> list[Frame]:
        """Consume ``data`` and return the frames completed by it.

        Parameters
        ----------
        data : bytes-like
            Next chunk of the stream, of any length (may be empty).
        now_s : float, optional
            Arrival time of ``data`` (for :meth:`expire`).

        Returns
        -------
        list of Frame
            Complete, valid frames in stream order.
        """
        end = len(self._buffer)
        try:
            self._buffer += data
        except TypeError:
            return []
        if len(self._buffer) > end:
            self._arrivals.append([self._base + end, now_s])
        return self._scan()

    # ------------------------------------------------------------- internals

    def _clear_lookahead(self) -> None:
        # Rule-3 memo, in stream offsets: the first complete valid candidate
        # found after the pending one, candidates that still needed bytes, and
        # how far the buffer has been examined (every other '$' before it is bad).
        self._lookahead_found: int | None = None
        self._lookahead_open: list[int] = []
        self._lookahead_scanned_to = 0

    def _discard(self, count: int, dropped: int) -> None:
        del self._buffer[:count]
        self._base += count
        self.stats.bytes_dropped += dropped
        arrivals = self._arrivals
        if not self._buffer:
            arrivals.clear()
            return
        while len(arrivals) > 1 and arrivals[1][0] <= self._base:
            arrivals.popleft()

    def _scan(self) -> list[Frame]:
        buffer = self._buffer
        frames: list[Frame] = []
        position = 0
        dropped = 0
        length = len(buffer)
        while position < length:
            if buffer[position] != _START_BYTE:
                next_start = buffer.find(b"$", position)
                if next_start < 0:
                    next_start = length
                dropped += next_start - position
                position = next_start
                continue
            outcome, value = self._try_frame(buffer, position, length, True)
            if outcome == _INCOMPLETE:
                if not self._frame_buffered_after(position):
                    break
                self.stats.lookahead_resyncs += 1
                outcome = _BAD
            elif outcome == _COMPLETE and self._frame_inside(position, value[1]):  # type: ignore[index]
                self.stats.lookahead_resyncs += 1
                outcome = _BAD
            if outcome == _BAD:
                dropped += 1
                position += 1
                continue
            frame, frame_length = value  # type: ignore[misc]
            frames.append(frame)
            self.stats.frames_ok += 1
            position += frame_length
        self._discard(position, dropped)
        return frames

    def _frame_buffered_after(self, position: int) -> bool:
        """Rule 3: is a complete valid frame buffered after the pending ``'$'`` at ``position``?"""
        if not self.lookahead:
            return False
        buffer = self._buffer
        length = len(buffer)
        base = self._base
        start = base + position
        if self._lookahead_found is not None and self._lookahead_found > start:
            return True
        self._lookahead_found = None
        candidates = [offset for offset in self._lookahead_open if offset > start]
        still_open: list[int] = []
        for index, offset in enumerate(candidates):
            outcome, _ = self._try_frame(buffer, offset - base, length, False)
            if outcome == _COMPLETE:
                self._lookahead_found = offset
                self._lookahead_open = still_open + candidates[index + 1 :]
                return True
            if outcome == _INCOMPLETE:
                still_open.append(offset)
        scan = max(start + 1, self._lookahead_scanned_to) - base
        while True:
            scan = buffer.find(b"$", scan)
            if scan < 0:
                break
            outcome, _ = self._try_frame(buffer, scan, length, False)
            if outcome == _COMPLETE:
                self._lookahead_found = base + scan
                self._lookahead_open = still_open
                self._lookahead_scanned_to = base + scan + 1
                return True
            if outcome == _INCOMPLETE:
                still_open.append(base + scan)
            scan += 1
        self._lookahead_open = still_open
        self._lookahead_scanned_to = base + length
        return False

    def _frame_inside(self, position: int, frame_length: int) -> bool:
        """Rule 3 for a complete frame: does a complete valid frame start inside it?"""
        if not self.lookahead:
            return False
        buffer = self._buffer
        end = position + frame_length
        inner = buffer.find(b"$", position + 1, end)
        while inner >= 0:
            if self._try_frame(buffer, inner, end, False)[0] == _COMPLETE:
                return True
            inner = buffer.find(b"$", inner + 1, end)
        return False

    def _size_rejected(self, size: int, cmd: int, direction_byte: int, count: bool) -> bool:
        """Rule 2: is ``size`` over ``max_payload_bytes`` or the command's response bound?"""
        if size > self._max_payload_bytes:
            if count:
                self.stats.oversize_frames += 1
            return True
        if direction_byte != _REQUEST_BYTE:
            bound = self._response_bounds.get(cmd)
            if bound is not None and size > bound:
                if count:
                    self.stats.implausible_frames += 1
                return True
        return False

    def _try_frame(
        self, buffer: bytearray, start: int, length: int, count: bool
    ) -> tuple[int, tuple[Frame, int] | None]:
        """Examine a candidate frame at ``buffer[start] == '$'`` (``count``: update stats)."""
        available = length - start
        if available < 2:
            return _INCOMPLETE, None
        marker = buffer[start + 1]
        if marker != _V1_MARKER and marker != _V2_MARKER:
            return _BAD, None
        if available < 3:
            return _INCOMPLETE, None
        direction_byte = buffer[start + 2]
        if direction_byte not in _DIRECTION_BYTES:
            return _BAD, None
        if marker == _V1_MARKER:
            return self._try_v1(buffer, start, available, direction_byte, count)
        return self._try_v2(buffer, start, available, direction_byte, count)

    def _try_v1(
        self, buffer: bytearray, start: int, available: int, direction_byte: int, count: bool
    ) -> tuple[int, tuple[Frame, int] | None]:
        if available < _V1_HEADER_BYTES:
            return _INCOMPLETE, None
        size = buffer[start + 3]
        cmd = buffer[start + 4]
        header_bytes = _V1_HEADER_BYTES
        if size == MSP_V1_JUMBO_SIZE_MARKER:
            if available < _V1_JUMBO_HEADER_BYTES:
                return _INCOMPLETE, None
            size = buffer[start + 5] | (buffer[start + 6] << 8)
            header_bytes = _V1_JUMBO_HEADER_BYTES
            if size < MSP_V1_JUMBO_SIZE_MARKER:
                return _BAD, None  # never sent: shorter payloads use the plain form
        if self._size_rejected(size, cmd, direction_byte, count):
            return _BAD, None
        frame_length = header_bytes + size + 1
        if available < frame_length:
            return _INCOMPLETE, None
        checked = buffer[start + 3 : start + frame_length - 1]
        if xor_checksum(checked) != buffer[start + frame_length - 1]:
            if count:
                self.stats.crc_errors += 1
            return _BAD, None
        if not count:
            return _COMPLETE, None
        payload = bytes(buffer[start + header_bytes : start + header_bytes + size])
        frame = Frame(1, chr(direction_byte), cmd, 0, payload)
        return _COMPLETE, (frame, frame_length)

    def _try_v2(
        self, buffer: bytearray, start: int, available: int, direction_byte: int, count: bool
    ) -> tuple[int, tuple[Frame, int] | None]:
        if available < _V2_HEADER_BYTES:
            return _INCOMPLETE, None
        flags = buffer[start + 3]
        cmd = buffer[start + 4] | (buffer[start + 5] << 8)
        size = buffer[start + 6] | (buffer[start + 7] << 8)
        if self._size_rejected(size, cmd, direction_byte, count):
            return _BAD, None
        frame_length = _V2_HEADER_BYTES + size + 1
        if available < frame_length:
            return _INCOMPLETE, None
        checked = buffer[start + 3 : start + frame_length - 1]
        if crc8_dvb_s2(checked) != buffer[start + frame_length - 1]:
            if count:
                self.stats.crc_errors += 1
            return _BAD, None
        if not count:
            return _COMPLETE, None
        payload = bytes(buffer[start + _V2_HEADER_BYTES : start + _V2_HEADER_BYTES + size])
        frame = Frame(2, chr(direction_byte), cmd, flags, payload)
        return _COMPLETE, (frame, frame_length)


_INCOMPLETE: Final = 0
_BAD: Final = 1
_COMPLETE: Final = 2
