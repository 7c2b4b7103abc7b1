"""MSP (MultiWii Serial Protocol) v1/v2 for Betaflight: codec, commands, transports.

Sub-modules
-----------
codec
    Sans-IO framing: :func:`encode_v1`, :func:`encode_v2`, :func:`crc8_dvb_s2`,
    the streaming :class:`Decoder` and :class:`Frame`.
commands
    Command ids and typed payload helpers (``pack_set_raw_rc``,
    ``unpack_status``, ...).
transport
    Non-blocking serial / TCP / UDP / fd transports and :class:`MspClient`.
fake_fc
    :class:`~quadadrc.msp.fake_fc.FakeFlightController` for tests (import it
    from its module; it is not needed at run time).
"""

from quadadrc.msp.codec import (
    DEFAULT_MAX_PAYLOAD_BYTES,
    Decoder,
    DecoderStats,
    Frame,
    crc8_dvb_s2,
    encode_v1,
    encode_v2,
)
from quadadrc.msp.transport import (
    FdTransport,
    MspClient,
    MspErrorResponse,
    SerialTransport,
    TcpTransport,
    Transport,
    TransportClosedError,
    TransportStats,
    UdpTransport,
)

__all__ = [
    "DEFAULT_MAX_PAYLOAD_BYTES",
    "Decoder",
    "DecoderStats",
    "FdTransport",
    "Frame",
    "MspClient",
    "MspErrorResponse",
    "SerialTransport",
    "TcpTransport",
    "Transport",
    "TransportClosedError",
    "TransportStats",
    "UdpTransport",
    "crc8_dvb_s2",
    "encode_v1",
    "encode_v2",
]
