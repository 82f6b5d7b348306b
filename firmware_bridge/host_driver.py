"""Host side of the bridge link over pyserial: handshake, incremental decoding, counters, clock unwrap, reconnect.

This is the only module that imports ``serial``; pyserial's exceptions are caught here and nowhere else and are
re-raised as :mod:`edge.errors` types with ``from``. Data faults never raise (STYLE R5): they are counted in
:class:`LinkCounters`. A vanished port is reopened every ``reconnect_period_s`` until it comes back.

A bridge that reboots announces a HELLO with a new session (handled as PROTOCOL.md §3). If that HELLO is lost,
its next HEARTBEAT says it is not streaming and the host repeats the whole handshake (HELLO first, so the new
session is seen); a link that stays open but delivers no frame at all for ``hello_timeout_s`` (heartbeats
come every 0.5 s: the bridge hung) also restarts the handshake, which closes and reopens the port when the
bridge does not answer. So neither wedges the link.
"""

from __future__ import annotations

import enum
import logging
import os
import select
import termios
import time
from dataclasses import dataclass, field
from typing import Self

import numpy as np
import serial

from edge import samples as limits
from edge.config import SerialConfig
from edge.errors import DeviceDisconnectedError, PortNotOpenError, SourceError
from edge.samples import InsoleSample
from firmware_bridge import protocol as p

log = logging.getLogger(__name__)

WRITE_TIMEOUT_S = 1.0
MAX_PENDING_SAMPLES = 4096  # samples held while waiting for HELLO after a reconnect
# A port that select() calls readable but that holds no byte is either unplugged (a vanished USB device stays
# readable with nothing to read) or saw a spurious wake-up (seen on ptys under load). Only a readiness without
# data that lasts this long, or a device node that is gone, counts as a disconnect; a one-off is ignored.
EMPTY_READY_LIMIT_S = 0.25
EMPTY_READY_BACKOFF_S = 0.002  # wait between such reads, so an unplugged port does not spin a core
_WRAP = 1 << 32
_HALF = 1 << 31


class Verdict(enum.Enum):
    """What a sequence tracker decided about one sample."""

    NEW = "new"  # in order (possibly after a gap): deliver
    DUPLICATE = "duplicate"  # seen before: drop
    REORDERED = "reordered"  # older than the newest, not seen: arrived late, drop (t_s stays monotonic)
    RESTART = "restart"  # implausible jump: tracking restarted at this sample, deliver


class SequenceTracker:
    """Per-foot uint32 sequence bookkeeping with a bitmap of the last ``window`` numbers.

    ``lost`` counts numbers that have not arrived (a late arrival takes itself back out of ``lost``).
    """

    def __init__(self, window: int = 1024, max_gap: int = 1 << 20) -> None:
        self.window, self.max_gap = window, max_gap
        self.lost = self.duplicates = self.reorders = self.restarts = 0
        self._last: int | None = None
        self._seen = 0  # bit k set: sequence (last - k) arrived
        self._span = 0  # how far back from last the tracked history reaches

    def classify(self, seq: int) -> Verdict:
        if self._last is None:
            self._start(seq)
            return Verdict.NEW
        d = (seq - self._last) % _WRAP
        d = d - _WRAP if d >= _HALF else d
        if 0 < d <= self.max_gap:
            self.lost += d - 1
            self._seen = ((self._seen << d) | 1) & ((1 << self.window) - 1)
            self._span = min(self._span + d, self.window - 1)
            self._last = seq
            return Verdict.NEW
        k = -d
        if 0 <= k < self.window:
            if self._seen >> k & 1:
                self.duplicates += 1
                return Verdict.DUPLICATE
            self._seen |= 1 << k
            self.reorders += 1
            if k <= self._span:
                self.lost -= 1
            return Verdict.REORDERED
        self.restarts += 1
        log.info("sequence jumped from %d to %d: tracking restarted", self._last, seq)
        self._start(seq)
        return Verdict.RESTART

    def reset(self) -> None:
        """Forget history (device rebooted: a new session); counters are kept."""
        self._last = None

    def _start(self, seq: int) -> None:
        self._last, self._seen, self._span = seq, 1, 0


class DeviceClock:
    """Unwraps the bridge's uint32 microsecond clock into monotonic microseconds.

    Correct as long as consecutive observations are less than 2**31 us (35.8 min) apart; late (reordered)
    stamps map just before the newest one instead of a wrap ahead.
    """

    def __init__(self) -> None:
        self._ref_raw: int | None = None
        self._ref_us = 0
        self._newest_us = -1

    def unwrap_us(self, raw_us: int) -> int:
        if self._ref_raw is None:
            self._ref_raw, self._ref_us = raw_us, max(raw_us, self._newest_us + 1)
        d = (raw_us - self._ref_raw) % _WRAP
        d = d - _WRAP if d >= _HALF else d
        us = self._ref_us + d
        if d > 0:
            self._ref_raw, self._ref_us = raw_us, us
        self._newest_us = max(self._newest_us, us)
        return us

    def restart(self) -> None:
        """The device rebooted: its next stamp continues after the newest one seen (the gap is unknown)."""
        self._ref_raw = None


@dataclass
class FootCounters:
    """Per-foot sample counters."""

    delivered: int = 0
    lost: int = 0
    duplicates: int = 0
    reorders: int = 0
    restarts: int = 0
    implausible: int = 0  # CRC-valid samples outside the sensor's range (InsoleSample.is_plausible), dropped
    saturated: int = 0  # delivered samples with an acc or gyro axis at the int16 rail (full scale): kept


@dataclass
class LinkCounters:
    """Link-level counters (frame errors cannot be attributed to a foot: a corrupt side byte lies)."""

    frames: p.DecoderCounts = field(default_factory=p.DecoderCounts)
    feet: tuple[FootCounters, FootCounters] = field(default_factory=lambda: (FootCounters(), FootCounters()))
    reconnects: int = 0
    sessions: int = 0  # distinct bridge boots seen
    reboots: int = 0  # a HELLO with a new session after the first: the bridge restarted
    handshake_restarts: int = 0  # streaming stopped on its own, or the link went silent: handshake repeated
    pending_dropped: int = 0  # samples received before HELLO that overflowed the holding queue


class State(enum.Enum):
    CLOSED = "closed"
    DISCONNECTED = "disconnected"
    AWAIT_HELLO = "await_hello"
    AWAIT_ACK = "await_ack"
    STREAMING = "streaming"


# (25,) float32 LSB per channel in the sample's channel order: 16 pressure, 3 acc, 3 gyro, force, 2 CoP.
_CHANNEL_LSB = np.array(
    [p.PRESSURE_LSB_NCM2] * 16 + [p.ACC_LSB_G] * 3 + [p.GYRO_LSB_DPS] * 3 + [p.FORCE_LSB_N] + [p.COP_LSB] * 2,
    dtype=np.float32,
)
_INT16_SPAN = p.INT16_LIMIT + 1  # |raw| of any int16 field
# Every int16 acc/gyro/CoP value is within InsoleSample.is_plausible's limits (16 g, 2300 dps, 0.501), so for a
# wire sample plausibility depends on pressure and force only: packet_is_plausible is then exact.
_WIRE_IMU_COP_ALWAYS_PLAUSIBLE = (
    _INT16_SPAN * p.ACC_LSB_G <= limits.ACC_LIMIT_G
    and _INT16_SPAN * p.GYRO_LSB_DPS <= limits.GYRO_LIMIT_DPS
    and _INT16_SPAN * p.COP_LSB <= 0.5 + 1e-3
)
_PRESSURE_RAW_LIMIT = limits.PRESSURE_LIMIT_NCM2 / p.PRESSURE_LSB_NCM2  # raw 400 = 100 N/cm^2
_FORCE_RAW_LIMIT = limits.FORCE_LIMIT_N / p.FORCE_LSB_N


def sample_from_packet(packet: p.SamplePacket, t_s: float) -> InsoleSample:
    """The data contract's sample of a decoded packet (physical units, float32 arrays).

    The arrays are views of one (25,) float32 array: raw value x its LSB, in float32 (bit-exact per channel).
    """
    raw = (*packet.pressure_raw, *packet.acc_raw, *packet.gyro_raw, packet.force_raw, *packet.cop_raw)
    c = np.array(raw, dtype=np.float32) * _CHANNEL_LSB
    return InsoleSample(
        side=packet.side,
        t_s=t_s,
        seq=packet.seq,
        pressure_ncm2=c[0:16],
        acc_g=c[16:19],
        gyro_dps=c[19:22],
        force_n=float(packet.force_raw) * p.FORCE_LSB_N,
        cop=c[23:25],
        step_event=packet.step_event,
    )


def packet_is_plausible(packet: p.SamplePacket, sample: InsoleSample) -> bool:
    """``sample.is_plausible()`` for the sample of ``packet``, from the raw integers when that is exact."""
    if not _WIRE_IMU_COP_ALWAYS_PLAUSIBLE:
        return sample.is_plausible()
    return max(packet.pressure_raw) <= _PRESSURE_RAW_LIMIT and packet.force_raw <= _FORCE_RAW_LIMIT


def _at_rail(raw: tuple[int, ...]) -> bool:
    """True when an int16 axis sits at the encoder's clamp (+-32767; -32768 is never sent)."""
    return any(v >= p.INT16_LIMIT or v <= -p.INT16_LIMIT for v in raw)


class BridgeDriver:
    """One bridge on one serial port (a device path or a symlink to it).

    ``open()`` connects and completes the handshake or raises :class:`SourceError`; afterwards ``poll()`` never
    raises for data faults or for the port vanishing: it reconnects on its own and returns [] meanwhile.
    """

    def __init__(self, port: str, cfg: SerialConfig) -> None:
        self.port, self.cfg = port, cfg
        self.counters = LinkCounters()
        self.device_info: p.HelloPacket | None = None
        self.last_status: p.StatusPacket | None = None
        self.last_error = ""
        self.state = State.CLOSED
        self._serial: serial.Serial | None = None
        # monotonic s of the first of consecutive readinesses without data (see EMPTY_READY_LIMIT_S)
        self._empty_ready_since: float | None = None
        self._decoder = p.FrameDecoder()
        self._trackers = (SequenceTracker(), SequenceTracker())
        self._clock = DeviceClock()
        self._pending: list[p.SamplePacket] = []
        self._early: list[InsoleSample] = []
        self._command_id = 0
        self._deadline = self._resend_at = self._retry_at = 0.0
        self._last_frame_at = 0.0  # time.monotonic() of the newest good frame
        self._reopened = False  # the port was reopened after a loss; the next ack completes a reconnect

    @property
    def connected(self) -> bool:
        return self.state is State.STREAMING

    def open(self) -> p.HelloPacket:
        """Open the port, check the bridge's protocol version, request ``cfg.sample_rate_hz`` and start.

        Raises:
            SourceError: the port cannot be opened, no HELLO/ack within ``hello_timeout_s``, the bridge speaks
                another protocol version or rejects the configuration (the message says which).
        """
        if self.state is not State.CLOSED:
            self.close()
        self._connect()
        while self.state is not State.STREAMING:
            self._early += self._pump(self._deadline)  # samples right behind the ack: poll() returns them
            if self.state is State.DISCONNECTED:  # handshake failed; _fail stored why
                self.state = State.CLOSED
                self._early.clear()  # samples accepted while awaiting the ack: not for the next open()
                raise SourceError(self.last_error)
        assert self.device_info is not None
        return self.device_info

    def poll(self, timeout_s: float) -> list[InsoleSample]:
        """Samples decoded within ``timeout_s`` (returns early once some arrived).

        Raises:
            PortNotOpenError: called before open() or after close().
        """
        if self.state is State.CLOSED:
            raise PortNotOpenError(f"serial port {self.port}: poll() before open() or after close()")
        end = time.monotonic() + max(0.0, timeout_s)
        out, self._early = self._early, []
        while not out:
            if self.state is State.DISCONNECTED and time.monotonic() >= self._retry_at:
                self._try_reconnect()
            if self.state is State.DISCONNECTED:
                time.sleep(max(0.0, min(end, self._retry_at) - time.monotonic()))
            else:
                out += self._pump(end)
            if time.monotonic() >= end:
                break
        return out

    def close(self) -> None:
        """Stop streaming (best effort) and release the port; safe to call twice."""
        if self._serial is not None and self.state is State.STREAMING:
            self._command_id = self._next_command_id()  # the next open()'s CONFIG gets a fresh id again
            self._send(p.ConfigPacket(self._command_id, self.cfg.sample_rate_hz, False), quiet=True)
        self._close_port()
        self._early.clear()
        self.state = State.CLOSED

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- transport (the only place pyserial is touched) --------------------------------------------------------

    def _connect(self) -> None:
        """Open the port and send HELLO_REQUEST. Raises SourceError when the port cannot be opened."""
        try:
            self._serial = serial.Serial(self.port, self.cfg.baud, timeout=0, write_timeout=WRITE_TIMEOUT_S)
            self._serial.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError, termios.error) as e:  # tcflush: unwrapped
            self._close_port()  # opened, then hung up before the flush: release the descriptor
            raise SourceError(f"serial port {self.port}: cannot open at {self.cfg.baud} baud: {e}") from e
        self._decoder.reset_buffer()
        self._empty_ready_since = None
        self._await_hello()

    def _await_hello(self) -> None:
        """Send HELLO_REQUEST (repeated every reconnect_period_s) and wait up to hello_timeout_s for HELLO."""
        self.state = State.AWAIT_HELLO
        self._deadline = time.monotonic() + self.cfg.hello_timeout_s
        self._request_hello()

    def _read(self, timeout_s: float) -> bytes:
        """Bytes available within ``timeout_s``. Raises DeviceDisconnectedError when the port vanished."""
        assert self._serial is not None
        try:
            ready, _, _ = select.select([self._serial.fileno()], [], [], max(0.0, timeout_s))
            if not ready:
                self._empty_ready_since = None
                return b""
            # Ask how much is queued instead of reading blind: pyserial raises on a readable port without
            # data, which is also what a spurious wake-up looks like.
            waiting = int(self._serial.in_waiting)
            if waiting > 0:
                self._empty_ready_since = None
                return bytes(self._serial.read(min(waiting, self.cfg.read_chunk_bytes)))
        except (serial.SerialException, OSError, ValueError) as e:
            raise DeviceDisconnectedError(f"serial port {self.port}: read failed: {e}") from e
        return self._ready_without_data()

    def _ready_without_data(self) -> bytes:
        """A readable port held no byte: a disconnect if the node is gone or it lasts; otherwise nothing."""
        now = time.monotonic()
        if self._empty_ready_since is None:
            self._empty_ready_since = now
        lasted_s = now - self._empty_ready_since
        if not os.path.exists(self.port) or lasted_s > EMPTY_READY_LIMIT_S:
            self._empty_ready_since = None
            raise DeviceDisconnectedError(
                f"serial port {self.port}: readable but without data for {lasted_s:.2f} s"
                f"{'' if os.path.exists(self.port) else ' and the device node is gone'} (unplugged?)"
            )
        time.sleep(EMPTY_READY_BACKOFF_S)
        return b""

    def _send(self, packet: p.WirePacket, quiet: bool = False) -> None:
        """Write one frame (led by a delimiter that ends any partial frame). Disconnects on failure."""
        if self._serial is None:
            return
        try:
            self._serial.write(b"\x00" + p.encode_frame(packet))
        except (serial.SerialException, OSError) as e:
            if not quiet:
                self._lose_port(DeviceDisconnectedError(f"serial port {self.port}: write failed: {e}"))

    def _close_port(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError) as e:
                log.debug("serial port %s: close failed: %s", self.port, e)
            self._serial = None

    # -- link state machine ------------------------------------------------------------------------------------

    def _pump(self, end: float) -> list[InsoleSample]:
        """Read until ``end`` or until samples or a state change arrive; run handshake timers.

        The timers (handshake deadline, silent-link watchdog) are checked after the read, and a deadline only
        once the input is drained: an answer that queued up while this process was busy still counts.
        """
        now = time.monotonic()
        wait = end - now
        if self.state in (State.AWAIT_HELLO, State.AWAIT_ACK):
            if now >= self._resend_at:
                self._resend()
            wait = min(wait, self._resend_at - now, self._deadline - now)
        if self.state is State.DISCONNECTED:  # that write, or the one that began the handshake, lost the port
            return []
        try:
            chunk = self._read(wait)
        except DeviceDisconnectedError as e:
            self._lose_port(e)
            return []
        out: list[InsoleSample] = []
        packets = self._decoder.feed(chunk)
        for packet in packets:
            self._handle(packet, out)
        self.counters.frames = self._decoder.counts
        now = time.monotonic()
        if packets:
            self._last_frame_at = now
        drained = (
            len(chunk) < self.cfg.read_chunk_bytes
        )  # (a flood cannot postpone it by more than a timeout)
        late = now >= self._deadline and (drained or now >= self._deadline + self.cfg.hello_timeout_s)
        if self.state in (State.AWAIT_HELLO, State.AWAIT_ACK) and late:
            self._fail_handshake()
        elif (
            self.state is State.STREAMING
            and not packets
            and now - self._last_frame_at > self.cfg.hello_timeout_s
        ):
            self._restart_handshake(f"no frame for {now - self._last_frame_at:.1f} s")
        return out

    def _restart_handshake(self, why: str) -> None:
        """The bridge stopped streaming or went quiet: repeat the handshake from HELLO (finds a reboot)."""
        log.warning("serial port %s: %s; repeating the handshake", self.port, why)
        self.counters.handshake_restarts += 1
        self._await_hello()

    def _handle(self, packet: p.Packet, out: list[InsoleSample]) -> None:
        if isinstance(packet, p.SamplePacket):
            if self.device_info is None or self.state is State.AWAIT_HELLO:
                if len(self._pending) < MAX_PENDING_SAMPLES:
                    self._pending.append(packet)
                else:
                    self.counters.pending_dropped += 1
            else:
                self._accept(packet, out)
        elif isinstance(packet, (p.HeartbeatPacket, p.StatusPacket)):
            if self.device_info is not None and self.state is not State.AWAIT_HELLO:
                self._clock.unwrap_us(packet.t_us)
            if isinstance(packet, p.StatusPacket):
                self.last_status = packet
            elif self.state is State.STREAMING and not packet.streaming:
                self._restart_handshake("bridge stopped streaming on its own")
        elif isinstance(packet, p.IncompatibleHello) and self.state is State.AWAIT_HELLO:
            self._fail(
                f"serial port {self.port}: bridge speaks protocol version {packet.protocol_version}, this "
                f"host speaks {p.PROTOCOL_VERSION}; update the bridge firmware or the host software"
            )
        elif isinstance(packet, p.HelloPacket) and (
            self.state is State.AWAIT_HELLO
            or (self.state in (State.STREAMING, State.AWAIT_ACK) and self._is_new_session(packet))
        ):  # a reboot on a UART link, also one before the ack (which then comes from the new session)
            was_awaiting_ack, deadline = self.state is State.AWAIT_ACK, self._deadline
            self._on_hello(packet)
            if was_awaiting_ack:
                self._deadline = deadline  # a bridge in a boot loop still fails the handshake in time
            for held in self._pending:  # samples that raced ahead of HELLO, now that the session is known
                self._accept(held, out)
            self._pending.clear()
        elif isinstance(packet, p.ConfigAckPacket) and self.state is State.AWAIT_ACK:
            self._on_ack(packet)

    def _on_hello(self, hello: p.HelloPacket) -> None:
        if self._is_new_session(hello):
            if self.device_info is not None:
                self.counters.reboots += 1
                log.warning(
                    "serial port %s: bridge rebooted (session %08x -> %08x); sequence tracking restarted",
                    self.port,
                    self.device_info.session_id,
                    hello.session_id,
                )
            for tracker in self._trackers:
                tracker.reset()
            self._clock.restart()
            self.counters.sessions += 1
        self.device_info = hello
        log.info(
            "serial port %s: bridge fw %d.%d.%d, protocol %d, %d Hz, size %d, insoles L%d R%d",
            self.port,
            *hello.firmware_version,
            hello.protocol_version,
            hello.sample_rate_hz,
            hello.insole_size,
            hello.left_serial,
            hello.right_serial,
        )
        self._await_ack()

    def _is_new_session(self, hello: p.HelloPacket) -> bool:
        return self.device_info is None or hello.session_id != self.device_info.session_id

    def _await_ack(self) -> None:
        """Send CONFIG (rate, start) with a fresh id and wait for its ack."""
        self.state = State.AWAIT_ACK
        self._deadline = time.monotonic() + self.cfg.hello_timeout_s
        self._command_id = self._next_command_id()
        self._resend()

    def _on_ack(self, ack: p.ConfigAckPacket) -> None:
        if ack.command_id != self._command_id:
            return  # an answer to an older command
        if ack.result is not p.ConfigResult.OK or not ack.streaming:
            self._fail(
                f"serial port {self.port}: bridge rejected config sample_rate_hz="
                f"{self.cfg.sample_rate_hz} start=1 ({ack.result.name}; it runs at {ack.sample_rate_hz} Hz)"
            )
            return
        if self._reopened:
            self.counters.reconnects += 1
            log.warning("serial port %s: reconnected", self.port)
        self._reopened = False
        self.last_error = ""
        self.state = State.STREAMING
        self._last_frame_at = time.monotonic()

    def _accept(self, packet: p.SamplePacket, out: list[InsoleSample]) -> None:
        foot = self.counters.feet[packet.side.index]
        tracker = self._trackers[packet.side.index]
        t_us = self._clock.unwrap_us(packet.t_us)
        verdict = tracker.classify(packet.seq)
        foot.lost, foot.duplicates, foot.reorders = tracker.lost, tracker.duplicates, tracker.reorders
        foot.restarts = tracker.restarts
        if verdict in (Verdict.DUPLICATE, Verdict.REORDERED):
            return
        sample = sample_from_packet(packet, t_us * 1e-6)
        if not packet_is_plausible(packet, sample):
            foot.implausible += 1
            return
        if _at_rail(packet.acc_raw) or _at_rail(packet.gyro_raw):
            foot.saturated += 1  # a real reading at full scale (the true value is beyond it): kept, counted
        foot.delivered += 1
        out.append(sample)

    def _request_hello(self) -> None:
        self._resend_at = time.monotonic() + self.cfg.reconnect_period_s
        self._send(p.HelloRequestPacket())

    def _resend(self) -> None:
        if self.state is State.AWAIT_HELLO:
            self._request_hello()
        elif self.state is State.AWAIT_ACK:
            self._resend_at = time.monotonic() + self.cfg.reconnect_period_s
            self._send(p.ConfigPacket(self._command_id, self.cfg.sample_rate_hz, True))

    def _next_command_id(self) -> int:
        return (self._command_id + 1) & p.UINT16_MAX

    def _fail_handshake(self) -> None:
        waiting = "HELLO" if self.state is State.AWAIT_HELLO else "CONFIG_ACK"
        c = self._decoder.counts
        self._fail(
            f"serial port {self.port}: no {waiting} from the bridge within {self.cfg.hello_timeout_s} s "
            f"({c.frames_ok} good frames, {c.crc_errors} CRC errors, {c.cobs_errors} COBS errors so far)"
        )

    def _fail(self, message: str, level: int = logging.ERROR) -> None:
        if message != self.last_error:
            log.log(level, "%s", message)
        self.last_error = message
        self._close_port()
        self._pending.clear()
        self.state = State.DISCONNECTED
        self._retry_at = time.monotonic() + self.cfg.reconnect_period_s

    def _lose_port(self, error: DeviceDisconnectedError) -> None:
        level = logging.WARNING if self.state is State.STREAMING else logging.INFO
        self._fail(f"{error}; reconnecting every {self.cfg.reconnect_period_s} s", level)

    def _try_reconnect(self) -> None:
        try:
            self._connect()
            self._reopened = True
        except SourceError as e:
            if str(e) != self.last_error:
                log.info("%s (retrying)", e)
            self.last_error = str(e)
            self.state = State.DISCONNECTED
            self._retry_at = time.monotonic() + self.cfg.reconnect_period_s
