"""Property tests for the streaming MSP decoder (hypothesis)."""

from __future__ import annotations

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from quadadrc.msp.codec import Decoder, Frame

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def framing_decoder(lookahead: bool = True) -> Decoder:
    """A decoder for generic framing properties: 4096-byte limit, no per-command bounds."""
    return Decoder(4096, response_max_payload_bytes={}, lookahead=lookahead)


@st.composite
def frames(draw: st.DrawFn, max_payload: int = 600, payload_bytes: st.SearchStrategy | None = None) -> Frame:
    """Any valid frame: v1 (including jumbo) or v2, any direction."""
    version = draw(st.sampled_from([1, 2]))
    direction = draw(st.sampled_from(["<", ">", "!"]))
    if payload_bytes is None:
        payload = draw(st.binary(max_size=max_payload))
    else:
        payload = draw(payload_bytes)
    if version == 1:
        return Frame(1, direction, draw(st.integers(0, 254)), 0, payload)
    return Frame(2, direction, draw(st.integers(0, 0xFFFF)), draw(st.integers(0, 255)), payload)


# Garbage that cannot start a frame: no '$'.
garbage_without_start = st.binary(max_size=64).map(lambda data: data.replace(b"$", b""))


def split_points(data: bytes, draw: st.DrawFn) -> list[bytes]:
    cuts = sorted(draw(st.lists(st.integers(0, len(data)), max_size=20)))
    chunks, previous = [], 0
    for cut in cuts + [len(data)]:
        chunks.append(data[previous:cut])
        previous = cut
    return chunks


def feed_in_chunks(decoder: Decoder, chunks: list[bytes]) -> list[Frame]:
    out: list[Frame] = []
    for chunk in chunks:
        out += decoder.feed(chunk)
    return out


@SETTINGS
@given(data=st.binary(max_size=4096), chunking=st.data())
def test_random_bytes_never_crash(data: bytes, chunking: st.DataObject) -> None:
    decoder = framing_decoder()
    decoded = feed_in_chunks(decoder, split_points(data, chunking.draw))
    decoded += decoder.resync()
    # Every input byte is accounted for: in a frame, dropped, or pending.
    in_frames = sum(len(frame.encode()) for frame in decoded)
    assert in_frames + decoder.stats.bytes_dropped + decoder.pending_bytes == len(data)


@SETTINGS
@given(data=st.lists(st.sampled_from([b"$", b"M", b"X", b"<", b">", b"!", b"\xff", b"\x00", b"\x05"]), max_size=400))
def test_frame_like_noise_never_crashes(data: list[bytes]) -> None:
    decoder = Decoder(max_payload_bytes=300)
    stream = b"".join(data)
    decoded = decoder.feed(stream)
    for frame in decoded:
        assert frame.version in (1, 2)
        assert frame.direction in ("<", ">", "!")
    while decoder.pending_bytes:
        decoder.resync()


@SETTINGS
@given(
    pieces=st.lists(st.tuples(garbage_without_start, frames()), max_size=12),
    trailing_garbage=garbage_without_start,
    chunking=st.data(),
)
def test_frames_between_garbage_are_all_recovered_in_order(
    pieces: list[tuple[bytes, Frame]], trailing_garbage: bytes, chunking: st.DataObject
) -> None:
    stream = b"".join(garbage + frame.encode() for garbage, frame in pieces) + trailing_garbage
    # Rule 3 (look-ahead) stays on: frames split across reads must survive it.
    decoder = framing_decoder()
    decoded = feed_in_chunks(decoder, split_points(stream, chunking.draw))
    assert decoded == [frame for _, frame in pieces]
    assert decoder.stats.frames_ok == len(pieces)
    assert decoder.stats.crc_errors == 0
    assert decoder.stats.bytes_dropped == sum(len(g) for g, _ in pieces) + len(trailing_garbage)
    assert decoder.pending_bytes == 0


@SETTINGS
@given(
    data=st.lists(
        st.one_of(st.binary(max_size=40), frames(max_payload=80).map(Frame.encode)), max_size=15
    ).map(b"".join),
    chunking=st.data(),
)
def test_splitting_the_stream_anywhere_gives_the_same_frames(data: bytes, chunking: st.DataObject) -> None:
    # Arbitrary garbage (including '$') mixed with frames: chunking must not matter
    # to the pure framing rules (the look-ahead rule acts on what is buffered).
    whole = framing_decoder(lookahead=False)
    expected = whole.feed(data)
    pieces = framing_decoder(lookahead=False)
    assert feed_in_chunks(pieces, split_points(data, chunking.draw)) == expected
    assert pieces.stats == whole.stats
    assert pieces.pending_bytes == whole.pending_bytes


@SETTINGS
@given(
    before=frames(max_payload=100),
    victim=frames(max_payload=100, payload_bytes=st.binary(min_size=1, max_size=100).map(lambda b: b.replace(b"$", b"#"))),
    after=frames(max_payload=100),
    position=st.integers(min_value=0),
    flip=st.integers(1, 255),
)
def test_a_corrupted_payload_byte_loses_only_that_frame(
    before: Frame, victim: Frame, after: Frame, position: int, flip: int
) -> None:
    wire = bytearray(victim.encode())
    header = 5 if victim.version == 1 else 8
    if victim.version == 1 and len(victim.payload) >= 255:
        header = 7
    # Corrupt one payload byte or the checksum byte, never into a '$'.
    index = header + position % (len(victim.payload) + 1)
    wire[index] ^= flip
    if wire[index] == ord("$"):
        wire[index] ^= 0x80
    # No second '$' in the victim, so no false frame can start inside it.
    assume(b"$" not in wire[1:])
    decoder = framing_decoder()
    decoded = decoder.feed(before.encode() + bytes(wire) + after.encode())
    assert decoded == [before, after]
    assert decoder.stats.crc_errors >= 1


@SETTINGS
@given(payloads=st.lists(st.binary(max_size=64), max_size=8), limit=st.integers(0, 64))
def test_payloads_over_the_limit_are_rejected(payloads: list[bytes], limit: int) -> None:
    decoder = Decoder(max_payload_bytes=limit, response_max_payload_bytes={})
    stream = b"".join(Frame(2, ">", 7, 0, p.replace(b"$", b"")).encode() for p in payloads)
    decoded = decoder.feed(stream)
    assert all(len(frame.payload) <= limit for frame in decoded)
    kept = [p.replace(b"$", b"") for p in payloads if len(p.replace(b"$", b"")) <= limit]
    assert [frame.payload for frame in decoded] == kept
