"""MSP v1 over a raw SITL socket, for the launcher and its tests, over :mod:`quadadrc.msp.codec`.

The runtime speaks MSP through :class:`quadadrc.msp.transport.MspClient`; the harness
only needs to frame a request and pick replies out of a blocking TCP stream, so it has
these two small pieces instead.
"""

from __future__ import annotations

from quadadrc.msp.codec import Decoder, encode_v1

__all__ = ["encode_request", "MspReplyReader"]


def encode_request(cmd: int, payload: bytes = b"") -> bytes:
    """Encode an MSP v1 request (``quadadrc.msp.codec.encode_v1``)."""
    return encode_v1(cmd, payload)


class MspReplyReader:
    """Streaming MSP v1 reply reader: ``feed(bytes) -> [(cmd, payload, is_error)]``,
    over ``quadadrc.msp.codec.Decoder`` (requests and v2 frames are skipped)."""

    def __init__(self) -> None:
        self._decoder = Decoder()

    def feed(self, data: bytes) -> list[tuple[int, bytes, bool]]:
        return [(f.cmd, bytes(f.payload), f.is_error) for f in self._decoder.feed(data)
                if f.version == 1 and not f.is_request]
