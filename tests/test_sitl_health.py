"""The SITL launcher notices a firmware whose PID loop is stalled and restarts it.

A stand-in "firmware" (a small Python program run by :class:`SitlProcess` in the
private network namespace the test creates, exactly as it runs Betaflight SITL) serves
MSP on TCP 5761 and answers ``MSP_STATUS`` with a frozen PID cycle time for its first
starts, as Betaflight 4.6.0 SITL does in about 1 start of 15 (issue 10), then with a
moving one. No real firmware is needed; root is (for the namespace).
"""
from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import pytest

from quadadrc.sitl import SitlError, SitlProcess, netns_unavailable_reason
from quadadrc.sitl.errors import SitlStalledError
from quadadrc.sitl.health import PID_LOOP_MIN_SAMPLES, PID_LOOP_PROBE_S, pid_loop_verdict

ROOT = Path(__file__).resolve().parents[1]

# --------------------------------------------------------------------------
# The criterion (no process needed)
# --------------------------------------------------------------------------


def test_moving_cycle_time_is_a_running_loop():
    # Given replies as a healthy 4.6.0 SITL sends them (measured values)
    v = pid_loop_verdict([142, 144], 0.04)
    # then two different, non-zero cycle times decide at once
    assert v is not None and v.running and v.cycle_times_us == (142, 144)
    # a loop that started late (0, then a measurement) is running too
    assert pid_loop_verdict([0, 0, 87], 0.06).running


def test_zero_cycle_time_throughout_is_stalled_never_ran():
    n = PID_LOOP_MIN_SAMPLES
    assert pid_loop_verdict([0] * (n - 1), PID_LOOP_PROBE_S) is None       # not enough replies yet
    assert pid_loop_verdict([0] * n, PID_LOOP_PROBE_S / 2) is None          # not long enough yet
    v = pid_loop_verdict([0] * n, PID_LOOP_PROBE_S)
    assert v is not None and not v.running
    assert f"cycle time 0 µs in all {n} replies" in v.reason and "never ran" in v.reason


def test_frozen_cycle_time_is_stalled_stopped():
    v = pid_loop_verdict([125] * 10, 1.2)
    assert not v.running and "125 µs in all 10" in v.reason and "stopped" in v.reason
    # a last reply of 0 after a real one is not "running"
    assert pid_loop_verdict([125, 0], 0.04) is None


def test_too_few_replies_is_not_running():
    v = pid_loop_verdict([90], 2 * PID_LOOP_PROBE_S)
    assert not v.running and "only 1 MSP_STATUS replies" in v.reason


# --------------------------------------------------------------------------
# A stand-in firmware in a namespace
# --------------------------------------------------------------------------

FAKE_FIRMWARE = r'''#!{python}
"""Serves MSP on TCP 5761 like SITL's UART1. Start n (counted in ./starts) reports a
frozen PID cycle time (0 µs) while n <= int(./stall_first), a moving one after."""
import socket, sys
from pathlib import Path
sys.path.insert(0, {src!r})
from quadadrc.msp import commands as msp
from quadadrc.msp.codec import Decoder, encode_v1

starts = Path("starts")
n = int(starts.read_text()) + 1 if starts.exists() else 1
starts.write_text(str(n))
stalled = n <= int(Path("stall_first").read_text())
srv = socket.socket()
srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
srv.bind(("0.0.0.0", 5761))
srv.listen(1)
k = 0
while True:
    conn, _ = srv.accept()
    dec = Decoder()
    while True:
        data = conn.recv(4096)
        if not data:
            break
        for f in dec.feed(data):
            if f.cmd == msp.MSP_API_VERSION:
                conn.sendall(encode_v1(f.cmd, msp.pack_api_version(0, 1, 47), ">"))
            elif f.cmd == msp.MSP_STATUS:
                k += 1
                cycle = 0 if stalled else 125 + (k * 37) % 29
                conn.sendall(encode_v1(f.cmd, msp.pack_status(cycle_time_us=cycle, arming_disable_flags=1 << 9,
                                                              arming_disable_flag_count=29), ">"))
    conn.close()
'''


@pytest.fixture
def fake_firmware(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("the launcher runs the firmware in a private network namespace, which needs root")
    reason = netns_unavailable_reason()
    if reason is not None:
        pytest.skip(f"cannot create a network namespace: {reason}")
    exe = tmp_path / "fake_sitl"
    exe.write_text(FAKE_FIRMWARE.replace("{python}", sys.executable).replace("{src!r}", repr(str(ROOT / "src"))))
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)

    def make(stall_first: int, attempts: int) -> SitlProcess:
        work = tmp_path / "work"
        work.mkdir()
        (work / "stall_first").write_text(str(stall_first))
        return SitlProcess(exe, work, priority=(), start_attempts=attempts, answer_timeout_s=2.0)

    return make


def test_stalled_starts_are_killed_and_restarted(fake_firmware):
    # Given a firmware whose first two starts have a stalled PID loop
    sitl = fake_firmware(stall_first=2, attempts=4)
    try:
        # when it is started
        sitl.start()
        # then the launcher saw both stalls, killed those processes and kept the third
        assert sitl.start_count == 3 and sitl.stalled_starts == 2 and sitl.failed_starts == 2
        assert (sitl.workdir / "starts").read_text() == "3"
        assert sitl.is_running()
        assert sitl.last_pid_loop is not None and sitl.last_pid_loop.running
        assert len(set(sitl.last_pid_loop.cycle_times_us)) >= 2
        assert "stalled_starts=2" in sitl.diagnostics()
        # and a restart (as after `save`) is checked again, here healthy at once
        sitl.restart()
        assert sitl.start_count == 4 and sitl.stalled_starts == 2
    finally:
        sitl.stop()


def test_every_start_stalled_ends_in_a_clear_error(fake_firmware):
    sitl = fake_firmware(stall_first=99, attempts=3)
    try:
        with pytest.raises(SitlStalledError) as info:
            sitl.start()
    finally:
        sitl.stop()
    text = str(info.value)
    assert isinstance(info.value, SitlError)
    assert text.startswith("Betaflight SITL started with its PID loop stalled in all 3 attempts")
    for attempt in (1, 2, 3):
        assert f"attempt {attempt} (pid " in text
    assert text.count("MSP_STATUS cycle time 0 µs in all") == 3 and "never ran" in text
    assert sitl.start_count == 3 and sitl.stalled_starts == 3 and not sitl.is_running()


def test_check_can_be_switched_off(fake_firmware):
    sitl = fake_firmware(stall_first=99, attempts=1)
    sitl.check_pid_loop = False
    try:
        sitl.start()
        assert sitl.start_count == 1 and sitl.stalled_starts == 0 and sitl.last_pid_loop is None
    finally:
        sitl.stop()


def test_firmware_dies_with_the_process_that_started_it(fake_firmware, tmp_path):
    """A test runner killed by a timeout or ``kill -9`` leaves no firmware behind (an orphaned
    Betaflight SITL spins at real-time priority, 25-30 % of a core, until the machine stops):
    the firmware is started with a parent-death signal (``setpriv --pdeathsig KILL``)."""
    import signal
    import subprocess
    import time

    from quadadrc.sitl.process import parent_death_prefix

    if not parent_death_prefix():
        pytest.skip("util-linux setpriv with --pdeathsig is not installed")
    sitl = fake_firmware(stall_first=0, attempts=1)     # only for its executable and work dir
    child = subprocess.Popen([sys.executable, "-c", (
        "import os, signal, sys\n"
        f"sys.path.insert(0, {str(ROOT / 'src')!r})\n"
        "from quadadrc.sitl import SitlProcess\n"
        f"s = SitlProcess({str(sitl.binary)!r}, {str(sitl.workdir)!r}, priority=(), start_attempts=1)\n"
        "s.start()\n"
        "print(s.pid, flush=True)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n")], stdout=subprocess.PIPE, text=True)
    out, _ = child.communicate(timeout=30)
    assert child.returncode == -signal.SIGKILL, out
    pid = int(out.split()[0])
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(pid, signal.SIGKILL)
        raise AssertionError(f"the firmware (pid {pid}) outlived the process that started it")


def _cpu_latency_target_us() -> int:
    """The kernel's aggregate PM QoS CPU latency target (reading the device returns it)."""
    fd = os.open("/dev/cpu_dma_latency", os.O_RDONLY)
    try:
        return int.from_bytes(os.read(fd, 4), "little", signed=True)
    finally:
        os.close(fd)


def test_the_cpus_are_kept_awake_while_the_firmware_runs_and_released_after(fake_firmware):
    """A 0 µs CPU wake-up latency request (PM QoS) is held from start to stop, so a VM's
    idle vCPUs poll instead of halting while the firmware paces itself with short sleeps."""
    if not os.path.exists("/dev/cpu_dma_latency"):
        pytest.skip("no /dev/cpu_dma_latency (PM QoS) on this kernel")
    before = _cpu_latency_target_us()
    if before == 0:
        pytest.skip("another process already holds a 0 µs CPU latency request")
    sitl = fake_firmware(stall_first=0, attempts=1)
    try:
        sitl.start()
        assert sitl.cpu_awake_held and _cpu_latency_target_us() == 0
        assert "cpu_awake=True" in sitl.diagnostics()
        sitl.restart()                                   # a restart keeps the one request
        assert _cpu_latency_target_us() == 0
    finally:
        sitl.stop()
    assert _cpu_latency_target_us() == before
