"""Packet types of the insole-bridge serial protocol v1 (PROTOCOL.md section 4): wire constants and dataclasses.

Pure data, no I/O. Every packet class carries its type byte (``TYPE``), its body layout (``FORMAT``, a
little-endian :class:`struct.Struct`), the ranges of its fields (``SPEC``) and the conversion to and from the
flat tuple of wire values. Framing (COBS, CRC) and decoding live in :mod:`firmware_bridge.protocol`.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from typing import ClassVar

from edge.errors import FrameError
from edge.samples import NUM_CELLS, STEP_EVENT_CODES, Side

PROTOCOL_VERSION = 1
DELIMITER = 0x00
MAX_PAYLOAD_BYTES = 250  # type byte + body
CRC_BYTES = 4
MAX_ENCODED_BYTES = 256  # COBS-encoded (payload + CRC), delimiter excluded
MIN_FRAME_BYTES = 1 + CRC_BYTES

# Quantisation steps (one LSB) of the sample packet, chosen to match the insole's own resolution.
PRESSURE_LSB_NCM2 = 0.25
ACC_LSB_G = 1.0 / 2048.0
GYRO_LSB_DPS = 0.07
FORCE_LSB_N = 1.0
COP_LSB = 0.5 / 32767.0
INT16_LIMIT = 32767
UINT16_MAX = 0xFFFF
UINT32_MAX = 0xFFFFFFFF
UNKNOWN_PCT = 255  # battery / link quality not known


class PacketType(enum.IntEnum):
    """First payload byte. Bit 7 set = host -> device."""

    HELLO = 0x01
    SAMPLE = 0x02
    HEARTBEAT = 0x03
    STATUS = 0x04
    CONFIG_ACK = 0x05
    HELLO_REQUEST = 0x81
    CONFIG = 0x82


class ConfigResult(enum.IntEnum):
    """Outcome of a CONFIG command, reported in CONFIG_ACK."""

    OK = 0
    UNSUPPORTED_RATE = 1
    REJECTED = 2


_CONFIG_RESULTS = frozenset(r.value for r in ConfigResult)
_STEP_EVENTS = frozenset((0, *STEP_EVENT_CODES))  # SAMPLE.step_event: a Moticon step code or 0 (none)


class StatusFlag(enum.IntFlag):
    """Bits of STATUS.error_flags."""

    NONE = 0
    LEFT_LINK_LOST = 0x0001
    RIGHT_LINK_LOST = 0x0002
    TX_OVERFLOW = 0x0004
    LEFT_BATTERY_LOW = 0x0008
    RIGHT_BATTERY_LOW = 0x0010


def _check_range(name: str, value: object, lo: int, hi: int) -> None:
    if not isinstance(value, int) or not lo <= value <= hi:
        raise FrameError(f"packet field {name} = {value!r}: expected an int in {lo}..{hi}")


def _check_fields(packet: object, spec: tuple[tuple[str, int, int, int], ...]) -> None:
    """Check each ``(name, lo, hi, count)`` of ``spec``; count 0 = a scalar, else a tuple of that length."""
    for name, lo, hi, count in spec:
        value = getattr(packet, name)
        if count and (not isinstance(value, tuple) or len(value) != count):
            raise FrameError(f"packet field {name} = {value!r}: expected a tuple of {count} ints")
        for v in value if count else (value,):
            _check_range(name, v, lo, hi)


def _quantize(value: float, lsb: float, lo: int, hi: int) -> int:
    """Round to the nearest step and clamp; NaN becomes 0, +-inf the limits."""
    if math.isnan(value):
        return 0
    if math.isinf(value):
        return hi if value > 0 else lo
    return max(lo, min(hi, round(value / lsb)))


_U8, _U16, _U32, _I16 = (0, 0xFF), (0, UINT16_MAX), (0, UINT32_MAX), (-32768, 32767)


@dataclass(frozen=True, slots=True)
class HelloPacket:
    """Device information, sent on HELLO_REQUEST and at boot. ``session_id`` is random per device boot."""

    TYPE: ClassVar[PacketType] = PacketType.HELLO
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<BBBBHBBIII")
    SPEC: ClassVar = (
        ("protocol_version", *_U8, 0),
        ("firmware_version", *_U8, 3),
        ("sample_rate_hz", *_U16, 0),
        ("insole_size", *_U8, 0),
        ("session_id", *_U32, 0),
        ("left_serial", *_U32, 0),
        ("right_serial", *_U32, 0),
    )
    protocol_version: int
    firmware_version: tuple[int, ...]  # (major, minor, patch)
    sample_rate_hz: int
    insole_size: int  # Moticon size 1..9 (0 = unknown)
    streaming: bool
    session_id: int
    left_serial: int
    right_serial: int

    def wire_values(self) -> tuple[int, ...]:
        return (
            self.protocol_version,
            *self.firmware_version,
            self.sample_rate_hz,
            self.insole_size,
            int(self.streaming),
            self.session_id,
            self.left_serial,
            self.right_serial,
        )

    @classmethod
    def from_wire(cls, v: tuple[int, ...]) -> HelloPacket | None:
        return cls(v[0], (v[1], v[2], v[3]), v[4], v[5], bool(v[6] & 1), v[7], v[8], v[9])


@dataclass(frozen=True, slots=True)
class IncompatibleHello:
    """A HELLO whose first byte names another protocol version; the rest of its body is not interpreted."""

    protocol_version: int
    body: bytes


@dataclass(frozen=True, slots=True)
class SamplePacket:
    """One foot's sample in wire units (see the ``*_LSB_*`` constants); ``from_physical`` quantises."""

    TYPE: ClassVar[PacketType] = PacketType.SAMPLE
    FORMAT: ClassVar[struct.Struct] = struct.Struct(f"<BBII{NUM_CELLS}H3h3hH2h")
    SPEC: ClassVar = (
        ("seq", *_U32, 0),
        ("t_us", *_U32, 0),
        ("pressure_raw", *_U16, NUM_CELLS),
        ("acc_raw", *_I16, 3),
        ("gyro_raw", *_I16, 3),
        ("force_raw", *_U16, 0),
        ("cop_raw", *_I16, 2),
        ("step_event", *_U8, 0),
    )
    side: Side
    seq: int  # uint32, per foot, wraps
    t_us: int  # uint32 device clock in microseconds, wraps every 2**32 us (71.6 min)
    pressure_raw: tuple[int, ...]  # 16 x uint16, PRESSURE_LSB_NCM2
    acc_raw: tuple[int, ...]  # 3 x int16, ACC_LSB_G, insole sensor frame
    gyro_raw: tuple[int, ...]  # 3 x int16, GYRO_LSB_DPS, insole sensor frame
    force_raw: int  # uint16, N
    cop_raw: tuple[int, ...]  # 2 x int16, COP_LSB
    step_event: int = 0  # Moticon step code or 0

    @classmethod
    def from_physical(
        cls,
        side: Side,
        seq: int,
        t_us: int,
        pressure_ncm2: Iterable[float],
        acc_g: Iterable[float],
        gyro_dps: Iterable[float],
        force_n: float,
        cop: Iterable[float],
        step_event: int = 0,
    ) -> SamplePacket:
        """Quantise physical values (N/cm^2, g, deg/s, N, normalised CoP) exactly as the firmware does.

        Values are rounded to the nearest step and clamped to the wire range (NaN -> 0).
        """
        lim = INT16_LIMIT
        return cls(
            side,
            seq,
            t_us,
            tuple(_quantize(float(p), PRESSURE_LSB_NCM2, 0, UINT16_MAX) for p in pressure_ncm2),
            tuple(_quantize(float(a), ACC_LSB_G, -lim, lim) for a in acc_g),
            tuple(_quantize(float(g), GYRO_LSB_DPS, -lim, lim) for g in gyro_dps),
            _quantize(float(force_n), FORCE_LSB_N, 0, UINT16_MAX),
            tuple(_quantize(float(c), COP_LSB, -lim, lim) for c in cop),
            step_event,
        )

    def wire_values(self) -> tuple[int, ...]:
        if not isinstance(self.side, Side):
            raise FrameError(f"packet field side = {self.side!r}: expected Side.LEFT or Side.RIGHT")
        return (
            self.side.index,
            self.step_event,
            self.seq,
            self.t_us,
            *self.pressure_raw,
            *self.acc_raw,
            *self.gyro_raw,
            self.force_raw,
            *self.cop_raw,
        )

    @classmethod
    def from_wire(cls, v: tuple[int, ...]) -> SamplePacket | None:
        if v[0] > 1 or v[1] not in _STEP_EVENTS:
            return None
        n = 4 + NUM_CELLS
        return cls(
            Side.LEFT if v[0] == 0 else Side.RIGHT,
            v[2],
            v[3],
            v[4:n],
            v[n : n + 3],
            v[n + 3 : n + 6],
            v[n + 6],
            v[n + 7 : n + 9],
            v[1],
        )


@dataclass(frozen=True, slots=True)
class HeartbeatPacket:
    """Sent every 0.5 s whether or not the bridge streams; keeps the host's clock unwrapper fed."""

    TYPE: ClassVar[PacketType] = PacketType.HEARTBEAT
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<IB")
    SPEC: ClassVar = (("t_us", *_U32, 0),)
    t_us: int
    streaming: bool

    def wire_values(self) -> tuple[int, ...]:
        return (self.t_us, int(self.streaming))

    @classmethod
    def from_wire(cls, v: tuple[int, ...]) -> HeartbeatPacket | None:
        return cls(v[0], bool(v[1] & 1))


@dataclass(frozen=True, slots=True)
class StatusPacket:
    """Battery (%) and insole radio link quality (%) per foot (left, right); 255 = unknown."""

    TYPE: ClassVar[PacketType] = PacketType.STATUS
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<IBBBBHHH")
    SPEC: ClassVar = (
        ("t_us", *_U32, 0),
        ("battery_pct", *_U8, 2),
        ("link_quality_pct", *_U8, 2),
        ("error_flags", *_U16, 0),
        ("tx_dropped", *_U16, 2),
    )
    t_us: int
    battery_pct: tuple[int, ...]
    link_quality_pct: tuple[int, ...]
    error_flags: StatusFlag
    tx_dropped: tuple[int, ...]  # samples the bridge could not queue for the host, per foot, wraps at 2**16

    def wire_values(self) -> tuple[int, ...]:
        return (self.t_us, *self.battery_pct, *self.link_quality_pct, int(self.error_flags), *self.tx_dropped)

    @classmethod
    def from_wire(cls, v: tuple[int, ...]) -> StatusPacket | None:
        return cls(v[0], v[1:3], v[3:5], StatusFlag(v[5]), v[6:8])


@dataclass(frozen=True, slots=True)
class ConfigAckPacket:
    """Answer to CONFIG: the effective rate (Hz) and streaming state after the command."""

    TYPE: ClassVar[PacketType] = PacketType.CONFIG_ACK
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<HBHB")
    SPEC: ClassVar = (("command_id", *_U16, 0), ("sample_rate_hz", *_U16, 0))
    command_id: int
    result: ConfigResult
    sample_rate_hz: int
    streaming: bool

    def wire_values(self) -> tuple[int, ...]:
        return (self.command_id, int(ConfigResult(self.result)), self.sample_rate_hz, int(self.streaming))

    @classmethod
    def from_wire(cls, v: tuple[int, ...]) -> ConfigAckPacket | None:
        if v[1] not in _CONFIG_RESULTS:
            return None
        return cls(v[0], ConfigResult(v[1]), v[2], bool(v[3] & 1))


@dataclass(frozen=True, slots=True)
class HelloRequestPacket:
    """Host -> device: please send HELLO. Carries the host's protocol version for the device's logs."""

    TYPE: ClassVar[PacketType] = PacketType.HELLO_REQUEST
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<B")
    SPEC: ClassVar = (("host_protocol_version", *_U8, 0),)
    host_protocol_version: int = PROTOCOL_VERSION

    def wire_values(self) -> tuple[int, ...]:
        return (self.host_protocol_version,)

    @classmethod
    def from_wire(cls, v: tuple[int, ...]) -> HelloRequestPacket | None:
        return cls(v[0])


@dataclass(frozen=True, slots=True)
class ConfigPacket:
    """Host -> device: set the sample rate (Hz, >= 1) and start (True) or stop streaming; id echoed in the ack."""

    TYPE: ClassVar[PacketType] = PacketType.CONFIG
    FORMAT: ClassVar[struct.Struct] = struct.Struct("<HHB")
    SPEC: ClassVar = (("command_id", *_U16, 0), ("sample_rate_hz", 1, UINT16_MAX, 0))
    command_id: int
    sample_rate_hz: int
    streaming: bool

    def wire_values(self) -> tuple[int, ...]:
        return (self.command_id, self.sample_rate_hz, int(self.streaming))

    @classmethod
    def from_wire(cls, v: tuple[int, ...]) -> ConfigPacket | None:
        return None if v[1] == 0 else cls(v[0], v[1], bool(v[2] & 1))


WirePacket = (
    HelloPacket
    | SamplePacket
    | HeartbeatPacket
    | StatusPacket
    | ConfigAckPacket
    | HelloRequestPacket
    | ConfigPacket
)
Packet = WirePacket | IncompatibleHello
_PACKET_CLASSES: dict[int, type[WirePacket]] = {
    c.TYPE.value: c
    for c in (
        HelloPacket,
        SamplePacket,
        HeartbeatPacket,
        StatusPacket,
        ConfigAckPacket,
        HelloRequestPacket,
        ConfigPacket,
    )
}
