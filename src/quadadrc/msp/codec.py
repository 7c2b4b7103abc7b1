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

import dataclasses
import struct
from typing import Final, Literal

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

DEFAULT_MAX_PAYLOAD_BYTES: Final = 4096
"""Default largest payload the :class:`Decoder` will wait for."""

_MAX_U16: Final = 0xFFFF
_V1_HEADER_BYTES: Final = 5  # '$' 'M' dir size cmd
_V1_JUMBO_HEADER_BYTES: Final = 7  # ... plus u16 size
_V2_HEADER_BYTES: Final = 8  # '$' 'X' dir flags cmd16 size16
_START_BYTE: Final = ord("$")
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
        Headers announcing more payload than the decoder's limit.
    bytes_dropped : int
        Bytes discarded as not belonging to any good frame.
    """

    frames_ok: int = 0
    crc_errors: int = 0
    oversize_frames: int = 0
    bytes_dropped: int = 0


class Decoder:
    """Streaming MSP v1/v2 decoder that never raises on input.

    Feed it arbitrary chunks of a byte stream; it returns every complete,
    checksum-valid frame in stream order and keeps any incomplete tail for
    the next call.

    Resynchronisation: when a candidate frame turns out bad (unknown second
    or third byte, payload over the limit, bad checksum / CRC) only its
    ``'$'`` is discarded and scanning resumes at the next byte, so a good
    frame that was hidden inside a bogus header's announced length is still
    found.

    Parameters
    ----------
    max_payload_bytes : int, optional
        Largest payload accepted (default 4096). A header announcing more is
        rejected at once, so line noise cannot make the decoder wait for a
        64 KiB frame.

    Attributes
    ----------
    stats : DecoderStats
        Running counters.
    """

    def __init__(self, max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES) -> None:
        if isinstance(max_payload_bytes, bool) or not isinstance(max_payload_bytes, int):
            raise ValueError(f"max_payload_bytes must be an int, got {max_payload_bytes!r}")
        if not 0 <= max_payload_bytes <= _MAX_U16:
            raise ValueError(
                f"max_payload_bytes must be in 0..{_MAX_U16}, got {max_payload_bytes}"
            )
        self.max_payload_bytes = max_payload_bytes
        self.stats = DecoderStats()
        self._buffer = bytearray()

    @property
    def pending_bytes(self) -> int:
        """Bytes held back as the start of a frame not yet complete."""
        return len(self._buffer)

    def reset(self) -> None:
        """Drop any buffered partial frame (counted in ``bytes_dropped``)."""
        self.stats.bytes_dropped += len(self._buffer)
        self._buffer.clear()

    def resync(self) -> list[Frame]:
        """Give up on the pending partial frame and rescan after its ``'$'``.

        Use this when a partial frame has been pending for too long (a bogus
        header may announce a length that will never arrive on a
        request/response link). Frames found in the rescanned bytes are
        returned.

        Returns
        -------
        list of Frame
            Frames recovered from the buffered bytes.
        """
        if not self._buffer:
            return []
        del self._buffer[0]
        self.stats.bytes_dropped += 1
        return self.feed(b"")

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Consume ``data`` and return the frames completed by it.

        Parameters
        ----------
        data : bytes-like
            Next chunk of the stream, of any length (may be empty).

        Returns
        -------
        list of Frame
            Complete, valid frames in stream order.
        """
        try:
            self._buffer += data
        except TypeError:
            return []
        buffer = self._buffer
        frames: list[Frame] = []
        position = 0
        length = len(buffer)
        while position < length:
            if buffer[position] != _START_BYTE:
                next_start = buffer.find(b"$", position)
                if next_start < 0:
                    next_start = length
                self.stats.bytes_dropped += next_start - position
                position = next_start
                continue
            outcome, value = self._try_frame(buffer, position, length)
            if outcome == _INCOMPLETE:
                break
            if outcome == _BAD:
                self.stats.bytes_dropped += 1
                position += 1
                continue
            frame, frame_length = value  # type: ignore[misc]
            frames.append(frame)
            self.stats.frames_ok += 1
            position += frame_length
        del buffer[:position]
        return frames

    def _try_frame(
        self, buffer: bytearray, start: int, length: int
    ) -> tuple[int, tuple[Frame, int] | None]:
        """Examine a candidate frame at ``buffer[start] == '$'``."""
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
        direction = chr(direction_byte)
        if marker == _V1_MARKER:
            return self._try_v1(buffer, start, available, direction)
        return self._try_v2(buffer, start, available, direction)

    def _try_v1(
        self, buffer: bytearray, start: int, available: int, direction: str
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
        if size > self.max_payload_bytes:
            self.stats.oversize_frames += 1
            return _BAD, None
        frame_length = header_bytes + size + 1
        if available < frame_length:
            return _INCOMPLETE, None
        checked = buffer[start + 3 : start + frame_length - 1]
        if xor_checksum(checked) != buffer[start + frame_length - 1]:
            self.stats.crc_errors += 1
            return _BAD, None
        payload = bytes(buffer[start + header_bytes : start + header_bytes + size])
        return _COMPLETE, (Frame(1, direction, cmd, 0, payload), frame_length)

    def _try_v2(
        self, buffer: bytearray, start: int, available: int, direction: str
    ) -> tuple[int, tuple[Frame, int] | None]:
        if available < _V2_HEADER_BYTES:
            return _INCOMPLETE, None
        flags = buffer[start + 3]
        cmd = buffer[start + 4] | (buffer[start + 5] << 8)
        size = buffer[start + 6] | (buffer[start + 7] << 8)
        if size > self.max_payload_bytes:
            self.stats.oversize_frames += 1
            return _BAD, None
        frame_length = _V2_HEADER_BYTES + size + 1
        if available < frame_length:
            return _INCOMPLETE, None
        checked = buffer[start + 3 : start + frame_length - 1]
        if crc8_dvb_s2(checked) != buffer[start + frame_length - 1]:
            self.stats.crc_errors += 1
            return _BAD, None
        payload = bytes(buffer[start + _V2_HEADER_BYTES : start + _V2_HEADER_BYTES + size])
        return _COMPLETE, (Frame(2, direction, cmd, flags, payload), frame_length)


_INCOMPLETE: Final = 0
_BAD: Final = 1
_COMPLETE: Final = 2
