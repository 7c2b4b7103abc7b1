"""The Betaflight SITL process: its namespace, working directory, start-up checks, CLI.

:class:`SitlProcess` runs SITL inside a fresh network namespace that has only
loopback (:class:`~quadadrc.sitl.netns.NetworkNamespace`; needs root). The test talks
to it through sockets *created inside that namespace* (:meth:`SitlProcess.socket`);
helper processes are started in the same namespace with :meth:`SitlProcess.popen`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Iterable, Sequence

from .errors import SitlError, SitlStalledError
from .health import PidLoopVerdict, probe_pid_loop
from .msp_adapter import encode_request as _msp_v1_encode
from .netns import NetworkNamespace
from .packets import SITL_PWM_UDP_PORT, SITL_RC_UDP_PORT, SITL_STATE_UDP_PORT, SITL_UART1_TCP_PORT

__all__ = ["SitlProcess", "hold_cpu_awake", "parent_death_prefix", "realtime_priority_prefix"]

_RT_PREFIX: tuple[str, ...] | None = None


_PDEATHSIG_PREFIX: tuple[str, ...] | None = None


def parent_death_prefix() -> tuple[str, ...]:
    """``("setpriv", "--pdeathsig", "KILL", "--")`` if util-linux's ``setpriv`` can set a
    parent-death signal here, else ``()``: a firmware started through it is killed with
    the process (strictly: the thread) that started it, so a test runner killed by a
    timeout or ``kill -9`` leaves no SITL spinning at real-time priority (one orphan
    costs 25-30 % of a core for as long as the machine runs)."""
    global _PDEATHSIG_PREFIX
    if _PDEATHSIG_PREFIX is None:
        prefix = (shutil.which("setpriv"), "--pdeathsig", "KILL", "--")
        _PDEATHSIG_PREFIX = prefix if _prefix_works(prefix) else ()
    return _PDEATHSIG_PREFIX


def _prefix_works(prefix: tuple) -> bool:
    """Whether ``prefix true`` runs and exits 0 here (the tool exists and is permitted)."""
    if prefix[0] is None:
        return False
    try:
        return subprocess.run([*prefix, "true"], capture_output=True, timeout=5).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


#: Linux's PM QoS interface for a CPU wake-up latency bound (µs), held while the file is open.
CPU_DMA_LATENCY_PATH = "/dev/cpu_dma_latency"


def hold_cpu_awake(path: str = CPU_DMA_LATENCY_PATH) -> int | None:
    """Ask the kernel to keep the CPUs out of every idle state that takes time to leave (a
    PM QoS CPU latency request of 0 µs, as ``cyclictest`` makes): an open file descriptor
    that holds the request until it is closed, or None where that cannot be asked (not
    root, no such device).

    Betaflight SITL paces its scheduler with short sleeps (8 kHz gyro and PID tasks). In a
    virtual machine an idle vCPU halts and is woken by the host, as late as the host's own
    load makes it: the firmware's loop then runs slow and its serial task falls behind the
    200 Hz setpoints (docs/betaflight-sitl.md §10.2). With the request the guest polls
    instead of halting; measured on this 2-core VM (haltpoll idle driver,
    ``guest_halt_poll_ns`` 0): 100 µs sleeps at SCHED_FIFO overshoot by 20 µs (p50) and
    up to 133-425 µs without it, by 9 µs and up to 112-169 µs with it. The cost is the idle
    CPUs' time, for as long as the firmware runs."""
    try:
        fd = os.open(path, os.O_WRONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    try:
        os.write(fd, (0).to_bytes(4, "little", signed=True))
    except OSError:
        os.close(fd)
        return None
    return fd


def realtime_priority_prefix(priority: int = 10) -> tuple[str, ...]:
    """Return ``("chrt", "-f", str(priority))`` if SCHED_FIFO is permitted here, else ``()``.

    Measured on a 2-core machine with three CPU hogs: without it SITL answered
    34 of 100 ``MSP_STATUS`` requests within 1 s and 45 % of ``MSP_SET_RAW_RC``
    frames; with it, all of them in 10 ms.  SITL needs about 25 % of one core.
    """
    global _RT_PREFIX
    if _RT_PREFIX is None:
        prefix = (shutil.which("chrt"), "-f", str(priority))
        _RT_PREFIX = prefix if _prefix_works(prefix) else ()
    return _RT_PREFIX



class SitlProcess:
    """Betaflight SITL in its own network namespace and a fresh working directory.

    Use as a context manager::

        with SitlProcess(install_betaflight_sitl()) as sitl:
            sitl.configure(["aux 0 0 0 1700 2100 0 0", "set serial_update_rate_hz = 1000"])
            msp = sitl.open_msp()           # TCP to UART1 (MSP; the receiver is RX_MSP)
            state = sitl.socket()           # UDP: sendto(pack_fdm_state(...), sitl.state_address)
            motors = sitl.socket(); motors.bind(sitl.motor_address)
            ...

    Parameters
    ----------
    binary : path
        The SITL executable (from :func:`install_betaflight_sitl`).
    workdir : path, optional
        Working directory (``eeprom.bin``, ``stdout.log``, ``stderr.log``);
        default a fresh temporary directory, removed on :meth:`stop` unless
        ``keep_workdir``.
    start_timeout_s : float
        Bound on the wait for TCP 5761 to listen after each start attempt.
    start_attempts : int
        Attempts per :meth:`start` (see there: a known start-up race).
    answer_timeout_s : float
        Bound on the first ``MSP_API_VERSION`` round trip of each attempt.
    check_pid_loop : bool
        After the handshake of each attempt, check that the firmware's PID loop runs
        (:func:`quadadrc.sitl.health.probe_pid_loop`); a stalled one is killed and
        started again within ``start_attempts``.
    keep_workdir : bool
        Keep the working directory after :meth:`stop` (for diagnostics).
    priority : sequence of str or "auto"
        Command prefix that sets SITL's scheduling, e.g. ``("chrt", "-f", "10")``.
        ``"auto"`` (default) uses :func:`realtime_priority_prefix`: SCHED_FIFO
        when permitted.  Without it, on a loaded machine SITL's scheduler is
        starved and more than half of the MSP requests go unanswered.
    """

    def __init__(self, binary: str | os.PathLike, workdir: str | os.PathLike | None = None,
                 *, start_timeout_s: float = 15.0, keep_workdir: bool = False,
                 priority: Sequence[str] | str = "auto", start_attempts: int = 4,
                 answer_timeout_s: float = 3.0, check_pid_loop: bool = True, cpu_awake: bool = True) -> None:
        self.binary = Path(binary)
        if not self.binary.is_file():
            raise SitlError(f"SITL binary not found: {self.binary}")
        self.start_timeout_s = start_timeout_s
        if priority == "auto":
            priority = realtime_priority_prefix()
        self.priority = tuple(priority)
        self._own_workdir = workdir is None
        self.keep_workdir = keep_workdir
        self.workdir = Path(workdir) if workdir is not None else None
        self.netns: NetworkNamespace | None = None
        self._proc: subprocess.Popen | None = None
        self._logs: list = []
        self.start_count = 0
        self.failed_starts = 0
        self.start_attempts = start_attempts
        self.answer_timeout_s = answer_timeout_s
        self.check_pid_loop = check_pid_loop
        #: Starts whose PID loop was found stalled (each was killed and retried).
        self.stalled_starts = 0
        #: The PID-loop check of the latest start (None: not checked).
        self.last_pid_loop: PidLoopVerdict | None = None
        self.last_start_duration_s: float | None = None
        self._stderr_path: Path | None = None
        #: Hold a 0 µs CPU wake-up latency request while the firmware runs (:func:`hold_cpu_awake`).
        self.cpu_awake = cpu_awake
        self._qos_fd: int | None = None
        #: True once the request was granted (False: not asked, or not possible here).
        self.cpu_awake_held = False

    # -- addresses inside the namespace -----------------------------------
    state_address = ("127.0.0.1", SITL_STATE_UDP_PORT)
    rc_address = ("127.0.0.1", SITL_RC_UDP_PORT)
    motor_address = ("127.0.0.1", SITL_PWM_UDP_PORT)
    uart1_address = ("127.0.0.1", SITL_UART1_TCP_PORT)

    # -- lifecycle ----------------------------------------------------------
    def __enter__(self) -> "SitlProcess":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def is_running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def start(self) -> None:
        """Start SITL and wait until UART1 answers MSP; retry a failed start (bounded).

        Creates the namespace and working directory on first use.  Betaflight
        4.6.0 SITL has a start-up race (its TCP library is not thread-safe and
        the listening stream can be dropped while it is being created): in
        about 1 of 10 starts TCP 5761 listens but never accepts, or its bind
        fails.  Each attempt is therefore checked with an ``MSP_API_VERSION``
        round trip and, if that fails, killed and started again, up to
        ``start_attempts`` times.

        Each attempt must also pass the PID-loop check (``check_pid_loop``): about 1 in
        15 starts of 4.6.0 SITL answers MSP with its PID loop stalled (gyro rate 0,
        ``BOOTGRACE`` never clears). Such a start is killed and retried like the others;
        when every attempt stalls, :class:`~quadadrc.sitl.errors.SitlStalledError`.
        """
        if self.is_running():
            raise SitlError("SITL is already running")
        if self.netns is None:
            self.netns = NetworkNamespace()
        if self.cpu_awake and self._qos_fd is None:
            self._qos_fd = hold_cpu_awake()
            self.cpu_awake_held = self._qos_fd is not None
        if self.workdir is None:
            self.workdir = Path(tempfile.mkdtemp(prefix="quadadrc-sitl-"))
        self.workdir.mkdir(parents=True, exist_ok=True)
        t0 = time.monotonic()
        failures = []
        stalls = 0
        for attempt in range(1, self.start_attempts + 1):
            try:
                self._spawn()
                self._wait_for_tcp(self.start_timeout_s)
                self._check_answers()
            except SitlStalledError as exc:
                stalls += 1
                self.stalled_starts += 1
                failures.append(f"attempt {attempt} (pid {self.pid}): {exc}; killed")
                self._kill()
                continue
            except SitlError as exc:
                failures.append(f"attempt {attempt}: {str(exc).splitlines()[0]}")
                self._kill()
                continue
            self.last_start_duration_s = time.monotonic() - t0
            self.failed_starts += len(failures)
            return
        self.failed_starts += len(failures)
        error = SitlError
        what = f"SITL did not come up in {self.start_attempts} attempts"
        if stalls == len(failures):
            error = SitlStalledError
            what = (f"Betaflight SITL started with its PID loop stalled in all {self.start_attempts} "
                    f"attempts (killed and restarted each time)")
        raise error(what + ":\n  " + "\n  ".join(failures) + "\n" + self.diagnostics())

    def _check_answers(self) -> None:
        """One ``MSP_API_VERSION`` round trip, then (``check_pid_loop``) the PID-loop check."""
        sock = self.open_msp(timeout_s=self.answer_timeout_s)
        try:
            if not self.check_pid_loop:
                return
            try:
                verdict = probe_pid_loop(sock)
            except OSError as exc:
                raise SitlError(f"MSP failed during the PID-loop check: {exc}") from None
            self.last_pid_loop = verdict
            if not verdict.running:
                raise SitlStalledError(verdict.reason)
        finally:
            sock.close()

    def _spawn(self) -> None:
        self.start_count += 1
        n = self.start_count
        out = open(self.workdir / f"stdout.{n}.log", "wb")
        err = open(self.workdir / f"stderr.{n}.log", "wb")
        self._logs = [out, err]
        self._stderr_path = self.workdir / f"stderr.{n}.log"
        argv, fds = self.netns.wrap_command([*parent_death_prefix(), *self.priority, str(self.binary)])
        self._proc = subprocess.Popen(
            argv, cwd=self.workdir, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
            pass_fds=fds, start_new_session=True,
        )

    def _wait_for_tcp(self, timeout_s: float) -> None:
        # Poll the namespace's TCP table instead of connecting: SITL serves one
        # client per UART and refuses (closes) a second one until it has noticed
        # that the previous one left, so a probe connection would race the test's.
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.is_running():
                raise SitlError(
                    f"SITL exited with code {self._proc.returncode} before TCP "
                    f"{SITL_UART1_TCP_PORT} opened\n{self.diagnostics()}"
                )
            if self._is_listening(SITL_UART1_TCP_PORT):
                return
            try:
                if b"failed!!" in self._stderr_path.read_bytes():
                    raise SitlError(f"SITL could not bind TCP {SITL_UART1_TCP_PORT} "
                                    "(start-up race or port in use)")
            except OSError:
                pass
            time.sleep(0.02)
        raise SitlError(
            f"SITL did not listen on TCP {SITL_UART1_TCP_PORT} within {timeout_s:.1f} s\n"
            f"{self.diagnostics()}"
        )

    def _is_listening(self, port: int) -> bool:
        try:
            with open(f"/proc/{self._proc.pid}/net/tcp") as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            return False
        for row in rows:
            fields = row.split()
            if len(fields) > 3 and fields[3] == "0A" and fields[1].endswith(f":{port:04X}"):
                return True
        return False

    def wait_exit(self, timeout_s: float = 10.0) -> int:
        """Wait for the process to exit by itself (after ``save``/``exit``); return its code."""
        if self._proc is None:
            raise SitlError("SITL was never started")
        try:
            return self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise SitlError(
                f"SITL did not exit within {timeout_s:.1f} s after a reboot request\n"
                f"{self.diagnostics()}"
            ) from None

    def wait_uart1_free(self, timeout_s: float = 2.0) -> bool:
        """Wait until SITL has seen every UART1 client leave (its stderr logs ``[NEW]UART1``
        on a connect and ``[CLS]UART1`` on a close); the next connection is then served.
        Returns False on timeout (the next connect retries or fails with its own message)."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                text = self._stderr_path.read_bytes() if self._stderr_path is not None else b""
            except OSError:
                text = b""
            if text.count(b"[CLS]UART1") >= text.count(b"[NEW]UART1"):
                return True
            if time.monotonic() >= deadline or not self.is_running():
                return False
            time.sleep(0.02)

    def restart(self) -> None:
        """Start again in the same namespace and working directory (keeps ``eeprom.bin``)."""
        self._kill()
        self.start()

    def _kill(self) -> None:
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()  # the only process we own; nsenter exec'd SITL with this pid
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
        for f in self._logs:
            f.close()
        self._logs = []

    def stop(self) -> str:
        """Kill SITL (always), close the namespace, return the diagnostics text."""
        self._kill()
        if self._qos_fd is not None:
            os.close(self._qos_fd)
            self._qos_fd = None
        text = self.diagnostics() if self.workdir is not None else ""
        if self.netns is not None:
            self.netns.close()
            self.netns = None
        if self.workdir is not None and self._own_workdir and not self.keep_workdir:
            shutil.rmtree(self.workdir, ignore_errors=True)
        self.last_diagnostics = text
        return text

    def diagnostics(self, max_chars: int = 4000) -> str:
        """The tail of SITL's stdout/stderr (all starts), minus the flash-write noise."""
        if self.workdir is None:
            return ""
        chunks = []
        for f in self._logs:
            with contextlib.suppress(Exception):
                f.flush()
        for path in sorted(self.workdir.glob("std*.log")):
            try:
                text = path.read_text(errors="replace")
            except OSError:
                continue
            lines = [ln for ln in text.splitlines() if not ln.startswith("[FLASH_ProgramWord]")]
            body = "\n".join(lines)
            chunks.append(f"--- {path.name} ---\n{body[-max_chars:]}")
        code = self._proc.poll() if self._proc is not None else None
        return (f"SITL pid={self.pid} exit={code} starts={self.start_count} "
                f"failed_starts={self.failed_starts} stalled_starts={self.stalled_starts} "
                f"cpu_awake={self.cpu_awake_held} workdir={self.workdir}\n" + "\n".join(chunks))

    # -- sockets and processes inside the namespace --------------------------
    def socket(self, family: int = socket.AF_INET, type: int = socket.SOCK_DGRAM) -> socket.socket:
        """A socket created in SITL's namespace (UDP by default)."""
        if self.netns is None:
            raise SitlError("SITL namespace not created (call start())")
        return self.netns.socket(family, type)

    def connect_tcp(self, port: int = SITL_UART1_TCP_PORT, timeout_s: float = 2.0) -> socket.socket:
        """Connect to a SITL UART over TCP (inside the namespace); TCP_NODELAY set."""
        s = self.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.settimeout(timeout_s)
        try:
            s.connect(("127.0.0.1", port))
        except OSError:
            s.close()
            raise
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return s

    def _connect_handshake(self, port: int, probe: bytes, expect: bytes, timeout_s: float,
                           what: str) -> tuple[socket.socket, bytes]:
        """Connect, send ``probe``, read until ``expect``; retry while SITL refuses.

        SITL accepts one client per UART; a connection made before it has
        processed the previous client's close is closed at once (reset / EOF).
        """
        deadline = time.monotonic() + timeout_s
        last: str = "no attempt"
        while time.monotonic() < deadline:
            try:
                s = self.connect_tcp(port, timeout_s=max(0.1, min(1.0, deadline - time.monotonic())))
            except OSError as exc:
                last = f"connect: {exc}"
                time.sleep(0.05)
                continue
            try:
                s.sendall(probe)
                reply = self._read_until(s, min(deadline, time.monotonic() + 1.0), expect, what)
                return s, reply
            except (OSError, SitlError) as exc:
                last = str(exc).splitlines()[0]
                s.close()
                if not self.is_running():
                    break
                time.sleep(0.05)
        raise SitlError(f"no {what} on TCP {port} within {timeout_s:.1f} s (last: {last}); "
                        "SITL serves one client per UART: is another connection to it open?\n"
                        f"{self.diagnostics()}")

    def open_msp(self, port: int = SITL_UART1_TCP_PORT, timeout_s: float = 5.0) -> socket.socket:
        """Connect to a UART for MSP, verified by an ``MSP_API_VERSION`` round trip.

        Returns the TCP socket (blocking, ``TCP_NODELAY``) with the reply consumed.
        Close other connections to the same UART first: SITL serves one client.
        """
        probe = _msp_v1_encode(1)  # MSP_API_VERSION
        s, reply = self._connect_handshake(port, probe, b"$M>", timeout_s, "MSP reply")
        rest = reply[reply.index(b"$M>"):]
        # consume the rest of the API_VERSION frame (size 3 + checksum)
        deadline = time.monotonic() + 1.0
        buf = bytearray(rest)
        while len(buf) < 6 or len(buf) < 6 + buf[3]:
            s.settimeout(max(0.01, deadline - time.monotonic()))
            chunk = s.recv(64)
            if not chunk:
                raise SitlError("MSP connection closed during handshake")
            buf += chunk
        s.settimeout(None)
        return s

    def popen(self, args: Sequence[str], **kwargs) -> subprocess.Popen:
        """Start a helper process inside SITL's namespace (``subprocess.Popen`` arguments)."""
        if self.netns is None:
            raise SitlError("SITL namespace not created (call start())")
        argv, fds = self.netns.wrap_command(args)
        kwargs["pass_fds"] = tuple(kwargs.get("pass_fds", ())) + fds
        return subprocess.Popen(argv, **kwargs)

    # -- CLI ------------------------------------------------------------------
    def cli(self, commands: Iterable[str], *, timeout_s: float = 10.0,
            leave: str = "exit noreboot") -> str:
        """Enter the CLI on UART1 (``#``), run ``commands``, leave, return the transcript.

        Each command waits for the ``# `` prompt that follows its output.
        ``leave`` is sent last: ``"exit noreboot"`` (default; SITL keeps
        running), ``"save"`` or ``"exit"`` (both reboot, which in SITL means the
        process exits with code 0; see :meth:`configure`), or ``None`` to stay
        in CLI mode (arming is then blocked by the ``CLI`` flag).
        """
        deadline = time.monotonic() + timeout_s
        transcript = bytearray()
        s, banner = self._connect_handshake(SITL_UART1_TCP_PORT, b"#", b"\n# ",
                                            max(0.1, deadline - time.monotonic()), "CLI prompt")
        transcript += banner
        with s:
            try:
                for command in commands:
                    s.sendall(command.encode() + b"\n")
                    transcript += self._read_until_prompt(s, deadline, repr(command))
                if leave:
                    s.sendall(leave.encode() + b"\n")
                    if "noreboot" in leave and leave.startswith("exit"):
                        transcript += self._read_until(s, deadline, b"no reboot", repr(leave))
                    else:
                        # reboots: SITL exits and closes the socket
                        transcript += self._read_until_closed(s, deadline)
            except (SitlError, OSError) as exc:
                time.sleep(0.1)
                if not self.is_running():  # e.g. "aux 0" alone segfaults 4.6.0 SITL
                    raise SitlError(f"SITL died during the CLI session ({exc}); exit code "
                                    f"{self._proc.returncode}\n{self.diagnostics()}") from exc
                raise
        text = transcript.decode(errors="replace")
        for line in text.splitlines():
            if "###ERROR" in line or "Invalid name" in line or "Unknown command" in line:
                raise SitlError(f"CLI rejected a command: {line.strip()}\ntranscript:\n{text}")
        return text

    def configure(self, commands: Iterable[str], *, timeout_s: float = 20.0) -> str:
        """Run CLI ``commands``, ``save`` (SITL exits), restart it; return the transcript.

        Use for settings that need a reboot (features, motor protocol, serial
        rates).  ``eeprom.bin`` in the working directory keeps them.
        """
        text = self.cli(commands, timeout_s=timeout_s, leave="save")
        code = self.wait_exit(timeout_s=timeout_s)
        if code != 0:
            raise SitlError(f"SITL exited with {code} after save\n{self.diagnostics()}")
        self.restart()
        return text

    def _read_until_prompt(self, s: socket.socket, deadline: float, what: str) -> bytes:
        return self._read_until(s, deadline, b"\n# ", what)

    @staticmethod
    def _read_until(s: socket.socket, deadline: float, marker: bytes, what: str) -> bytes:
        buf = bytearray()
        while marker not in buf:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SitlError(f"CLI timed out waiting after {what}; got:\n"
                                f"{buf.decode(errors='replace')[-2000:]}")
            s.settimeout(remaining)
            try:
                chunk = s.recv(65536)
            except socket.timeout:
                continue
            if not chunk:
                raise SitlError(f"CLI connection closed after {what}; got:\n"
                                f"{buf.decode(errors='replace')[-2000:]}")
            buf += chunk
        return bytes(buf)

    @staticmethod
    def _read_until_closed(s: socket.socket, deadline: float) -> bytes:
        buf = bytearray()
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SitlError("SITL did not close the CLI connection after a reboot command; got:\n"
                                + buf.decode(errors="replace")[-2000:])
            s.settimeout(remaining)
            try:
                chunk = s.recv(65536)
            except socket.timeout:
                continue
            except ConnectionResetError:
                return bytes(buf)
            if not chunk:
                return bytes(buf)
            buf += chunk
