"""Pure codec of the insole-bridge serial protocol, version 1 (see PROTOCOL.md): no I/O, no clocks.

A frame on the wire is ``COBS(payload || crc32_le(payload)) || 0x00``; the payload is one type byte then a
fixed-size little-endian body (the packet classes of :mod:`firmware_bridge.packets`, re-exported here).
:func:`encode_frame` builds frames (raises :class:`FrameError` for out-of-range fields: a caller mistake);
:class:`FrameDecoder` is fed arbitrary byte chunks and is total: every input, however broken, yields packets
plus counters and :class:`Reject` records, never an exception (STYLE R5).
"""

from __future__ import annotations

import enum
import struct
import zlib
from collections import deque
from dataclasses import dataclass

from edge.errors import FrameError
from firmware_bridge.packets import (
    _PACKET_CLASSES,
    ACC_LSB_G,
    COP_LSB,
    CRC_BYTES,
    DELIMITER,
    FORCE_LSB_N,
    GYRO_LSB_DPS,
    INT16_LIMIT,
    MAX_ENCODED_BYTES,
    MAX_PAYLOAD_BYTES,
    MIN_FRAME_BYTES,
    PRESSURE_LSB_NCM2,
    PROTOCOL_VERSION,
    UINT16_MAX,
    UINT32_MAX,
    UNKNOWN_PCT,
    ConfigAckPacket,
    ConfigPacket,
    ConfigResult,
    HeartbeatPacket,
    HelloPacket,
    HelloRequestPacket,
    IncompatibleHello,
    Packet,
    PacketType,
    SamplePacket,
    StatusFlag,
    StatusPacket,
    WirePacket,
    _check_fields,
)

__all__ = [
    "ACC_LSB_G",
    "COP_LSB",
    "CRC_BYTES",
    "DELIMITER",
    "FORCE_LSB_N",
    "GYRO_LSB_DPS",
    "INT16_LIMIT",
    "MAX_ENCODED_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MIN_FRAME_BYTES",
    "PRESSURE_LSB_NCM2",
    "PROTOCOL_VERSION",
    "UINT16_MAX",
    "UINT32_MAX",
    "UNKNOWN_PCT",
    "ConfigAckPacket",
    "ConfigPacket",
    "ConfigResult",
    "DecoderCounts",
    "FrameDecoder",
    "HeartbeatPacket",
    "HelloPacket",
    "HelloRequestPacket",
    "IncompatibleHello",
    "Packet",
    "PacketType",
    "Reject",
    "RejectReason",
    "SamplePacket",
    "StatusFlag",
    "StatusPacket",
    "WirePacket",
    "cobs_decode",
    "cobs_encode",
    "crc32",
    "decode_frame",
    "encode_frame",
]


class RejectReason(enum.Enum):
    """Why a frame was dropped."""

    COBS = "cobs"  # invalid COBS code bytes
    CRC = "crc"  # checksum mismatch
    SHORT = "short"  # fewer than type + CRC bytes
    LENGTH = "length"  # body size does not match the packet type
    FIELD = "field"  # a field holds a value the protocol does not define (e.g. side 7)
    UNKNOWN_TYPE = "unknown_type"  # intact frame of a type this version does not know
    OVERSIZE = "oversize"  # no delimiter within MAX_ENCODED_BYTES


@dataclass(frozen=True, slots=True)
class Reject:
    """A dropped frame: ``offset`` is the stream byte offset of its first byte (since decoder creation)."""

    reason: RejectReason
    offset: int
    length: int
    detail: str


def crc32(data: bytes) -> int:
    """CRC-32/IEEE (zlib.crc32, reflected, init and xor-out 0xFFFFFFFF) as an unsigned int."""
    return zlib.crc32(data) & UINT32_MAX


def cobs_encode(data: bytes) -> bytes:
    """Consistent-overhead byte stuffing: the result contains no 0x00 (blocks of at most 254 bytes)."""
    out = bytearray()
    for part in data.split(b"\x00"):
        while len(part) >= 254:
            out.append(0xFF)
            out += part[:254]
            part = part[254:]
        out.append(len(part) + 1)
        out += part
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Inverse of :func:`cobs_encode`; None when a code byte is 0 or points past the end."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if code == 0 or end > n or DELIMITER in data[i + 1 : end]:
            return None
        out += data[i + 1 : end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(packet: WirePacket) -> bytes:
    """The complete wire frame of ``packet``, delimiter included.

    Raises:
        FrameError: a field is out of its wire range (message names the packet, field, value and range).
    """
    if not isinstance(packet, tuple(_PACKET_CLASSES.values())):
        raise FrameError(f"cannot encode {type(packet).__name__}: not a protocol v{PROTOCOL_VERSION} packet")
    try:
        _check_fields(packet, packet.SPEC)
        body = packet.FORMAT.pack(*packet.wire_values())
    except (FrameError, ValueError, struct.error) as e:
        raise FrameError(f"{packet.TYPE.name}: {e}") from e
    payload = bytes([packet.TYPE]) + body
    return cobs_encode(payload + struct.pack("<I", crc32(payload))) + b"\x00"


def decode_frame(encoded: bytes, offset: int = 0) -> Packet | Reject:
    """Decode one frame's bytes (without its delimiter); ``offset`` only labels rejects. Never raises."""
    n = len(encoded)
    decoded = cobs_decode(encoded)
    if decoded is None:
        return Reject(RejectReason.COBS, offset, n, f"invalid COBS code in {n}-byte frame")
    if len(decoded) < MIN_FRAME_BYTES:
        return Reject(
            RejectReason.SHORT, offset, n, f"{len(decoded)} decoded bytes, expected >= {MIN_FRAME_BYTES}"
        )
    payload = decoded[:-CRC_BYTES]
    (expected,) = struct.unpack("<I", decoded[-CRC_BYTES:])
    actual = crc32(payload)
    if actual != expected:
        return Reject(RejectReason.CRC, offset, n, f"crc32 0x{actual:08x}, frame says 0x{expected:08x}")
    ptype, body = payload[0], payload[1:]
    cls = _PACKET_CLASSES.get(ptype)
    if cls is None:
        return Reject(RejectReason.UNKNOWN_TYPE, offset, n, f"packet type 0x{ptype:02x}")
    if cls is HelloPacket and body and body[0] != PROTOCOL_VERSION:
        return IncompatibleHello(body[0], bytes(body))
    if len(body) != cls.FORMAT.size:
        return Reject(
            RejectReason.LENGTH,
            offset,
            n,
            f"{cls.TYPE.name} body of {len(body)} bytes, expected {cls.FORMAT.size}",
        )
    packet = cls.from_wire(cls.FORMAT.unpack(body))
    if packet is None:
        return Reject(RejectReason.FIELD, offset, n, f"{cls.TYPE.name} with an undefined field value")
    return packet


@dataclass(frozen=True, slots=True)
class DecoderCounts:
    """Frame counters of a :class:`FrameDecoder` (bytes_discarded counts bytes of every rejected frame)."""

    frames_ok: int = 0
    crc_errors: int = 0
    cobs_errors: int = 0
    oversize: int = 0
    malformed: int = 0  # SHORT, LENGTH or FIELD
    unknown_type: int = 0
    resyncs: int = 0  # times a good frame followed one or more rejects
    bytes_discarded: int = 0


_COUNTER_OF = {
    RejectReason.CRC: "crc_errors",
    RejectReason.COBS: "cobs_errors",
    RejectReason.OVERSIZE: "oversize",
    RejectReason.SHORT: "malformed",
    RejectReason.LENGTH: "malformed",
    RejectReason.FIELD: "malformed",
    RejectReason.UNKNOWN_TYPE: "unknown_type",
}


class FrameDecoder:
    """Incremental, total frame decoder: feed any byte chunks, get packets; faults become counters.

    Empty frames (two delimiters in a row) are ignored, so a sender may prefix 0x00 to force a frame boundary.
    """

    def __init__(self, max_encoded_bytes: int = MAX_ENCODED_BYTES, keep_rejects: int = 16) -> None:
        self._max = max_encoded_bytes
        self._buf = bytearray()
        self._buf_offset = 0  # stream offset of _buf[0]
        self._offset = 0  # stream offset of the next fed byte
        self._discarding = False  # inside an oversize frame, skipping to the next delimiter
        self._in_error = False
        self._counts: dict[str, int] = dict.fromkeys(DecoderCounts.__dataclass_fields__, 0)
        self.recent_rejects: deque[Reject] = deque(maxlen=keep_rejects)

    @property
    def counts(self) -> DecoderCounts:
        """A snapshot of the counters."""
        return DecoderCounts(**self._counts)

    def reset_buffer(self) -> None:
        """Forget a partial frame (e.g. after reconnecting); counters are kept."""
        self._buf.clear()
        self._discarding = False

    def feed(self, chunk: bytes) -> list[Packet]:
        """Packets completed by ``chunk``, in stream order."""
        data = bytes(chunk)
        out: list[Packet] = []
        start = 0
        while start <= len(data):
            idx = data.find(b"\x00", start)
            piece = data[start:] if idx < 0 else data[start:idx]
            if not self._buf:
                self._buf_offset = self._offset + start
            if self._discarding:
                self._counts["bytes_discarded"] += len(piece)
            else:
                self._buf += piece
                if len(self._buf) > self._max:
                    self._reject(
                        Reject(
                            RejectReason.OVERSIZE,
                            self._buf_offset,
                            len(self._buf),
                            f"no delimiter within {self._max} bytes",
                        )
                    )
                    self._buf.clear()
                    self._discarding = True
            if idx < 0:
                break
            if self._discarding:
                self._discarding = False
            elif self._buf:
                self._complete(bytes(self._buf), out)
            self._buf.clear()
            start = idx + 1
        self._offset += len(data)
        return out

    def _complete(self, frame: bytes, out: list[Packet]) -> None:
        result = decode_frame(frame, self._buf_offset)
        if isinstance(result, Reject):
            self._reject(result)
            return
        self._counts["frames_ok"] += 1
        if self._in_error:
            self._counts["resyncs"] += 1
            self._in_error = False
        out.append(result)

    def _reject(self, reject: Reject) -> None:
        self._counts[_COUNTER_OF[reject.reason]] += 1
        self._counts["bytes_discarded"] += reject.length
        self._in_error = True
        self.recent_rejects.append(reject)
