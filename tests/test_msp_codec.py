"""Golden byte vectors and unit tests for quadadrc.msp.codec and .commands.

Every expected byte string below was derived by hand from the wire format
(XOR checksum for v1, CRC-8/DVB-S2 poly 0xD5 for v2), not produced by the
code under test.
"""

from __future__ import annotations

import struct

import pytest

from quadadrc.msp import commands as msp
from quadadrc.msp.codec import Decoder, Frame, crc8_dvb_s2, encode_v1, encode_v2, xor_checksum

# (name, encoder arguments, exact wire bytes, decoded frame)
GOLDEN_V1 = [
    (
        "api_version_request",
        dict(cmd=1),
        b"$M<\x00\x01\x01",
        Frame(1, "<", 1),
    ),
    (
        "status_request",
        dict(cmd=101),
        b"$M<\x00\x65\x65",
        Frame(1, "<", 101),
    ),
    (
        # roll 1500, pitch 1500, throttle 1000, yaw 1500, AUX1 2000, AUX2..4 1000
        "set_raw_rc_8_channels",
        dict(cmd=200, payload=b"\xdc\x05\xdc\x05\xe8\x03\xdc\x05\xd0\x07\xe8\x03\xe8\x03\xe8\x03"),
        b"$M<\x10\xc8\xdc\x05\xdc\x05\xe8\x03\xdc\x05\xd0\x07\xe8\x03\xe8\x03\xe8\x03\xd6",
        Frame(1, "<", 200, 0, b"\xdc\x05\xdc\x05\xe8\x03\xdc\x05\xd0\x07\xe8\x03\xe8\x03\xe8\x03"),
    ),
    (
        "set_raw_rc_ack",
        dict(cmd=200, direction=">"),
        b"$M>\x00\xc8\xc8",
        Frame(1, ">", 200),
    ),
    (
        "api_version_response_1_46",
        dict(cmd=1, payload=b"\x00\x01\x2e", direction=">"),
        b"$M>\x03\x01\x00\x01\x2e\x2d",
        Frame(1, ">", 1, 0, b"\x00\x01\x2e"),
    ),
    (
        "fc_variant_response_btfl",
        dict(cmd=2, payload=b"BTFL", direction=">"),
        b"$M>\x04\x02BTFL\x1a",
        Frame(1, ">", 2, 0, b"BTFL"),
    ),
    (
        "error_response_unknown_command",
        dict(cmd=250, direction="!"),
        b"$M!\x00\xfa\xfa",
        Frame(1, "!", 250),
    ),
    (
        # 254 bytes: still the plain form; checksum 0xFE ^ 0x74
        "largest_plain_v1_254",
        dict(cmd=116, payload=bytes(254), direction=">"),
        b"$M>\xfe\x74" + bytes(254) + b"\x8a",
        Frame(1, ">", 116, 0, bytes(254)),
    ),
    (
        # 255 bytes: jumbo; size byte 0xFF, cmd, u16 LE 0x00FF; checksum over all four
        "jumbo_v1_255",
        dict(cmd=116, payload=bytes(255), direction=">"),
        b"$M>\xff\x74\xff\x00" + bytes(255) + b"\x74",
        Frame(1, ">", 116, 0, bytes(255)),
    ),
    (
        # 300 bytes: 0..255 then 44 zeros (payload XOR is 0); 0xFF^0x74^0x2C^0x01 = 0xA6
        "jumbo_v1_300",
        dict(cmd=116, payload=bytes(range(256)) + bytes(44), direction=">"),
        b"$M>\xff\x74\x2c\x01" + bytes(range(256)) + bytes(44) + b"\xa6",
        Frame(1, ">", 116, 0, bytes(range(256)) + bytes(44)),
    ),
]

GOLDEN_V2 = [
    (
        "status_request_v2",
        dict(cmd=101),
        b"$X<\x00\x65\x00\x00\x00\xca",
        Frame(2, "<", 101),
    ),
    (
        "api_version_response_v2",
        dict(cmd=1, payload=b"\x00\x01\x2e", direction=">"),
        b"$X>\x00\x01\x00\x03\x00\x00\x01\x2e\x9c",
        Frame(2, ">", 1, 0, b"\x00\x01\x2e"),
    ),
    (
        "error_response_v2_cmd_0x3000",
        dict(cmd=0x3000, direction="!"),
        b"$X!\x00\x00\x30\x00\x00\x2b",
        Frame(2, "!", 0x3000),
    ),
]


def _ids(vectors: list[tuple]) -> list[str]:
    return [vector[0] for vector in vectors]


def test_crc8_dvb_s2_check_value() -> None:
    assert crc8_dvb_s2(b"123456789") == 0xBC


def test_crc8_dvb_s2_continues_a_running_crc() -> None:
    assert crc8_dvb_s2(b"56789", crc8_dvb_s2(b"1234")) == 0xBC
    assert crc8_dvb_s2(b"") == 0


def test_xor_checksum() -> None:
    assert xor_checksum(b"\x03\x01\x00\x01\x2e") == 0x2D


@pytest.mark.parametrize(("name", "arguments", "wire", "frame"), GOLDEN_V1, ids=_ids(GOLDEN_V1))
def test_encode_v1_golden(name: str, arguments: dict, wire: bytes, frame: Frame) -> None:
    assert encode_v1(**arguments) == wire


@pytest.mark.parametrize(("name", "arguments", "wire", "frame"), GOLDEN_V2, ids=_ids(GOLDEN_V2))
def test_encode_v2_golden(name: str, arguments: dict, wire: bytes, frame: Frame) -> None:
    assert encode_v2(**arguments) == wire


@pytest.mark.parametrize(
    ("name", "arguments", "wire", "frame"), GOLDEN_V1 + GOLDEN_V2, ids=_ids(GOLDEN_V1 + GOLDEN_V2)
)
def test_decode_golden(name: str, arguments: dict, wire: bytes, frame: Frame) -> None:
    decoder = Decoder()
    assert decoder.feed(wire) == [frame]
    assert decoder.stats.frames_ok == 1
    assert decoder.stats.bytes_dropped == 0
    assert decoder.pending_bytes == 0
    assert frame.encode() == wire


@pytest.mark.parametrize(
    ("name", "arguments", "wire", "frame"), GOLDEN_V1 + GOLDEN_V2, ids=_ids(GOLDEN_V1 + GOLDEN_V2)
)
def test_decode_golden_byte_by_byte(name: str, arguments: dict, wire: bytes, frame: Frame) -> None:
    decoder = Decoder()
    frames = []
    for index in range(len(wire)):
        frames += decoder.feed(wire[index : index + 1])
    assert frames == [frame]


def test_frame_is_error() -> None:
    assert Frame(1, "!", 7).is_error
    assert not Frame(1, ">", 7).is_error
    assert Frame(2, "<", 7).is_request


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: encode_v1(-1), r"v1 command id must be in 0\.\.254, got -1"),
        (lambda: encode_v1(255), r"255 is reserved for MSPv2-over-v1"),
        (lambda: encode_v1(256), r"0\.\.254, got 256"),
        (lambda: encode_v1(1.0), r"must be an int"),  # type: ignore[arg-type]
        (lambda: encode_v1(1, bytes(65536)), r"payload too long: 65536 bytes, the maximum is 65535"),
        (lambda: encode_v1(1, "abc"), r"payload must be bytes-like, got str"),  # type: ignore[arg-type]
        (lambda: encode_v1(1, direction="?"), r"direction must be '<' \(request\), '>' \(response\) or '!'"),
        (lambda: encode_v1(1, direction=b"<"), r"direction"),  # type: ignore[arg-type]
        (lambda: encode_v2(65536), r"v2 command id must be in 0\.\.65535, got 65536"),
        (lambda: encode_v2(1, flags=256), r"v2 flags must be in 0\.\.255, got 256"),
        (lambda: encode_v2(1, bytes(70000)), r"payload too long: 70000 bytes"),
        (lambda: encode_v2(1, direction="<>"), r"direction"),
    ],
)
def test_encode_rejects_bad_arguments(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()


def test_bad_v1_checksum_is_counted_and_skipped() -> None:
    decoder = Decoder()
    bad = b"$M<\x00\x01\x02"  # checksum should be 0x01
    good = encode_v1(101)
    assert decoder.feed(bad + good) == [Frame(1, "<", 101)]
    assert decoder.stats.crc_errors == 1
    assert decoder.stats.frames_ok == 1
    assert decoder.stats.bytes_dropped == len(bad)


def test_bad_v2_crc_is_counted_and_skipped() -> None:
    decoder = Decoder()
    bad = b"$X<\x00\x65\x00\x00\x00\xcb"  # CRC should be 0xCA
    assert decoder.feed(bad + b"$M<\x00\x01\x01") == [Frame(1, "<", 1)]
    assert decoder.stats.crc_errors == 1
    assert decoder.stats.bytes_dropped == len(bad)


def test_garbage_before_between_and_after_frames_is_dropped() -> None:
    decoder = Decoder()
    stream = b"\x00\xffnoise" + b"$M<\x00\x01\x01" + b"$$M" + b"$X<\x00\x65\x00\x00\x00\xca" + b"tail"
    assert decoder.feed(stream) == [Frame(1, "<", 1), Frame(2, "<", 101)]
    assert decoder.stats.bytes_dropped == len(b"\x00\xffnoise") + 3 + 4


def test_good_frame_inside_a_bogus_frame_is_recovered() -> None:
    # "$M<" size 10 announces a frame that swallows the real one; the checksum
    # fails, the decoder rescans from the byte after '$' and finds it.
    decoder = Decoder()
    stream = b"$M<\x0a\x07" + b"$M<\x00\x01\x01" + b"12345"
    assert decoder.feed(stream) == [Frame(1, "<", 1)]
    assert decoder.stats.crc_errors == 1


def test_oversize_header_is_rejected_at_once() -> None:
    decoder = Decoder(max_payload_bytes=64)
    # v2 header announcing 0x1000 bytes: rejected without waiting for them.
    assert decoder.feed(b"$X>\x00\x01\x00\x00\x10" + b"$M<\x00\x01\x01") == [Frame(1, "<", 1)]
    assert decoder.stats.oversize_frames == 1
    assert decoder.pending_bytes == 0
    # v1 jumbo header announcing 300 bytes: likewise.
    assert decoder.feed(b"$M>\xff\x74\x2c\x01" + b"$M<\x00\x02\x02") == [Frame(1, "<", 2)]
    assert decoder.stats.oversize_frames == 2


def test_jumbo_header_with_a_short_size_is_rejected() -> None:
    # Jumbo form announcing 3 bytes (Betaflight uses the plain form below 255).
    decoder = Decoder()
    assert decoder.feed(b"$M>\xff\x01\x03\x00\x00\x01\x2e\xd2" + b"$M<\x00\x01\x01") == [Frame(1, "<", 1)]
    assert decoder.stats.bytes_dropped == 11


def test_resync_gives_up_on_a_stale_partial_frame() -> None:
    # Framing rules 1, 2 and 4 only: no per-command bound, no look-ahead.
    decoder = Decoder(4096, response_max_payload_bytes={}, lookahead=False)
    # A bogus header announcing 1000 bytes, then a complete real reply.
    real = encode_v1(1, b"\x00\x01\x2e", ">")
    assert decoder.feed(b"$X>\x00\x01\x00\xe8\x03" + real) == []
    assert decoder.pending_bytes == 8 + len(real)
    assert decoder.resync() == [Frame(1, ">", 1, 0, b"\x00\x01\x2e")]
    assert decoder.pending_bytes == 0


def test_decoder_max_payload_validation() -> None:
    with pytest.raises(ValueError, match="max_payload_bytes"):
        Decoder(max_payload_bytes=-1)
    with pytest.raises(ValueError, match="max_payload_bytes"):
        Decoder(max_payload_bytes=70000)


def test_decoder_ignores_non_bytes_input() -> None:
    decoder = Decoder()
    assert decoder.feed("not bytes") == []  # type: ignore[arg-type]
    assert decoder.feed(b"$M<\x00\x01\x01") == [Frame(1, "<", 1)]


# ------------------------------------------------------------------ commands


def test_command_ids_match_betaflight() -> None:
    assert (msp.MSP_API_VERSION, msp.MSP_FC_VARIANT, msp.MSP_FC_VERSION) == (1, 2, 3)
    assert (msp.MSP_STATUS, msp.MSP_RC, msp.MSP_ATTITUDE, msp.MSP_ANALOG) == (101, 105, 108, 110)
    assert (msp.MSP_SET_RAW_RC, msp.MSP_STATUS_EX, msp.MSP_REBOOT) == (200, 150, 68)
    assert (msp.MSP_SET_ARMING_DISABLED, msp.MSP_BOXNAMES, msp.MSP_BOXIDS) == (99, 116, 119)
    assert msp.command_name(101) == "MSP_STATUS"
    assert msp.command_name(77) == "MSP_77"


def test_pack_set_raw_rc_golden() -> None:
    payload = msp.pack_set_raw_rc([1500, 1500, 1000, 1500, 2000, 1000, 1000, 1000])
    assert payload == b"\xdc\x05\xdc\x05\xe8\x03\xdc\x05\xd0\x07\xe8\x03\xe8\x03\xe8\x03"
    assert msp.unpack_rc(payload) == (1500, 1500, 1000, 1500, 2000, 1000, 1000, 1000)


def test_pack_set_raw_rc_accepts_numpy_integers() -> None:
    numpy = pytest.importorskip("numpy")
    payload = msp.pack_set_raw_rc(numpy.array([1000, 2000, 1500, 1500], dtype=numpy.int32))
    assert payload == b"\xe8\x03\xd0\x07\xdc\x05\xdc\x05"


@pytest.mark.parametrize(
    ("channels", "message"),
    [
        ([1500, 1500, 999, 1500], r"channel 2: 999 us is outside 1000\.\.2000 us"),
        ([1500, 2001], r"channel 1: 2001 us is outside"),
        ([1500, 1500, 1500, 1500, 1500.5], r"channel 4: expected an integer"),
        ([True, 1500], r"channel 0: expected an integer"),
        ([], r"takes 1\.\.18 channels, got 0"),
        ([1500] * 19, r"takes 1\.\.18 channels, got 19"),
    ],
)
def test_pack_set_raw_rc_validates(channels: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        msp.pack_set_raw_rc(channels)


def test_unpack_rc_rejects_odd_length() -> None:
    with pytest.raises(ValueError, match="even length"):
        msp.unpack_rc(b"\x00\x01\x02")


def test_unpack_attitude_golden() -> None:
    # roll 123 decidegrees, pitch -45 decidegrees, yaw 270 degrees
    attitude = msp.unpack_attitude(b"\x7b\x00\xd3\xff\x0e\x01")
    assert attitude == msp.Attitude(roll_deg=12.3, pitch_deg=-4.5, yaw_deg=270.0)
    assert msp.pack_attitude(12.3, -4.5, 270.0) == b"\x7b\x00\xd3\xff\x0e\x01"


def test_unpack_attitude_too_short() -> None:
    with pytest.raises(ValueError, match="MSP_ATTITUDE payload too short: 4 bytes, need at least 6"):
        msp.unpack_attitude(b"\x00\x00\x00\x00")


def test_unpack_api_version_and_variant() -> None:
    assert msp.unpack_api_version(b"\x00\x01\x2e") == msp.ApiVersion(0, 1, 46)
    assert msp.unpack_fc_variant(b"BTFL") == "BTFL"
    assert msp.unpack_fc_version(b"\x04\x05\x01") == (4, 5, 1)
    with pytest.raises(ValueError, match="MSP_API_VERSION"):
        msp.unpack_api_version(b"\x00")
    with pytest.raises(ValueError, match="MSP_FC_VARIANT"):
        msp.unpack_fc_variant(b"BT")


# Betaflight 4.5 MSP_STATUS, written out field by field.
STATUS_4_5 = (
    b"\x7d\x00"  # cycle time 125 us
    b"\x00\x00"  # i2c errors
    b"\x21\x00"  # sensors: ACC | GYRO
    b"\x01\x00\x00\x00"  # flight modes: box 0 (ARM) on
    b"\x00"  # PID profile 0
    b"\x05\x00"  # system load 5 %
    b"\x00\x00"  # gyro cycle time (always 0)
    b"\x00"  # no extra flight-mode bytes
    b"\x1b"  # 27 arming-disable flags
    b"\x04\x00\x00\x04"  # RX_FAILSAFE (bit 2) | ARM_SWITCH (bit 26)
    b"\x00"  # config state
)


def test_unpack_status_golden() -> None:
    status = msp.unpack_status(STATUS_4_5)
    assert status.cycle_time_us == 125
    assert status.i2c_errors == 0
    assert status.sensors == msp.SENSOR_ACC | msp.SENSOR_GYRO
    assert status.flight_mode_flags == 1
    assert status.armed
    assert status.pid_profile == 0
    assert status.average_system_load_percent == 5
    assert status.gyro_cycle_time_us == 0
    assert status.arming_disable_flag_count == 27
    assert status.arming_disable_flags == (1 << 2) | (1 << 26)
    assert status.arm_switch_blocking
    assert status.arming_disable_names() == ["RX_FAILSAFE", "ARM_SWITCH"]
    assert status.config_state_flags == 0
    assert status.core_temperature_c is None
    assert msp.pack_status(
        flight_mode_flags=1, arming_disable_flags=(1 << 2) | (1 << 26)
    ) == STATUS_4_5


def test_unpack_status_extra_flight_mode_bytes_and_temperature() -> None:
    payload = (
        STATUS_4_5[:15]
        + b"\x01\x02"  # one extra byte: flight-mode bit 33
        + b"\x1b\x00\x00\x00\x00"  # 27 flags, none set
        + b"\x01"  # reboot required
        + b"\x2a\x00"  # core temperature 42 C
    )
    status = msp.unpack_status(payload)
    assert status.flight_mode_flags == 1 | (1 << 33)
    assert status.box_active(33)
    assert status.arming_disable_flags == 0
    assert not status.arm_switch_blocking
    assert status.config_state_flags == 1
    assert status.core_temperature_c == 42


def test_unpack_status_ex_layout() -> None:
    payload = STATUS_4_5[:13] + b"\x04\x01" + STATUS_4_5[15:]
    status = msp.unpack_status(payload, extended=True)
    assert status.pid_profile_count == 4
    assert status.rate_profile == 1
    assert status.gyro_cycle_time_us is None
    assert status.arming_disable_flags == (1 << 2) | (1 << 26)


def test_unpack_status_old_short_layout() -> None:
    # Pre-4.0 firmware: only the first 11 bytes.
    status = msp.unpack_status(STATUS_4_5[:11])
    assert status.armed
    assert status.average_system_load_percent is None
    assert status.arming_disable_flags is None
    assert status.arming_disable_names() == []


def test_unpack_status_errors() -> None:
    with pytest.raises(ValueError, match="MSP_STATUS payload too short: 10 bytes"):
        msp.unpack_status(STATUS_4_5[:10])
    with pytest.raises(ValueError, match="announces 3 extra flight-mode bytes"):
        msp.unpack_status(STATUS_4_5[:15] + b"\x03\x00")


def test_arming_disable_flag_names_uses_the_reported_count() -> None:
    # 4.4 has 26 flags: ARM_SWITCH is bit 25 there (CRASHFLIP in 4.5).
    assert msp.arming_disable_flag_names(1 << 25, flag_count=26) == ["ARM_SWITCH"]
    assert msp.arming_disable_flag_names(1 << 25) == ["CRASHFLIP"]
    assert msp.arming_disable_flag_names((1 << 7) | (1 << 30), flag_count=27) == ["THROTTLE", "BIT30"]


def test_pack_set_arming_disabled() -> None:
    assert msp.pack_set_arming_disabled(True) == b"\x01\x00"
    assert struct.unpack("<BB", msp.pack_set_arming_disabled(False, True)) == (0, 1)
