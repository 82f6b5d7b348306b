"""Optional I2C devices: the ``[i2c]`` config section, auto-detection, and the poller that never crashes.

Detection (:func:`open_devices`): open ``/dev/i2c-<bus>``, probe a BNO055 at the configured address then the
other one (CHIP_ID 0xA0), and a MAX17048 at 0x36 (VERSION 0x001X). A missing bus or device is logged (INFO
for ``auto``, WARNING when the config asked for it by name / ``enabled = "on"``) and is simply absent:
detection never raises.

Polling (:class:`I2cPoller`): each device is read on its own period. A bus error is counted and logged at
most once per ``error_log_period_s`` (with the count of the ones not logged); the device is read again on the
next period, and after 3 errors in a row it is re-initialised after ``retry_s``, backing off to 30 s. The
poller runs :meth:`I2cPoller.poll` on its own daemon thread (:meth:`I2cPoller.start`) or from the caller's
loop; either way no exception leaves it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Self

from edge.config import I2cConfig
from edge.errors import SourceError
from edge.i2c.bno055 import ADDRESSES as BNO055_ADDRESSES
from edge.i2c.bno055 import Bno055, Bno055Mode, PelvisImuReading
from edge.i2c.bus import I2cBus, device_path, open_bus
from edge.i2c.max17048 import ADDRESS as MAX17048_ADDRESS
from edge.i2c.max17048 import BatteryReading, Max17048

log = logging.getLogger(__name__)

_ERRORS_BEFORE_REINIT = 3
_MAX_BACKOFF_S = 30.0
_PELVIS_BUFFER_S = 10.0  # readings kept for drain_pelvis() (a caller that stops draining loses the oldest)
PELVIS_MODES: dict[str, Bno055Mode] = {"ndof": Bno055Mode.NDOF, "imu": Bno055Mode.IMU}


@dataclass(frozen=True, slots=True)
class I2cDeviceStats:
    """Counters of one polled device (for the status line / JSON summary)."""

    name: str
    reads: int  # successful reads
    invalid: int  # reads that returned no usable value (BNO055 fusion not running yet)
    errors: int  # bus errors (OSError), init failures included
    inits: int  # successful (re)initialisations
    healthy: bool  # the last attempt succeeded


class _Link:
    """Schedule, (re)initialisation and error accounting of one device."""

    def __init__(self, name: str, period_s: float, cfg: I2cConfig, init: Callable[[], None],
                 read: Callable[[float], object | None]) -> None:  # fmt: skip
        self.name, self.period_s, self._init, self._read = name, period_s, init, read
        self._retry_s, self._log_period_s = cfg.retry_s, cfg.error_log_period_s
        self.next_due_s = -math.inf
        self.needs_init = True
        self.reads = self.invalid = self.errors = self.inits = self.consecutive = 0
        self._backoff_s = cfg.retry_s
        self._last_log_s = -math.inf
        self._unlogged = 0

    def stats(self) -> I2cDeviceStats:
        healthy = self.consecutive == 0 and not self.needs_init
        return I2cDeviceStats(self.name, self.reads, self.invalid, self.errors, self.inits, healthy)

    def poll(self, now_s: float) -> object | None:
        """Read if due; None when not due, on error, or when the read had no value."""
        if now_s < self.next_due_s:
            return None
        try:
            if self.needs_init:
                self._init()
                self.inits += 1
                self.needs_init = False
            value = self._read(now_s)
        except OSError as e:  # SourceError (wrong chip / setup not taken) is an OSError too
            self._failed(now_s, e)
            return None
        if self.consecutive:
            log.info("%s: back after %d I2C error(s)", self.name, self.consecutive)
        self.consecutive, self._backoff_s = 0, self._retry_s
        # Keep the cadence; when late by a whole period, restart it (no bursts of catch-up reads).
        due_s = self.next_due_s + self.period_s
        self.next_due_s = due_s if due_s > now_s else now_s + self.period_s
        self.reads += 1
        if value is None:
            self.invalid += 1
        return value

    def _failed(self, now_s: float, error: OSError) -> None:
        self.errors += 1
        self.consecutive += 1
        if now_s - self._last_log_s >= self._log_period_s:
            more = f", {self._unlogged} more not logged" if self._unlogged else ""
            log.warning("%s: I2C error: %s (%d so far%s); retrying", self.name, error, self.errors, more)
            self._last_log_s, self._unlogged = now_s, 0
        else:
            self._unlogged += 1
        if self.consecutive >= _ERRORS_BEFORE_REINIT:
            self.needs_init = True
            self.next_due_s = now_s + self._backoff_s
            self._backoff_s = min(2.0 * self._backoff_s, _MAX_BACKOFF_S)
        else:
            self.next_due_s = now_s + self.period_s


@dataclass
class I2cDevices:
    """What detection found on the bus (the bus stays open; :class:`I2cPoller` closes it)."""

    bus: I2cBus
    pelvis: Bno055 | None
    battery: Max17048 | None


def _absent(explicit: bool, message: str, *args: object) -> None:
    log.log(logging.WARNING if explicit else logging.INFO, message, *args)


def _detect_pelvis(cfg: I2cConfig, bus: I2cBus, sleep: Callable[[float], None]) -> Bno055 | None:
    if cfg.pelvis_imu == "none":
        return None
    candidates = [cfg.pelvis_address]
    if cfg.pelvis_imu == "auto":
        candidates += [a for a in BNO055_ADDRESSES if a != cfg.pelvis_address]
    for address in candidates:
        if Bno055.probe(bus, address):
            log.info("pelvis IMU: BNO055 at 0x%02x on %s", address, device_path(cfg.bus))
            mode = PELVIS_MODES[cfg.pelvis_mode]
            return Bno055(bus, address, mode=mode, placement=cfg.pelvis_placement, sleep=sleep)
    tried = ", ".join(f"0x{a:02x}" for a in candidates)
    _absent(cfg.pelvis_imu == "bno055" or cfg.enabled == "on", "pelvis IMU: no BNO055 at %s on %s",
            tried, device_path(cfg.bus))  # fmt: skip
    return None


def _detect_battery(cfg: I2cConfig, bus: I2cBus) -> Max17048 | None:
    if cfg.battery == "none":
        return None
    if Max17048.probe(bus, MAX17048_ADDRESS):
        log.info("battery: MAX17048 at 0x%02x on %s", MAX17048_ADDRESS, device_path(cfg.bus))
        return Max17048(bus, MAX17048_ADDRESS)
    _absent(cfg.battery == "max17048" or cfg.enabled == "on", "battery: no MAX17048 at 0x%02x on %s",
            MAX17048_ADDRESS, device_path(cfg.bus))  # fmt: skip
    return None


def open_devices(
    cfg: I2cConfig,
    bus_factory: Callable[[int], I2cBus] = open_bus,
    sleep: Callable[[float], None] = time.sleep,
) -> I2cDevices | None:
    """Open the bus and probe the configured devices; None (bus closed again) when nothing is there.

    Never raises for absent hardware: a missing or inaccessible bus and absent devices are logged.
    """
    if cfg.enabled == "off" or (cfg.pelvis_imu == "none" and cfg.battery == "none"):
        return None
    try:
        bus = bus_factory(cfg.bus)
    except (SourceError, OSError) as e:
        _absent(cfg.enabled == "on", "I2C devices off: %s", e)
        return None
    found = I2cDevices(bus, _detect_pelvis(cfg, bus, sleep), _detect_battery(cfg, bus))
    if found.pelvis is None and found.battery is None:
        bus.close()
        return None
    return found


class I2cPoller:
    """Reads the detected devices on their periods; readings are stamped with ``clock`` (default
    ``time.perf_counter``, the clock the pose worker stamps sample reads with).

    Use :meth:`from_config`; then either :meth:`start` (own daemon thread) or call :meth:`poll` from a loop.
    Consumers: :meth:`drain_pelvis` (new IMU readings, oldest first), :meth:`latest_battery`, :meth:`stats`.
    """

    def __init__(
        self,
        cfg: I2cConfig,
        devices: I2cDevices,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.cfg = cfg
        self.devices = devices
        self._clock = clock
        self._lock = threading.Lock()
        kept = int(cfg.pelvis_poll_hz * _PELVIS_BUFFER_S) + 1
        self._pelvis_buffer: deque[PelvisImuReading] = deque(maxlen=kept)
        self._battery: BatteryReading | None = None
        self._links: list[tuple[_Link, Callable[[object], None]]] = []
        if devices.pelvis is not None:
            pelvis = devices.pelvis
            link = _Link("pelvis IMU (BNO055)", 1.0 / cfg.pelvis_poll_hz, cfg, pelvis.init, pelvis.read)
            self._links.append((link, self._store_pelvis))
        if devices.battery is not None:
            battery = devices.battery
            link = _Link("battery (MAX17048)", cfg.battery_poll_s, cfg, battery.init, battery.read)
            self._links.append((link, self._store_battery))
        self.internal_errors = 0
        self._internal_logged_s = -math.inf  # when an internal error was last logged
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @classmethod
    def from_config(
        cls,
        cfg: I2cConfig,
        bus_factory: Callable[[int], I2cBus] = open_bus,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> I2cPoller | None:
        """Detect and wrap the devices; None when I2C is off or nothing was found (never raises)."""
        devices = open_devices(cfg, bus_factory, sleep)
        return None if devices is None else cls(cfg, devices, clock)

    @property
    def has_pelvis(self) -> bool:
        return self.devices.pelvis is not None

    @property
    def has_battery(self) -> bool:
        return self.devices.battery is not None

    def _store_pelvis(self, value: object) -> None:
        if isinstance(value, PelvisImuReading):
            with self._lock:
                self._pelvis_buffer.append(value)

    def _store_battery(self, value: object) -> None:
        if isinstance(value, BatteryReading):
            with self._lock:
                self._battery = value

    def poll(self, now_s: float | None = None) -> None:
        """Read every device that is due at ``now_s`` (default: the clock). Never raises."""
        now_s = self._clock() if now_s is None else now_s
        for link, store in self._links:
            try:
                value = link.poll(now_s)
            except Exception:  # a driver bug must not stop the runtime: count, log once per period
                self.internal_errors += 1
                link.needs_init, link.next_due_s = True, now_s + self.cfg.retry_s
                if now_s - self._internal_logged_s >= self.cfg.error_log_period_s:
                    self._internal_logged_s = now_s
                    log.exception("%s: unexpected error in the I2C poller (device re-initialised)", link.name)
                continue
            if value is not None:
                store(value)

    def next_due_s(self) -> float:
        """Earliest time a device is due (``inf`` with no devices)."""
        return min((link.next_due_s for link, _ in self._links), default=math.inf)

    def drain_pelvis(self) -> list[PelvisImuReading]:
        """The pelvis IMU readings since the last call, oldest first (at most the last 10 s)."""
        with self._lock:
            out = list(self._pelvis_buffer)
            self._pelvis_buffer.clear()
        return out

    def latest_battery(self) -> BatteryReading | None:
        with self._lock:
            return self._battery

    def stats(self) -> list[I2cDeviceStats]:
        return [link.stats() for link, _ in self._links]

    def start(self) -> None:
        """Poll on a daemon thread until :meth:`close`."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="i2c-poller", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll(self._clock())
            wait_s = self.next_due_s() - self._clock()
            self._stop.wait(min(max(wait_s, 0.0005), 0.5))

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (if any) and close the bus."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        try:
            self.devices.bus.close()
        except OSError as e:
            log.debug("closing the I2C bus: %s", e)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
