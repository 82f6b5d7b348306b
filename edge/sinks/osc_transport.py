"""OSC 1.0 encoding and UDP sending for every sink.

The encoder is ~40 lines of ``struct`` because python-osc's builder re-parses each message it builds and cost
~3.5 ms per VMC frame here (a Pi-sized share of a 33 ms frame); its output is byte-identical to python-osc's
(``tests/edge/test_osc_transport.py`` checks it with python-osc's own builder and parser, which stay the test
oracle and the receivers of the integration tests). Every sink speaks through :class:`OscSender`. A destination that is down or unreachable never stops the
runtime: send errors are counted, rate-limited in the log, and the next bundle is tried again.
"""

from __future__ import annotations

import logging
import socket
import struct
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from pythonosc.osc_message import OscMessage as PyOscMessage

log = logging.getLogger(__name__)

OscArg = tuple[str, float | int | str]  # (OSC type tag "f" | "i" | "s", value)
MAX_UDP_PAYLOAD = 1500 - 28  # one Ethernet MTU minus IP/UDP headers: bundles should not fragment


@dataclass(frozen=True, slots=True)
class OscMessage:
    """An OSC message with explicit type tags (we never let a library guess float64 vs float32)."""

    address: str
    args: tuple[OscArg, ...]


def floats(address: str, values: Sequence[float]) -> OscMessage:
    """A message of float32 arguments."""
    return OscMessage(address, tuple(("f", float(v)) for v in values))


def ints(address: str, values: Sequence[int]) -> OscMessage:
    """A message of int32 arguments."""
    return OscMessage(address, tuple(("i", int(v)) for v in values))


_NTP_EPOCH_OFFSET_S = 2208988800  # 1900-01-01 to 1970-01-01
_BUNDLE_TAG = b"#bundle\x00"


def _osc_string(text: str) -> bytes:
    """OSC-string: ASCII/UTF-8, NUL-terminated, padded with NULs to a multiple of 4 bytes."""
    raw = text.encode("utf-8")
    return raw + b"\x00" * (4 - len(raw) % 4)


def encode_message(message: OscMessage) -> bytes:
    """One OSC message: address, type-tag string, big-endian int32/float32/string arguments."""
    tags = "".join(tag for tag, _ in message.args)
    parts = [_osc_string(message.address), _osc_string("," + tags)]
    if tags and set(tags) <= {"f"}:
        parts.append(struct.pack(f">{len(tags)}f", *(v for _, v in message.args)))
    else:
        for tag, value in message.args:
            if tag == "f":
                parts.append(struct.pack(">f", value))
            elif tag == "i":
                parts.append(struct.pack(">i", value))
            elif tag == "s":
                parts.append(_osc_string(str(value)))
            else:
                raise ValueError(f"OSC type tag {tag!r} for {message.address}: expected f, i or s")
    return b"".join(parts)


def ntp_timetag(unix_s: float) -> bytes:
    """64-bit NTP timetag of a Unix time (0 = "immediately", the OSC special value 1).

    NTP seconds are 32 bits: era 0 ends on 2036-02-07 06:28:16 UTC, and era 1 counts from 0 again (RFC 5905
    §6), which receivers expect; without the wrap the value no longer fits 64 bits and packing raises."""
    if unix_s == 0:
        return struct.pack(">Q", 1)
    return struct.pack(">Q", int((unix_s + _NTP_EPOCH_OFFSET_S) * 4294967296.0) % (1 << 64))


def encode_bundle(messages: Sequence[OscMessage], timetag_s: float) -> bytes:
    """One OSC bundle datagram; ``timetag_s`` is Unix time in seconds (converted to an NTP timetag)."""
    parts = [_BUNDLE_TAG, ntp_timetag(timetag_s)]
    for m in messages:
        body = encode_message(m)
        parts.append(struct.pack(">i", len(body)))
        parts.append(body)
    return b"".join(parts)


def decode_message(datagram: bytes) -> tuple[str, list[object]]:
    """(address, arguments) of one OSC message datagram (python-osc's parser: the one adapter for it).

    Raises:
        ValueError: the datagram is not a well-formed OSC message (python-osc's several error types are
            folded into this one, so callers handle junk with a single except).
    """
    try:
        message = PyOscMessage(datagram)
        return message.address, list(message.params)
    except Exception as e:
        raise ValueError(f"not an OSC message: {e}") from e


class OscSender:
    """A UDP destination for OSC datagrams; sending never blocks and never raises.

    The destination is resolved once, not per datagram: a numeric address at once, a host name on a
    background thread (a DNS lookup can take seconds, and the sending thread is the live pose output), retried
    every :data:`RESOLVE_RETRY_S` until it resolves; datagrams before that are dropped and counted. The socket
    is connected to the resolved address, so a closed port (ICMP port unreachable) is reported by the kernel
    on a later send and counted as well.
    """

    RESOLVE_RETRY_S = 5.0

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._sock: socket.socket | None = None
        self._addr: object = None  # the resolved address, kept to connect again while ``_connected`` is False
        self._connected = False
        self._closed = threading.Event()
        self.datagrams_sent = 0
        self.send_errors = 0
        self.max_datagram_bytes = 0
        if not self._connect(numeric_only=True):
            threading.Thread(target=self._resolve_loop, name=f"osc-resolve-{host}", daemon=True).start()

    def _connect(self, numeric_only: bool) -> bool:
        flags = socket.AI_NUMERICHOST if numeric_only else 0
        try:
            family, kind, proto, _, addr = socket.getaddrinfo(self.host, self.port, 0, socket.SOCK_DGRAM, 0, flags)[0]
            sock = socket.socket(family, kind, proto)
        except (OSError, UnicodeError) as e:
            if not numeric_only:
                log.warning("OSC destination %s:%d does not resolve (%s); retrying", self.host, self.port, e)
            return False
        sock.setblocking(False)
        if family == socket.AF_INET:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)  # x.x.x.255 destinations are allowed
        self._addr = addr
        try:
            sock.connect(addr)
            self._connected = True
        except OSError as e:  # e.g. no route right now: sends connect again, counted as errors until it works
            log.warning("OSC destination %s:%d: %s", self.host, self.port, e)
        if self._closed.is_set():
            sock.close()
            return True
        self._sock = sock
        return True

    def _resolve_loop(self) -> None:
        while not self._closed.is_set() and not self._connect(numeric_only=False):
            self._closed.wait(self.RESOLVE_RETRY_S)

    def send(self, datagram: bytes) -> bool:
        """Send one datagram; False (counted) when it could not go out."""
        sock = self._sock
        try:
            if sock is None:
                raise OSError(f"{self.host} is not resolved (yet)")
            if not self._connected:  # connect failed (no route at boot): an unconnected send never works
                sock.connect(self._addr)
                self._connected = True
            sock.send(datagram)
        except OSError as e:  # unresolved, unreachable, refused port (ICMP), full buffer: never fatal
            self.send_errors += 1
            if self.send_errors in (1, 10, 100) or self.send_errors % 1000 == 0:
                log.warning("OSC to %s:%d failed (%d so far): %s", self.host, self.port, self.send_errors, e)
            return False
        self.datagrams_sent += 1
        self.max_datagram_bytes = max(self.max_datagram_bytes, len(datagram))
        return True

    def send_bundle(self, messages: Sequence[OscMessage], timetag_s: float) -> bool:
        return self.send(encode_bundle(messages, timetag_s))

    def close(self) -> None:
        self._closed.set()
        if self._sock is not None:
            self._sock.close()
