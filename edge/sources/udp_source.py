"""``udp:PORT`` / ``udp:HOST:PORT``: the OpenGo desktop software's live UDP stream.

One datagram per sample, ASCII, whitespace-separated, 51 values (MOTICON_FORMATS.md §2.1). Its field order
differs from the text export: timestamp, then per foot (left, right) acc XYZ, gyro XYZ, CoP XY, 16 pressures,
total force. Malformed datagrams are counted as rejected, never raised.

A timestamp more than ``edge.samples.CLOCK_RESET_S`` older than the newest is the sender's stream restarted
(OpenGo's live stream stopped and started again counts from its new start): the samples continue after the
newest delivered one, as many frames later as the host clock says passed (counted in ``health.reconnects``).
Without that, every datagram was rejected (its number from the first timestamp came out negative) or dropped
as a duplicate until the new timestamps passed the old, as the serial link's reboot handling already avoids.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import time

import numpy as np

from edge.config import SourceConfig
from edge.errors import PortNotOpenError, SourceError
from edge.samples import CLOCK_RESET_S, IngestHealth, InsoleSample, SequenceTracker, Side, make_sample

log = logging.getLogger(__name__)

UDP_VALUES = 51
MAX_DATAGRAM = 4096

# Per-foot UDP field order -> index into Step2Motion's per-foot channel order (16 p, 3 acc, 3 gyro, F, 2 CoP).
_UDP_TO_CHANNEL = np.array([16, 17, 18, 19, 20, 21, 23, 24, *range(16), 22])


def parse_udp_datagram(payload: bytes) -> tuple[float, np.ndarray] | None:
    """(timestamp as sent, (2, 25) float32 channels left/right) or None when the datagram is malformed."""
    try:
        fields = payload.decode("ascii").split()
    except UnicodeDecodeError:
        return None
    if len(fields) != UDP_VALUES:
        return None
    try:
        values = np.array([float(f) for f in fields], dtype=np.float64)
    except ValueError:
        return None
    if not np.all(np.isfinite(values)):
        return None
    channels = np.empty((2, 25), dtype=np.float32)
    channels[0, _UDP_TO_CHANNEL] = values[1:26]
    channels[1, _UDP_TO_CHANNEL] = values[26:51]
    return float(values[0]), channels


def format_udp_datagram(timestamp: float, left: np.ndarray, right: np.ndarray) -> bytes:
    """Inverse of :func:`parse_udp_datagram` (used by tests and simulators to speak OpenGo's format)."""
    values = [timestamp]
    for ch in (left, right):
        values.extend(float(v) for v in np.asarray(ch)[_UDP_TO_CHANNEL])
    return " ".join(f"{v:.6f}" for v in values).encode("ascii")


class UdpSource:
    """Receives OpenGo UDP datagrams on HOST:PORT (default bind 0.0.0.0)."""

    def __init__(self, host: str, port: int, cfg: SourceConfig) -> None:
        self.host, self.port, self.cfg = host, port, cfg
        self._sock: socket.socket | None = None
        self._health = IngestHealth()
        self._sequence = SequenceTracker(self._health)
        self._t0: float | None = None
        self._offset_s = 0.0  # added to the sender's time: moves a restarted stream after the newest sample
        self._newest: tuple[float, float] | None = None  # (t_s, host perf_counter s) of the newest delivered

    def open(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self.port))
        except OSError as e:
            sock.close()
            raise SourceError(f"udp source: cannot bind {self.host}:{self.port}: {e.strerror or e}") from e
        sock.setblocking(False)
        self._sock = sock
        log.info("listening for OpenGo UDP on %s:%d", self.host, self.port)

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port); useful with port 0 in tests."""
        if self._sock is None:
            raise PortNotOpenError(f"udp source {self.host}:{self.port}: not open")
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def read(self, timeout_s: float) -> list[InsoleSample]:
        if self._sock is None:
            raise PortNotOpenError(f"udp source {self.host}:{self.port}: read() before open()")
        out: list[InsoleSample] = []
        ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        while ready:
            try:
                payload = self._sock.recv(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as e:  # e.g. ICMP errors surfaced on some stacks: count, carry on
                log.debug("udp recv error: %s", e)
                break
            out.extend(self._decode(payload, time.perf_counter()))
        return out

    def _decode(self, payload: bytes, received_s: float) -> list[InsoleSample]:
        parsed = parse_udp_datagram(payload)
        if parsed is None:
            self._health.rejected += 1
            return []
        stamp, channels = parsed
        t_s = stamp * self.cfg.udp_time_scale_s + self._offset_s
        if self._newest is not None and t_s < self._newest[0] - CLOCK_RESET_S:  # the stream restarted (module doc)
            newest_t_s, newest_rx_s = self._newest
            later_s = max(received_s - newest_rx_s, 1.0 / self.cfg.udp_rate_hz)
            self._offset_s += newest_t_s + later_s - t_s
            log.info("udp source: the sender's time went back %.3f s: its stream restarted; continuing %.3f s "
                     "after the newest sample", newest_t_s - t_s, later_s)  # fmt: skip
            t_s = newest_t_s + later_s
            self._health.reconnects += 1
        if self._t0 is None:
            self._t0 = t_s
        seq = round((t_s - self._t0) * self.cfg.udp_rate_hz)
        if not math.isfinite(t_s) or seq < 0:
            self._health.rejected += 1
            return []
        samples = [make_sample(side, t_s, seq, channels[side.index]) for side in Side]
        delivered = [s for s in samples if self._sequence.accept(s)]
        if delivered and (self._newest is None or t_s > self._newest[0]):
            self._newest = (t_s, received_s)
        return delivered

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @property
    def exhausted(self) -> bool:
        return False

    @property
    def health(self) -> IngestHealth:
        return self._health

    def __enter__(self) -> UdpSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
