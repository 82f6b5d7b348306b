"""``serial:PORT``: samples from our insole bridge over USB serial (firmware_bridge/PROTOCOL.md).

A thin :class:`InsoleSource` around :class:`firmware_bridge.host_driver.BridgeDriver`, which owns pyserial,
the handshake, the frame decoder and reconnection. Data faults and a vanished port never raise from ``read``:
they are counted in :attr:`health` and ``read`` returns [] while the driver keeps reconnecting.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Self

from edge.config import SerialConfig
from edge.errors import PortNotOpenError
from edge.samples import IngestHealth, InsoleSample
from firmware_bridge.host_driver import BridgeDriver, LinkCounters

log = logging.getLogger(__name__)


@dataclass(slots=True)
class SerialHealth(IngestHealth):
    """:class:`IngestHealth` plus what only the bridge link knows (``as_dict`` carries these keys too).

    ``implausible`` (per foot) are the CRC-valid samples outside the sensor's range that ``rejected`` includes;
    ``saturated`` (per foot) are delivered samples with an IMU axis at full scale; ``reboots`` counts bridge
    restarts (a new session id), which are not reconnects (the port may never have vanished).
    """

    implausible: list[int] = field(default_factory=lambda: [0, 0])
    saturated: list[int] = field(default_factory=lambda: [0, 0])
    reboots: int = 0

    def as_dict(self) -> dict[str, object]:
        out = IngestHealth.as_dict(self)  # (zero-argument super() does not work in slotted dataclasses)
        out.update(implausible=list(self.implausible), saturated=list(self.saturated), reboots=self.reboots)
        return out


class SerialSource:
    """The firmware bridge on ``port`` (a device such as /dev/ttyACM0, or the simulator's symlink).

    Health mapping: ``lost`` = sequence numbers that never arrived, ``duplicates`` = repeated plus late
    (reordered) sequence numbers, ``rejected`` = frames failing COBS/CRC/size/field checks plus CRC-valid samples
    outside the sensor's range, ``reconnects`` = completed reconnections after the port vanished; plus the
    :class:`SerialHealth` extras (implausible and saturated samples per foot, bridge reboots).
    """

    def __init__(self, port: str, cfg: SerialConfig) -> None:
        self.port = port
        self._driver = BridgeDriver(port, cfg)
        self._health = SerialHealth()
        self._open = False

    def open(self) -> None:
        """Connect and handshake. Raises SourceError naming the port and what failed."""
        self._driver.open()
        self._open = True

    def read(self, timeout_s: float) -> list[InsoleSample]:
        """Samples decoded within ``timeout_s`` seconds (possibly none; [] while reconnecting).

        Raises:
            PortNotOpenError: before open() or after close().
        """
        if not self._open:
            raise PortNotOpenError(f"serial source {self.port}: read() before open() or after close()")
        samples = self._driver.poll(timeout_s)
        for sample in samples:
            self._health.samples[sample.side.index] += 1
        self._update_health(self._driver.counters)
        return samples

    def close(self) -> None:
        """Stop streaming and release the port; safe to call twice."""
        self._driver.close()
        self._open = False

    @property
    def exhausted(self) -> bool:
        """A live source is never exhausted."""
        return False

    @property
    def health(self) -> SerialHealth:
        return self._health

    @property
    def driver(self) -> BridgeDriver:
        """The link underneath (device info, link counters, last STATUS, last error), for diagnostics."""
        return self._driver

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _update_health(self, c: LinkCounters) -> None:
        h, f = self._health, c.frames
        h.lost = [foot.lost for foot in c.feet]
        h.duplicates = [foot.duplicates + foot.reorders for foot in c.feet]
        frame_rejects = f.crc_errors + f.cobs_errors + f.oversize + f.malformed
        h.rejected = frame_rejects + sum(foot.implausible for foot in c.feet)
        h.reconnects = c.reconnects
        h.implausible = [foot.implausible for foot in c.feet]
        h.saturated = [foot.saturated for foot in c.feet]
        h.reboots = c.reboots
