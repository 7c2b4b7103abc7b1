"""Pose sources as boundaries: any malformed input is a counted, rejected sample, never an
exception into the loop (issue 8). Fuzzed parsers against an independent schema oracle,
hostile datagrams over loopback, a motion-capture driver that misbehaves, malformed replay
files."""
import collections
import json
import logging
import math
import os
import socket
import struct
import threading
import time
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadadrc.runtime.ratelimit import RateLimitedLog
from quadadrc.runtime.pose import (POSE_MAX_ABS, POSE_MAX_ABS_TIME_S, QUAT_NORM_TOLERANCE, REJECT_REASONS,
                                   UDP_POSE_FORMATS, UDP_POSE_MAX_BYTES, MotionCaptureSource, PoseParseError,
                                   ReplayPoseSource, UdpPoseSource, euler_to_quat, pack_udp_pose, parse_udp_pose,
                                   quat_to_euler)

FUZZ = settings(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def valid_pose(p):
    """A delivered pose is always usable: 3 finite positions and angles within range, an
    honest frame (None or u32) and source time (None or finite)."""
    assert len(p.position_m) == 3 and len(p.euler_rad) == 3
    assert all(isinstance(v, float) and math.isfinite(v) and abs(v) <= POSE_MAX_ABS
               for v in (*p.position_m, *p.euler_rad))
    assert p.frame is None or (type(p.frame) is int and 0 <= p.frame <= 0xFFFFFFFF)
    assert p.source_time_s is None or (math.isfinite(p.source_time_s) and abs(p.source_time_s) <= POSE_MAX_ABS_TIME_S)


def parse_or_reason(data, fmt):
    """The parsed pose, or the rejection reason; any exception other than PoseParseError
    fails the test."""
    try:
        p = parse_udp_pose(data, 1.0, format=fmt)
    except PoseParseError as error:
        assert error.reason in REJECT_REASONS
        assert isinstance(error, ValueError)
        return error.reason
    valid_pose(p)
    return p


def qap1(frame=7, t=1.5, pos=(1.0, -2.0, 0.5), quat=(1.0, 0.0, 0.0, 0.0)):
    return pack_udp_pose(frame, t, pos, quat)


def doubles(t=1.5, pos=(1.0, -2.0, 0.5), eta=(0.1, 0.2, 0.3)):
    return struct.pack("<7d", t, *pos, *eta)


def jtext(obj):
    return json.dumps(obj).encode()


# ------------------------------------------------------------------ wire formats


def test_qap1_golden_bytes():
    """IEEE-754 little-endian by hand: 1.5 = 0x3FF8…, 1.0 = 0x3FF0…, -2.0 = 0xC000…, 0.5 = 0x3FE0…."""
    golden = bytes.fromhex(
        "51415031" "07000000"                       # b"QAP1", frame 7
        "000000000000f83f"                          # t 1.5
        "000000000000f03f" "00000000000000c0" "000000000000e03f"   # x 1, y -2, z 0.5
        "000000000000f03f" + "0000000000000000" * 3)               # q = (1, 0, 0, 0)
    assert qap1() == golden
    p = parse_udp_pose(golden, 9.0, format="qap1")
    assert (p.t_s, p.position_m, p.euler_rad, p.frame, p.source_time_s) == (9.0, (1.0, -2.0, 0.5), (0, 0, 0), 7, 1.5)


def test_doubles_golden_bytes():
    golden = bytes.fromhex("000000000000f83f" "000000000000f03f" "00000000000000c0" "000000000000e03f"
                           "000000000000f03f" "0000000000000000" "000000000000e0bf")
    p = parse_udp_pose(golden, 9.0, format="doubles")
    assert (p.position_m, p.euler_rad, p.frame, p.source_time_s) == ((1.0, -2.0, 0.5), (1.0, 0.0, -0.5), None, 1.5)


def test_json_pose_with_quaternion_is_normalised_and_honest_about_missing_fields():
    q = euler_to_quat((0.4, -0.1, 0.2))
    p = parse_udp_pose(jtext({"pos": [1, 2, 3], "quat": [v * 1.005 for v in q]}), 2.0, format="json")
    assert p.euler_rad == pytest.approx((0.4, -0.1, 0.2), abs=1e-12)
    assert p.position_m == (1.0, 2.0, 3.0) and all(type(v) is float for v in p.position_m)
    assert p.frame is None and p.source_time_s is None
    p = parse_udp_pose(jtext({"frame": 0, "t": 0, "pos": [0, 0, 0], "euler": [0, 0, 0]}), 2.0, format="json")
    assert p.frame == 0 and p.source_time_s == 0.0


@pytest.mark.parametrize("fmt, data, reason", [
    ("qap1", doubles(), "size"),                                   # 56-byte doubles to a qap1 source
    ("doubles", qap1(), "size"),                                   # 72-byte qap1 to a doubles source
    ("json", qap1(), "encoding"),
    ("json", doubles(), "encoding"),
    ("qap1", jtext({"pos": [0, 0, 1], "euler": [0, 0, 0]}), "size"),
    ("doubles", jtext({"pos": [0, 0, 1], "euler": [0, 0, 0]}), "size"),
    ("json", jtext({"pos": [0, 0, 1], "quat": [1, 0, 0]}), "schema"),          # 3-number quaternion
    ("json", jtext({"pos": [0, 0, 1], "quat": [1, 0, 0, 0, 0]}), "schema"),
    ("json", jtext({"pos": [0, 1], "euler": [0, 0, 0]}), "schema"),
    ("json", jtext({"pos": [0, 0, 1], "euler": [0, 0, 0, 0]}), "schema"),
    ("qap1", b"QAP2" + qap1()[4:], "magic"),
    ("qap1", qap1(quat=(0.0, 0.0, 0.0, 0.0)), "quat_norm"),
    ("qap1", qap1(quat=(1.0, 0.0, 0.0, 0.2)), "quat_norm"),        # norm 1.02
    ("qap1", qap1(quat=(math.nan, 0.0, 0.0, 1.0)), "nonfinite"),
    ("qap1", qap1(t=math.inf), "nonfinite"),
    ("qap1", qap1(pos=(0.0, 2e6, 0.0)), "range"),
    ("doubles", doubles(eta=(math.nan, 0.0, 0.0)), "nonfinite"),
    ("doubles", doubles(t=-2e12), "range"),
    ("qap1", b"", "size"),
    ("doubles", b"", "size"),
    ("json", b"", "json"),
    ("auto", b"x" * (UDP_POSE_MAX_BYTES + 1), "size"),
], ids=lambda v: v if isinstance(v, str) else f"{len(v)}B")
def test_a_datagram_not_of_the_configured_format_is_rejected_not_reinterpreted(fmt, data, reason):
    assert parse_or_reason(data, fmt) == reason


def test_quaternion_norm_tolerance_edges():
    inside = 1.0 + 0.9 * QUAT_NORM_TOLERANCE
    outside = 1.0 + 1.1 * QUAT_NORM_TOLERANCE
    assert parse_udp_pose(qap1(quat=(inside, 0, 0, 0)), 0.0).euler_rad == (0.0, 0.0, 0.0)
    assert parse_or_reason(qap1(quat=(outside, 0, 0, 0)), "qap1") == "quat_norm"
    # Euler angles sent where a quaternion belongs: norm far from 1
    assert parse_or_reason(jtext({"pos": [0, 0, 1], "quat": [0, 0.1, 0.2, 0.3]}), "json") == "quat_norm"


def test_auto_keeps_the_old_sniffing_and_its_ambiguity():
    assert parse_udp_pose(qap1(), 0.0, format="auto").frame == 7
    assert parse_udp_pose(doubles(), 0.0, format="auto").frame is None
    assert parse_udp_pose(jtext({"pos": [0, 0, 1], "euler": [0, 0, 0]}), 0.0, format="auto").position_m[2] == 1.0
    text = jtext({"pos": [0, 0, 1], "euler": [0, 0, 0], "t": 12345.5}).ljust(56)
    assert len(text) == 56
    assert parse_or_reason(text, "json").source_time_s == 12345.5
    assert parse_or_reason(text, "auto") == "range"      # read as doubles: the ambiguity documented


def test_unknown_format_is_a_configuration_error():
    with pytest.raises(ValueError, match="qap1, doubles, json, auto"):
        parse_udp_pose(qap1(), 0.0, format="binary")
    with pytest.raises(ValueError, match="format must be one of"):
        UdpPoseSource(0, format="QAP1")
    assert parse_or_reason("a str", "json") == "type"
    assert parse_or_reason(bytearray(qap1()), "qap1").frame == 7


# ------------------------------------------------------------------ fuzzing


@pytest.mark.parametrize("fmt", UDP_POSE_FORMATS)
@settings(FUZZ, max_examples=400)
@given(data=st.binary(max_size=UDP_POSE_MAX_BYTES + 200))
def test_arbitrary_bytes_give_a_pose_or_a_pose_parse_error(fmt, data):
    parse_or_reason(data, fmt)


@pytest.mark.parametrize("fmt", UDP_POSE_FORMATS)
@settings(FUZZ, max_examples=200)
@given(data=st.one_of(st.binary(min_size=56, max_size=56), st.binary(min_size=72, max_size=72).map(
    lambda b: b"QAP1" + b[4:])))
def test_arbitrary_bytes_of_the_binary_sizes_give_a_pose_or_a_pose_parse_error(fmt, data):
    parse_or_reason(data, fmt)


def flipped(base):
    """Strategy: ``base`` with some bytes overwritten."""
    return st.lists(st.tuples(st.integers(0, len(base) - 1), st.integers(0, 255)), min_size=1, max_size=6).map(
        lambda edits: bytes(_apply(base, edits)))


def _apply(base, edits):
    out = bytearray(base)
    for i, v in edits:
        out[i] = v
    return out


@pytest.mark.parametrize("fmt, base", [
    ("qap1", qap1()), ("doubles", doubles()),
    ("json", jtext({"frame": 12, "t": 3.25, "pos": [0.5, -1.25, 1.0], "quat": [1.0, 0.0, 0.0, 0.0]})),
], ids=["qap1", "doubles", "json"])
@settings(FUZZ, max_examples=300)
@given(data=st.data())
def test_corrupted_valid_datagrams_give_a_pose_or_a_pose_parse_error(fmt, base, data):
    parse_or_reason(data.draw(flipped(base)), fmt)


def _number(v):
    return type(v) in (int, float)


def _numbers_ok(v, n, limit):
    return (type(v) is list and len(v) == n and all(_number(x) for x in v)
            and all(math.isfinite(float(x)) and abs(float(x)) <= limit for x in v))


def schema_oracle(obj):
    """The JSON schema of the module docstring, written out independently."""
    if type(obj) is not dict or not set(obj) <= {"pos", "quat", "euler", "frame", "t"}:
        return False
    if "pos" not in obj or ("quat" in obj) == ("euler" in obj):
        return False
    if not _numbers_ok(obj["pos"], 3, POSE_MAX_ABS):
        return False
    if "quat" in obj:
        if not _numbers_ok(obj["quat"], 4, 2.0):
            return False
        if abs(math.sqrt(sum(float(x) ** 2 for x in obj["quat"])) - 1.0) > QUAT_NORM_TOLERANCE:
            return False
    elif not _numbers_ok(obj["euler"], 3, POSE_MAX_ABS):
        return False
    if "frame" in obj and not (type(obj["frame"]) is int and 0 <= obj["frame"] <= 2 ** 32 - 1):
        return False
    if "t" in obj and not (_number(obj["t"]) and math.isfinite(float(obj["t"]))
                           and abs(float(obj["t"])) <= POSE_MAX_ABS_TIME_S):
        return False
    return True


hostile_number = st.one_of(
    st.floats(-10, 10), st.integers(-5, 5), st.integers(-10 ** 25, 10 ** 25), st.integers(2 ** 32 - 2, 2 ** 32 + 1),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e300, -1e300, 1e7, 1e13, 5e-324]),
    st.booleans(), st.none(), st.text(max_size=3), st.just([]), st.just({}))
hostile_list = st.one_of(st.lists(hostile_number, max_size=6), hostile_number,
                         st.lists(st.lists(st.floats(-1, 1), max_size=3), max_size=3))
unit_quat = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(v * v for v in q) > 0.01).map(
    lambda q: [v / math.sqrt(sum(x * x for x in q)) for v in q])
hostile_object = st.fixed_dictionaries({}, optional={
    "pos": st.one_of(st.lists(st.floats(-100, 100), min_size=3, max_size=3), hostile_list),
    "quat": st.one_of(unit_quat, hostile_list),
    "euler": st.one_of(st.lists(st.floats(-4, 4), min_size=3, max_size=3), hostile_list),
    "frame": st.one_of(st.integers(0, 2 ** 32 - 1), hostile_number),
    "t": st.one_of(st.floats(0, 1e4), hostile_number),
    "extra": hostile_number,
})
_DELETE = object()


@st.composite
def near_valid_object(draw):
    """A valid pose object with up to two keys replaced by hostile values, deleted or added."""
    obj = {"pos": draw(st.lists(st.floats(-100, 100), min_size=3, max_size=3))}
    if draw(st.booleans()):
        scale = draw(st.one_of(st.just(1.0), st.floats(1 - 2 * QUAT_NORM_TOLERANCE, 1 + 2 * QUAT_NORM_TOLERANCE)))
        obj["quat"] = [v * scale for v in draw(unit_quat)]
    else:
        obj["euler"] = draw(st.lists(st.floats(-4, 4), min_size=3, max_size=3))
    if draw(st.booleans()):
        obj["frame"] = draw(st.integers(0, 2 ** 32 - 1))
    if draw(st.booleans()):
        obj["t"] = draw(st.floats(-1e4, 1e4))
    keys = st.sampled_from(["pos", "quat", "euler", "frame", "t", "extra"])
    for key, value in draw(st.lists(st.tuples(keys, st.one_of(st.just(_DELETE), hostile_list)), max_size=2)):
        if value is _DELETE:
            obj.pop(key, None)
        else:
            obj[key] = value
    return obj


hostile_json_value = st.one_of(near_valid_object(), hostile_object, hostile_list, st.recursive(
    hostile_number, lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=4), kids, max_size=4),
    max_leaves=20))


@settings(FUZZ, max_examples=1500)
@given(obj=hostile_json_value)
def test_structured_hostile_json_is_accepted_exactly_when_the_schema_oracle_accepts(obj):
    text = json.dumps(obj, allow_nan=True).encode()        # NaN / Infinity literals included
    got = parse_or_reason(text, "json")
    if len(text) > UDP_POSE_MAX_BYTES or text.count(b"[") + text.count(b"{") > 8:
        assert isinstance(got, str)
        return
    assert isinstance(got, str) != schema_oracle(obj), (obj, got)
    if not isinstance(got, str):
        assert got.position_m == tuple(float(v) for v in obj["pos"])
        if "euler" in obj:
            assert got.euler_rad == tuple(float(v) for v in obj["euler"])
        else:
            n = math.sqrt(sum(float(v) ** 2 for v in obj["quat"]))
            assert got.euler_rad == pytest.approx(quat_to_euler([float(v) / n for v in obj["quat"]]), abs=1e-12)
        assert got.frame == obj.get("frame")
        assert got.source_time_s == (float(obj["t"]) if "t" in obj else None)


HOSTILE_JSON_TEXTS = [
    b"[" * 100000, b"[" * 1000 + b"]" * 1000, b"{\"pos\":" * 500, b'{"a":' * 9 + b"1" + b"}" * 9,
    b'{"pos":[0,0,1],"euler":[0,0,0],"frame":' + b"9" * 5000 + b"}",
    b'{"pos":[0,0,1],"euler":[0,0,0],"frame":' + b"9" * 21 + b"}",
    b'{"pos":[0,0,' + b"9" * 400 + b'],"euler":[0,0,0]}',
    b'{"pos":[0,0,1e999],"euler":[0,0,0]}', b'{"pos":[0,0,-1e999],"euler":[0,0,0]}',
    b'{"pos":[NaN,0,1],"euler":[0,0,0]}', b'{"pos":[Infinity,0,1],"euler":[0,0,0]}',
    b'{"pos":[-Infinity,0,1],"euler":[0,0,0]}', b'{"pos":[0,0,1],"euler":[0,0,0],"t":NaN}',
    b'{"pos":[0,0,1],"pos":[5,5,5],"euler":[0,0,0]}', b'{"pos":[0,0,1],"euler":[0,0,0],"euler":[1,1,1]}',
    b'{"pos":[true,false,true],"euler":[0,0,0]}', b'{"pos":[0,0,1],"euler":[0,0,0],"frame":true}',
    b'{"pos":[0,0,1],"euler":[0,0,0],"frame":1.0}', b'{"pos":[0,0,1],"euler":[0,0,0],"frame":4294967296}',
    b'{"pos":[0,0,1],"euler":[0,0,0],"t":"now"}', b'{"pos":"0,0,1","euler":[0,0,0]}',
    b'{"pos":{"x":0,"y":0,"z":1},"euler":[0,0,0]}', b'{"pos":[[0],[0],[1]],"euler":[0,0,0]}',
    b'{"pos":[0,0,1]}', b'{"euler":[0,0,0]}', b'{"pos":[0,0,1],"quat":[1,0,0,0],"euler":[0,0,0]}',
    b'{"pos":[0,0,1],"quat":[1,0,0,0],"name":"drone"}', b'[1,2,3]', b'"pos"', b'42', b'null', b'',
    b'\xef\xbb\xbf{"pos":[0,0,1],"euler":[0,0,0]}', b'{"pos":[0,0,1],"euler":[0,0,0]}{}',
    b'{"pos":[0,0,1],"euler":[0,0,0]', b'\xff' * 40, '{"pos":[0,0,1],"euler":[0,0,"\u00e9"]}'.encode(),
    b'{"pos":[0,0,1],"euler":[0,0,0]}\x00', b'{"pos":[1,2,3],"euler":[0,0,0],"frame":-1}',
]


@pytest.mark.parametrize("text", HOSTILE_JSON_TEXTS, ids=range(len(HOSTILE_JSON_TEXTS)))
def test_hand_written_hostile_json_is_rejected(text):
    assert isinstance(parse_or_reason(text, "json"), str)


# ------------------------------------------------------------------ UDP source

QAP1_HOSTILE = [  # (datagram, reason)
    (b"", "size"), (b"garbage", "size"), (doubles(), "size"), (b"\x00" * 72, "magic"),
    (b"QAP2" + qap1()[4:], "magic"), (qap1(quat=(0, 0, 0, 0)), "quat_norm"), (qap1(quat=(1, 0, 0, 1)), "quat_norm"),
    (qap1(pos=(math.nan, 0, 0)), "nonfinite"), (qap1(t=math.inf), "nonfinite"), (qap1(pos=(0, 0, 1e9)), "range"),
    (qap1() + b"\x00", "size"), (b"x" * 3000, "size"), (b"x" * 65000, "size"),
    (jtext({"pos": [0, 0, 1], "euler": [0, 0, 0]}), "size"),
]
JSON_HOSTILE = [
    (b"", "json"), (b"garbage", "json"), (qap1(), "encoding"), (doubles(), "encoding"), (b"[" * 1500, "json"),
    (jtext({"pos": [0, 0, 1], "quat": [1, 0, 0]}), "schema"), (b'{"pos":[0,0,1e999],"euler":[0,0,0]}', "nonfinite"),
    (b'{"pos":[NaN,0,1],"euler":[0,0,0]}', "nonfinite"), (b'{"pos":[0,0,1],"pos":[0,0,1],"euler":[0,0,0]}', "schema"),
    (b'{"pos":[0,0,1],"euler":[0,0,0],"frame":' + b"9" * 30 + b"}", "json"),
    (b'{"pos":[true,0,1],"euler":[0,0,0]}', "schema"), (b"{" * 3000, "size"), (b"x" * 65000, "size"),
]


def _valid(fmt, k):
    if fmt == "qap1":
        return qap1(frame=k, t=100.0 + k, pos=(0.0, 0.0, 1.0 + k))
    return jtext({"frame": k, "t": 100.0 + k, "pos": [0, 0, 1 + k], "euler": [0.1, 0, 0]})


def _poll_until(src, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    while (p := src.poll()) is None:
        assert time.monotonic() < deadline, "no datagram within the deadline"
        time.sleep(0.0005)
    return p


@pytest.mark.parametrize("fmt, hostile", [("qap1", QAP1_HOSTILE), ("json", JSON_HOSTILE)], ids=["qap1", "json"])
def test_udp_source_on_loopback_rejects_hostile_datagrams_and_delivers_the_valid_ones(fmt, hostile, caplog):
    """Each hostile datagram is followed by a valid one: the valid one is delivered, the
    hostile one is counted once under its reason, and poll never raises."""
    caplog.set_level(logging.WARNING, logger="quadadrc.runtime.pose")
    src = UdpPoseSource(0, format=fmt)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0 = time.monotonic()
    try:
        expected = collections.Counter()
        for k, (data, reason) in enumerate(hostile):
            tx.sendto(data, src.address)
            tx.sendto(_valid(fmt, k), src.address)
            p = _poll_until(src)
            expected[reason] += 1
            assert p.frame == k and p.source_time_s == 100.0 + k and p.position_m[2] == 1.0 + k
            assert src.stats.reasons == expected, data[:40]
        st_ = src.stats
        n = len(hostile)
        assert (st_.received, st_.delivered, st_.skipped, st_.dropped, st_.errors) == (n, n, 0, n, 0)
        assert sum(st_.reasons.values()) == st_.dropped and src.healthy
    finally:
        tx.close()
        src.close()
    lines = [r for r in caplog.records if "UDP pose source" in r.getMessage()]
    assert 1 <= len(lines) <= 2 + (time.monotonic() - t0)       # at most one line a second


def test_reasons_hold_every_reason_from_the_start_so_the_loop_can_iterate_them_while_a_reader_counts():
    src = UdpPoseSource(0)
    try:
        assert tuple(src.stats.reasons) == REJECT_REASONS and not any(src.stats.reasons.values())
    finally:
        src.close()


def test_udp_source_reads_a_bounded_number_of_datagrams_per_poll():
    src = UdpPoseSource(0, max_datagrams_per_poll=4)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for k in range(10):
            tx.sendto(qap1(frame=k) if k % 2 else b"bad", src.address)
        deadline = time.monotonic() + 2.0
        while src.stats.received + src.stats.dropped < 10:
            before = src.stats.received + src.stats.dropped
            src.poll()
            assert src.stats.received + src.stats.dropped - before <= 4
            assert time.monotonic() < deadline
        assert (src.stats.received, src.stats.dropped, src.stats.reasons["size"]) == (5, 5, 5)
    finally:
        tx.close()
        src.close()


def test_udp_source_whose_socket_fails_reports_unhealthy_without_raising():
    src = UdpPoseSource(0)
    assert src.healthy
    src._sock.close()                                   # the socket fails under the source
    assert src.poll() is None and src.poll() is None
    assert src.stats.errors == 1 and not src.healthy
    assert isinstance(src.error, OSError)
    src.close()
    assert src.poll() is None and not src.healthy


def test_udp_source_refuses_a_port_in_use_and_a_bad_port():
    src = UdpPoseSource(0)
    try:
        with pytest.raises(OSError, match=f"cannot bind '127.0.0.1' port {src.address[1]}"):
            UdpPoseSource(src.address[1])
    finally:
        src.close()
    with pytest.raises(ValueError, match="port"):
        UdpPoseSource(70000)


def _ipv6_loopback():
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _ipv6_loopback(), reason="no IPv6 loopback")
def test_udp_source_on_ipv6_loopback():
    src = UdpPoseSource(0, "::1")
    tx = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    try:
        tx.sendto(qap1(frame=3), src.address)
        assert _poll_until(src).frame == 3
    finally:
        tx.close()
        src.close()


def test_rate_limited_log_keeps_one_line_a_second_and_counts_the_rest(caplog):
    caplog.set_level(logging.WARNING, logger="quadadrc.runtime.pose")
    now = [0.0]
    warn = RateLimitedLog(logging.getLogger("quadadrc.runtime.pose"), clock=lambda: now[0], prefix="src")
    for k in range(100):
        now[0] = k * 0.01
        warn.warning("bad %d", k)
    now[0] = 1.0
    warn.warning("bad %d", 100)
    assert [r.getMessage() for r in caplog.records] == ["src: bad 0", "src: bad 100 (99 similar suppressed)"]


# ------------------------------------------------------------------ motion capture


class _Rot:
    def __init__(self, w, x, y, z):
        self.w, self.x, self.y, self.z = w, x, y, z


class _Body:
    def __init__(self, position, rotation):
        self.position, self.rotation = position, rotation


class _ScriptedMocap:
    """``waitForNextFrame`` plays a script: an exception to raise, or the rigidBodies of
    the next frame; at the end it blocks until released."""

    def __init__(self, script):
        self.script = list(script)
        self.rigidBodies = {}
        self.release = threading.Event()
        self.closed = False

    def waitForNextFrame(self):
        if not self.script:
            self.release.wait(5.0)
            raise RuntimeError("released")
        item = self.script.pop(0)
        if isinstance(item, BaseException):
            raise item
        self.rigidBodies = item

    def close(self):
        self.closed = True
        self.release.set()


def _good(z=1.0):
    return {"drone": _Body(np.array([0.5, -0.5, z], dtype=np.float32), _Rot(*euler_to_quat((0.2, 0.0, 0.0))))}


class _NoGet:
    pass


class _RaisingBodies:
    def get(self, name):
        raise KeyError(name)


MOCAP_BAD_FRAMES = [  # (rigidBodies, reason)
    ({}, "missing_body"),
    ({"other": _good()["drone"]}, "missing_body"),
    ({"drone": _Body([math.nan, 0, 1], _Rot(1, 0, 0, 0))}, "nonfinite"),
    ({"drone": _Body([0, 0, math.inf], _Rot(1, 0, 0, 0))}, "nonfinite"),
    ({"drone": _Body([0, 0, 1e9], _Rot(1, 0, 0, 0))}, "range"),
    ({"drone": _Body([0, 0], _Rot(1, 0, 0, 0))}, "schema"),
    ({"drone": _Body([[0, 0, 1]], _Rot(1, 0, 0, 0))}, "schema"),
    ({"drone": _Body(["a", "b", "c"], _Rot(1, 0, 0, 0))}, "frame"),
    ({"drone": _Body(None, _Rot(1, 0, 0, 0))}, "schema"),
    ({"drone": _Body([0, 0, 1], object())}, "frame"),
    ({"drone": _Body([0, 0, 1], _Rot(0, 0, 0, 0))}, "quat_norm"),
    ({"drone": _Body([0, 0, 1], _Rot(math.nan, 0, 0, 1))}, "nonfinite"),
    ({"drone": _Body([0, 0, 1], _Rot("w", 0, 0, 1))}, "frame"),
    ({"drone": object()}, "frame"),
    (_NoGet(), "frame"),
    (None, "frame"),
    (_RaisingBodies(), "frame"),
]


def _wait_for(cond, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "condition not met within the deadline"
        time.sleep(0.001)


def test_mocap_reader_survives_bad_frames_and_a_transient_driver_error():
    script = [_good(1.0)]
    for bodies, _ in MOCAP_BAD_FRAMES:
        script.append(bodies)
    script += [RuntimeError("one lost frame"), _good(2.0)]
    fake = _ScriptedMocap(script)
    src = MotionCaptureSource("mock", "drone", module=types.SimpleNamespace(connect=lambda kind, cfg: fake),
                              retry_delay_s=0.0)
    try:
        n_bad = len(MOCAP_BAD_FRAMES)
        _wait_for(lambda: src.stats.received + src.stats.dropped + src.stats.errors == n_bad + 3)
        assert src.alive and src.healthy and src.error is None
        st_ = src.stats
        assert (st_.received, st_.dropped, st_.errors, st_.skipped) == (2, n_bad, 1, 1)
        assert st_.reasons == collections.Counter(reason for _, reason in MOCAP_BAD_FRAMES)
        p = src.poll()
        assert p.position_m == (0.5, -0.5, 2.0) and p.euler_rad == pytest.approx((0.2, 0.0, 0.0), abs=1e-6)
        assert p.frame is None and p.source_time_s is None
        assert src.poll() is None and src.frames_read == n_bad + 2
    finally:
        src.close()
    assert fake.closed


def test_mocap_reader_stops_on_a_persistent_driver_failure_and_says_so():
    fake = _ScriptedMocap([_good()] + [ConnectionError(f"lost {k}") for k in range(10)])
    src = MotionCaptureSource("mock", "drone", module=types.SimpleNamespace(connect=lambda kind, cfg: fake),
                              max_consecutive_errors=4, retry_delay_s=0.0)
    try:
        _wait_for(lambda: not src.alive)
        assert not src.healthy and isinstance(src.error, ConnectionError) and str(src.error) == "lost 3"
        assert src.stats.errors == 4 and src.stats.received == 1
        assert src.poll() is not None and src.poll() is None     # the last good pose, then nothing
    finally:
        src.close()


# ------------------------------------------------------------------ replay files


def _one_line_value_error(call, *fragments):
    with pytest.raises(ValueError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


def _csv(tmp_path, text, name="poses.csv"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


HEADER = "time,x,y,z,yaw,pitch,roll,label\n"


@pytest.mark.parametrize("body, fragments", [
    ("0,0,0,1,0,0,0,a\n0.005,zero,0,1,0,0,0,b\n", ["'x'", "line 3", "'zero'"]),
    ("0,0,0,1,0,0,0,a\n0.005,0,0,1,0,0,0,b\n0.005,0,0,1,0,0,0,c\n", ["'time'", "row 2", "does not increase"]),
    ("0,0,0,1,0,0,0,a\n-1,0,0,1,0,0,0,b\n", ["'time'", "row 1"]),
    ("0,0,0,1,0,0,0,a\n,0,0,1,0,0,0,b\n", ["'time'", "row 1", "not finite"]),
    ("0,0,0,1,0,0,0,a\ninf,0,0,1,0,0,0,b\n", ["'time'", "not finite"]),
    ("0,0,0,1,0,0,0,a\n0.005,0,0\n", ["line 3", "'z'"]),
    ("", ["no data rows"]),
])
def test_malformed_csv_is_a_one_line_error_naming_file_and_column(tmp_path, body, fragments):
    path = _csv(tmp_path, HEADER + body)
    _one_line_value_error(lambda: ReplayPoseSource.from_csv(path), str(path), *fragments)


def test_malformed_files_of_every_kind_are_one_line_value_errors(tmp_path):
    missing_z = _csv(tmp_path, "t,x,y,yaw,pitch,roll\n0,0,0,0,0,0\n", "noz.csv")
    _one_line_value_error(lambda: ReplayPoseSource.from_csv(missing_z), str(missing_z), "no column for z_m")
    empty = _csv(tmp_path, "", "empty.csv")
    _one_line_value_error(lambda: ReplayPoseSource.from_csv(empty), str(empty), "empty")
    dup = _csv(tmp_path, "t,x,x,y,z,yaw,pitch,roll\n0,0,0,0,1,0,0,0\n", "dup.csv")
    _one_line_value_error(lambda: ReplayPoseSource.from_csv(dup), str(dup), "'x' appears twice")
    latin = _csv(tmp_path, HEADER.encode() + b"0,0,0,1,0,0,0,\xe9\n", "latin.csv")
    _one_line_value_error(lambda: ReplayPoseSource.from_csv(latin), str(latin), "not a readable CSV")
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    for loader in (ReplayPoseSource.from_csv, ReplayPoseSource.from_parquet, ReplayPoseSource.from_flight_log,
                   ReplayPoseSource.from_file):
        _one_line_value_error(lambda: loader(fifo), str(fifo), "not a regular file")     # never blocks
        _one_line_value_error(lambda: loader(tmp_path), str(tmp_path), "not a regular file")
        _one_line_value_error(lambda: loader(tmp_path / "absent.csv"), "absent.csv", "cannot read")
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"PAR1 not really")
    _one_line_value_error(lambda: ReplayPoseSource.from_file(junk), str(junk), "not a readable parquet file")
    log = tmp_path / "junk.qalog"
    log.write_bytes(b"\x00" * 100)
    _one_line_value_error(lambda: ReplayPoseSource.from_file(log), str(log))


def test_parquet_with_a_text_column_names_the_column(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "p.parquet"
    cols = {n: [0.0, 0.005] for n in ("t_s", "x_m", "y_m", "psi_rad", "theta_rad", "phi_rad")}
    pq.write_table(pa.table(dict(cols, z_m=["high", "low"])), path)
    _one_line_value_error(lambda: ReplayPoseSource.from_parquet(path), str(path), "'z_m'", "not numeric")


@pytest.mark.parametrize("columns, fragments", [
    ({"t": ["a", "b"], "x": [0, 0], "y": [0, 0], "z": [1, 1], "yaw": [0, 0], "pitch": [0, 0], "roll": [0, 0]},
     ["'t'", "not numeric"]),
    ({"t": [0, 1, 2], "x": [0, 0], "y": [0, 0], "z": [1, 1], "yaw": [0, 0], "pitch": [0, 0], "roll": [0, 0]},
     ["different lengths"]),
    ({"t": [], "x": [], "y": [], "z": [], "yaw": [], "pitch": [], "roll": []}, ["no pose rows"]),
    ({"t": [0, 1], "x": [0, 0], "y": [0, 0], "z": [1, 1], "yaw": [0, 0], "pitch": [0, 0], "roll": [0, 0],
      "pose_fresh": [0, 0]}, ["no pose rows"]),
    ({"t": [[0, 1]], "x": [0], "y": [0], "z": [1], "yaw": [0], "pitch": [0], "roll": [0]}, ["one-dimensional"]),
])
def test_malformed_tables_are_one_line_value_errors(columns, fragments):
    _one_line_value_error(lambda: ReplayPoseSource.from_table(columns), "pose table", *fragments)


def test_samples_with_non_increasing_or_non_finite_time_are_refused():
    rows = np.zeros((3, 7))
    rows[:, 0] = [0.0, 0.01, 0.01]
    _one_line_value_error(lambda: ReplayPoseSource(rows), "row 2", "does not increase")
    rows[:, 0] = [0.0, math.nan, 0.02]
    _one_line_value_error(lambda: ReplayPoseSource(rows), "row 1", "not finite")
    _one_line_value_error(lambda: ReplayPoseSource([[0, 1], [2]]), "(n, 7)")


@settings(deadline=None, derandomize=True, max_examples=150,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(body=st.one_of(st.binary(max_size=300), st.lists(
    st.lists(st.sampled_from(["0", "1", "0.005", "-1", "", "nan", "inf", "x", "1e999", "\"", "1,2"]),
             min_size=0, max_size=9).map(",".join), max_size=6).map(lambda rows: (HEADER + "\n".join(rows)).encode())))
def test_fuzzed_csv_loads_or_raises_one_line_value_error_and_polls_never_raise(tmp_path, body):
    path = tmp_path / "fuzz.csv"
    path.write_bytes(body)
    try:
        src = ReplayPoseSource.from_csv(path, clock=lambda: 1e3, start_s=0.0)
    except ValueError as error:
        assert "\n" not in str(error) and str(path) in str(error)
        return
    assert np.all(np.diff(src.samples[:, 0]) > 0) and np.all(np.isfinite(src.samples[:, 0]))
    p = src.poll()
    assert p is not None and p.frame == src.samples.shape[0] - 1 and src.exhausted
