"""The simulated insole bridge: protocol v1 on a pseudo-terminal, with injectable faults (used by ``bridge-sim``).

Fault times (``AT_S:DUR_S``) are seconds of *stream time*: data time since the first streamed sample, which is
wall time at ``speed`` 1. Sequence numbers are assigned per foot to every sample the bridge accepts while
streaming, so drops, corruption and disconnects show up as gaps; a silent insole assigns none (a time gap).
A disconnect closes both pty ends and removes the link (a vanished /dev/ttyACM0); afterwards a new pty is made
and the link repointed, so a host that opens the link path reconnects.

A reboot (``reboots``) is the firmware restarting on a link that stays up (a UART; combine it with a
disconnect of the same window for USB, which re-enumerates): the transmit queue is lost, the bridge is silent
for the window (no heartbeat, no answers), then boots with a new ``session_id``, sequence numbers and device
clock from 0, streaming off, and announces itself with a HELLO. A clock jump (``clock_jumps``) steps the
device's microsecond counter once (a glitch; nothing else changes). Bad values (``bad_values_p``) replace a
sample's readings, before encoding, with what a faulty insole might report (:class:`BadValue`); the encoder
then clamps them as the firmware does (NaN -> 0, beyond range -> the rail), so what the host sees is
predictable per kind. Faults with a duration need ``speed > 0`` (at speed 0 the stream has no wall clock).

In-process use (tests)::

    sim = BridgeSimulator(samples, link_path=tmp / "bridge", speed=5.0, faults=FaultPlan(drop_p=0.1)).start()
    port = sim.wait_ready(5.0)  # the link (or pty) path to open; ...; then sim.stop(); sim.join(5.0)
"""

from __future__ import annotations

import enum
import logging
import math
import os
import random
import threading
import time
import tty
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from edge.samples import InsoleSample, Side
from firmware_bridge import protocol as p

log = logging.getLogger(__name__)

DEFAULT_LINK = "/tmp/insole-bridge"
OUT_LIMIT_BYTES = (
    32768  # the bridge's transmit queue; beyond it, frames are dropped (real time) or paced (speed 0)
)


def _two_numbers(text: str) -> tuple[float, float] | None:
    """``"A:B"`` -> (A, B) when both are finite numbers, else None (the callers name what they expected)."""
    a, sep, b = text.partition(":")
    try:
        pair = (float(a), float(b))
    except ValueError:
        return None
    return pair if sep and math.isfinite(pair[0] + pair[1]) else None


@dataclass(frozen=True)
class TimeWindow:
    """[at_s, at_s + dur_s) in stream seconds."""

    at_s: float
    dur_s: float

    @classmethod
    def parse(cls, text: str) -> TimeWindow:
        """``"AT_S:DUR_S"``, e.g. ``"2.5:1"``. Raises ValueError naming the text."""
        pair = _two_numbers(text)
        if pair is None or pair[0] < 0 or pair[1] <= 0:
            raise ValueError(f"{text!r}: expected AT_S:DUR_S with AT_S >= 0 and DUR_S > 0, e.g. 2.5:1")
        return cls(*pair)

    def contains(self, t_s: float) -> bool:
        return self.at_s <= t_s < self.at_s + self.dur_s


MAX_CLOCK_JUMP_S = (1 << 31) / 1e6  # beyond half the 2**32 us wrap the host cannot tell a jump from a wrap


@dataclass(frozen=True)
class ClockJump:
    """At stream second ``at_s`` the device clock steps by ``jump_s`` seconds (negative = backwards), once."""

    at_s: float
    jump_s: float

    @classmethod
    def parse(cls, text: str) -> ClockJump:
        """``"AT_S:JUMP_S"``, e.g. ``"2:10"`` or ``"2:-10"``. Raises ValueError naming the text."""
        pair = _two_numbers(text)
        if pair is None or pair[0] < 0 or not 0 < abs(pair[1]) < MAX_CLOCK_JUMP_S:
            raise ValueError(
                f"{text!r}: expected AT_S:JUMP_S with AT_S >= 0 and 0 < |JUMP_S| < {MAX_CLOCK_JUMP_S:.0f} s, "
                "e.g. 2:10"
            )
        return cls(*pair)


class BadValue(enum.Enum):
    """What a bad-values fault puts into a sample, and what the wire makes of it (what the host sees).

    - ``NAN_FORCE``: force and pressure cell 1 NaN -> sent as 0 (NaN cannot cross the wire): a plausible sample.
    - ``HUGE_PRESSURE``: cell 1 = 1e9 N/cm^2 -> the rail 16383.75: implausible, the host drops and counts it.
    - ``ACC_OVERRANGE``: acc X = 1e3 g -> the rail 15.9995 g: a saturated reading, the host keeps and counts it.
    - ``HUGE_FORCE``: total force 1e9 N -> the rail 65535 N: implausible, dropped and counted.
    """

    NAN_FORCE = "nan_force"
    HUGE_PRESSURE = "huge_pressure"
    ACC_OVERRANGE = "acc_overrange"
    HUGE_FORCE = "huge_force"


@dataclass(frozen=True)
class BadValueRecord:
    """One injected bad sample: which foot, its sequence number, what was injected."""

    side: Side
    seq: int
    kind: BadValue


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject; probabilities are per sample frame except ``corrupt_p`` (per transmitted byte)."""

    drop_p: float = 0.0
    corrupt_p: float = 0.0
    duplicate_p: float = 0.0
    reorder_p: float = 0.0  # hold a sample frame until the next one of the same foot has been sent
    delay_bursts: tuple[TimeWindow, ...] = ()  # hold sample frames during the window, then release at once
    disconnects: tuple[TimeWindow, ...] = ()  # close the pty (and remove the link) for the window
    silent: tuple[tuple[Side, TimeWindow], ...] = ()  # the insole sends nothing during the window
    seed: int = 0
    reboots: tuple[TimeWindow, ...] = ()  # the firmware restarts at at_s and is back after dur_s (module doc)
    clock_jumps: tuple[ClockJump, ...] = ()  # the device clock steps once at each
    bad_values_p: float = 0.0  # per sample frame: replace its values by the next BadValue kind (in turn)


# Per channel (Step2Motion order: 16 pressure, 3 acc, 3 gyro, force, 2 CoP): LSB and clamp range of the wire.
_LSB = np.array([p.PRESSURE_LSB_NCM2] * 16 + [p.ACC_LSB_G] * 3 + [p.GYRO_LSB_DPS] * 3 + [p.FORCE_LSB_N]
                + [p.COP_LSB] * 2)  # fmt: skip
_LO = np.array([0] * 16 + [-p.INT16_LIMIT] * 6 + [0] + [-p.INT16_LIMIT] * 2, dtype=np.float64)
_HI = np.array(
    [p.UINT16_MAX] * 16 + [p.INT16_LIMIT] * 6 + [p.UINT16_MAX] + [p.INT16_LIMIT] * 2, dtype=np.float64
)


def quantize_sample(sample: InsoleSample, seq: int, t_us: int) -> p.SamplePacket:
    """``SamplePacket.from_physical`` of ``sample``, vectorised (the same float64 division, round-half-even,
    clamp, NaN -> 0 and +-inf -> the limits; identical packets, ~2x faster: the simulator's hot path)."""
    v = np.empty(25, dtype=np.float64)
    v[0:16], v[16:19], v[19:22], v[22], v[23:25] = (
        sample.pressure_ncm2, sample.acc_g, sample.gyro_dps, sample.force_n, sample.cop)  # fmt: skip
    q = np.clip(np.round(v / _LSB), _LO, _HI)
    q[np.isnan(q)] = 0.0
    r = q.astype(np.int64).tolist()
    return p.SamplePacket(sample.side, seq, t_us, tuple(r[0:16]), tuple(r[16:19]), tuple(r[19:22]), r[22],
                          tuple(r[23:25]), sample.step_event)  # fmt: skip


@dataclass(frozen=True)
class BridgeIdentity:
    """What the simulated bridge reports in HELLO; ``protocol_version`` can be changed to test rejection."""

    protocol_version: int = p.PROTOCOL_VERSION
    firmware_version: tuple[int, int, int] = (1, 0, 0)
    native_rate_hz: int = 100  # rate of the injected samples; CONFIG may ask for native / k
    insole_size: int = 7
    left_serial: int = 5968
    right_serial: int = 9171
    battery_pct: tuple[int, int] = (87, 91)


@dataclass
class SimStats:
    """What the simulator did, for tests to compare with the host's counters (index 0 left, 1 right)."""

    samples_sent: list[int] = field(default_factory=lambda: [0, 0])
    dropped_seqs: tuple[list[int], list[int]] = field(
        default_factory=lambda: ([], [])
    )  # never reached the host
    duplicated: list[int] = field(default_factory=lambda: [0, 0])
    reordered: list[int] = field(default_factory=lambda: [0, 0])
    corrupted_bytes: int = 0
    tx_overflow_frames: int = 0
    disconnects: int = 0
    reconnected_at: list[float] = field(default_factory=list)  # time.monotonic() when a new pty was ready
    hello_requests: int = 0
    configs: int = 0
    reboots: int = 0
    booted_at: list[float] = field(default_factory=list)  # time.monotonic() when a reboot's HELLO was sent
    session_ids: list[int] = field(default_factory=list)  # one per boot, the first included
    clock_jumps: int = 0
    bad_values: list[BadValueRecord] = field(default_factory=list)


class BridgeSimulator:
    """The simulated bridge. ``run()`` blocks until the samples end or ``stop()``; ``start()`` runs it in a thread."""

    def __init__(
        self,
        samples: Iterable[InsoleSample],
        link_path: str | Path | None = None,
        speed: float = 1.0,
        faults: FaultPlan = FaultPlan(),
        identity: BridgeIdentity = BridgeIdentity(),
        clock_start_us: int = 0,
        wait_for_start: bool = True,
        heartbeat_period_s: float = 0.5,
        status_period_s: float = 1.0,
        linger_s: float = 0.2,
        tx_queue_bytes: int = OUT_LIMIT_BYTES,
    ) -> None:
        if not (math.isfinite(speed) and speed >= 0):
            raise ValueError(f"speed = {speed}: expected >= 0 (0 = as fast as possible)")
        if not 1 <= identity.native_rate_hz <= p.UINT16_MAX:  # 0 would divide by zero at the first CONFIG
            raise ValueError(f"native_rate_hz = {identity.native_rate_hz}: expected 1..{p.UINT16_MAX} Hz")
        self._samples: Iterator[InsoleSample] = iter(samples)
        self.link_path = None if link_path is None else str(link_path)
        self.speed, self.faults, self.identity = speed, faults, identity
        self.clock_start_us, self.wait_for_start, self.linger_s = clock_start_us, wait_for_start, linger_s
        self.heartbeat_period_s, self.status_period_s = heartbeat_period_s, status_period_s
        # the bridge's transmit queue; tests that must not lose frames to a busy host make it larger
        self.tx_queue_bytes = tx_queue_bytes
        self.stats = SimStats()
        self.pty_path: str | None = None
        self.error: BaseException | None = None  # what ended run() early (e.g. the source failed)
        self._rng = random.Random(faults.seed)
        self.session_id = self._rng.getrandbits(32)
        self.stats.session_ids.append(self.session_id)
        self._master: int | None = None
        self._slave: int | None = None
        self._decoder, self._out = p.FrameDecoder(), bytearray()
        self._held: list[bytes] = []  # sample frames held by a delay burst
        self._reorder_held: list[bytes | None] = [None, None]
        self._streaming, self._decimation = False, 1
        self._source_count, self._seq, self._tx_dropped = [0, 0], [0, 0], [0, 0]
        self._t0_wall: float | None = None  # wall time of stream second 0 (set by the first CONFIG start)
        self._first_t_s: float | None = None  # t_s of the first sample
        self._stream_t_s = 0.0
        self._next: InsoleSample | None = None
        self._done_windows: set[tuple[str, int]] = set()
        self._disconnect_end: float | None = None
        self._down_until: float | None = None  # stream time a reboot ends (the bridge is silent until then)
        self._clock_base_us, self._clock_base_st = clock_start_us, 0.0  # device clock = base + (st - base_st)
        self._bad_count = 0
        self._next_heartbeat = self._next_status = 0.0
        self._stop, self._ready, self._finished = threading.Event(), threading.Event(), threading.Event()

    # -- public control ----------------------------------------------------------------------------------------

    def start(self) -> BridgeSimulator:
        """Run in a daemon thread; returns self."""
        threading.Thread(target=self._run_in_thread, name="bridge-sim", daemon=True).start()
        return self

    def wait_ready(self, timeout_s: float) -> str:
        """The path a host should open (link, else pty) once the first pty exists. Raises TimeoutError."""
        if not self._ready.wait(timeout_s) or self.pty_path is None:
            raise TimeoutError(
                f"bridge simulator did not create its pty within {timeout_s} s ({self.error!r})"
            )
        return self.link_path or str(self.pty_path)

    def stop(self) -> None:
        self._stop.set()

    def join(self, timeout_s: float) -> bool:
        """Wait for the run to end; True when it did."""
        return self._finished.wait(timeout_s)

    @property
    def finished(self) -> bool:
        return self._finished.is_set()

    @property
    def stream_time_s(self) -> float:
        """Stream seconds elapsed so far (0 before the host started streaming); safe to read from any thread."""
        return self._stream_clock()

    def run(self) -> None:
        """Stream until the samples are exhausted (then linger ``linger_s``) or ``stop()`` is called.

        An exception from the sample stream ends the run; it is stored in :attr:`error` and re-raised.
        """
        try:
            self._open_pty()
            self._write(p.encode_frame(self._hello()))  # the firmware announces itself at boot (PROTOCOL.md)
            self._ready.set()
            self._next = next(self._samples, None)
            if not self.wait_for_start:
                self._t0_wall, self._streaming = time.monotonic(), True
            while not self._stop.is_set():
                self._service_link()
                self._emit_due()
                self._apply_windows(self._stream_clock())
                if self._next is None and not self._held and not self._out:
                    self._stop.wait(self.linger_s)
                    break
                self._wait()
        except Exception as e:
            self.error = e
            log.error("bridge simulator stopped: %s", e)
            raise
        finally:
            self._close_pty()
            self._ready.set()
            self._finished.set()

    def _run_in_thread(self) -> None:
        try:
            self.run()
        except Exception:  # noqa: BLE001 - stored in self.error and logged by run(); no caller to raise to
            log.debug("bridge simulator thread ended by %r", self.error)

    # -- time and faults ---------------------------------------------------------------------------------------

    def _stream_clock(self) -> float:
        """Stream seconds elapsed: from the wall clock, or the data itself when running as fast as possible."""
        if self._t0_wall is None:
            return 0.0
        if self.speed == 0:
            return self._stream_t_s
        return (time.monotonic() - self._t0_wall) * self.speed

    def _first_time(self, kind: str, i: int, due: bool) -> bool:
        """True once per (kind, i) fault, the first time it is ``due``."""
        if not due or (kind, i) in self._done_windows:
            return False
        self._done_windows.add((kind, i))
        return True

    def _apply_windows(self, st: float) -> None:
        for i, window in enumerate(self.faults.disconnects):
            if self._first_time("disconnect", i, window.contains(st)):
                end = window.at_s + window.dur_s
                if self._disconnect_end is not None:  # overlaps an outage in progress: until both end
                    self._disconnect_end = max(self._disconnect_end, end)
                    continue
                log.info("fault: disconnect at stream %.2f s for %.2f s", st, window.dur_s)
                self._close_pty()
                self.stats.disconnects += 1
                self._disconnect_end = end
        for i, window in enumerate(self.faults.reboots):
            if self._first_time("reboot", i, window.contains(st)):
                self._go_down(st, window)
        for i, jump in enumerate(self.faults.clock_jumps):
            if self._first_time("clock_jump", i, st >= jump.at_s):
                log.info("fault: device clock jumps by %+.3f s at stream %.2f s", jump.jump_s, st)
                self._clock_base_us += round(jump.jump_s * 1e6)
                self.stats.clock_jumps += 1
        if self._disconnect_end is not None and st >= self._disconnect_end:
            self._disconnect_end = None
            self._open_pty()
            self.stats.reconnected_at.append(time.monotonic())
        if self._down_until is not None and st >= self._down_until:
            self._boot(st)
        if self._held and not any(w.contains(st) for w in self.faults.delay_bursts):
            for frame in self._held:
                self._write(frame)
            self._held.clear()

    def _device_us(self, st: float) -> int:
        """The device's uint32 microsecond counter at stream time ``st``."""
        return (self._clock_base_us + round((st - self._clock_base_st) * 1e6)) & p.UINT32_MAX

    def _go_down(self, st: float, window: TimeWindow) -> None:
        """A reboot starts: queued bytes and held frames are lost, streaming stops, the bridge goes quiet."""
        end = window.at_s + window.dur_s
        if self._down_until is not None:  # overlaps a reboot in progress: one outage, until both windows end
            self._down_until = max(self._down_until, end)
            return
        log.info("fault: bridge reboots at stream %.2f s (back after %.2f s)", st, window.dur_s)
        self.stats.reboots += 1
        self._out.clear()
        self._held.clear()
        self._reorder_held = [None, None]
        self._streaming, self._decimation = False, 1
        self._down_until = end

    def _boot(self, st: float) -> None:
        """The rebooted firmware starts: new session, sequence numbers and clock from 0, HELLO announced."""
        self._down_until = None
        session = self._rng.getrandbits(32)
        while session == self.session_id:
            session = self._rng.getrandbits(32)
        self.session_id = session
        self.stats.session_ids.append(session)
        self._seq, self._source_count, self._tx_dropped = [0, 0], [0, 0], [0, 0]
        self._clock_base_us, self._clock_base_st = 0, st
        self._decoder.reset_buffer()
        self._write(p.encode_frame(self._hello()))
        self.stats.booted_at.append(time.monotonic())
        self._next_heartbeat = self._next_status = 0.0
        log.info("bridge booted: session %08x", session)

    def _silent(self, side: Side, st: float) -> bool:
        return any(s is side and w.contains(st) for s, w in self.faults.silent)

    # -- samples -----------------------------------------------------------------------------------------------

    def _emit_due(self) -> None:
        if self._t0_wall is None:
            return
        now_st = self._stream_clock()
        while self._next is not None:
            if self._first_t_s is None:
                self._first_t_s = self._next.t_s
            st = self._next.t_s - self._first_t_s
            if (self.speed > 0 and st > now_st) or (
                self.speed == 0 and len(self._out) > self.tx_queue_bytes // 2
            ):
                return
            self._stream_t_s = st
            self._apply_windows(st)
            self._emit(self._next, st)
            self._next = next(self._samples, None)

    def _emit(self, sample: InsoleSample, st: float) -> None:
        i = sample.side.index
        if self._silent(sample.side, st) or self._down_until is not None:
            return
        self._source_count[i] += 1
        if not self._streaming or (self._source_count[i] - 1) % self._decimation:
            return
        seq = self._seq[i]
        self._seq[i] = (seq + 1) & p.UINT32_MAX
        t_us = self._device_us(st)
        if self.faults.bad_values_p > 0 and self._rng.random() < self.faults.bad_values_p:
            sample = self._bad_sample(sample, seq)
        packet = quantize_sample(sample, seq, t_us)
        if self._master is None or self._rng.random() < self.faults.drop_p:
            self.stats.dropped_seqs[i].append(seq)
            return
        frame = p.encode_frame(packet)
        frames = [frame, frame] if self._rng.random() < self.faults.duplicate_p else [frame]
        self.stats.duplicated[i] += len(frames) - 1
        if self._reorder_held[i] is None and self._rng.random() < self.faults.reorder_p:
            self._reorder_held[i] = frame
            self.stats.reordered[i] += 1
            frames = frames[1:]
        elif self._reorder_held[i] is not None:
            frames.append(self._reorder_held[i])  # type: ignore[arg-type]
            self._reorder_held[i] = None
        self.stats.samples_sent[i] += 1
        for f in frames:
            if any(w.contains(st) for w in self.faults.delay_bursts):
                self._held.append(f)
            elif not self._write(f):
                self._tx_dropped[i] += 1

    def _bad_sample(self, sample: InsoleSample, seq: int) -> InsoleSample:
        """``sample`` with the next :class:`BadValue` kind injected (recorded in ``stats.bad_values``)."""
        kind = list(BadValue)[self._bad_count % len(BadValue)]
        self._bad_count += 1
        self.stats.bad_values.append(BadValueRecord(sample.side, seq, kind))
        pressure, acc, force = sample.pressure_ncm2.copy(), sample.acc_g.copy(), sample.force_n
        if kind is BadValue.NAN_FORCE:
            pressure[0], force = np.nan, math.nan
        elif kind is BadValue.HUGE_PRESSURE:
            pressure[0] = 1e9
        elif kind is BadValue.ACC_OVERRANGE:
            acc[0] = 1e3
        else:
            force = 1e9
        return replace(sample, pressure_ncm2=pressure, acc_g=acc, force_n=force)

    # -- link --------------------------------------------------------------------------------------------------

    def _write(self, frame: bytes) -> bool:
        """Queue one frame (with byte corruption applied); False when the queue is full or the pty is gone."""
        if self._master is None:
            return False
        if self.speed > 0 and len(self._out) + len(frame) > self.tx_queue_bytes:
            self.stats.tx_overflow_frames += 1
            return False
        if self.faults.corrupt_p > 0:
            data = bytearray(frame)
            for k in range(len(data)):
                if self._rng.random() < self.faults.corrupt_p:
                    data[k] ^= self._rng.randrange(1, 256)
                    self.stats.corrupted_bytes += 1
            frame = bytes(data)
        self._out += frame
        return True

    def _service_link(self) -> None:
        if self._master is None:
            return
        try:
            chunk = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            chunk = b""
        except OSError:  # EIO: no slave open; cannot happen while we hold the slave, but never crash on it
            chunk = b""
        if self._down_until is not None:
            return  # rebooting: what the host sends is lost, nothing is sent
        for packet in self._decoder.feed(chunk):
            self._answer(packet)
        now = time.monotonic()
        t_us = self._device_us(self._stream_clock())
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self.heartbeat_period_s
            self._write(p.encode_frame(p.HeartbeatPacket(t_us, self._streaming)))
        if now >= self._next_status:
            self._next_status = now + self.status_period_s
            self._write(p.encode_frame(self._status(t_us)))
        if self._out:
            try:
                written = os.write(self._master, self._out)
                del self._out[:written]
            except (BlockingIOError, InterruptedError):
                pass

    def _status(self, t_us: int) -> p.StatusPacket:
        st = self._stream_clock()
        link = tuple(0 if self._silent(side, st) else 100 for side in (Side.LEFT, Side.RIGHT))
        flags = p.StatusFlag.TX_OVERFLOW if self.stats.tx_overflow_frames else p.StatusFlag.NONE
        for quality, flag in zip(link, (p.StatusFlag.LEFT_LINK_LOST, p.StatusFlag.RIGHT_LINK_LOST)):
            flags |= flag if quality == 0 else p.StatusFlag.NONE
        dropped = (self._tx_dropped[0] & p.UINT16_MAX, self._tx_dropped[1] & p.UINT16_MAX)
        return p.StatusPacket(t_us, self.identity.battery_pct, link, flags, dropped)

    def _answer(self, packet: p.Packet) -> None:
        ident = self.identity
        if isinstance(packet, p.HelloRequestPacket):
            self.stats.hello_requests += 1
            self._write(p.encode_frame(self._hello()))
        elif isinstance(packet, p.ConfigPacket):
            self.stats.configs += 1
            result = p.ConfigResult.UNSUPPORTED_RATE
            if ident.native_rate_hz % packet.sample_rate_hz == 0:
                result = p.ConfigResult.OK
                self._decimation = ident.native_rate_hz // packet.sample_rate_hz
                self._streaming = packet.streaming
                if self._streaming and self._t0_wall is None:
                    self._t0_wall = time.monotonic()
            ack = p.ConfigAckPacket(
                packet.command_id, result, ident.native_rate_hz // self._decimation, self._streaming
            )
            self._write(p.encode_frame(ack))

    def _hello(self) -> p.HelloPacket:
        ident = self.identity
        return p.HelloPacket(
            ident.protocol_version,
            ident.firmware_version,
            ident.native_rate_hz // self._decimation,
            ident.insole_size,
            self._streaming,
            self.session_id,
            ident.left_serial,
            ident.right_serial,
        )

    def _wait(self) -> None:
        timeout = 0.02
        if self._next is not None and self._t0_wall is not None and self.speed > 0:
            due = self._t0_wall + (self._next.t_s - (self._first_t_s or self._next.t_s)) / self.speed
            timeout = min(timeout, max(0.0, due - time.monotonic()))
        if self.speed == 0 and self._next is not None and len(self._out) <= self.tx_queue_bytes // 2:
            timeout = 0.0
        self._stop.wait(timeout)

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.pty_path = os.ttyname(self._slave)
        self._decoder.reset_buffer()
        if self.link_path:
            tmp = f"{self.link_path}.{os.getpid()}.tmp"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.pty_path, tmp)
            os.replace(tmp, self.link_path)
        log.info("bridge pty %s%s", self.pty_path, f" (link {self.link_path})" if self.link_path else "")

    def _close_pty(self) -> None:
        """Unplug: close both ends (the host's reads fail) and remove the link, as a vanished /dev/ttyACM0."""
        self._out.clear()
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        if self.link_path and os.path.islink(self.link_path):
            os.unlink(self.link_path)
