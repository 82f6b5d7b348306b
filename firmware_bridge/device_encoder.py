"""Device-side reference encoder of the bridge protocol v1, written for MicroPython (see PROTOCOL.md).

Only ``struct`` and (optionally) ``binascii.crc32`` are used: no dataclasses, typing, enum, numpy or f-strings,
so the file can be copied onto a MicroPython board as is. On CPython the test-suite checks that every frame it
builds is byte-identical to ``firmware_bridge.protocol.encode_frame``.

Firmware usage::

    reader = CommandReader()
    for cmd in reader.feed(uart.read() or b""):
        if cmd[0] == "hello_request":
            uart.write(encode_hello(1, 0, 0, 100, 7, False, session_id, left_sn, right_sn))
        elif cmd[0] == "config":
            _, command_id, rate_hz, streaming = cmd
            ...
    uart.write(encode_sample(0, seq, t_us, pressure_raw, acc_raw, gyro_raw, force_n, cop_raw, 0))
"""

import struct

try:
    from binascii import crc32 as _binascii_crc32
except ImportError:  # some MicroPython ports build binascii without crc32
    _binascii_crc32 = None

PROTOCOL_VERSION = 1
TYPE_HELLO = 0x01
TYPE_SAMPLE = 0x02
TYPE_HEARTBEAT = 0x03
TYPE_STATUS = 0x04
TYPE_CONFIG_ACK = 0x05
TYPE_HELLO_REQUEST = 0x81
TYPE_CONFIG = 0x82
ACK_OK = 0
ACK_UNSUPPORTED_RATE = 1
ACK_REJECTED = 2
MAX_ENCODED_BYTES = 256

_SAMPLE_FORMAT = "<BBBII16H3h3hH2h"  # type byte first, then the body of PROTOCOL.md section 4.2
_CRC_TABLE = []


def _make_crc_table():
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        _CRC_TABLE.append(c)


def crc32_table(data):
    """Table-driven CRC-32/IEEE (same result as zlib.crc32) for ports without binascii.crc32."""
    if not _CRC_TABLE:
        _make_crc_table()
    c = 0xFFFFFFFF
    for b in data:
        c = _CRC_TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def crc32(data):
    """CRC-32/IEEE of ``data`` as an unsigned int."""
    if _binascii_crc32 is not None:
        return _binascii_crc32(data) & 0xFFFFFFFF
    return crc32_table(data)


def cobs_encode(data):
    """COBS-encode ``data`` (no 0x00 in the result); byte-by-byte, as a C port would do it."""
    out = bytearray(b"\x00")
    code_index = 0
    code = 1
    for b in data:
        if b == 0:
            out[code_index] = code
            code_index = len(out)
            out.append(0)
            code = 1
            continue
        out.append(b)
        code += 1
        if code == 0xFF:
            out[code_index] = code
            code_index = len(out)
            out.append(0)
            code = 1
    out[code_index] = code
    return bytes(out)


def cobs_decode(data):
    """Inverse of :func:`cobs_encode`; None for an invalid encoding."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0 or i + code > n:
            return None
        for j in range(i + 1, i + code):
            if data[j] == 0:
                return None
            out.append(data[j])
        i += code
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


_RANGES = {"B": (0, 0xFF), "H": (0, 0xFFFF), "h": (-0x8000, 0x7FFF), "I": (0, 0xFFFFFFFF)}


def _pack(fmt, *values):
    """``struct.pack`` that refuses what MicroPython's would corrupt: it wraps an out-of-range value (70000 as a
    uint16 is sent as 4464) and does not count the values (15 pressure cells shift every later field), and the
    CRC then vouches for the wrong frame. Raises ValueError naming the field instead, as CPython does."""
    kinds = []
    count = ""
    for ch in fmt[1:]:  # after the byte-order character
        if ch.isdigit():
            count += ch
            continue
        kinds.extend(ch * int(count or "1"))
        count = ""
    if len(values) != len(kinds):
        raise ValueError("frame " + fmt + ": " + str(len(values)) + " values, expected " + str(len(kinds)))
    for i, (kind, value) in enumerate(zip(kinds, values)):
        lo, hi = _RANGES[kind]
        if not lo <= value <= hi:
            raise ValueError("frame " + fmt + " field " + str(i) + " = " + str(value) + ": expected " + str(lo)
                             + ".." + str(hi))  # fmt: skip
    return struct.pack(fmt, *values)


def frame(payload):
    """Wire frame of ``payload`` (type byte + body): COBS(payload + crc32 LE) + 0x00."""
    return cobs_encode(payload + struct.pack("<I", crc32(payload))) + b"\x00"


def _clamp(value, lo, hi):
    return lo if value < lo else min(value, hi)


def _quantize(value, lsb, lo, hi):
    if value != value:  # noqa: PLR0124 - NaN test without math (absent on some ports)
        return 0
    if value in (float("inf"), float("-inf")):
        return hi if value > 0 else lo
    return _clamp(round(value / lsb), lo, hi)


def quantize_pressure(ncm2):
    """N/cm^2 -> uint16 steps of 0.25 N/cm^2."""
    return _quantize(ncm2, 0.25, 0, 0xFFFF)


def quantize_acc(g):
    """g -> int16 steps of 1/2048 g, clamped to +-32767."""
    return _quantize(g, 1.0 / 2048.0, -32767, 32767)


def quantize_gyro(dps):
    """deg/s -> int16 steps of 0.07 dps, clamped to +-32767 (+-2293.69 dps)."""
    return _quantize(dps, 0.07, -32767, 32767)


def quantize_force(n):
    """N -> uint16 whole newtons."""
    return _quantize(n, 1.0, 0, 0xFFFF)


def quantize_cop(cop):
    """Normalised CoP [-0.5, 0.5] -> int16 steps of 0.5/32767."""
    return _quantize(cop, 0.5 / 32767.0, -32767, 32767)


_STEP_EVENTS = (0, 11, 15, 21, 25)  # none, or a Moticon step code (edge.samples.STEP_EVENT_CODES)


def encode_sample(side, seq, t_us, pressure_raw, acc_raw, gyro_raw, force_raw, cop_raw, step_event=0):
    """SAMPLE frame from wire units. side: 0 left, 1 right; seq and t_us wrap at 2**32.

    Raises:
        ValueError: a side other than 0/1, a step_event other than 0/11/15/21/25, a field out of its wire
            range, or not 16 / 3 / 3 / 2 values.
    """
    if side not in (0, 1):
        raise ValueError("SAMPLE side = " + str(side) + ": expected 0 (left) or 1 (right)")
    if step_event not in _STEP_EVENTS:  # the host rejects the whole sample for any other code
        raise ValueError("SAMPLE step_event = " + str(step_event) + ": expected 0 or 11/15/21/25 (Moticon codes)")
    return frame(
        _pack(
            _SAMPLE_FORMAT,
            TYPE_SAMPLE,
            side,
            step_event,
            seq & 0xFFFFFFFF,
            t_us & 0xFFFFFFFF,
            *(tuple(pressure_raw) + tuple(acc_raw) + tuple(gyro_raw) + (force_raw,) + tuple(cop_raw)),
        )
    )


def encode_sample_physical(side, seq, t_us, pressure_ncm2, acc_g, gyro_dps, force_n, cop, step_event=0):
    """SAMPLE frame from physical units (N/cm^2, g, deg/s, N, normalised CoP), quantised as documented."""
    return encode_sample(
        side,
        seq,
        t_us,
        [quantize_pressure(p) for p in pressure_ncm2],
        [quantize_acc(a) for a in acc_g],
        [quantize_gyro(g) for g in gyro_dps],
        quantize_force(force_n),
        [quantize_cop(c) for c in cop],
        step_event,
    )


def encode_hello(
    fw_major,
    fw_minor,
    fw_patch,
    sample_rate_hz,
    insole_size,
    streaming,
    session_id,
    left_serial,
    right_serial,
    protocol_version=PROTOCOL_VERSION,
):
    """HELLO frame: device information (session_id: random per boot)."""
    return frame(
        _pack(
            "<BBBBBHBBIII",
            TYPE_HELLO,
            protocol_version,
            fw_major,
            fw_minor,
            fw_patch,
            sample_rate_hz,
            insole_size,
            1 if streaming else 0,
            session_id,
            left_serial,
            right_serial,
        )
    )


def encode_heartbeat(t_us, streaming):
    """HEARTBEAT frame with the device clock (us, wraps at 2**32)."""
    return frame(_pack("<BIB", TYPE_HEARTBEAT, t_us & 0xFFFFFFFF, 1 if streaming else 0))


def encode_status(
    t_us, battery_left, battery_right, link_left, link_right, error_flags, dropped_left, dropped_right
):
    """STATUS frame: battery and link quality in percent (255 = unknown), error flag bits, tx drop counters."""
    return frame(
        _pack(
            "<BIBBBBHHH",
            TYPE_STATUS,
            t_us & 0xFFFFFFFF,
            battery_left,
            battery_right,
            link_left,
            link_right,
            error_flags,
            dropped_left & 0xFFFF,
            dropped_right & 0xFFFF,
        )
    )


def encode_config_ack(command_id, result, sample_rate_hz, streaming):
    """CONFIG_ACK frame answering the CONFIG with ``command_id``."""
    return frame(
        _pack("<BHBHB", TYPE_CONFIG_ACK, command_id, result, sample_rate_hz, 1 if streaming else 0)
    )


class CommandReader:
    """Splits the host's byte stream into commands; bad frames are counted in ``errors``, never raised.

    ``feed`` returns tuples: ``("hello_request", host_version)`` or
    ``("config", command_id, sample_rate_hz, streaming)``.
    """

    def __init__(self):
        self.buf = bytearray()
        self.overflow = False
        self.errors = 0

    def feed(self, chunk):
        commands = []
        for b in chunk:
            if b != 0:
                if len(self.buf) >= MAX_ENCODED_BYTES:
                    self.overflow = True
                else:
                    self.buf.append(b)
                continue
            if self.overflow:
                self.errors += 1
            elif len(self.buf):
                cmd = self._decode(bytes(self.buf))
                if cmd is None:
                    self.errors += 1
                else:
                    commands.append(cmd)
            self.buf = bytearray()
            self.overflow = False
        return commands

    def _decode(self, encoded):
        data = cobs_decode(encoded)
        if data is None or len(data) < 5:
            return None
        payload = data[:-4]
        if struct.unpack("<I", data[-4:])[0] != crc32(payload):
            return None
        if payload[0] == TYPE_HELLO_REQUEST and len(payload) == 2:
            return ("hello_request", payload[1])
        if payload[0] == TYPE_CONFIG and len(payload) == 6:
            command_id, rate, flags = struct.unpack("<HHB", payload[1:])
            if rate:
                return ("config", command_id, rate, bool(flags & 1))
        return None
