"""Host driver: sequence/clock bookkeeping, and the whole link against the simulator over a real pty."""

from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
import serial

from edge.config import SerialConfig
from edge.errors import DeviceDisconnectedError, PortNotOpenError, SourceError
from edge.samples import InsoleSample, Side
from firmware_bridge import device_encoder as dev
from firmware_bridge import protocol as p
from firmware_bridge.host_driver import BridgeDriver, DeviceClock, SequenceTracker, State, Verdict
from firmware_bridge.sim import BridgeIdentity, BridgeSimulator, FaultPlan, TimeWindow, synthetic_samples
from tests.bridge_helpers import read_until_finished

FAST = SerialConfig(hello_timeout_s=2.0, reconnect_period_s=0.1)
StartSim = Callable[..., BridgeSimulator]


# -- pure bookkeeping ------------------------------------------------------------------------------------------


def test_sequence_tracker_gap_duplicate_reorder_are_counted() -> None:
    t = SequenceTracker()
    verdicts = [t.classify(s) for s in (10, 11, 14, 12, 12, 11, 15)]
    assert verdicts == [
        Verdict.NEW,
        Verdict.NEW,
        Verdict.NEW,
        Verdict.REORDERED,
        Verdict.DUPLICATE,
        Verdict.DUPLICATE,
        Verdict.NEW,
    ]
    assert (t.lost, t.duplicates, t.reorders) == (1, 2, 1)  # 13 never came; 12 came late


def test_sequence_tracker_wraps_at_2_32() -> None:
    t = SequenceTracker()
    verdicts = [t.classify(s) for s in (0xFFFFFFFE, 0xFFFFFFFF, 1, 0)]
    assert verdicts == [Verdict.NEW, Verdict.NEW, Verdict.NEW, Verdict.REORDERED] and t.lost == 0


def test_sequence_tracker_huge_jump_restarts() -> None:
    t = SequenceTracker(window=64)
    assert [t.classify(s) for s in (5000, 10, 11)] == [Verdict.NEW, Verdict.RESTART, Verdict.NEW]
    assert (t.lost, t.restarts) == (0, 1)


def test_device_clock_unwraps_and_late_stamps_stay_behind() -> None:
    c = DeviceClock()
    wrap = 1 << 32
    got = [c.unwrap_us(r) for r in (wrap - 20, wrap - 10, 5, wrap - 15, 30)]
    assert got == [wrap - 20, wrap - 10, wrap + 5, wrap - 15, wrap + 30]
    c.restart()  # device rebooted: its clock restarts near 0 but time continues after the newest stamp
    assert c.unwrap_us(0) == wrap + 31 and c.unwrap_us(1000) == wrap + 1031


def test_poll_before_open_raises_port_not_open() -> None:
    with pytest.raises(PortNotOpenError, match="/nonexistent/tty"):
        BridgeDriver("/nonexistent/tty", FAST).poll(0.0)


def test_open_missing_port_raises_source_error_naming_port() -> None:
    with pytest.raises(SourceError, match="serial port /nonexistent/tty: cannot open"):
        BridgeDriver("/nonexistent/tty", FAST).open()


def test_open_silent_port_times_out_naming_what_was_expected() -> None:
    master, slave = os.openpty()
    try:
        driver = BridgeDriver(os.ttyname(slave), SerialConfig(hello_timeout_s=0.3, reconnect_period_s=0.1))
        start = time.monotonic()
        with pytest.raises(SourceError, match=r"no HELLO from the bridge within 0.3 s"):
            driver.open()
        assert time.monotonic() - start < 2.0
    finally:
        os.close(master)
        os.close(slave)


class _WakingPort:
    """A port as pyserial shows it: readable per select(); ``queued`` says what TIOCINQ reports, read by read.

    A read of a readable port without data raises, as pyserial's does (a spurious wake-up looks like that).
    """

    def __init__(self, queued: list[int], data: bytes = b"") -> None:
        self._r, self._w = os.pipe()
        os.write(self._w, data or b"\0")  # keeps the pipe readable
        self.queued = queued

    def fileno(self) -> int:
        return self._r

    @property
    def in_waiting(self) -> int:
        return self.queued.pop(0) if len(self.queued) > 1 else self.queued[0]

    def read(self, size: int) -> bytes:
        if self.queued[0] == 0:
            raise serial.SerialException("device reports readiness to read but returned no data")
        return os.read(self._r, size)

    def close(self) -> None:
        os.close(self._r)
        os.close(self._w)


def _driver_on(port_path: Path | str, fake: _WakingPort) -> BridgeDriver:
    driver = BridgeDriver(str(port_path), FAST)
    driver._serial = fake  # type: ignore[assignment]  # the transport seam: only _read touches it here
    return driver


def test_driver_read_ignores_a_spurious_wake_up(tmp_path: Path) -> None:
    node = tmp_path / "ttyACM0"
    node.touch()
    fake = _WakingPort([0, 3], b"abc")  # one wake-up without data, then the bytes
    try:
        driver = _driver_on(node, fake)
        assert driver._read(0.1) == b""
        assert driver._read(0.1) == b"abc"
    finally:
        fake.close()


def test_driver_read_calls_a_lasting_readiness_without_data_a_disconnect(tmp_path: Path) -> None:
    node = tmp_path / "ttyACM0"
    node.touch()
    fake = _WakingPort([0])
    try:
        driver = _driver_on(node, fake)
        start = time.monotonic()
        with pytest.raises(DeviceDisconnectedError, match=r"ttyACM0: readable but without data for 0\.2"):
            while time.monotonic() - start < 5.0:
                assert driver._read(0.1) == b""
        assert 0.25 <= time.monotonic() - start < 1.0
    finally:
        fake.close()


def test_driver_read_with_the_device_node_gone_is_a_disconnect_at_once(tmp_path: Path) -> None:
    fake = _WakingPort([0])
    try:
        driver = _driver_on(tmp_path / "ttyACM0", fake)  # never created: the USB device has left
        with pytest.raises(DeviceDisconnectedError, match="the device node is gone"):
            driver._read(0.1)
    finally:
        fake.close()


class _UnwritablePort(_WakingPort):
    """A port that opens but whose first write fails (the device left right after open; a write timeout)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__([0])

    def reset_input_buffer(self) -> None:
        pass

    def write(self, data: bytes) -> int:
        raise serial.SerialTimeoutException("Write timeout")


def test_open_whose_first_write_fails_raises_source_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(serial, "Serial", _UnwritablePort)
    driver = BridgeDriver("/dev/ttyACM7", FAST)
    with pytest.raises(SourceError, match="ttyACM7: write failed: Write timeout"):
        driver.open()  # (an AssertionError escaped here: the handshake read from the port it had just closed)
    assert driver.state is State.CLOSED and driver._serial is None


# -- against the simulator -------------------------------------------------------------------------------------


def collect(driver: BridgeDriver, sim: BridgeSimulator, timeout_s: float = 20.0) -> list[InsoleSample]:
    """Poll until the simulator has finished and the link went quiet (bounded by timeout_s)."""
    return read_until_finished(driver.poll, sim, timeout_s)


def expected_packets(samples: list[InsoleSample]) -> dict[Side, list[p.SamplePacket]]:
    """What the bridge sends for each source sample when nothing is lost (seq k = k-th sample of that foot)."""
    out: dict[Side, list[p.SamplePacket]] = {Side.LEFT: [], Side.RIGHT: []}
    for s in samples:
        seq = len(out[s.side])
        out[s.side].append(
            p.SamplePacket.from_physical(
                s.side,
                seq,
                round(s.t_s * 1e6),
                s.pressure_ncm2,
                s.acc_g,
                s.gyro_dps,
                s.force_n,
                s.cop,
                s.step_event,
            )
        )
    return out


def assert_matches_expected(got: list[InsoleSample], samples: list[InsoleSample]) -> None:
    expected = expected_packets(samples)
    for s in got:
        e = expected[s.side][s.seq]
        np.testing.assert_allclose(s.pressure_ncm2, np.float32(e.pressure_raw) * np.float32(0.25))
        np.testing.assert_allclose(s.acc_g, np.float32(e.acc_raw) / np.float32(2048.0))
        np.testing.assert_allclose(s.gyro_dps, np.float32(e.gyro_raw) * np.float32(0.07), rtol=1e-6)
        assert s.force_n == e.force_raw and s.t_s == pytest.approx(e.t_us * 1e-6, abs=1e-9)


def test_driver_against_sim_delivers_every_sample_in_order(start_sim: StartSim) -> None:
    samples = list(synthetic_samples(1.0))
    sim = start_sim(samples, speed=10.0)
    with BridgeDriver(sim.link_path or "", FAST) as driver:
        assert driver.device_info is not None
        assert (driver.device_info.left_serial, driver.device_info.sample_rate_hz) == (5968, 100)
        got = collect(driver, sim)
        c = driver.counters
    assert len(got) == len(samples) == 200
    for side in Side:
        assert [s.seq for s in got if s.side is side] == list(range(100))
    assert_matches_expected(got, samples)
    assert (c.frames.crc_errors, c.feet[0].lost, c.feet[1].duplicates, c.reconnects) == (0, 0, 0, 0)


def test_driver_other_protocol_version_raises_naming_both_versions(start_sim: StartSim) -> None:
    sim = start_sim(synthetic_samples(1.0), identity=BridgeIdentity(protocol_version=2))
    with pytest.raises(SourceError, match=r"bridge speaks protocol version 2, this host speaks 1"):
        BridgeDriver(sim.link_path or "", FAST).open()


def test_driver_unsupported_rate_raises_naming_rates(start_sim: StartSim) -> None:
    sim = start_sim(synthetic_samples(1.0))
    with pytest.raises(SourceError, match=r"rejected config sample_rate_hz=30 .*UNSUPPORTED_RATE.* 100 Hz"):
        BridgeDriver(sim.link_path or "", SerialConfig(sample_rate_hz=30)).open()


def test_driver_counts_drops_and_duplicates_exactly(start_sim: StartSim) -> None:
    sim = start_sim(synthetic_samples(3.0), speed=10.0, faults=FaultPlan(drop_p=0.1, duplicate_p=0.1, seed=3))
    with BridgeDriver(sim.link_path or "", FAST) as driver:
        got = collect(driver, sim)
        feet = driver.counters.feet
    for side in Side:
        i = side.index
        last = max(s.seq for s in got if s.side is side)
        assert feet[i].lost == sum(1 for q in sim.stats.dropped_seqs[i] if q < last) > 0
        assert feet[i].duplicates == sim.stats.duplicated[i] > 0
        assert feet[i].delivered == sim.stats.samples_sent[i]


def test_driver_reordered_frames_are_counted_and_dropped(start_sim: StartSim) -> None:
    sim = start_sim(synthetic_samples(3.0), speed=10.0, faults=FaultPlan(reorder_p=0.05, seed=5))
    with BridgeDriver(sim.link_path or "", FAST) as driver:
        got = collect(driver, sim)
        feet = driver.counters.feet
    for side in Side:
        seqs = [s.seq for s in got if s.side is side]
        assert seqs == sorted(seqs) and feet[side.index].reorders > 0
        assert feet[side.index].reorders + feet[side.index].delivered + feet[side.index].lost == 300
        assert (
            feet[side.index].reorders >= sim.stats.reordered[side.index] - 1
        )  # the last hold may never leave


def test_driver_corruption_counted_and_no_corrupted_sample_delivered(start_sim: StartSim) -> None:
    samples = list(synthetic_samples(3.0))
    sim = start_sim(samples, speed=10.0, faults=FaultPlan(corrupt_p=0.002, seed=11))
    with BridgeDriver(sim.link_path or "", FAST) as driver:
        got = collect(driver, sim)
        c = driver.counters
    assert sim.stats.corrupted_bytes > 0
    assert c.frames.crc_errors + c.frames.cobs_errors + c.frames.malformed > 0 and c.frames.resyncs > 0
    assert c.feet[0].lost + c.feet[1].lost > 0
    assert_matches_expected(got, samples)  # every delivered sample is bit-exact


def test_driver_reconnects_within_2s_after_disconnect(start_sim: StartSim) -> None:
    sim = start_sim(synthetic_samples(3.0), speed=1.0, faults=FaultPlan(disconnects=(TimeWindow(1.0, 0.5),)))
    driver = BridgeDriver(sim.link_path or "", FAST)
    driver.open()
    got: list[InsoleSample] = []
    first_after: float | None = None
    deadline = time.monotonic() + 10.0
    while not sim.finished and time.monotonic() < deadline:
        batch = driver.poll(0.05)
        if batch and sim.stats.reconnected_at and first_after is None and min(s.t_s for s in batch) > 1.4:
            first_after = time.monotonic()
        got += batch
    driver.close()
    assert sim.stats.disconnects == 1 and first_after is not None
    assert first_after - sim.stats.reconnected_at[0] <= 2.0
    assert driver.counters.reconnects == 1 and driver.counters.sessions == 1
    for side in Side:
        foot = driver.counters.feet[side.index]
        # every sequence number is either delivered or lost; frames in flight at the unplug are lost too
        assert foot.delivered + foot.lost == 300 and foot.delivered == len([s for s in got if s.side is side])
        assert (
            len(sim.stats.dropped_seqs[side.index]) + 20
            >= foot.lost
            >= len(sim.stats.dropped_seqs[side.index])
        )
        assert len(sim.stats.dropped_seqs[side.index]) >= 40


def test_driver_one_silent_foot_does_not_block_the_other(start_sim: StartSim) -> None:
    sim = start_sim(
        synthetic_samples(2.5), speed=1.0, faults=FaultPlan(silent=((Side.RIGHT, TimeWindow(0.5, 1.0)),))
    )
    driver = BridgeDriver(sim.link_path or "", FAST)
    driver.open()
    got: list[InsoleSample] = []
    slowest = 0.0
    deadline = time.monotonic() + 10.0
    while not sim.finished and time.monotonic() < deadline:
        start = time.monotonic()
        got += driver.poll(0.05)
        slowest = max(slowest, time.monotonic() - start)
    driver.close()
    left_in_window = [s for s in got if s.side is Side.LEFT and 0.6 < s.t_s < 1.4]
    right_t = [s.t_s for s in got if s.side is Side.RIGHT]
    assert len(left_in_window) >= 70 and slowest < 0.5
    assert max(np.diff(right_t)) >= 0.9  # the right insole's time gap
    assert driver.counters.feet[1].lost == 0  # a silent insole is not a lossy link
    assert driver.last_status is not None


def test_driver_unwraps_device_clock_across_2_32(start_sim: StartSim) -> None:
    start_us = (1 << 32) - 300_000
    sim = start_sim(synthetic_samples(1.0), speed=10.0, clock_start_us=start_us)
    with BridgeDriver(sim.link_path or "", FAST) as driver:
        got = collect(driver, sim)
    t = np.array([s.t_s for s in got if s.side is Side.LEFT])
    assert len(t) == 100 and t[0] == pytest.approx(start_us * 1e-6)
    np.testing.assert_allclose(np.diff(t), 0.01, atol=2e-6)


def test_driver_delay_burst_loses_nothing(start_sim: StartSim) -> None:
    sim = start_sim(synthetic_samples(1.5), speed=2.0, faults=FaultPlan(delay_bursts=(TimeWindow(0.3, 0.5),)))
    with BridgeDriver(sim.link_path or "", FAST) as driver:
        got = collect(driver, sim)
        lost = [f.lost for f in driver.counters.feet]
    assert len(got) == 300 and lost == [0, 0]


def test_driver_link_path_follows_recreated_pty(start_sim: StartSim, tmp_path: Path) -> None:
    sim = start_sim(synthetic_samples(1.5), speed=1.0, faults=FaultPlan(disconnects=(TimeWindow(0.5, 0.3),)))
    first = sim.pty_path
    with BridgeDriver(str(tmp_path / "bridge"), FAST) as driver:
        got = collect(driver, sim)
        assert driver.counters.reconnects == 1
    assert sim.stats.reconnected_at and not (tmp_path / "bridge").exists()  # link removed at the end
    assert first is not None  # (the recreated pty may get the same /dev/pts number back)
    assert max(s.t_s for s in got) > 1.0  # samples kept coming through the link after the reconnect (0.5 + 0.3 s)


class ScriptedDevice:
    """A hand-driven bridge on a raw pty master, built from the MicroPython reference encoder."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.reader = dev.CommandReader()
        self.session = 0x1111

    def answer(self, timeout_s: float = 2.0) -> list[tuple[object, ...]]:
        """Answer whatever commands arrive within timeout_s (HELLO and CONFIG_ACK), return them."""
        commands: list[tuple[object, ...]] = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not any(c[0] == "config" for c in commands):
            ready, _, _ = select.select([self.master], [], [], 0.05)
            for cmd in self.reader.feed(os.read(self.master, 4096)) if ready else []:
                commands.append(cmd)
                if cmd[0] == "hello_request":
                    self.hello()
                else:
                    os.write(self.master, dev.encode_config_ack(cmd[1], dev.ACK_OK, cmd[2], cmd[3]))
        return commands

    def hello(self) -> None:
        os.write(self.master, dev.encode_hello(2, 0, 1, 100, 7, False, self.session, 1, 2))

    def samples(self, side: int, seqs: range, t0_us: int) -> None:
        for k in seqs:
            os.write(
                self.master,
                dev.encode_sample(
                    side, k, t0_us + 10_000 * k, [4] * 16, [0, 0, 2048], [0, 0, 0], 300, [0, 0]
                ),
            )

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


def test_driver_bridge_reboot_on_uart_restarts_handshake_and_keeps_time_monotonic() -> None:
    device = ScriptedDevice()
    driver = BridgeDriver(device.path, FAST)
    try:
        answering = threading.Thread(target=device.answer)
        answering.start()
        driver.open()
        answering.join(5.0)
        device.samples(0, range(5), t0_us=50_000_000)
        first = _poll_samples(driver, 5)  # one poll may return before all 5 are read
        device.session = 0x2222  # reboot: an unsolicited HELLO with a new session, clock restarts near 0
        device.hello()
        assert driver.poll(0.3) == []  # the driver now waits for the ack of its new CONFIG
        assert {c[0] for c in device.answer()} == {"config"}  # resent every reconnect_period_s until acked
        device.samples(0, range(3), t0_us=0)
        second = _poll_samples(driver, 3)
    finally:
        driver.close()
        device.close()
    assert [s.seq for s in first] == list(range(5)) and [s.seq for s in second] == [0, 1, 2]
    times = [s.t_s for s in first + second]
    assert times == sorted(times) and times[0] == pytest.approx(50.0)
    assert driver.counters.sessions == 2 and driver.counters.feet[0].lost == 0
    assert driver.counters.reconnects == 0


def _poll_samples(driver: BridgeDriver, count: int, timeout_s: float = 2.0) -> list[InsoleSample]:
    """Poll until ``count`` samples arrived or ``timeout_s`` passed (the caller asserts on what came)."""
    got: list[InsoleSample] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        got += driver.poll(0.1)
    return got


def _streaming_driver(device: ScriptedDevice, cfg: SerialConfig = FAST) -> BridgeDriver:
    driver = BridgeDriver(device.path, cfg)
    answering = threading.Thread(target=device.answer)
    answering.start()
    driver.open()
    answering.join(5.0)
    return driver


def _poll_while_answering(
    driver: BridgeDriver, device: ScriptedDevice, answer: Callable[[], object] | None = None
) -> list[tuple[object, ...]]:
    """Let the device answer the host's handshake while it polls: ``answer`` (default HELLO_REQUEST -> HELLO,
    CONFIG -> ack, whose commands are returned)."""
    commands: list[tuple[object, ...]] = []
    answering = threading.Thread(target=answer or (lambda: commands.extend(device.answer())))
    answering.start()
    while answering.is_alive():
        assert driver.poll(0.05) == []
    return commands


def _samples_across_a_reboot(
    reboot: Callable[[ScriptedDevice, BridgeDriver], None],
) -> tuple[BridgeDriver, list[InsoleSample], list[InsoleSample]]:
    """A streaming driver's samples before and after ``reboot(device, driver)``, the new session's from seq 0
    and device time 0.02 s; the driver is closed on return (its counters stay readable)."""
    device = ScriptedDevice()
    driver = _streaming_driver(device)
    try:
        device.samples(0, range(5), t0_us=50_000_000)
        first = _poll_samples(driver, 5)  # one poll may return before all 5 are read
        reboot(device, driver)
        device.samples(0, range(3), t0_us=20_000)
        second = _poll_samples(driver, 3)
    finally:
        driver.close()
        device.close()
    assert [s.seq for s in second] == [0, 1, 2]  # tracking restarted with the session
    times = [s.t_s for s in first + second]
    assert times == sorted(times)  # the new session's clock continues after the newest time
    return driver, first, second


def test_driver_reboot_whose_hello_was_lost_is_found_by_the_heartbeat() -> None:
    def reboot(device: ScriptedDevice, driver: BridgeDriver) -> None:
        device.session = 0x3333  # rebooted, but its boot HELLO never arrived: only "not streaming" heartbeats
        os.write(device.master, dev.encode_heartbeat(10_000, False))
        commands = _poll_while_answering(driver, device)  # the host asks who is there, then configures
        assert [c[0] for c in commands][:1] == ["hello_request"] and commands[-1][0] == "config"

    driver, _, _ = _samples_across_a_reboot(reboot)
    c = driver.counters
    assert (c.sessions, c.reboots, c.handshake_restarts, c.reconnects) == (2, 1, 1, 0)
    assert c.feet[0].restarts == 0  # tracking restarted with the session, not as a sequence restart


def test_driver_unplugged_while_repeating_the_handshake_reconnects_instead_of_crashing() -> None:
    device = ScriptedDevice()
    driver = _streaming_driver(device)
    try:
        os.write(device.master, dev.encode_heartbeat(10_000, False))  # not streaming: the handshake again
        assert driver.poll(0.05) == [] and driver.state is State.AWAIT_HELLO
        time.sleep(FAST.reconnect_period_s * 1.5)  # the next HELLO_REQUEST is due ...
        os.close(device.master)  # ... and the bridge is unplugged: that write fails before any read does
        assert driver.poll(0.05) == []  # (an AssertionError escaped: it read the port it had just closed)
        assert driver.state is State.DISCONNECTED and "write failed" in driver.last_error
    finally:
        driver.close()
        os.close(device.slave)


def _answer_rebooting_at_the_config(device: ScriptedDevice, session: int) -> None:
    """Answer HELLO_REQUEST; reboot at the first CONFIG (a boot HELLO of ``session``, no ack); ack the others
    until one with a new command id was acked (bounded)."""
    first_id: object = None
    deadline = time.monotonic() + 2.0
    done = False
    while time.monotonic() < deadline and not done:
        ready, _, _ = select.select([device.master], [], [], 0.05)
        for cmd in device.reader.feed(os.read(device.master, 4096)) if ready else []:
            if cmd[0] == "hello_request":
                device.hello()
            elif first_id is None:
                first_id, device.session = cmd[1], session
                device.hello()
            else:
                os.write(device.master, dev.encode_config_ack(cmd[1], dev.ACK_OK, cmd[2], cmd[3]))
                done = cmd[1] != first_id


def test_driver_reboot_while_awaiting_the_ack_restarts_tracking() -> None:
    """(The new session's 0..2 were dropped as duplicates of the old one's, its time went back 50 s.)"""

    def reboot(device: ScriptedDevice, driver: BridgeDriver) -> None:
        os.write(device.master, dev.encode_heartbeat(50_100_000, False))  # stopped: the host asks who is on
        _poll_while_answering(driver, device, lambda: _answer_rebooting_at_the_config(device, 0x5555))

    driver, _, _ = _samples_across_a_reboot(reboot)
    c = driver.counters
    assert (c.sessions, c.reboots, c.feet[0].duplicates) == (2, 1, 0)


def test_driver_silent_link_repeats_the_handshake_instead_of_waiting_forever() -> None:
    device = ScriptedDevice()
    driver = _streaming_driver(device, SerialConfig(hello_timeout_s=0.4, reconnect_period_s=0.1))
    try:
        device.samples(1, range(3), t0_us=1_000)
        assert len(_poll_samples(driver, 3)) == 3
        start = time.monotonic()
        while driver.counters.handshake_restarts == 0 and time.monotonic() - start < 2.0:
            assert driver.poll(0.05) == []  # nothing at all arrives: no heartbeat either
        assert 0.4 <= time.monotonic() - start < 1.0
        commands = _poll_while_answering(driver, device)  # the host asks; the device answers
        assert [c[0] for c in commands][:1] == ["hello_request"] and commands[-1][0] == "config"
        device.samples(1, range(3, 6), t0_us=1_000)
        got = _poll_samples(driver, 3)
    finally:
        driver.close()
        device.close()
    assert (
        [s.seq for s in got] == [3, 4, 5] and driver.counters.sessions == 1 and driver.counters.reboots == 0
    )


def test_driver_counts_saturated_imu_samples_and_keeps_them() -> None:
    device = ScriptedDevice()
    driver = _streaming_driver(device)
    try:
        for k, (acc, gyro) in enumerate((([32767, 0, 2048], [0, 0, 0]), ([0, 0, 2048], [0, -32767, 0]),
                                         ([0, 0, 2048], [0, 100, 0]))):  # fmt: skip
            os.write(device.master, dev.encode_sample(0, k, 10_000 * k, [4] * 16, acc, gyro, 300, [0, 0]))
        got = _poll_samples(driver, 3)
    finally:
        driver.close()
        device.close()
    assert (
        len(got) == 3 and driver.counters.feet[0].saturated == 2 and driver.counters.feet[0].implausible == 0
    )


class _HangingUpPort(_WakingPort):
    """A port that opens, but hangs up before its input is flushed: tcflush raises termios.error (pyserial
    does not wrap it)."""

    opened: ClassVar[list[_HangingUpPort]] = []

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__([0])
        self.closed = False
        _HangingUpPort.opened.append(self)

    def reset_input_buffer(self) -> None:
        raise termios.error(5, "Input/output error")

    def close(self) -> None:
        if not self.closed:
            super().close()
        self.closed = True


def test_port_hanging_up_before_the_flush_is_a_failed_connect_and_closes_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(serial, "Serial", _HangingUpPort)
    monkeypatch.setattr(_HangingUpPort, "opened", [])
    driver = BridgeDriver("/dev/ttyACM7", FAST)
    with pytest.raises(SourceError, match="ttyACM7: cannot open .*Input/output error"):
        driver.open()  # (termios.error escaped here)
    driver.state, driver._retry_at = State.DISCONNECTED, 0.0  # as after a lost port: poll() reconnects
    assert driver.poll(0.05) == []  # (termios.error escaped poll(): the runtime crashed on a device event)
    assert driver.state is State.DISCONNECTED and "Input/output error" in driver.last_error
    assert len(_HangingUpPort.opened) >= 2 and all(port.closed for port in _HangingUpPort.opened)  # (leaked)
    assert driver._serial is None


def _answer_config(device: ScriptedDevice, on_config: Callable[[tuple], None], timeout_s: float = 2.0) -> None:
    """Device side of one handshake: HELLO to every HELLO_REQUEST, ``on_config(cmd)`` to the first CONFIG."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([device.master], [], [], 0.05)
        for cmd in device.reader.feed(os.read(device.master, 4096)) if ready else []:
            if cmd[0] == "hello_request":
                device.hello()
            else:
                on_config(cmd)
                return


def test_open_failing_after_samples_arrived_leaves_none_for_the_next_open() -> None:
    device = ScriptedDevice()
    driver = BridgeDriver(device.path, FAST)

    def samples_then_reject(cmd: tuple) -> None:  # still streaming from before: samples ahead of the rejection
        device.samples(0, range(3), t0_us=1_000)
        os.write(device.master, dev.encode_config_ack(cmd[1], dev.ACK_REJECTED, cmd[2], True))

    try:
        answering = threading.Thread(target=_answer_config, args=(device, samples_then_reject))
        answering.start()
        with pytest.raises(SourceError, match="rejected config"):
            driver.open()
        answering.join(5.0)
        answering = threading.Thread(target=device.answer)
        answering.start()
        driver.open()
        answering.join(5.0)
        got = driver.poll(0.1)
    finally:
        driver.close()
        device.close()
    assert got == []  # (the 3 samples of the failed open came back here)


def test_open_after_close_uses_a_new_command_id_so_a_late_stop_ack_is_ignored() -> None:
    device = ScriptedDevice()
    driver = _streaming_driver(device)
    driver.close()  # sends CONFIG stop; its ack comes late, after the next open's CONFIG start
    ready, _, _ = select.select([device.master], [], [], 1.0)
    stop = device.reader.feed(os.read(device.master, 4096)) if ready else []
    assert len(stop) == 1 and stop[0][3] is False

    def late_stop_ack_first(cmd: tuple) -> None:
        os.write(device.master, dev.encode_config_ack(stop[0][1], dev.ACK_OK, cmd[2], False))
        os.write(device.master, dev.encode_config_ack(cmd[1], dev.ACK_OK, cmd[2], cmd[3]))

    try:
        answering = threading.Thread(target=_answer_config, args=(device, late_stop_ack_first))
        answering.start()
        driver.open()  # (the stop ack had the start CONFIG's id: "bridge rejected config")
        answering.join(5.0)
        assert driver.connected
    finally:
        driver.close()
        device.close()
