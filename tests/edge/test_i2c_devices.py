"""I2C devices (edge/i2c/): bus adapter errors, BNO055 / MAX17048 drivers against the register-map fakes,
auto-detection, the never-crashing poller and the [i2c] config section."""

from __future__ import annotations

import dataclasses
import errno
import logging
import math
import time

import numpy as np
import pytest

from edge import config as edge_config
from edge.errors import ConfigError, SourceError
from edge.i2c import bno055 as bno
from edge.i2c import bus as bus_module
from edge.i2c import max17048 as gauge
from edge.i2c.devices import I2cConfig, I2cDevices, I2cPoller, open_devices
from edge.i2c.fake_bus import FakeBno055, FakeClock, FakeI2cBus, FakeMax17048


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock(10.0)


@pytest.fixture
def chip(clock: FakeClock) -> FakeBno055:
    return FakeBno055(clock.now)


def _driver(bus: FakeI2cBus, clock: FakeClock, **kwargs: object) -> bno.Bno055:
    return bno.Bno055(bus, 0x28, sleep=clock.sleep, **kwargs)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------------- the bus


def test_open_bus_names_the_missing_device_node() -> None:
    with pytest.raises(SourceError, match=r"/dev/i2c-250 does not exist"):
        bus_module.open_bus(250)


def test_open_bus_names_the_node_on_permission_denied(monkeypatch: pytest.MonkeyPatch) -> None:
    def denied(number: int) -> None:
        raise PermissionError(errno.EACCES, "Permission denied", f"/dev/i2c-{number}")

    monkeypatch.setattr("edge.i2c.bus.smbus2.SMBus", denied)
    with pytest.raises(SourceError, match=r"permission denied on I2C bus /dev/i2c-1 .*'i2c' group"):
        bus_module.open_bus(1)


def test_fake_bus_nacks_unknown_addresses_like_the_kernel() -> None:
    bus = FakeI2cBus()
    with pytest.raises(OSError) as info:
        bus.read_byte_data(0x28, 0x00)
    assert info.value.errno == errno.EREMOTEIO == 121
    with pytest.raises(ValueError, match="block length"):
        FakeI2cBus({0x36: FakeMax17048()}).read_i2c_block_data(0x36, 0, 33)


# ------------------------------------------------------------------------------------------------- BNO055


def test_bno055_probe_by_chip_id(chip: FakeBno055) -> None:
    bus = FakeI2cBus({0x29: chip, 0x36: FakeMax17048()})
    assert bno.Bno055.probe(bus, 0x29)
    assert not bno.Bno055.probe(bus, 0x28)  # nothing there: NACK -> False
    assert not bno.Bno055.probe(bus, 0x36)  # something else there: wrong ID -> False


def test_bno055_init_configures_in_config_mode_then_starts_fusion(chip: FakeBno055, clock: FakeClock) -> None:
    bus = FakeI2cBus({0x28: chip})
    chip.set_heading(0.5)
    assert _driver(bus, clock).read(clock.now()) is None  # before init: CONFIG mode reads zeros -> no reading
    driver = _driver(bus, clock, mode=bno.Bno055Mode.IMU, placement="P3")
    driver.init()
    writes = [(r, d[0]) for a, r, d in bus.writes if a == 0x28]
    assert writes == [(bno.PAGE_ID, 0x00), (bno.OPR_MODE, bno.Bno055Mode.CONFIG), (bno.PWR_MODE, 0x00),
                      (bno.UNIT_SEL, 0x00), (bno.AXIS_MAP_CONFIG, 0x21), (bno.AXIS_MAP_SIGN, 0x02),
                      (bno.OPR_MODE, bno.Bno055Mode.CONFIG), (bno.OPR_MODE, bno.Bno055Mode.IMU)]  # fmt: skip
    assert chip.ignored_writes == [] and chip.mode is bno.Bno055Mode.IMU
    assert chip.regs[0][bno.AXIS_MAP_CONFIG] == 0x21 and chip.regs[0][bno.AXIS_MAP_SIGN] == 0x02
    (t_cfg, _), (t_imu, mode) = chip.mode_log[-2:]
    assert mode == bno.Bno055Mode.IMU and t_imu - t_cfg >= bno.SWITCH_TO_CONFIG_S  # waited 19 ms in CONFIG
    assert driver.epoch == 1 and driver.system_status() == (5, 0)  # fusion running, no error


def test_bno055_init_detects_config_writes_lost_in_a_mode_switch(chip: FakeBno055, clock: FakeClock) -> None:
    bus = FakeI2cBus({0x28: chip})
    _driver(bus, clock).init()  # the chip now runs NDOF with placement P1
    hasty = bno.Bno055(bus, 0x28, placement="P3", sleep=lambda s: None)  # does not wait the 19 ms into CONFIG
    expected = "ignored its configuration: .* read 0x00/0x24/0x00, wrote 0x00/0x21/0x02"
    with pytest.raises(SourceError, match=expected):
        hasty.init()
    assert (0, bno.AXIS_MAP_CONFIG, 0x21) in chip.ignored_writes  # the fake enforces the datasheet's timing


def test_bno055_rejects_a_wrong_chip_id(clock: FakeClock) -> None:
    bus = FakeI2cBus({0x28: FakeMax17048()})
    with pytest.raises(SourceError, match="CHIP_ID reads 0x00, expected 0xa0"):
        _driver(bus, clock).init()


def test_bno055_quaternion_euler_and_gyro_scaling_and_sign(chip: FakeBno055, clock: FakeClock) -> None:
    bus = FakeI2cBus({0x28: chip})
    driver = _driver(bus, clock)
    driver.init()
    chip.set_heading(math.radians(-120.0), pitch_rad=math.radians(10.0), roll_rad=math.radians(-5.0))
    chip.gyro_rad_s = np.array([0.1, -0.2, 1.5])
    chip.calib = (1, 3, 2, 0)
    reading = driver.read(clock.now())
    assert reading is not None
    q = chip.quat_wxyz
    np.testing.assert_allclose(reading.quat_wxyz, q, atol=1.5 / 2**14)  # 1 LSB = 2^-14, negative parts too
    assert (reading.quat_wxyz[1:] < 0).sum() >= 1  # the case exercises two's complement
    assert math.degrees(reading.heading_rad) == pytest.approx(-120.0, abs=0.02)  # CCW about Z up
    np.testing.assert_allclose(reading.gyro_rad_s, [0.1, -0.2, 1.5], atol=math.radians(1 / 16))  # 1/16 dps
    assert (reading.calib_sys, reading.calib_gyro, reading.calib_acc, reading.calib_mag) == (1, 3, 2, 0)
    heading_cw, roll, pitch = driver.read_euler_deg()
    assert heading_cw == pytest.approx(120.0, abs=1 / 16)  # the chip's Euler heading turns the other way
    assert (roll, pitch) == (pytest.approx(-5.0, abs=1 / 16), pytest.approx(10.0, abs=1 / 16))
    raw = bus.read_i2c_block_data(0x28, bno.QUA_DATA, 2)
    assert raw[0] | raw[1] << 8 == round(q[0] * 2**14)  # LSB register first (little-endian)


def test_bno055_init_resets_a_chip_in_system_error(chip: FakeBno055, clock: FakeClock) -> None:
    bus = FakeI2cBus({0x28: chip})
    chip.sys_err = 4  # SYS_STATUS reads 1 (system error), SYS_ERR 4 (register map value out of range)
    driver = _driver(bus, clock)
    driver.init()  # resets via SYS_TRIGGER (the chip NACKs for 650 ms; the driver waits), then configures
    assert chip.resets == 1 and driver.system_status() == (5, 0)


# ------------------------------------------------------------------------------------------------ MAX17048


def test_max17048_voltage_soc_rate_scaling_big_endian() -> None:
    cell = FakeMax17048(voltage_v=4.123, soc_pct=87.3, crate_pct_per_h=-12.48)
    bus = FakeI2cBus({0x36: cell})
    gauge_driver = gauge.Max17048(bus)
    assert gauge.Max17048.probe(bus) and gauge_driver.version() == 0x0012
    gauge_driver.init()
    reading = gauge_driver.read(1.5)
    assert reading.t_s == 1.5
    assert reading.voltage_v == pytest.approx(4.123, abs=78.125e-6)
    assert reading.soc_pct == pytest.approx(87.3, abs=1 / 256)
    assert reading.charge_rate_pct_per_h == pytest.approx(-12.48, abs=0.208)  # signed
    msb, lsb = bus.read_i2c_block_data(0x36, gauge.VCELL, 2)
    assert msb != lsb and (msb << 8 | lsb) * 78.125e-6 == pytest.approx(reading.voltage_v)
    smbus_word_v = (lsb << 8 | msb) * 78.125e-6  # what read_word_data (little-endian) would give
    assert smbus_word_v != pytest.approx(reading.voltage_v, abs=0.01)
    assert not reading.low
    cell.status_msb = gauge.ALERT_SOC_LOW
    assert gauge_driver.read(2.0).low


def test_max17048_probe_rejects_other_chips(chip: FakeBno055) -> None:
    assert not gauge.Max17048.probe(FakeI2cBus({0x36: chip}))
    assert not gauge.Max17048.probe(FakeI2cBus())  # no battery: the gauge does not answer


# -------------------------------------------------------------------------------------- detection / config


def test_auto_detection_finds_what_is_there(chip: FakeBno055, clock: FakeClock) -> None:
    bus = FakeI2cBus({0x29: chip, 0x36: FakeMax17048()})
    found = open_devices(I2cConfig(), bus_factory=lambda n: bus, sleep=clock.sleep)
    assert found is not None and found.pelvis is not None and found.battery is not None
    assert found.pelvis.address == 0x29  # 0x28 probed first, then the other address


def test_detection_of_nothing_returns_none_and_logs_info(caplog: pytest.LogCaptureFixture) -> None:
    bus = FakeI2cBus()
    with caplog.at_level(logging.INFO, logger="edge.i2c.devices"):
        assert open_devices(I2cConfig(), bus_factory=lambda n: bus) is None
    assert bus.closed
    assert {r.levelno for r in caplog.records} == {logging.INFO}
    assert any("no BNO055 at 0x28, 0x29 on /dev/i2c-1" in r.getMessage() for r in caplog.records)


def test_missing_bus_is_logged_never_raised(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="edge.i2c.devices"):
        assert I2cPoller.from_config(I2cConfig(bus=250)) is None  # the real smbus2 adapter: no /dev/i2c-250
        assert I2cPoller.from_config(I2cConfig(bus=250, enabled="on")) is None
    levels = [(r.levelno, "/dev/i2c-250" in r.getMessage()) for r in caplog.records]
    assert levels == [(logging.INFO, True), (logging.WARNING, True)]


def test_explicit_device_missing_is_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    bus = FakeI2cBus({0x36: FakeMax17048()})
    cfg = I2cConfig(pelvis_imu="bno055", pelvis_address=0x28)
    with caplog.at_level(logging.INFO, logger="edge.i2c.devices"):
        found = open_devices(cfg, bus_factory=lambda n: bus)
    assert found is not None and found.pelvis is None and found.battery is not None
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any("no BNO055 at 0x28 on" in m for m in warnings)


def test_i2c_off_never_opens_the_bus() -> None:
    def factory(number: int) -> FakeI2cBus:
        raise AssertionError("bus opened")

    assert open_devices(I2cConfig(enabled="off"), bus_factory=factory) is None


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("enabled", "yes", "auto"),
        ("bus", -1, "0..255"),
        ("pelvis_address", 0x30, "0x28 or 0x29"),
        ("pelvis_placement", "P9", "P0, P1"),
        ("pelvis_poll_hz", 0.0, "0 < rate"),
        ("heading_tau_s", 0.5, "1..3600"),
        ("heading_min_calib_sys", 4, "0..3"),
        ("battery", "bq27441", "max17048"),
    ],
)
def test_config_validation_names_key_and_expectation(key: str, value: object, expected: str) -> None:
    with pytest.raises(ConfigError, match=rf"config i2c\.{key} = .*expected .*{expected}"):
        dataclasses.replace(I2cConfig(), **{key: value})  # type: ignore[arg-type]


def test_config_section_works_with_the_toml_override_machinery() -> None:
    # edge.config's section merge (what [i2c] in a TOML file / --set i2c.key=value will go through).
    values = {"enabled": "on", "pelvis_address": 0x29, "heading_tau_s": 20}
    cfg = edge_config._apply(I2cConfig(), "i2c", values, "test")
    assert (cfg.enabled, cfg.pelvis_address, cfg.heading_tau_s) == ("on", 0x29, 20.0)
    with pytest.raises(ConfigError, match="i2c.bus"):
        edge_config._apply(I2cConfig(), "i2c", {"bus": "one"}, "test")


# ------------------------------------------------------------------------------------------------ the poller


def _poller(chip: FakeBno055, clock: FakeClock, bus: FakeI2cBus | None = None, **cfg: object) -> I2cPoller:
    bus = bus or FakeI2cBus({0x28: chip, 0x36: FakeMax17048()})
    config = I2cConfig(**cfg)  # type: ignore[arg-type]
    devices = open_devices(config, bus_factory=lambda n: bus, sleep=clock.sleep)
    assert devices is not None
    return I2cPoller(config, devices, clock=clock.now)


def test_poller_reads_on_its_periods(chip: FakeBno055, clock: FakeClock) -> None:
    poller = _poller(chip, clock, pelvis_poll_hz=50.0, battery_poll_s=5.0)
    chip.set_heading(0.3)
    start = clock.now()
    while clock.now() < start + 10.0:
        poller.poll(clock.now())
        clock.advance(0.005)
    readings = poller.drain_pelvis()
    assert 490 <= len(readings) <= 502 and poller.drain_pelvis() == []
    assert all(r.heading_rad == pytest.approx(0.3, abs=1e-3) for r in readings[1:])
    assert np.all(np.diff([r.t_s for r in readings]) > 0)
    battery = poller.latest_battery()
    assert battery is not None and battery.voltage_v == pytest.approx(3.85, abs=1e-4)
    stats = {s.name: s for s in poller.stats()}
    assert stats["battery (MAX17048)"].reads in (2, 3) and all(s.healthy for s in stats.values())


def test_bus_error_mid_read_is_counted_and_retried(chip: FakeBno055, clock: FakeClock,
                                                   caplog: pytest.LogCaptureFixture) -> None:  # fmt: skip
    bus = FakeI2cBus({0x28: chip})
    poller = _poller(chip, clock, bus=bus, pelvis_poll_hz=50.0, error_log_period_s=30.0)
    poller.poll(clock.now())  # init + first read
    bus.fail_next(1, 0x28, errno.EIO)  # the quaternion burst fails
    clock.advance(0.02)
    with caplog.at_level(logging.WARNING, logger="edge.i2c.devices"):
        poller.poll(clock.now())  # must not raise
    (stats,) = poller.stats()
    assert stats.errors == 1 and not stats.healthy and stats.inits == 1
    clock.advance(0.02)
    poller.poll(clock.now())
    (stats,) = poller.stats()
    assert stats.healthy and stats.reads == 2 and stats.inits == 1  # retried on the next period, no re-init
    bus.fail_next(4, 0x28, errno.ETIMEDOUT)  # 3 reads in a row, then the re-initialisation 1 s later
    for _ in range(100):
        clock.advance(0.05)
        poller.poll(clock.now())
    (stats,) = poller.stats()
    assert stats.errors == 5 and stats.inits == 2 and stats.healthy  # 3 in a row -> re-initialised (2nd try)
    assert len(caplog.records) == 1  # 5 errors within 30 s, one log line (rate limited)
    assert len(poller.drain_pelvis()) > 5


def test_a_failing_driver_never_crashes_the_poller(chip: FakeBno055, clock: FakeClock) -> None:
    poller = _poller(chip, clock)
    assert poller.devices.pelvis is not None

    def broken(t_s: float) -> None:
        raise ZeroDivisionError("driver bug")

    poller._links[0][0]._read = broken
    for _ in range(5):
        poller.poll(clock.now())
        clock.advance(1.5)
    assert poller.internal_errors >= 3


def test_unplugged_imu_is_retried_with_backoff(chip: FakeBno055, clock: FakeClock) -> None:
    bus = FakeI2cBus({0x28: chip})
    poller = _poller(chip, clock, bus=bus, retry_s=1.0)
    poller.poll(clock.now())
    bus.detach(0x28)
    attempts_before = bus.transfers
    for _ in range(100):  # 10 s unplugged
        clock.advance(0.1)
        poller.poll(clock.now())
    assert bus.transfers - attempts_before <= 7  # 3 errors, then re-inits 1, 2, 4 s apart (a fixed 1 s retry: 12)
    bus.attach(0x28, chip)
    for _ in range(100):
        clock.advance(0.1)
        poller.poll(clock.now())
    (stats,) = poller.stats()
    assert stats.healthy and stats.inits == 2 and poller.drain_pelvis()[-1].epoch == 2


@pytest.mark.parametrize("poll_hz", [2.0, 50.0])
def test_imu_that_fell_back_to_config_mode_is_reinitialised(chip: FakeBno055, clock: FakeClock,
                                                            poll_hz: float) -> None:  # fmt: skip
    """The chip reset itself (brown-out, watchdog) and answers again in CONFIG mode, reading all zeros. At a
    slow poll its 650 ms of NACKs are fewer than the 3 errors that trigger a re-init; a chip that lost only
    its mode never NACKs. Either way the poller must bring it back, not count "invalid" reads as healthy."""
    bus = FakeI2cBus({0x28: chip})
    poller = _poller(chip, clock, bus=bus, pelvis_poll_hz=poll_hz, retry_s=1.0)
    poller.poll(clock.now())
    assert len(poller.drain_pelvis()) == 1
    if poll_hz < 5.0:
        chip.write(bno.SYS_TRIGGER, [bno.SYS_TRIGGER_RST_SYS])  # a reset: NACKs 650 ms, back in CONFIG mode
    else:
        chip.write(bno.OPR_MODE, [bno.Bno055Mode.CONFIG])  # only the mode lost
    for _ in range(200):  # 10 s
        clock.advance(0.05)
        poller.poll(clock.now())
    (stats,) = poller.stats()
    readings = poller.drain_pelvis()
    assert stats.inits == 2 and stats.healthy and chip.mode is bno.Bno055Mode.NDOF
    assert readings and readings[-1].epoch == 2 and readings[-1].t_s > clock.now() - 1.0


def test_bno055_read_before_init_is_no_reading_not_an_error(chip: FakeBno055, clock: FakeClock) -> None:
    bus = FakeI2cBus({0x28: chip})
    assert _driver(bus, clock).read(clock.now()) is None  # CONFIG mode before init: not "lost its mode"


def test_poller_thread_delivers_and_stops(chip: FakeBno055) -> None:
    chip._clock = time.perf_counter
    bus = FakeI2cBus({0x28: chip})
    config = I2cConfig(pelvis_poll_hz=100.0)
    poller = I2cPoller(config, I2cDevices(bus, bno.Bno055(bus, 0x28), None))
    chip.set_heading(-0.7)
    with poller:
        poller.start()
        deadline = time.perf_counter() + 5.0
        got: list[bno.PelvisImuReading] = []
        while len(got) < 5 and time.perf_counter() < deadline:
            time.sleep(0.02)
            got += poller.drain_pelvis()
    assert len(got) >= 5 and got[-1].heading_rad == pytest.approx(-0.7, abs=1e-3)
    assert bus.closed and poller._thread is None


def test_a_driver_bug_is_logged_again_after_the_log_period(
    chip: FakeBno055, clock: FakeClock, caplog: pytest.LogCaptureFixture
) -> None:
    """Rate limited like bus errors (once per error_log_period_s), not logged only the first time ever."""
    poller = _poller(chip, clock, error_log_period_s=30.0, retry_s=1.0)

    def broken(t_s: float) -> None:
        raise ZeroDivisionError("driver bug")

    poller._links[0][0]._read = broken
    with caplog.at_level(logging.ERROR, logger="edge.i2c.devices"):
        for _ in range(40):  # 60 s of a driver that always raises
            poller.poll(clock.now())
            clock.advance(1.5)
    assert poller.internal_errors >= 20
    assert len([r for r in caplog.records if "unexpected error" in r.getMessage()]) == 2  # at 0 s and ~30 s
