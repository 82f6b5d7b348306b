"""The one adapter around python-osc (STYLE R8): build typed messages and bundles, send them over UDP.

Every sink speaks through :class:`OscSender`. A destination that is down or unreachable never stops the
runtime: send errors are counted, rate-limited in the log, and the next bundle is tried again.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Sequence
from dataclasses import dataclass

from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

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


def encode_bundle(messages: Sequence[OscMessage], timetag_s: float) -> bytes:
    """One OSC bundle datagram; ``timetag_s`` is Unix time in seconds (converted to an NTP timetag)."""
    bundle = OscBundleBuilder(timetag_s)  # type: ignore[arg-type]  # python-osc takes float seconds
    for m in messages:
        builder = OscMessageBuilder(address=m.address)
        for tag, value in m.args:
            builder.add_arg(value, tag)
        bundle.add_content(builder.build())
    return bundle.build().dgram


class OscSender:
    """A UDP destination for OSC datagrams."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.datagrams_sent = 0
        self.send_errors = 0
        self.max_datagram_bytes = 0

    def send(self, datagram: bytes) -> bool:
        """Send one datagram; False (counted) when the network refused it."""
        try:
            self._sock.sendto(datagram, (self.host, self.port))
        except OSError as e:  # unreachable host, refused port (ICMP), full buffer: never fatal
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
        self._sock.close()
