"""Issue 8 for the flight log, replay and plot: no byte, file, value or disk fault crashes
the writer's caller; readers raise only FlightLogError or list every problem; replay never
says "reproduced" for a log it could not check entirely; outputs are complete or absent.

The genuine log is written here with FlightLogWriter from an OuterLoop run (so replay of
the intact file must reproduce it: exit 0); every hostile file is derived from it."""
from __future__ import annotations

import errno
import functools
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadadrc.cli import main
from quadadrc.core import OuterLoop
from quadadrc.runtime import flightlog
from quadadrc.runtime.flightlog import (MAGIC, FlightLogError, FlightLogWriter, encode_chunk, encode_header,
                                        read_flight_log, write_flight_log_tables)
from quadadrc.runtime.loop import RUNTIME_FIELDS, default_outer_params
from quadadrc.runtime.replay import (EXIT_DIFFERS, EXIT_REPRODUCED, EXIT_UNCHECKED, EXIT_UNUSABLE,
                                     EXIT_WRITE_FAILED, run_replay)
from quadadrc.runtime.safety import STATE_CODES
from quadadrc.runtime.types import FlightState

FLYING, DISARMED = STATE_CODES[FlightState.FLYING], STATE_CODES[FlightState.DISARMED]


def hostile(examples: int) -> settings:
    return settings(max_examples=examples, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- a genuine log

def write_genuine_log(path, n_fly=120, n_ground=10, max_batch=16, event_every=25):
    """Ground rows, then FLYING rows whose setpoints are OuterLoop's own: a log that
    replay must reproduce exactly."""
    params = default_outer_params()
    clock = [0.0]
    outer = None
    with FlightLogWriter(path, RUNTIME_FIELDS, config={"outer_params": params}, clock=lambda: clock[0],
                         max_batch=max_batch, thread=False) as w:
        for i in range(n_ground + n_fly):
            t = clock[0] = i * 0.005
            pose = (0.2 * math.sin(t), 0.1 * math.cos(t), 0.5 + 0.1 * t, 0.01, 0.02 * math.sin(3 * t), -0.01)
            row = {"t_s": t, "pose_t_s": t, "pose_fresh": 1, "pose_accepted": 1, "use_controller": 0,
                   "state_code": DISARMED if i < n_ground else FLYING,
                   **{f"pose_{a}": v for a, v in zip(("x_m", "y_m", "z_m", "psi_rad", "theta_rad", "phi_rad"), pose)}}
            if i >= n_ground:
                if outer is None:
                    outer = OuterLoop(params, pos=pose[:3])
                ref = {"pos": (0.0, 0.0, 1.0), "vel": (0.0, 0.0, 0.1), "acc": (0.0, 0.0, 0.0), "yaw": 0.0}
                out = outer.step(pose, ref, fresh=True)
                row.update({"ref_x_m": 0.0, "ref_y_m": 0.0, "ref_z_m": 1.0, "ref_vx_mps": 0.0, "ref_vy_mps": 0.0,
                            "ref_vz_mps": 0.1, "ref_ax_mps2": 0.0, "ref_ay_mps2": 0.0, "ref_az_mps2": 0.0,
                            "ref_psi_rad": 0.0, "setpoint_roll_rad": out.phi_ref,
                            "setpoint_pitch_rad": out.theta_ref, "setpoint_thrust_n": out.thrust_n,
                            "use_controller": 1})
            if i % event_every == 0:
                w.event(t, "note", f"tick {i}", i=i)
            w.append_named(row)
    return path


@functools.lru_cache(maxsize=None)
def genuine_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as d:
        return write_genuine_log(Path(d) / "g.qalog").read_bytes()


def header_end(data: bytes) -> int:
    return len(MAGIC) + 8 + int.from_bytes(data[8:12], "little")


def split_chunks(data: bytes) -> list[bytes]:
    """The chunks of an intact log, as byte strings."""
    pos, out = header_end(data), []
    while pos < len(data):
        n = int.from_bytes(data[pos + 4:pos + 8], "little")
        out.append(data[pos:pos + 12 + n])
        pos += 12 + n
    return out


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("hostile")


def _file(directory: Path, data: bytes) -> Path:
    p = directory / f"h{random.getrandbits(48):012x}.qalog"
    p.write_bytes(data)
    return p


def read_or_refuse(path: Path):
    """read_flight_log raises FlightLogError (one line naming the file) or returns a log
    whose records are consistent; anything else fails the test."""
    try:
        log = read_flight_log(path)
    except FlightLogError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return None
    reader = log.header["reader"]
    assert all(isinstance(p, str) and "\n" not in p for p in reader["problems"])
    assert reader["complete"] == (not reader["problems"])
    seq = log.records["seq"]
    assert np.all(np.diff(seq) > 0)
    assert reader["discarded_bytes"] <= reader["file_bytes"]
    return log


def same_rows_as_genuine(log) -> None:
    """Every record read is the genuine record with the same counter, bit for bit."""
    genuine = genuine_log()
    idx = log.records["seq"].astype(int)
    assert np.all(idx < len(genuine.records))
    assert log.records.tobytes() == genuine.records[idx].tobytes()


@functools.lru_cache(maxsize=None)
def genuine_log():
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "g.qalog"
        p.write_bytes(genuine_bytes())
        return read_flight_log(p)


def replay_code(path: Path) -> int:
    return run_replay(path, quiet=True)


# --------------------------------------------------------------------------- the baseline

def test_the_genuine_log_is_intact_and_replay_reproduces_it(scratch):
    p = _file(scratch, genuine_bytes())
    log = read_flight_log(p)
    assert log.header["reader"]["problems"] == [] and log.header["reader"]["closed"]
    assert len(log.records) == 130 and [e["message"] for e in log.events][:2] == ["tick 0", "tick 25"]
    assert replay_code(p) == EXIT_REPRODUCED
    other = default_outer_params()
    other["z"] = dict(other["z"], k1z=other["z"]["k1z"] * 1.5)
    assert run_replay(p, quiet=True, outer_params=other) == EXIT_DIFFERS


# --------------------------------------------------------------------------- hostile bytes

@hostile(250)
@given(data=st.binary(max_size=3000), with_magic=st.booleans())
def test_arbitrary_bytes_are_refused_or_read_with_problems(scratch, data, with_magic):
    p = _file(scratch, (MAGIC + data) if with_magic else data)
    log = read_or_refuse(p)
    if log is not None:
        assert log.header["reader"]["problems"]        # no end marker in random bytes
    p.unlink()


@hostile(120)
@given(flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)), min_size=1, max_size=4),
       check_replay=st.booleans())
def test_byte_flips_are_caught_and_never_reproduced(scratch, flips, check_replay):
    data = bytearray(genuine_bytes())
    for where, xor in flips:
        data[int(where * len(data))] ^= xor
    p = _file(scratch, bytes(data))
    log = read_or_refuse(p)
    changed = [k for k, (a, b) in enumerate(zip(data, genuine_bytes())) if a != b]
    if log is None:
        assert changed and changed[0] < header_end(genuine_bytes())
    elif changed:
        assert log.header["reader"]["problems"], "a flipped byte went unnoticed"
        same_rows_as_genuine(log)
        if check_replay:
            assert replay_code(p) in (EXIT_UNCHECKED, EXIT_DIFFERS, EXIT_UNUSABLE)
    p.unlink()


def _cut_offsets(data: bytes) -> list[int]:
    """Every offset class: each byte of magic, header prefix and the header's first and
    last bytes; each byte around every chunk boundary; a stride through the payloads."""
    hend = header_end(data)
    cuts = set(range(0, 40)) | set(range(hend - 8, hend + 20))
    pos = hend
    for chunk in split_chunks(data):
        cuts |= set(range(pos - 2, pos + 14))
        pos += len(chunk)
    cuts |= set(range(hend, len(data), 53)) | {len(data) - 1}
    return sorted(c for c in cuts if 0 <= c < len(data))


def test_every_class_of_truncation_is_reported_and_never_reproduced(scratch):
    data = genuine_bytes()
    hend = header_end(data)
    genuine = genuine_log()
    cuts = _cut_offsets(data)
    assert len(cuts) > 400
    for k, cut in enumerate(cuts):
        p = _file(scratch, data[:cut])
        log = read_or_refuse(p)
        if cut < hend:
            assert log is None, cut
        else:
            assert log is not None and log.header["reader"]["problems"], cut
            assert log.records.tobytes() == genuine.records[:len(log.records)].tobytes()
            if k % 20 == 0:
                assert replay_code(p) == EXIT_UNCHECKED, cut
        p.unlink()


@hostile(120)
@given(ops=st.lists(st.tuples(st.sampled_from(["dup", "swap", "drop", "move"]), st.integers(0, 10 ** 6),
                              st.integers(0, 10 ** 6)), min_size=1, max_size=3))
def test_duplicated_reordered_or_missing_chunks_are_reported(scratch, ops):
    chunks = split_chunks(genuine_bytes())
    mutated = list(chunks)
    for op, a, b in ops:
        i, j = a % len(mutated), b % len(mutated)
        if op == "dup":
            mutated.insert(j, mutated[i])
        elif op == "swap":
            mutated[i], mutated[j] = mutated[j], mutated[i]
        elif op == "drop" and len(mutated) > 1:
            del mutated[i]
        elif op == "move":
            mutated.insert(j, mutated.pop(i))
    data = genuine_bytes()
    p = _file(scratch, data[:header_end(data)] + b"".join(mutated))
    log = read_or_refuse(p)
    assert log is not None
    if mutated != chunks:
        assert log.header["reader"]["problems"], ops
        assert replay_code(p) != EXIT_REPRODUCED
    else:
        assert not log.header["reader"]["problems"]
    same_rows_as_genuine(log)
    p.unlink()


_JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                                 max_size=4), max_leaves=12)


def _mutate_header(header: dict, how: str, key: str, value, index: int) -> object:
    h = json.loads(json.dumps(header))
    fields = h["fields"]
    if how == "replace":
        return value
    if how == "delete":
        h.pop(key, None)
    elif how == "set":
        h[key] = value
    elif how == "field-set":
        fields[index % len(fields)][key if key in ("name", "unit", "doc") else "name"] = value
    elif how == "field-dup":
        fields.append(dict(fields[index % len(fields)]))
    elif how == "field-drop":
        del fields[index % len(fields)]
    elif how == "many-fields":
        h["fields"] = [{"name": f"f{k}"} for k in range(5000)]
    elif how == "record-size":
        h["record_size"] = value if isinstance(value, int) else index
    return h


@hostile(200)
@given(how=st.sampled_from(["replace", "delete", "set", "field-set", "field-dup", "field-drop", "many-fields",
                            "record-size"]),
       key=st.sampled_from(["format", "version", "fields", "record_size", "config", "name", "unit", "doc",
                            "reader", "flush_interval_s"]),
       value=_JSON, index=st.integers(0, 200))
def test_crc_valid_but_malformed_headers_are_refused_in_one_line(scratch, how, key, value, index):
    data = genuine_bytes()
    header = json.loads(data[16:header_end(data)])
    mutated = _mutate_header(header, how, key, value, index)
    blob = json.dumps(mutated).encode()
    p = _file(scratch, encode_header(blob) + data[header_end(data):])
    log = read_or_refuse(p)
    if log is not None:
        assert log.records.dtype.names == tuple(f["name"] for f in log.header["fields"])
        code = replay_code(p)
        assert code in (EXIT_REPRODUCED, EXIT_DIFFERS, EXIT_UNCHECKED, EXIT_UNUSABLE)
        if code == EXIT_REPRODUCED:           # only when the header still describes the records
            assert [f["name"] for f in mutated["fields"]] == [f["name"] for f in header["fields"]]
            assert mutated["record_size"] == header["record_size"]
    else:                                   # refused: the header really changed (True is not 1 here)
        assert json.dumps(mutated, sort_keys=True) != json.dumps(header, sort_keys=True)
    p.unlink()


@hostile(100)
@given(which=st.integers(0, 10 ** 6),
       payload=st.one_of(st.binary(max_size=64), _JSON.map(lambda v: json.dumps(v).encode()),
                         st.just(b'{"a":' * 50_000 + b"1" + b"}" * 50_000)))
def test_crc_valid_chunks_with_hostile_payloads(scratch, which, payload):
    data = genuine_bytes()
    chunks = split_chunks(data)
    i = which % len(chunks)
    chunks[i] = encode_chunk(chunks[i][:4], payload)
    p = _file(scratch, data[:header_end(data)] + b"".join(chunks))
    log = read_or_refuse(p)
    assert log is not None
    problems = log.header["reader"]["problems"]
    try:
        an_event = chunks[i][:4] == b"QAE1" and isinstance(json.loads(payload), dict)
    except (ValueError, RecursionError):
        an_event = False
    if chunks[i] != split_chunks(data)[i] and not an_event:     # another JSON object is a valid event
        assert problems
    if problems:
        assert replay_code(p) != EXIT_REPRODUCED
    p.unlink()


def test_first_chunk_crc_failure_is_not_reproduced(scratch, capsys):
    data = bytearray(genuine_bytes())
    event0, chunk1 = split_chunks(bytes(data))[:2]                 # chunk 0 is the tick-0 event
    assert chunk1[:4] == b"QAD1"
    rows = (len(chunk1) - 12) // genuine_log().records.dtype.itemsize
    first_data = header_end(data) + len(event0)
    data[first_data + 20] ^= 0x40
    p = _file(scratch, bytes(data))
    log = read_flight_log(p)
    problems = log.header["reader"]["problems"]
    assert any(f"chunk 1 at byte {first_data}" in q and "CRC" in q for q in problems), problems
    assert any(f"records 0–{rows - 1} missing" in q for q in problems), problems
    assert len(log.records) == 130 - rows
    assert main(["replay", str(p)]) == EXIT_UNCHECKED
    out = capsys.readouterr().out
    assert "NOT fully checked" in out and "reproduced" not in out.replace("NOT", "")


def test_no_airborne_iteration_is_not_reproduced(scratch, capsys):
    p = scratch / "ground.qalog"
    write_genuine_log(p, n_fly=0, n_ground=40)
    assert read_flight_log(p).header["reader"]["problems"] == []
    assert main(["replay", str(p)]) == EXIT_UNCHECKED
    assert "no airborne iteration" in capsys.readouterr().out


# --------------------------------------------------------------------------- paths that are not files

def _no_hang(fn, timeout_s=5.0):
    box = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001
            box["exc"] = exc
    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout_s)
    assert not t.is_alive(), "hung"
    return box


def test_reader_refuses_fifo_device_directory_empty_and_missing(tmp_path):
    fifo = tmp_path / "pipe.qalog"
    os.mkfifo(fifo)
    empty = tmp_path / "empty.qalog"
    empty.write_bytes(b"")
    for path, needle in ((fifo, "FIFO"), (Path("/dev/zero"), "character device"), (tmp_path, "directory"),
                         (empty, "empty"), (tmp_path / "missing.qalog", "cannot read")):
        box = _no_hang(lambda: read_flight_log(path))
        assert isinstance(box.get("exc"), FlightLogError) and needle in str(box["exc"]), (path, box)
    assert main(["replay", str(fifo)]) == EXIT_UNUSABLE
    assert main(["plot", str(fifo), "--out", str(tmp_path / "f")]) == 2


def test_header_not_utf8_and_not_an_object(tmp_path):
    tail = genuine_bytes()[header_end(genuine_bytes()):]
    for blob, needle in ((b"\xff\xfe{}", "UTF-8"), (b"[1, 2]", "list"), (b"{", "not JSON"),
                         (b"[" * 50_000 + b"]" * 50_000, "not JSON")):
        p = tmp_path / "h.qalog"
        p.write_bytes(encode_header(blob) + tail)
        with pytest.raises(FlightLogError, match=needle):
            read_flight_log(p)


def test_writer_refuses_unusable_paths_before_flight(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    (tmp_path / "file").write_text("x")
    cases = [(tmp_path, "directory"), (fifo, "FIFO"), (Path("/dev/null"), "character device"),
             (tmp_path / "file" / "log.qalog", "cannot create")]
    for path, needle in cases:
        for overwrite in (False, True):
            box = _no_hang(lambda: FlightLogWriter(path, overwrite=overwrite))
            exc = box.get("exc")
            assert isinstance(exc, OSError) and needle in str(exc) and "\n" not in str(exc), (path, box)
    w = FlightLogWriter(tmp_path / "new" / "dir" / "log.qalog")     # missing directories are created
    w.close()
    assert read_flight_log(w.path).header["reader"]["problems"] == []


def test_writer_header_write_failure_leaves_no_file(tmp_path, monkeypatch):
    def full(fd, data):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(flightlog.os, "write", full)
    with pytest.raises(OSError, match="No space left"):
        FlightLogWriter(tmp_path / "log.qalog")
    monkeypatch.undo()
    assert not (tmp_path / "log.qalog").exists()


# --------------------------------------------------------------------------- writer faults

class FlakyDisk:
    """os.write that fails with the given errnos on chosen calls, the first failure of
    each run after a partial write (half the bytes land)."""

    def __init__(self, fail_calls: set, errnos=(errno.ENOSPC, errno.EIO)):
        self.real = os.write
        self.fail_calls, self.errnos, self.calls = fail_calls, errnos, 0
        self.partial_done = set()

    def __call__(self, fd, data):
        k = self.calls
        self.calls += 1
        if k in self.fail_calls:
            if k not in self.partial_done and len(data) > 1:
                self.partial_done |= {k, self.calls}
                self.fail_calls.add(self.calls)      # the continuation fails
                return self.real(fd, bytes(data[:len(data) // 2]))
            raise OSError(self.errnos[k % len(self.errnos)], os.strerror(self.errnos[k % len(self.errnos)]))
        return self.real(fd, data)


def _fly_like_caller(w: FlightLogWriter, n: int, clock: list) -> None:
    """What the loop does: append a row every 5 ms, an event now and then; any exception fails."""
    row = [0.0] * (w.n_fields - 1)
    for i in range(n):
        clock[0] = i * 0.005
        row[0] = clock[0]
        row[1] = float(i)
        w.append(row)
        if i % 37 == 0:
            w.event(clock[0], "note", f"e{i}", i=i)
        if i % 10 == 0:
            time.sleep(0.0005)             # let a writer thread write batch by batch


@pytest.mark.parametrize("thread", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_write_errors_mid_flight_never_reach_the_caller(tmp_path, monkeypatch, thread, seed):
    rng = random.Random(seed)
    clock = [0.0]
    w = FlightLogWriter(tmp_path / "f.qalog", clock=lambda: clock[0], thread=thread, max_batch=8)
    disk = FlakyDisk({rng.randrange(1, 40) for _ in range(6)})
    monkeypatch.setattr(flightlog.os, "write", disk)
    _fly_like_caller(w, 600, clock)
    w.close()
    monkeypatch.undo()
    assert w.write_errors > 0 and w.rows_lost > 0 and w.last_error and not w.ok
    assert w.records_written + w.rows_lost == 600
    assert w.stats["rows_lost"] == w.rows_lost and w.stats["ok"] is False
    log = read_flight_log(w.path)
    assert len(log.records) == w.records_written
    assert log.records["t_s"].tolist() == [s * 0.005 for s in log.records["seq"].astype(int)]
    assert log.header["reader"]["problems"]
    if log.header["reader"]["closed"]:
        assert any("missing" in p or "write errors" in p for p in log.header["reader"]["problems"])


def test_unrecoverable_partial_write_is_skipped_by_the_reader(tmp_path, monkeypatch):
    clock = [0.0]
    w = FlightLogWriter(tmp_path / "f.qalog", clock=lambda: clock[0], thread=False, max_batch=8)
    monkeypatch.setattr(flightlog.os, "write", FlakyDisk({10}))
    monkeypatch.setattr(flightlog.os, "ftruncate", lambda fd, n: (_ for _ in ()).throw(OSError(errno.EIO, "EIO")))
    _fly_like_caller(w, 300, clock)
    w.close()
    monkeypatch.undo()
    log = read_flight_log(w.path)
    problems = log.header["reader"]["problems"]
    assert any("skipped to the next valid chunk" in p for p in problems), problems
    assert len(log.records) == w.records_written and log.records["seq"][-1] == 299


class Weird:
    def __float__(self):
        raise RuntimeError("no float for you")

    def __repr__(self):
        raise RuntimeError("no repr either")


def _gen():
    yield 1.0
    raise RuntimeError("generator broke")


BAD_ROWS = st.one_of(st.none(), st.text(max_size=5), st.integers(-10 ** 400, 10 ** 400), st.floats(),
                     st.lists(st.one_of(st.floats(), st.none(), st.text(max_size=3), st.integers(-10 ** 400, 10 ** 400),
                                        st.just(Weird())), max_size=120),
                     st.just(Weird()), st.just({"a": 1}), st.builds(_gen), st.just(np.zeros(3)),
                     st.just(np.full(200, np.inf)))


@hostile(150)
@given(rows=st.lists(BAD_ROWS, min_size=1, max_size=12))
def test_bad_rows_never_raise_and_keep_the_counter(tmp_path_factory, rows):
    p = tmp_path_factory.mktemp("rows") / "f.qalog"
    with FlightLogWriter(p, thread=False) as w:
        for r in rows:
            w.append(r)
            w.append_named(r if isinstance(r, dict) else {"t_s": r})
    log = read_flight_log(p)
    assert log.header["reader"]["problems"] == []
    assert len(log.records) == 2 * len(rows) == w.records_written
    assert w.bad_rows <= 2 * len(rows)


def _circular():
    a = []
    a.append(a)
    return a


def _deep(n):
    v = []
    for _ in range(n):
        v = [v]
    return v


BAD_EVENT_DATA = [
    {"loop": _circular()}, {"weird": Weird()}, {"deep": _deep(100_000)}, {"huge": "x" * 2_000_000},
    {"surrogate": "\ud800"}, {"nan": math.nan, "arr": np.arange(3)}, {"bytes": b"\x00\xff"},
    {"set": {1, 2}}, {"big": 10 ** 500},
]


@pytest.mark.parametrize("thread", [False, True])
def test_unserialisable_or_huge_events_never_raise(tmp_path, thread):
    p = tmp_path / "f.qalog"
    with FlightLogWriter(p, thread=thread) as w:
        for k, data in enumerate(BAD_EVENT_DATA):
            w.event(float(k), "note", f"event {k}", **data)
        w.event(Weird(), Weird(), "\udcff" * 3)
        w.transition(object())
        w.append([0.0] * (w.n_fields - 1))
    assert w.bad_events >= 3 and w.events_truncated == 1 and w.internal_errors == 0
    log = read_flight_log(p)
    assert log.header["reader"]["problems"] == []
    assert [e["message"] for e in log.events[:len(BAD_EVENT_DATA)]] == [f"event {k}" for k in range(len(BAD_EVENT_DATA))]
    assert len(log.events) == len(BAD_EVENT_DATA) + 2
    assert all(len(json.dumps(e)) <= flightlog.MAX_EVENT_BYTES for e in log.events)


def test_a_stalled_disk_bounds_memory_and_close_returns(tmp_path, monkeypatch):
    """The writer thread blocks in os.write: the queue stays under max_queue_bytes (oldest
    batches dropped and counted) and close() returns after close_timeout_s."""
    gate = threading.Event()
    real = os.write

    def stalled(fd, data):
        gate.wait(10)
        return real(fd, data)

    clock = [0.0]
    w = FlightLogWriter(tmp_path / "f.qalog", clock=lambda: clock[0], max_batch=8, max_queue_bytes=20_000,
                        close_timeout_s=0.3)
    monkeypatch.setattr(flightlog.os, "write", stalled)
    row = [0.0] * (w.n_fields - 1)
    peak = 0
    for i in range(3000):
        clock[0] = i * 0.005
        w.append(row)
        peak = max(peak, w._queue_bytes)
    assert peak <= 20_000 and w.rows_dropped > 2000
    t0 = time.monotonic()
    w.close()
    assert time.monotonic() - t0 < 1.0 and w.close_timed_out
    gate.set()
    deadline = time.monotonic() + 5
    while w._fd is not None and time.monotonic() < deadline:
        time.sleep(0.01)
    monkeypatch.undo()
    assert w._fd is None                     # the thread closed the file once the disk returned
    log = read_flight_log(w.path)
    assert len(log.records) == w.records_written == 3000 - w.rows_dropped
    assert any("missing" in p for p in log.header["reader"]["problems"])


def test_a_removed_file_is_reported(tmp_path):
    clock = [0.0]
    w = FlightLogWriter(tmp_path / "f.qalog", clock=lambda: clock[0], thread=False)
    os.unlink(w.path)
    _fly_like_caller(w, 100, clock)
    w.close()
    assert w.file_removed and w.write_errors == 1 and "removed" in w.last_error


def test_append_after_close_and_a_raising_clock(tmp_path):
    calls = [0]

    def clock():
        calls[0] += 1
        if calls[0] % 3 == 0:
            raise RuntimeError("clock broke")
        return 0.0
    w = FlightLogWriter(tmp_path / "f.qalog", clock=lambda: 0.0, thread=False)
    w.clock = clock
    for _ in range(10):
        w.append([1.0] * (w.n_fields - 1))
    w.close()
    w.close()
    w.append([1.0])
    w.event(0.0, "note", "late")
    w.flush()
    assert w.rows_after_close == 1 and w.events_after_close == 1 and w.internal_errors >= 1
    assert len(read_flight_log(w.path).records) == 10


# --------------------------------------------------------------------------- replay outputs

def test_replay_never_writes_over_its_input(tmp_path):
    src = write_genuine_log(tmp_path / "flight.qalog")
    before = src.read_bytes()
    os.symlink(src, tmp_path / "sym.qalog")
    os.link(src, tmp_path / "hard.qalog")
    (tmp_path / "sub").mkdir()
    for out in (src, tmp_path / "sym.qalog", tmp_path / "hard.qalog", tmp_path / "sub" / ".." / "flight.qalog"):
        for force in ([], ["--force"]):
            assert main(["replay", str(src), "--out", str(out), *force]) == EXIT_UNUSABLE, out
    assert src.read_bytes() == before


def test_replay_refuses_existing_output_unless_forced(tmp_path, capsys):
    src = write_genuine_log(tmp_path / "flight.qalog")
    out = tmp_path / "replay.qalog"
    out.write_bytes(b"previous result")
    assert main(["replay", str(src), "--out", str(out)]) == EXIT_UNUSABLE
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"previous result"
    assert main(["replay", str(src), "--out", str(out), "--force", "--quiet"]) == EXIT_REPRODUCED
    replayed = read_flight_log(out)
    assert replayed.header["reader"]["problems"] == [] and len(replayed.records) == 120
    for bad in (tmp_path, tmp_path / "no" / "dir" / "x.qalog"):
        assert main(["replay", str(src), "--out", str(bad), "--force"]) == EXIT_UNUSABLE
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.qalog", "replay.qalog"]


def test_replay_output_write_failure_leaves_nothing(tmp_path, monkeypatch, capsys):
    src = write_genuine_log(tmp_path / "flight.qalog")
    monkeypatch.setattr(flightlog.os, "write", FlakyDisk(set(range(1, 10 ** 6))))
    code = main(["replay", str(src), "--out", str(tmp_path / "replay.qalog")])
    monkeypatch.undo()
    assert code == EXIT_WRITE_FAILED
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.qalog"]
    assert "Traceback" not in capsys.readouterr().err


SIGNAL_RUNS = [(seed, sig) for seed in range(3) for sig in (signal.SIGINT, signal.SIGTERM)]


@pytest.fixture(scope="module")
def long_log(tmp_path_factory):
    return write_genuine_log(tmp_path_factory.mktemp("long") / "long.qalog", n_fly=30_000, max_batch=256,
                             event_every=1000)


CHILD = "import sys; from quadadrc.cli import main; print('ready', flush=True); sys.exit(main(sys.argv[1:]))"


@pytest.mark.parametrize("seed,sig", SIGNAL_RUNS)
def test_signals_during_replay_leave_the_output_complete_or_absent(long_log, tmp_path, seed, sig):
    """SIGINT/SIGTERM at a seeded random moment of `quadadrc replay --out` (reading,
    replaying, writing, renaming): exit 128 + signal with no output, or a complete one."""
    rng = random.Random(seed * 7919 + sig)
    out = tmp_path / "replay.qalog"
    proc = subprocess.Popen([sys.executable, "-c", CHILD, "replay", str(long_log), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    assert proc.stdout.readline() == b"ready\n"
    time.sleep(rng.uniform(0.0, 1.5))
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)

    assert b"Traceback" not in err, err.decode()
    # -sig: the signal came while `quadadrc` parsed its arguments, before any handler (nothing written)
    assert proc.returncode in (128 + sig, -sig, EXIT_REPRODUCED), (proc.returncode, err)
    assert [p.name for p in tmp_path.iterdir() if p.name != "replay.qalog"] == []      # no temporary file
    if out.exists():
        log = read_flight_log(out)
        assert log.header["reader"]["problems"] == [] and len(log.records) == 30_000
    else:
        assert proc.returncode in (128 + sig, -sig)


# --------------------------------------------------------------------------- plot and tables outputs

def test_plot_checks_its_directory_and_writes_only_inside(tmp_path, capsys):
    src = write_genuine_log(tmp_path / "flight.qalog")
    (tmp_path / "afile").write_text("x")
    assert main(["plot", str(src), "--out", str(tmp_path / "afile")]) == 2
    figs = tmp_path / "figs"
    figs.mkdir()
    outside = tmp_path / "outside.png"
    outside.write_bytes(b"not yours")
    os.symlink(outside, figs / "timing.png")
    assert main(["plot", str(src), "--out", str(figs)]) == 2
    assert "--force" in capsys.readouterr().err and outside.read_bytes() == b"not yours"
    assert main(["plot", str(src), "--out", str(figs), "--force"]) == 0
    assert outside.read_bytes() == b"not yours"
    assert not (figs / "timing.png").is_symlink() and (figs / "timing.png").read_bytes()[:4] == b"\x89PNG"
    assert not [p for p in figs.iterdir() if p.name.startswith(".")]


def test_plot_warns_about_a_damaged_log(tmp_path, capsys):
    data = genuine_bytes()
    p = tmp_path / "cut.qalog"
    p.write_bytes(data[:len(data) - 100])
    assert main(["plot", str(p)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "truncated" in err
    assert (tmp_path / "cut-figures" / "timing.png").exists()


def test_tables_refuse_existing_outputs_unless_forced(tmp_path):
    src = write_genuine_log(tmp_path / "flight.qalog")
    out = tmp_path / "tables"
    paths = write_flight_log_tables(src, out)
    assert set(paths) == {"parquet", "csv", "events", "header"}
    from quadadrc.runtime.logtools import OutputError
    with pytest.raises(OutputError, match="--force"):
        write_flight_log_tables(src, out)
    write_flight_log_tables(src, out, force=True)
    assert sorted(p.name for p in out.iterdir()) == ["events.json", "header.json", "timeseries.csv",
                                                     "timeseries.parquet"]


ODD_LOGS = {   # name: (fields, rows, plot exit, replay exit)
    "seq only": ([], [], 2, EXIT_UNUSABLE),
    "no rows": (flightlog.FLIGHT_FIELDS, [], 0, EXIT_UNCHECKED),
    "all NaN": (flightlog.FLIGHT_FIELDS, [[math.nan] * len(flightlog.FLIGHT_FIELDS)] * 5, None, EXIT_UNCHECKED),
    "all inf": (flightlog.FLIGHT_FIELDS, [[math.inf] * len(flightlog.FLIGHT_FIELDS)] * 5, None, EXIT_UNCHECKED),
    "absurd values": (flightlog.FLIGHT_FIELDS, [[v] * len(flightlog.FLIGHT_FIELDS) for v in (1e308, -1e308)], 1,
                      EXIT_UNCHECKED),
    "garbage states": (flightlog.FLIGHT_FIELDS, [[float(i)] * len(flightlog.FLIGHT_FIELDS) for i in range(-3, 6)],
                       None, EXIT_UNCHECKED),
    "sim names collide": (["t_s", "x_m", "pose_x_m"], [[0.0, 1.0, 2.0], [1.0, 2.0, 3.0]], None, EXIT_UNUSABLE),
}


@pytest.mark.parametrize("name", sorted(ODD_LOGS))
def test_odd_but_valid_logs_end_with_a_documented_code(tmp_path, capsys, name):
    """Logs whose file is intact but whose contents are odd: no traceback, a documented
    exit code, never "reproduced" (nothing was compared)."""
    fields, rows, plot_code, replay_code_expected = ODD_LOGS[name]
    p = tmp_path / "odd.qalog"
    with FlightLogWriter(p, fields) as w:
        for r in rows:
            w.append(r)
    assert main(["replay", str(p)]) == replay_code_expected
    if plot_code is not None:
        assert main(["plot", str(p), "--out", str(tmp_path / "figs")]) == plot_code
        err = capsys.readouterr().err
        assert (plot_code == 1) == ("cannot draw" in err)
        assert not [f for f in (tmp_path / "figs").iterdir() if f.name.startswith(".")]
