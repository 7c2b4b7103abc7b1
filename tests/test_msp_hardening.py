"""No packet, byte or file may drop the drone: the MSP decoder, client, sink and fake FC
against line noise, bogus headers, truncated frames and failing transports (issue 8).

Everything here runs on injected clocks over an in-memory link, so every number is
deterministic; the hypothesis tests are derandomised.
"""

from __future__ import annotations

import errno
import logging
import struct

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from quadadrc.msp import commands as msp
from quadadrc.msp.codec import DEFAULT_MAX_PAYLOAD_BYTES, Decoder, Frame, encode_v1, encode_v2, xor_checksum
from quadadrc.msp.fake_fc import MSP_PORT_INBUF_SIZE, FakeFlightController
from quadadrc.msp.transport import MspClient, Transport, TransportClosedError
from quadadrc.runtime.sink import MspSetpointSink, RateLimitedLog
from quadadrc.runtime.types import AttitudeSetpoint
from quadadrc.sticks import StickMap

FUZZ = settings(max_examples=250, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
TICK_S = 0.005  # the fly loop's period
PENDING_BOUND = DEFAULT_MAX_PAYLOAD_BYTES + 8  # longest frame (v2: 8 header + payload + 1) minus 1


class Clock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class MemoryEnd(Transport):
    """One end of an in-memory byte link; ``fail_send`` / ``fail_receive`` make it raise."""

    def __init__(self, name: str) -> None:
        super().__init__(name=name)
        self.inbox = bytearray()
        self.peer: MemoryEnd | None = None
        self.fail_send: OSError | None = None
        self.fail_receive: OSError | None = None

    def _send_some(self, data: memoryview) -> int:
        if self.fail_send is not None:
            raise self.fail_send
        assert self.peer is not None
        self.peer.inbox += data
        return len(data)

    def _receive_available(self) -> bytes:
        if self.fail_receive is not None:
            raise self.fail_receive
        data = bytes(self.inbox)
        self.inbox.clear()
        return data

    def _close_resource(self) -> None:
        pass


def memory_link() -> tuple[MemoryEnd, MemoryEnd]:
    host, fc = MemoryEnd("host"), MemoryEnd("fc")
    host.peer, fc.peer = fc, host
    return host, fc


def wire(frame: Frame) -> bytes:
    """Exact wire bytes of a decoded frame (also v1 command 255, which encode_v1 refuses)."""
    if frame.version == 1 and frame.cmd == 255:
        size = len(frame.payload)
        fields = struct.pack("<BBH", 255, 255, size) if size >= 255 else struct.pack("<BB", size, 255)
        body = fields + frame.payload
        return b"$M" + frame.direction.encode() + body + bytes((xor_checksum(body),))
    return frame.encode()


def split_points(data: bytes, draw: st.DrawFn, max_cuts: int = 20) -> list[bytes]:
    cuts = sorted(draw(st.lists(st.integers(0, len(data)), max_size=max_cuts)))
    chunks, previous = [], 0
    for cut in cuts + [len(data)]:
        chunks.append(data[previous:cut])
        previous = cut
    return chunks


# Replies Betaflight sends on our link, byte-exact from the packers.
REPLIES = [
    encode_v1(msp.MSP_SET_RAW_RC, b"", ">"),
    encode_v1(msp.MSP_STATUS, msp.pack_status(flight_mode_flags=1), ">"),
    encode_v1(msp.MSP_ATTITUDE, msp.pack_attitude(1.5, -2.0, 90.0), ">"),
    encode_v1(msp.MSP_RC, msp.pack_rc([1500, 1500, 1500, 1100, 2000, 2000, 1000, 1000]), ">"),
    encode_v2(msp.MSP_SET_RAW_RC, b"", 0, ">"),
]


def bogus_header(version: int, cmd: int, size: int, direction: bytes = b">") -> bytes:
    """A header announcing ``size`` payload bytes that never come."""
    if version == 1:
        if size < 255:
            return b"$M" + direction + bytes((size, cmd))
        return b"$M" + direction + struct.pack("<BBH", 255, cmd, size)
    return b"$X" + direction + struct.pack("<BHH", 0, cmd, size)


BOGUS_SIZES = (200, 254, 255, 320, 321, 1000, 4096, 65535)
BOGUS_CASES = [
    pytest.param(version, cmd, size, id=f"v{version}-cmd{cmd}-size{size}")
    for version in (1, 2)
    for cmd in (77, msp.MSP_STATUS, msp.MSP_BOXNAMES)  # unknown, tight bound, 320 bound
    for size in BOGUS_SIZES
]


def run_trickle(client: MspClient, fc_end: MemoryEnd, clock: Clock, header: bytes, ticks: int,
                split: bool = False) -> list[int]:
    """Bogus ``header``, then one valid reply per 5 ms tick (with ``split``, each cut in
    two halves written a tick apart), polling every tick. Returns each reply's delay:
    ticks between the write of its last byte and the poll that returns it."""
    writes: list[list[bytes]] = [[header] for _ in range(1)] + [[] for _ in range(ticks - 1)]
    last_byte_tick = []
    for tick in range(ticks):
        reply = REPLIES[tick % len(REPLIES)]
        if not split:
            writes[tick].append(reply)
            last_byte_tick.append(tick)
        elif tick + 1 < ticks:
            writes[tick].append(reply[: len(reply) // 2])
            writes[tick + 1].append(reply[len(reply) // 2 :])
            last_byte_tick.append(tick + 1)
    delays: list[int] = []
    for tick in range(ticks):
        clock.t += TICK_S
        for chunk in writes[tick]:
            fc_end.write(chunk)
        for frame in client.poll():
            index = len(delays)
            assert frame.encode() == REPLIES[index % len(REPLIES)]
            delays.append(tick - last_byte_tick[index])
    return delays


@pytest.mark.parametrize("version, cmd, size", BOGUS_CASES)
def test_bogus_header_then_a_trickle_of_replies_every_reply_arrives_at_once(version, cmd, size) -> None:
    """The reported bug: before the fix a header announcing up to 4096 bytes withheld
    every later reply while the trickle kept the old input-based resync from firing.
    Now every reply is returned by the poll that reads its last byte: 0 ticks late."""
    host, fc_end = memory_link()
    clock = Clock()
    client = MspClient(host, clock=clock)
    delays = run_trickle(client, fc_end, clock, bogus_header(version, cmd, size), ticks=200)
    assert len(delays) == 200 and max(delays) == 0
    stats = client.decoder.stats
    assert stats.frames_ok == 200 and stats.crc_errors == 0
    # every bogus header is rejected by exactly one rule, and costs exactly its '$'
    assert stats.oversize_frames + stats.implausible_frames + stats.lookahead_resyncs == 1
    assert stats.bytes_dropped == len(bogus_header(version, cmd, size))
    assert client.decoder.pending_bytes == 0


@pytest.mark.parametrize("version, cmd, size", [(1, 77, 254), (2, 0x3000, 320), (1, msp.MSP_BOXNAMES, 300)])
def test_bogus_header_then_replies_split_across_reads_are_not_broken(version, cmd, size) -> None:
    # A header the size rules admit is pending; each reply is cut in two reads.
    host, fc_end = memory_link()
    clock = Clock()
    client = MspClient(host, clock=clock)
    delays = run_trickle(client, fc_end, clock, bogus_header(version, cmd, size), ticks=100, split=True)
    assert len(delays) == 99 and max(delays) == 0  # the 100th is still half-sent
    assert client.decoder.stats.lookahead_resyncs == 1


def test_the_bug_reproduced_without_the_new_rules_and_the_age_rule_alone_bounds_it() -> None:
    # Framing rules only (no size bounds, no look-ahead, no expiry): a v2 header
    # announcing 65535 bytes withholds 200 replies (1 s): the failsafe case.
    framing_only = Decoder(65535, response_max_payload_bytes={}, lookahead=False)
    stream = bogus_header(2, 77, 65535) + b"".join(REPLIES[k % 5] for k in range(200))
    assert framing_only.feed(stream) == []
    assert framing_only.pending_bytes == len(stream)
    # The age rule alone (rule 5, measured from the header's own '$', not from the
    # newest input) frees the trickle after stale_partial_frame_s = 50 ms.
    host, fc_end = memory_link()
    clock = Clock()
    client = MspClient(host, Decoder(65535, response_max_payload_bytes={}, lookahead=False), clock=clock)
    delays = run_trickle(client, fc_end, clock, bogus_header(2, 77, 65535), ticks=200)
    assert len(delays) == 200
    assert 10 <= max(delays) <= 11  # held 50 ms (+ one tick of polling), then all at once
    assert delays[12:] == [0] * 188
    assert client.decoder.stats.stale_resyncs == 1


def test_a_partial_frame_expires_by_its_own_age_while_bytes_keep_arriving() -> None:
    decoder = Decoder(65535, response_max_payload_bytes={}, lookahead=False)
    decoder.feed(bogus_header(1, 77, 1000), now_s=0.0)
    for k in range(1, 10):  # noise without '$' every 10 ms keeps the input "fresh"
        decoder.feed(b"\x00\x11", now_s=0.01 * k)
        assert decoder.expire(0.01 * k, 0.05) == []
        assert decoder.pending_bytes == (7 + 2 * k if 0.01 * k <= 0.05 else 0)
    assert decoder.stats.stale_resyncs == 1
    # A real frame whose bytes take 40 ms to arrive (slow UART) is not given up.
    real = encode_v1(msp.MSP_STATUS, msp.pack_status(), ">")
    decoder.feed(real[:10], now_s=1.00)
    assert decoder.expire(1.04, 0.05) == []
    assert decoder.pending_age_s(1.04) == pytest.approx(0.04)
    assert decoder.feed(real[10:], now_s=1.04) == [Frame(1, ">", msp.MSP_STATUS, 0, msp.pack_status())]
    assert decoder.pending_age_s(1.04) is None


def test_per_command_bounds_follow_the_payload_layouts() -> None:
    bounds = msp.RESPONSE_MAX_PAYLOAD_BYTES
    longest_status = msp.pack_status(flight_mode_flags=(1 << 151) | 1) + b"\x2a\x00"  # + core temperature
    assert len(longest_status) == 39 <= bounds[msp.MSP_STATUS] == bounds[msp.MSP_STATUS_EX]
    assert len(msp.pack_rc([1500] * msp.MAX_RC_CHANNELS)) == 36 <= bounds[msp.MSP_RC]
    assert len(msp.pack_attitude(0, 0, 0)) == 6 <= bounds[msp.MSP_ATTITUDE]
    assert len(msp.pack_api_version()) == 3 <= bounds[msp.MSP_API_VERSION]
    assert bounds[msp.MSP_SET_RAW_RC] > 0 and bounds[msp.MSP_SET_ARMING_DISABLED] > 0  # empty acks
    assert max(bounds.values()) == DEFAULT_MAX_PAYLOAD_BYTES == 320  # Betaflight's reply buffer
    decoder = Decoder()
    status = encode_v1(msp.MSP_STATUS, longest_status, ">")
    assert decoder.feed(status) == [Frame(1, ">", msp.MSP_STATUS, 0, longest_status)]
    # One byte over the bound is rejected at the header; a request is not bounded by it.
    too_long = encode_v1(msp.MSP_STATUS, bytes(65), ">")
    assert decoder.feed(too_long[:5]) == [] and decoder.pending_bytes == 0
    assert decoder.stats.implausible_frames == 1
    request = encode_v1(msp.MSP_STATUS, bytes(65), "<")
    assert decoder.feed(request) == [Frame(1, "<", msp.MSP_STATUS, 0, bytes(65))]
    # Unknown commands get the overall limit: 320 passes, 321 does not.
    assert decoder.feed(encode_v2(0x3000, bytes(320), 0, ">")) == [Frame(2, ">", 0x3000, 0, bytes(320))]
    assert decoder.feed(encode_v2(0x3000, bytes(321), 0, ">")[:8]) == [] and decoder.pending_bytes == 0
    assert decoder.stats.oversize_frames == 1


def test_a_valid_frame_inside_a_complete_valid_frame_wins_whatever_the_reads() -> None:
    # A bogus header whose announced span swallows a real reply and happens to pass
    # its checksum: the real reply is returned, the bogus frame is not.
    real = REPLIES[2]
    body = bytes((len(real) + 2, 77)) + b"\x00" + real + b"\x00"
    bogus = b"$M>" + body + bytes((xor_checksum(body),))
    assert Decoder(lookahead=False).feed(bogus) == [Frame(1, ">", 77, 0, body[2:])]
    for cut in range(len(bogus) + 1):
        decoder = Decoder()
        assert decoder.feed(bogus[:cut]) + decoder.feed(bogus[cut:]) == [Frame(1, ">", msp.MSP_ATTITUDE, 0,
                                                                              msp.pack_attitude(1.5, -2.0, 90.0))]
        assert decoder.stats.lookahead_resyncs == 1


# ----------------------------------------------------------------- hypothesis


@st.composite
def good_frames(draw: st.DrawFn) -> Frame:
    """Valid frames within their bounds, of the commands we use and of any other."""
    version = draw(st.sampled_from([1, 2]))
    direction = draw(st.sampled_from(["<", ">", "!"]))
    known = sorted(msp.RESPONSE_MAX_PAYLOAD_BYTES)
    cmd = draw(st.one_of(st.sampled_from(known), st.integers(0, 254 if version == 1 else 0xFFFF)))
    bound = DEFAULT_MAX_PAYLOAD_BYTES
    if direction != "<":
        bound = msp.RESPONSE_MAX_PAYLOAD_BYTES.get(cmd, bound)
    payload = draw(st.binary(max_size=bound))
    if version == 1:
        return Frame(1, direction, draw(st.integers(0, 254)) if cmd > 254 else cmd, 0, payload)
    return Frame(2, direction, cmd, draw(st.integers(0, 255)), payload)


extreme_sizes = st.one_of(st.integers(0, 0xFFFF), st.sampled_from([0, 1, 6, 200, 254, 255, 256, 320, 321, 4096, 65535]))


@st.composite
def hostile_bytes(draw: st.DrawFn) -> bytes:
    """Line noise, headers announcing extreme lengths, truncated frames, bad checksums, and
    checksum-valid garbage frames swallowing a valid frame."""
    kind = draw(st.sampled_from(["noise", "header", "truncated", "bad_checksum", "nested"]))
    if kind == "noise":
        return draw(st.binary(max_size=24))
    if kind == "header":
        version = draw(st.sampled_from([1, 2]))
        cmd = draw(st.one_of(st.sampled_from(sorted(msp.RESPONSE_MAX_PAYLOAD_BYTES)), st.integers(0, 255)))
        return bogus_header(version, cmd, draw(extreme_sizes), draw(st.sampled_from([b"<", b">", b"!"])))
    frame = wire(draw(good_frames()))
    if kind == "nested":
        padding = st.binary(max_size=8)
        payload = (draw(padding) + frame + draw(padding))[:DEFAULT_MAX_PAYLOAD_BYTES]
        return draw(st.sampled_from([encode_v1(77, payload, ">"), encode_v2(0x3000, payload, 0, "!")]))
    if kind == "truncated":
        return frame[: draw(st.integers(1, len(frame) - 1))]
    return frame[:-1] + bytes((frame[-1] ^ draw(st.integers(1, 255)),))


def occurrences(stream: bytes, needle: bytes) -> list[int]:
    """Every offset of ``needle`` in ``stream``, overlapping ones included."""
    found, at = [], stream.find(needle)
    while at >= 0:
        found.append(at)
        at = stream.find(needle, at + 1)
    return found


def has_inner_frame(frame_wire: bytes) -> bool:
    return bool(Decoder().feed(frame_wire[1:]))


@FUZZ
@given(data=st.lists(st.one_of(st.binary(max_size=64), hostile_bytes()), max_size=30).map(b"".join),
       chunking=st.data(), ages=st.lists(st.floats(0.0, 0.2), max_size=30))
def test_any_bytes_never_raise_and_memory_stays_bounded(data: bytes, chunking: st.DataObject, ages: list) -> None:
    decoder = Decoder()
    decoded: list[Frame] = []
    now = 0.0
    for index, chunk in enumerate(split_points(data, chunking.draw, max_cuts=30)):
        now += ages[index] if index < len(ages) else 0.001
        decoded += decoder.feed(chunk, now_s=now)
        assert decoder.pending_bytes <= PENDING_BOUND
        decoded += decoder.expire(now, 0.05)
        age = decoder.pending_age_s(now)
        assert age is None or 0.0 <= age <= 0.05
    # every byte is in a returned frame, dropped, or pending
    assert sum(len(wire(f)) for f in decoded) + decoder.stats.bytes_dropped + decoder.pending_bytes == len(data)


@FUZZ
@given(items=st.lists(st.one_of(good_frames().map(lambda f: ("good", f)), hostile_bytes().map(lambda b: ("junk", b))),
                      max_size=16),
       chunking=st.data())
def test_valid_frames_among_hostile_bytes_arrive_in_order_with_no_added_delay(items: list, chunking: st.DataObject) -> None:
    """Property, for valid frames G (within their bounds, no valid frame inside):

    * every G is returned, in stream order, by the very feed() that supplies its last
      byte (no added latency, whatever the garbage before it announces);
    * the only way to lose a G is a checksum-valid frame F made of garbage that starts
      before G and ends strictly inside G (F is then returned instead): the check
      below finds such an F in the stream for every lost G.
    """
    stream, goods = b"", []
    for kind, value in items:
        if kind == "good":
            frame_wire = wire(value)
            assume(not has_inner_frame(frame_wire))
            goods.append((value, len(stream), len(stream) + len(frame_wire)))
            stream += frame_wire
        else:
            stream += value
    # Each valid frame's bytes occur once in the stream, so a returned frame equal to one
    # is that one (garbage may embed copies of frames, which then come back as theirs).
    for _, start, stop in goods:
        assume(occurrences(stream, stream[start:stop]) == [start])
    chunks = split_points(stream, chunking.draw)
    chunk_ends, end = [], 0
    for chunk in chunks:
        end += len(chunk)
        chunk_ends.append(end)
    decoder = Decoder()
    returned = []
    for index, chunk in enumerate(chunks):
        returned += [(frame, index) for frame in decoder.feed(chunk)]
        assert decoder.pending_bytes <= PENDING_BOUND
    next_good, lost, spurious = 0, [], []
    for frame, index in returned:
        match = next((k for k in range(next_good, len(goods)) if goods[k][0] == frame), None)
        if match is None:
            spurious.append(frame)
            continue
        lost += goods[next_good:match]
        next_good = match + 1
        last_byte_chunk = next(i for i, e in enumerate(chunk_ends) if e >= goods[match][2])
        assert index == last_byte_chunk
    lost += goods[next_good:]
    for frame, start, stop in lost:
        explanations = [at < start < at + len(wire(f)) < stop for f in spurious for at in occurrences(stream, wire(f))]
        assert any(explanations), f"lost {frame} at {start}..{stop} without a garbage frame overlapping it"


@FUZZ
@given(data=st.lists(st.one_of(hostile_bytes(), good_frames().map(wire)), max_size=14).map(b"".join),
       chunking=st.data())
def test_the_frames_returned_do_not_depend_on_read_boundaries(data: bytes, chunking: st.DataObject) -> None:
    whole = Decoder().feed(data)
    pieces = Decoder()
    assert [f for chunk in split_points(data, chunking.draw) for f in pieces.feed(chunk)] == whole


UNPACKERS = [
    ("unpack_status", msp.unpack_status),
    ("unpack_status_ex", lambda p: msp.unpack_status(p, extended=True)),
    ("unpack_attitude", msp.unpack_attitude),
    ("unpack_rc", msp.unpack_rc),
    ("unpack_api_version", msp.unpack_api_version),
    ("unpack_boxids", msp.unpack_boxids),
    ("unpack_fc_variant", msp.unpack_fc_variant),
    ("unpack_fc_version", msp.unpack_fc_version),
    ("unpack_set_raw_rc", msp.unpack_set_raw_rc),
]


@pytest.mark.parametrize("name, unpack", UNPACKERS, ids=[n for n, _ in UNPACKERS])
@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(payload=st.one_of(st.binary(max_size=64), st.binary(min_size=300, max_size=DEFAULT_MAX_PAYLOAD_BYTES)))
def test_payload_decoders_raise_only_value_error(name: str, unpack, payload: bytes) -> None:
    try:
        unpack(payload)
    except ValueError:
        pass


@st.composite
def telemetry_frames(draw: st.DrawFn) -> Frame:
    """Replies (and stray requests) of the commands the sink parses, any payload within bounds."""
    cmd = draw(st.sampled_from([msp.MSP_STATUS, msp.MSP_STATUS_EX, msp.MSP_ATTITUDE, msp.MSP_RC,
                                msp.MSP_SET_RAW_RC, 77]))
    payload = draw(st.binary(max_size=msp.RESPONSE_MAX_PAYLOAD_BYTES.get(cmd, 64)))
    return Frame(draw(st.sampled_from([1, 2])), draw(st.sampled_from(["<", ">", "!"])), cmd, 0, payload)


@settings(max_examples=150, deadline=None, derandomize=True, database=None)
@given(frames=st.lists(telemetry_frames(), max_size=10))
def test_the_sink_counts_every_malformed_reply_and_never_raises(frames: list) -> None:
    host, fc_end = memory_link()
    clock = Clock()
    sink = MspSetpointSink(host, StickMap(), telemetry_rate_hz=0, clock=clock)
    for frame in frames:
        fc_end.write(frame.encode())
    assert sink.poll() == len(frames)
    replies = [f for f in frames if f.direction != "<"]
    assert sink.stats.replies == len(replies)
    assert sink.stats.error_replies == sum(f.is_error for f in replies)
    assert 0 <= sink.stats.bad_payloads <= len(replies) - sink.stats.error_replies


# ------------------------------------------------------------ the sink, in flight

CALIBRATION = {"angle_limit_deg": 45.0, "hover": {"us": 1420, "thrust_n": 0.45 * 9.81}}
HOVER = AttitudeSetpoint(0.02, -0.01, 0.0, 4.4)


def flight_rig(**sink_options):
    host, fc_end = memory_link()
    clock = Clock()
    fc = FakeFlightController(fc_end, clock=clock)
    sink = MspSetpointSink(host, StickMap.from_calibration(CALIBRATION), clock=clock, **sink_options)
    return sink, fc, clock


def fly_tick(sink: MspSetpointSink, fc: FakeFlightController, clock: Clock, arm: bool = True,
             setpoint: AttitudeSetpoint | None = HOVER) -> bool:
    """One loop iteration as loop.py runs it: poll, check the link, send, and the FC serves."""
    clock.t += TICK_S
    sink.poll(clock.t)
    ok = sink.link_ok(clock.t)
    sink.send(setpoint, arm, clock.t, poll=False)
    fc.service()
    return ok


def arm(sink, fc, clock) -> None:
    for _ in range(10):  # ARM low, throttle low
        fly_tick(sink, fc, clock, arm=False, setpoint=None)
    for _ in range(10):  # ARM high, throttle still low: arms
        fly_tick(sink, fc, clock, arm=True, setpoint=None)
    for _ in range(10):  # hover
        fly_tick(sink, fc, clock)
    assert fc.armed and sink.fc_armed and sink.link_ok()


NOISE = [bogus_header(2, 77, 65535), bogus_header(1, 77, 254), b"\x00\xff\x24\x4d", bogus_header(2, 0x3000, 320),
         encode_v1(msp.MSP_STATUS, msp.pack_status(), ">")[:9], REPLIES[3][:-1] + b"\x00", b"$M>\xff\x74\x2c\x01"]


def test_a_noisy_line_never_drops_the_link_or_disarms() -> None:
    """Noise from the FC every 100 ms for 2 s (all kinds above): every tick's link_ok is
    True, the reply age never exceeds one tick, and the FC stays armed."""
    sink, fc, clock = flight_rig()
    arm(sink, fc, clock)
    worst_age = 0.0
    for tick in range(400):
        if tick % 20 == 0:
            fc.inject_bytes(NOISE[(tick // 20) % len(NOISE)])
        assert fly_tick(sink, fc, clock)
        worst_age = max(worst_age, sink.reply_age_s(clock.t))
        assert fc.armed
    assert worst_age <= TICK_S + 1e-9
    assert fc.bytes_injected == sum(len(NOISE[k % len(NOISE)]) for k in range(20))
    stats = sink.client.decoder.stats
    assert stats.frames_ok >= 400 and sink.stats.bad_payloads == 0 and sink.stats.read_errors == 0


def test_replies_the_fc_truncates_or_corrupts_cost_only_themselves() -> None:
    sink, fc, clock = flight_rig()
    arm(sink, fc, clock)
    count = {"n": 0}

    def every_seventh_truncated(request: Frame, data: bytes) -> bytes:
        count["n"] += 1
        return data[: len(data) // 2] if count["n"] % 7 == 0 else data

    fc.reply_filter = every_seventh_truncated
    sink.poll(clock.t)  # replies sent before the filter
    replies_before = sink.stats.replies
    for _ in range(200):
        assert fly_tick(sink, fc, clock)
    fc.reply_filter = None
    fly_tick(sink, fc, clock)
    mangled = count["n"] // 7
    assert sink.stats.replies - replies_before == count["n"] - mangled
    assert fc.armed


def count_write_attempts(sink: MspSetpointSink) -> list[int]:
    attempts: list[int] = []
    send = sink.client.send

    def counting_send(cmd, payload=b"", **options):
        attempts.append(cmd)
        return send(cmd, payload, **options)

    sink.client.send = counting_send  # type: ignore[method-assign]
    return attempts


def test_a_transport_that_raises_never_raises_into_the_loop(caplog) -> None:
    sink, fc, clock = flight_rig(telemetry_rate_hz=40.0)
    arm(sink, fc, clock)
    host = sink.client.transport
    host.fail_send = OSError(errno.EIO, "Input/output error")
    host.fail_receive = OSError(errno.EIO, "Input/output error")
    caplog.set_level(logging.WARNING, logger="quadadrc.runtime.sink")
    attempts = count_write_attempts(sink)
    sent_before, requests_before = sink.stats.setpoints_sent, sink.stats.requests_sent
    for _ in range(200):  # 1 s: poll, link_ok, send (which runs service) per tick
        assert not fly_tick(sink, fc, clock)
    sink.send_disarm(flush_timeout_s=0.0)
    assert (sink.stats.setpoints_sent, sink.stats.requests_sent) == (sent_before, requests_before)
    assert sink.stats.read_errors == 200
    telemetry = len(attempts) - 200 - 4
    assert 39 <= telemetry <= 41  # 40 Hz for 1 s
    assert sink.stats.write_errors == len(attempts)  # setpoints, telemetry, 3 disarm frames + arming off
    # one line per kind in that second, not 200 + 244
    lines = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("MSP read failed") for m in lines) == 1
    assert sum(m.startswith("MSP write") for m in lines) == 1
    assert sink.log.suppressed == 199 + len(attempts) - 1
    host.fail_send = host.fail_receive = None
    for _ in range(60):  # the link comes back: ok once the last error is 0.2 s old
        fly_tick(sink, fc, clock)
    assert sink.link_ok()
    clock.t += 1.0
    host.fail_receive = OSError(errno.EIO, "again")
    sink.poll()
    assert caplog.records[-1].getMessage() == "MSP read failed: OSError(5, 'again') (199 similar suppressed)"
    assert not sink.link_ok()


def test_a_transport_closed_mid_flight_is_not_ok_and_raises_nothing() -> None:
    sink, fc, clock = flight_rig()
    arm(sink, fc, clock)
    attempts = count_write_attempts(sink)
    sink.client.transport.close()
    for _ in range(20):
        assert not fly_tick(sink, fc, clock)
    sink.send_disarm()
    assert len(attempts) >= 24 and sink.stats.write_errors == len(attempts)
    assert sink.stats.read_errors == 0  # a closed transport reads as empty
    with pytest.raises(TransportClosedError):
        sink.client.transport.write(b"x")  # the layer below still reports it


def test_an_unsendable_setpoint_is_counted_and_nothing_is_sent() -> None:
    class BrokenMap(StickMap):
        def to_rc(self, sp):
            return (1500, 1500, 2500, 1500)  # throttle beyond 2000 us: pack_set_raw_rc refuses

    host, fc_end = memory_link()
    clock = Clock()
    sink = MspSetpointSink(host, BrokenMap(), telemetry_rate_hz=0, clock=clock)
    frame = sink.send(HOVER, True)
    assert frame.channels_us == sink.channels_for(None, False)
    assert sink.stats.encode_errors == 1 and sink.stats.setpoints_sent == 0
    assert fc_end.inbox == b""
    with pytest.raises(ValueError, match="cannot be sent"):
        MspSetpointSink(host, StickMap(), arm_us=2100)


def test_rate_limited_log_says_how_many_it_suppressed(caplog) -> None:
    clock = Clock(0.0)
    limited = RateLimitedLog(logging.getLogger("test.ratelimit"), clock)
    caplog.set_level(logging.INFO, logger="test.ratelimit")
    for k in range(10):
        clock.t = 0.1 * k
        limited.log(logging.INFO, "a", "link %s", "down")
    limited.log(logging.INFO, "b", "other kind")
    clock.t = 1.0
    limited.log(logging.INFO, "a", "link %s", "down")
    assert [r.getMessage() for r in caplog.records] == [
        "link down", "other kind", "link down (9 similar suppressed)"]
    assert limited.suppressed == 9


def test_max_payload_bytes_reaches_the_decoder() -> None:
    host, _ = memory_link()
    assert MspSetpointSink(host, StickMap()).client.decoder.max_payload_bytes == 320
    assert MspSetpointSink(host, StickMap(), max_payload_bytes=64).client.decoder.max_payload_bytes == 64
    client = MspClient(host)
    MspSetpointSink(client, StickMap(), max_payload_bytes=128)
    assert client.decoder.max_payload_bytes == 128
    with pytest.raises(ValueError, match="max_payload_bytes"):
        MspSetpointSink(host, StickMap(), max_payload_bytes=70000)
    with pytest.raises(ValueError, match="not both"):
        MspClient(host, Decoder(), max_payload_bytes=64)


# ------------------------------------------------------------------- fake FC


def test_inject_bytes_puts_raw_bytes_before_the_replies_byte_exact() -> None:
    host, fc_end = memory_link()
    fc = FakeFlightController(fc_end, clock=Clock())
    fc.inject_bytes(b"\x00\xff$M>")
    fc.inject_bytes(bogus_header(2, 77, 65535))
    host.write(encode_v1(msp.MSP_API_VERSION))
    fc.service()
    assert host.read_available() == (b"\x00\xff$M>" + b"$X>\x00\x4d\x00\xff\xff"
                                     + b"$M>\x03\x01\x00\x01\x2e\x2d")
    assert fc.bytes_injected == 13
    fc.service()
    assert host.read_available() == b""  # injected once


def test_the_fake_fc_survives_noise_on_its_own_input() -> None:
    """Host-side noise must not make the FC withhold setpoints (RX failsafe)."""
    host, fc_end = memory_link()
    clock = Clock()
    fc = FakeFlightController(fc_end, clock=clock)
    setpoint = encode_v1(msp.MSP_SET_RAW_RC, msp.pack_set_raw_rc([1500] * 8))
    noise = [bogus_header(1, msp.MSP_SET_RAW_RC, 65535, b"<"),        # over 192: dropped at its header
             bogus_header(2, 0x3000, MSP_PORT_INBUF_SIZE, b"<"),      # admitted, pending: look-ahead
             b"$M<\x10\xc8" + bytes(6)]                               # truncated setpoint
    received = 0
    for tick in range(60):
        clock.t += TICK_S
        if tick % 20 == 0:
            host.write(noise[tick // 20])
        host.write(setpoint)
        received += fc.service()
        assert received == tick + 1  # each setpoint served in its own tick
    assert len(fc.received_frames(msp.MSP_SET_RAW_RC)) == 60
    # a partial request left alone is given up after stale_request_s
    host.write(bogus_header(2, 0x3000, 100, b"<"))
    fc.service()
    assert fc.decoder.pending_bytes == 8
    clock.t += 0.15
    fc.service()
    assert fc.decoder.pending_bytes == 0 and fc.decoder.stats.stale_resyncs == 1
