"""A python-osc receiver for tests: collects every message (address, args, bundle timetag) on loopback."""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field

from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage
from pythonosc.osc_packet import OscPacket


@dataclass
class Received:
    address: str
    args: list
    types: str
    timetag: float
    arrival_s: float  # time.monotonic() when the datagram arrived


@dataclass
class OscReceiver:
    """Binds 127.0.0.1:0 and records datagrams on a background thread until ``close()``."""

    messages: list[Received] = field(default_factory=list)
    datagram_sizes: list[int] = field(default_factory=list)
    bundles: int = 0

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            arrival = time.monotonic()
            if OscBundle.dgram_is_bundle(data):
                self.bundles += 1
            packet = OscPacket(data)
            for m in packet.messages:
                msg: OscMessage = m.message  # type: ignore[assignment]
                types = msg.dgram[len(msg.address) :].split(b",", 1)[1].split(b"\x00", 1)[0].decode()
                self.messages.append(Received(msg.address, list(msg.params), types, m.time, arrival))
            # Counted last: a test that waits for N datagrams then reads ``messages`` must find all of theirs
            # (counted first, a busy box let a test read a datagram's count before its messages: a flake).
            self.datagram_sizes.append(len(data))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def values(self, address: str) -> list[list]:
        return [m.args for m in self.messages if m.address == address]
