"""Byte transports for MSP and a small client on top of them.

Every transport is non-blocking: :meth:`Transport.write` never waits for the
operating system, and :meth:`Transport.read_available` returns whatever has
arrived (possibly ``b""``).

Outgoing queue and drop policy
------------------------------
Each ``write(message)`` is one message (normally one MSP frame). What the OS
does not take at once waits in a per-transport queue that
:meth:`Transport.flush` (called by every ``write`` and ``read_available``)
tries to drain. The queue is bounded by ``max_queued_bytes``: when a new
message would exceed it, the *oldest droppable messages not yet started* are
discarded, so a stalled link sheds stale setpoints instead of delaying fresh
ones or blocking the control loop. A message already partially written is
never dropped (that would corrupt the stream), and messages written with
``droppable=False`` (setup-time requests) are kept; if only those remain the
queue may exceed its bound. Drops are counted in
:attr:`TransportStats.frames_dropped` and :attr:`TransportStats.bytes_dropped`.
"""

from __future__ import annotations

import abc
import collections
import dataclasses
import errno
import os
import select
import socket
import time
import tty
from collections.abc import Callable
from typing import Any

from quadadrc.msp.codec import DEFAULT_MAX_PAYLOAD_BYTES, Decoder, Frame, encode_v1, encode_v2
from quadadrc.msp.commands import command_name

__all__ = [
    "DEFAULT_MAX_QUEUED_BYTES",
    "DEFAULT_STALE_PARTIAL_FRAME_S",
    "FdTransport",
    "MspClient",
    "MspErrorResponse",
    "SerialTransport",
    "TcpTransport",
    "Transport",
    "TransportClosedError",
    "TransportStats",
    "UdpTransport",
]

DEFAULT_MAX_QUEUED_BYTES = 1024
"""Default bound of the outgoing queue (about 40 eight-channel setpoints)."""

DEFAULT_STALE_PARTIAL_FRAME_S = 0.05
"""Default age at which :class:`MspClient` gives up a partial frame (seconds)."""

_READ_CHUNK_BYTES = 65536


class TransportClosedError(ConnectionError):
    """Raised when writing to a transport that has been closed."""


@dataclasses.dataclass
class TransportStats:
    """Counters kept by a :class:`Transport`.

    Attributes
    ----------
    bytes_written : int
        Bytes handed to the OS.
    bytes_read : int
        Bytes received.
    frames_dropped : int
        Queued messages discarded by the drop-oldest policy.
    bytes_dropped : int
        Bytes of those messages.
    write_would_block : int
        Times the OS refused (part of) a write because its buffer was full.
    send_errors : int
        Writes lost to errors the link survives (e.g. UDP port unreachable).
    """

    bytes_written: int = 0
    bytes_read: int = 0
    frames_dropped: int = 0
    bytes_dropped: int = 0
    write_would_block: int = 0
    send_errors: int = 0


@dataclasses.dataclass
class _QueuedMessage:
    data: bytes
    droppable: bool
    sent: int = 0


class Transport(abc.ABC):
    """Non-blocking byte link with a bounded outgoing queue.

    Subclasses implement :meth:`_send_some` and :meth:`_receive_available`.

    Parameters
    ----------
    max_queued_bytes : int, optional
        Bound of the outgoing queue, see the module docstring.
    name : str, optional
        Human-readable description used in error messages.
    """

    #: Whether a partially sent message can be resumed (False for datagrams).
    _stream_oriented = True

    def __init__(self, max_queued_bytes: int = DEFAULT_MAX_QUEUED_BYTES, name: str = "") -> None:
        if max_queued_bytes < 0:
            raise ValueError(f"max_queued_bytes must be >= 0, got {max_queued_bytes}")
        self.max_queued_bytes = max_queued_bytes
        self.name = name or type(self).__name__
        self.stats = TransportStats()
        self.closed = False
        self.peer_closed = False
        self._queue: collections.deque[_QueuedMessage] = collections.deque()
        self._queued_bytes = 0

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    @property
    def queued_bytes(self) -> int:
        """Bytes waiting in the outgoing queue."""
        return self._queued_bytes

    def write(self, data: bytes, droppable: bool = True) -> None:
        """Send one message without blocking; queue what the OS refuses.

        Parameters
        ----------
        data : bytes
            One message (normally one complete MSP frame).
        droppable : bool, optional
            Whether the drop-oldest policy may discard it while queued
            (default True; use False for requests that must arrive).

        Raises
        ------
        TransportClosedError
            If the transport is closed.
        """
        if self.closed:
            raise TransportClosedError(f"write on closed transport {self!r}")
        if not data:
            return
        self.flush()
        self._queue.append(_QueuedMessage(bytes(data), droppable))
        self._queued_bytes += len(data)
        self.flush()
        self._enforce_queue_bound()

    def flush(self) -> None:
        """Hand as much of the queue to the OS as it takes, without blocking."""
        while self._queue and not self.closed:
            message = self._queue[0]
            view = memoryview(message.data)[message.sent :]
            try:
                sent = self._send_some(view)
            except (BlockingIOError, InterruptedError):
                sent = 0
            if sent is None or sent <= 0:
                self.stats.write_would_block += 1
                return
            self.stats.bytes_written += sent
            self._queued_bytes -= sent
            message.sent += sent
            if message.sent >= len(message.data):
                self._queue.popleft()
            elif not self._stream_oriented:
                # A datagram is all or nothing: count the rest as sent.
                self._queued_bytes -= len(message.data) - message.sent
                self._queue.popleft()

    def _enforce_queue_bound(self) -> None:
        if self._queued_bytes <= self.max_queued_bytes:
            return
        kept: collections.deque[_QueuedMessage] = collections.deque()
        # Oldest first; keep the partially written head and the newest message.
        newest = self._queue[-1] if self._queue else None
        for message in list(self._queue):
            if (
                self._queued_bytes > self.max_queued_bytes
                and message.droppable
                and message.sent == 0
                and message is not newest
            ):
                self._queued_bytes -= len(message.data)
                self.stats.frames_dropped += 1
                self.stats.bytes_dropped += len(message.data)
                continue
            kept.append(message)
        self._queue = kept

    def read_available(self) -> bytes:
        """Return every byte that has arrived, ``b""`` if none; never blocks.

        Also flushes the outgoing queue. After the peer closes the link,
        :attr:`peer_closed` is set and ``b""`` is returned.
        """
        if self.closed:
            return b""
        self.flush()
        data = self._receive_available()
        self.stats.bytes_read += len(data)
        return data

    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` until input may be available.

        Uses ``select`` on :meth:`fileno` when there is one, else sleeps.
        Only for setup-time helpers and tests, never the control loop.
        """
        try:
            fd = self.fileno()
        except (OSError, ValueError, NotImplementedError):
            time.sleep(max(0.0, min(timeout_s, 0.005)))
            return True
        try:
            readable, _, _ = select.select([fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        return bool(readable)

    def fileno(self) -> int:
        """OS file descriptor for ``select``/``poll``, if there is one."""
        raise NotImplementedError(f"{self!r} has no file descriptor")

    def close(self) -> None:
        """Release the OS resource; idempotent. Queued bytes are discarded."""
        if self.closed:
            return
        self.closed = True
        self._queue.clear()
        self._queued_bytes = 0
        self._close_resource()

    @abc.abstractmethod
    def _send_some(self, data: memoryview) -> int:
        """Write a prefix of ``data`` without blocking; return its length (0: full)."""

    @abc.abstractmethod
    def _receive_available(self) -> bytes:
        """Read everything available without blocking."""

    @abc.abstractmethod
    def _close_resource(self) -> None:
        """Close the underlying OS object."""


class FdTransport(Transport):
    """Transport over a raw file descriptor (a pty end, a pipe, a tty).

    Parameters
    ----------
    fd : int
        Open file descriptor, readable and writable (or use ``write_fd``).
    set_raw : bool, optional
        If the fd is a terminal, put it in raw mode with ``tty.setraw`` so no
        byte is translated or echoed (default True).
    owns_fd : bool, optional
        Close the fd(s) in :meth:`close` (default True).
    write_fd : int, optional
        Separate fd for writing (e.g. the write end of a pipe).
    max_queued_bytes : int, optional
        Outgoing queue bound.
    name : str, optional
        Description for messages.
    """

    def __init__(
        self,
        fd: int,
        set_raw: bool = True,
        owns_fd: bool = True,
        write_fd: int | None = None,
        max_queued_bytes: int = DEFAULT_MAX_QUEUED_BYTES,
        name: str = "",
    ) -> None:
        super().__init__(max_queued_bytes, name or f"fd {fd}")
        self._read_fd = fd
        self._write_fd = fd if write_fd is None else write_fd
        self._owns_fd = owns_fd
        for descriptor in {self._read_fd, self._write_fd}:
            if set_raw and os.isatty(descriptor):
                tty.setraw(descriptor)
            os.set_blocking(descriptor, False)

    def fileno(self) -> int:
        return self._read_fd

    def _send_some(self, data: memoryview) -> int:
        try:
            return os.write(self._write_fd, data)
        except (BlockingIOError, InterruptedError):
            return 0
        except OSError as error:
            if error.errno in (errno.EIO, errno.EPIPE):
                self.peer_closed = True
                self.stats.send_errors += 1
                # The peer is gone: discard so the queue cannot grow.
                return len(data)
            raise

    def _receive_available(self) -> bytes:
        chunks = []
        while True:
            try:
                chunk = os.read(self._read_fd, _READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as error:
                if error.errno == errno.EIO:  # pty whose other end is closed
                    self.peer_closed = True
                    break
                raise
            if not chunk:
                self.peer_closed = True
                break
            chunks.append(chunk)
        return b"".join(chunks)

    def _close_resource(self) -> None:
        if self._owns_fd:
            for descriptor in {self._read_fd, self._write_fd}:
                try:
                    os.close(descriptor)
                except OSError:
                    pass


class SerialTransport(Transport):
    """Transport over a serial port via pyserial (imported lazily).

    Parameters
    ----------
    port : str
        Device, e.g. ``'/dev/ttyACM0'`` or ``'COM3'``.
    baudrate : int, optional
        Line speed (default 115200; USB VCP ignores it).
    max_queued_bytes : int, optional
        Outgoing queue bound.

    Raises
    ------
    ImportError
        If pyserial is not installed.
    """

    def __init__(
        self, port: str, baudrate: int = 115200, max_queued_bytes: int = DEFAULT_MAX_QUEUED_BYTES
    ) -> None:
        super().__init__(max_queued_bytes, f"serial {port} @ {baudrate} Bd")
        try:
            import serial  # type: ignore[import-not-found]
        except ImportError as error:
            raise ImportError(
                "SerialTransport needs pyserial: pip install pyserial"
            ) from error
        self._serial = serial.Serial(port, baudrate=baudrate, timeout=0, write_timeout=0)
        try:
            self._fd: int | None = self._serial.fileno()
            os.set_blocking(self._fd, False)
        except (AttributeError, OSError, ValueError):
            self._fd = None  # e.g. Windows: fall back to pyserial calls

    def fileno(self) -> int:
        if self._fd is None:
            raise NotImplementedError(f"{self!r} has no file descriptor")
        return self._fd

    def _send_some(self, data: memoryview) -> int:
        if self._fd is not None:
            try:
                return os.write(self._fd, data)
            except (BlockingIOError, InterruptedError):
                return 0
        import serial  # type: ignore[import-not-found]

        try:
            return int(self._serial.write(bytes(data)) or 0)
        except serial.SerialTimeoutException:
            return 0

    def _receive_available(self) -> bytes:
        if self._fd is not None:
            chunks = []
            while True:
                try:
                    chunk = os.read(self._fd, _READ_CHUNK_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                if not chunk:
                    break
                chunks.append(chunk)
            return b"".join(chunks)
        waiting = self._serial.in_waiting
        return bytes(self._serial.read(waiting)) if waiting else b""

    def _close_resource(self) -> None:
        self._serial.close()


class TcpTransport(Transport):
    """Transport over a TCP connection (non-blocking, ``TCP_NODELAY``).

    Parameters
    ----------
    host : str
        Peer address (e.g. Betaflight SITL's UART1 on ``127.0.0.1:5761``).
    port : int
        Peer port.
    connect_timeout_s : float, optional
        Bound on the (blocking, setup-time) connect.
    max_queued_bytes : int, optional
        Outgoing queue bound.
    """

    def __init__(
        self,
        host: str,
        port: int,
        connect_timeout_s: float = 2.0,
        max_queued_bytes: int = DEFAULT_MAX_QUEUED_BYTES,
        *,
        _sock: socket.socket | None = None,
    ) -> None:
        super().__init__(max_queued_bytes, f"tcp {host}:{port}")
        if _sock is None:
            _sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        self._sock = _sock
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.setblocking(False)

    @classmethod
    def from_socket(
        cls, sock: socket.socket, max_queued_bytes: int = DEFAULT_MAX_QUEUED_BYTES
    ) -> TcpTransport:
        """Wrap an already connected socket (e.g. one returned by ``accept``)."""
        host, port = sock.getpeername()[:2]
        return cls(host, port, max_queued_bytes=max_queued_bytes, _sock=sock)

    def fileno(self) -> int:
        return self._sock.fileno()

    def _send_some(self, data: memoryview) -> int:
        try:
            return self._sock.send(data)
        except (BlockingIOError, InterruptedError):
            return 0
        except (BrokenPipeError, ConnectionResetError):
            self.peer_closed = True
            self.stats.send_errors += 1
            return len(data)

    def _receive_available(self) -> bytes:
        chunks = []
        while True:
            try:
                chunk = self._sock.recv(_READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionResetError:
                self.peer_closed = True
                break
            if not chunk:
                self.peer_closed = True
                break
            chunks.append(chunk)
        return b"".join(chunks)

    def _close_resource(self) -> None:
        self._sock.close()


class UdpTransport(Transport):
    """Transport over a connected UDP socket (one message per datagram).

    Suits a Wi-Fi byte bridge (e.g. an ESP32 between PC and flight
    controller). A datagram is sent whole or not at all.

    Parameters
    ----------
    host, port : str, int
        Peer address.
    local_port : int, optional
        Local port to bind (0: any).
    local_host : str, optional
        Local address to bind (default all interfaces of the peer's family
        via ``''``; use ``'127.0.0.1'`` in tests).
    max_queued_bytes : int, optional
        Outgoing queue bound.
    """

    _stream_oriented = False

    def __init__(
        self,
        host: str,
        port: int,
        local_port: int = 0,
        local_host: str = "",
        max_queued_bytes: int = DEFAULT_MAX_QUEUED_BYTES,
    ) -> None:
        super().__init__(max_queued_bytes, f"udp {host}:{port}")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((local_host, local_port))
        self._sock.connect((host, port))
        self._sock.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        """``(host, port)`` this socket is bound to."""
        return self._sock.getsockname()[:2]

    def fileno(self) -> int:
        return self._sock.fileno()

    def _send_some(self, data: memoryview) -> int:
        try:
            return self._sock.send(data)
        except (BlockingIOError, InterruptedError):
            return 0
        except (ConnectionRefusedError, OSError):
            # Peer not listening yet (ICMP port unreachable) and the like:
            # the datagram is lost, the link is not.
            self.stats.send_errors += 1
            return len(data)

    def _receive_available(self) -> bytes:
        chunks = []
        while True:
            try:
                chunk = self._sock.recv(_READ_CHUNK_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            chunks.append(chunk)
        return b"".join(chunks)

    def _close_resource(self) -> None:
        self._sock.close()


class MspErrorResponse(RuntimeError):
    """The flight controller answered a request with an MSP error frame."""

    def __init__(self, frame: Frame, transport: Transport) -> None:
        self.frame = frame
        super().__init__(
            f"flight controller on {transport!r} answered "
            f"{command_name(frame.cmd)} ({frame.cmd}) with an MSP error frame"
        )


class MspClient:
    """MSP endpoint over a :class:`Transport`: send frames, poll for replies.

    Parameters
    ----------
    transport : Transport
        The link.
    decoder : Decoder, optional
        Decoder to use (default: a new one with ``max_payload_bytes``).
    clock : callable, optional
        Monotonic clock in seconds (injectable for tests); each read is
        stamped with it.
    stale_partial_frame_s : float, optional
        A partial frame pending this long since its own first byte arrived is
        given up and the bytes after it rescanned, even while later bytes keep
        arriving (:meth:`Decoder.expire`). The default 0.05 s is over the
        29 ms a 329-byte frame takes at 115200 Bd.
    max_payload_bytes : int, optional
        Payload limit of the default decoder (default
        :data:`~quadadrc.msp.codec.DEFAULT_MAX_PAYLOAD_BYTES`, 320); not
        allowed together with ``decoder``.
    """

    def __init__(
        self,
        transport: Transport,
        decoder: Decoder | None = None,
        clock: Callable[[], float] = time.monotonic,
        stale_partial_frame_s: float = DEFAULT_STALE_PARTIAL_FRAME_S,
        *,
        max_payload_bytes: int | None = None,
    ) -> None:
        if decoder is not None and max_payload_bytes is not None:
            raise ValueError("give MspClient either a decoder or max_payload_bytes, not both")
        if decoder is None:
            decoder = Decoder(
                DEFAULT_MAX_PAYLOAD_BYTES if max_payload_bytes is None else max_payload_bytes
            )
        if not stale_partial_frame_s > 0:
            raise ValueError(f"stale_partial_frame_s must be > 0, got {stale_partial_frame_s!r}")
        self.transport = transport
        self.decoder = decoder
        self.clock = clock
        self.stale_partial_frame_s = float(stale_partial_frame_s)
        self._backlog: list[Frame] = []

    def send(
        self,
        cmd: int,
        payload: bytes = b"",
        *,
        version: int | None = None,
        droppable: bool = True,
    ) -> None:
        """Send one request frame without blocking.

        Parameters
        ----------
        cmd : int
            Command id.
        payload : bytes, optional
            Request payload.
        version : {1, 2, None}, optional
            MSP version; None picks v1 for ids up to 254 and v2 above.
        droppable : bool, optional
            Whether the transport may drop it if its queue overflows (True
            suits setpoints; :meth:`request` uses False).
        """
        if version is None:
            version = 1 if cmd <= 254 else 2
        if version == 1:
            data = encode_v1(cmd, payload, "<")
        elif version == 2:
            data = encode_v2(cmd, payload, 0, "<")
        else:
            raise ValueError(f"MSP version must be 1, 2 or None, got {version!r}")
        self.transport.write(data, droppable=droppable)

    def poll(self) -> list[Frame]:
        """Return the frames that have arrived since the last call; never blocks."""
        frames, self._backlog = self._backlog, []
        frames.extend(self._read_frames())
        return frames

    def _read_frames(self) -> list[Frame]:
        data = self.transport.read_available()
        now = self.clock()
        frames = self.decoder.feed(data, now)
        frames.extend(self.decoder.expire(now, self.stale_partial_frame_s))
        return frames

    def request(
        self,
        cmd: int,
        payload: bytes = b"",
        timeout_s: float = 1.0,
        *,
        version: int | None = None,
        raise_on_error: bool = True,
    ) -> Frame:
        """Send a request and wait (bounded) for its reply. Setup time only.

        Frames of other commands that arrive meanwhile are kept and returned
        by the next :meth:`poll`.

        Parameters
        ----------
        cmd : int
            Command id.
        payload : bytes, optional
            Request payload.
        timeout_s : float, optional
            Longest wait for the reply.
        version : {1, 2, None}, optional
            As in :meth:`send`.
        raise_on_error : bool, optional
            Raise :class:`MspErrorResponse` on an error reply (default) or
            return the error frame.

        Returns
        -------
        Frame
            The response (or error) frame for ``cmd``.

        Raises
        ------
        TimeoutError
            If no reply arrives within ``timeout_s``; the message names the
            command and the transport.
        MspErrorResponse
            If the reply is an error frame and ``raise_on_error`` is set.
        """
        self.send(cmd, payload, version=version, droppable=False)
        deadline = time.monotonic() + timeout_s
        while True:
            for frame in self._read_frames():
                if frame.cmd == cmd and frame.direction in (">", "!"):
                    if frame.is_error and raise_on_error:
                        raise MspErrorResponse(frame, self.transport)
                    return frame
                self._backlog.append(frame)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(
                    f"no reply to {command_name(cmd)} ({cmd}) within {timeout_s:g} s "
                    f"on {self.transport!r}"
                )
            self.transport.wait_readable(min(remaining, 0.01))

    def close(self) -> None:
        """Close the transport."""
        self.transport.close()
