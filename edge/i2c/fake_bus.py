"""Software twin of an I2C bus with a BNO055 and a MAX17048 on it (tests, simulation; no hardware).

:class:`FakeI2cBus` implements :class:`edge.i2c.bus.I2cBus` over register-map device models keyed by 7-bit
address, with the kernel's failure modes: an address with no device raises ``OSError(121, Remote I/O error)``
(what i2c-bcm2835 returns for a NACK), :meth:`FakeI2cBus.fail_next` injects bus errors mid-transfer.

Device models hold injectable physical state (orientation, gyro, calibration, battery voltage, ...) and
encode it into their registers on each read, one snapshot per transaction (the BNO055 shadows multi-byte
data registers during a burst read, datasheet §4.2.1 "data shadowing"). Timing comes from an injected clock
(:class:`FakeClock` makes it virtual), so mode-switch delays are checked without sleeping.
"""

from __future__ import annotations

import errno
import math
import os
import struct
import time
from collections.abc import Callable, Mapping
from typing import Protocol

import numpy as np

from edge.i2c import bno055 as reg
from edge.i2c import max17048 as gauge
from edge.i2c.bus import BLOCK_MAX_BYTES


def _nack() -> OSError:
    return OSError(errno.EREMOTEIO, os.strerror(errno.EREMOTEIO))


class FakeClock:
    """A virtual monotonic clock, s; ``sleep`` advances it instead of waiting."""

    def __init__(self, start_s: float = 0.0) -> None:
        self.t_s = start_s

    def now(self) -> float:
        return self.t_s

    def sleep(self, dt_s: float) -> None:
        self.t_s += max(0.0, dt_s)

    advance = sleep


class FakeDevice(Protocol):
    """A register-map device model: whole transfers, so a burst read is one consistent snapshot."""

    def read(self, register: int, length: int) -> list[int]: ...

    def write(self, register: int, data: list[int]) -> None: ...


class FakeI2cBus:
    """In-process :class:`~edge.i2c.bus.I2cBus`; ``writes`` logs accepted writes (address, register, data)."""

    def __init__(self, devices: Mapping[int, FakeDevice] | None = None) -> None:
        self.devices: dict[int, FakeDevice] = dict(devices or {})
        self.writes: list[tuple[int, int, tuple[int, ...]]] = []
        self.transfers = 0
        self.closed = False
        self._faults: list[tuple[int | None, int]] = []  # (address or None = any, errno), consumed in order

    def attach(self, address: int, device: FakeDevice) -> None:
        self.devices[address] = device

    def detach(self, address: int) -> None:
        """Unplug: the address NACKs from now on."""
        self.devices.pop(address, None)

    def fail_next(self, count: int = 1, address: int | None = None, error: int = errno.EIO) -> None:
        """The next ``count`` transfers (to ``address``, or any) raise ``OSError(error)``."""
        self._faults.extend([(address, error)] * count)

    def _device(self, address: int) -> FakeDevice:
        if self.closed:
            raise OSError(errno.EBADF, os.strerror(errno.EBADF))
        self.transfers += 1
        for k, (fault_addr, code) in enumerate(self._faults):
            if fault_addr is None or fault_addr == address:
                del self._faults[k]
                raise OSError(code, os.strerror(code))
        device = self.devices.get(address)
        if device is None:
            raise _nack()
        return device

    def read_byte_data(self, i2c_addr: int, register: int) -> int:
        return self._device(i2c_addr).read(register, 1)[0]

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None:
        self.write_i2c_block_data(i2c_addr, register, [value])

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]:
        if not 0 < length <= BLOCK_MAX_BYTES:
            raise ValueError(f"block length {length} outside 1..{BLOCK_MAX_BYTES}")  # as smbus2
        return self._device(i2c_addr).read(register, length)

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: list[int]) -> None:
        if not 0 < len(data) <= BLOCK_MAX_BYTES or not all(0 <= b <= 255 for b in data):
            raise ValueError(f"block write of {len(data)} bytes: expected 1..{BLOCK_MAX_BYTES} bytes 0..255")
        self._device(i2c_addr).write(register, list(data))
        self.writes.append((i2c_addr, register, tuple(data)))

    def close(self) -> None:
        self.closed = True


# ----------------------------------------------------------------------------------------------- BNO055 model

# Page-0 registers only writable in CONFIG mode (datasheet §3.3.1: "the only mode in which all the writable
# register map entries can be changed", exceptions INT/INT_MSK and OPR_MODE; PAGE_ID works in every mode).
_CONFIG_ONLY = {reg.UNIT_SEL, reg.PWR_MODE, reg.AXIS_MAP_CONFIG, reg.AXIS_MAP_SIGN, 0x40}
_RESET_TIME_S = 0.65  # power-on-reset time after SYS_TRIGGER.RST_SYS, datasheet Table 0-2 (typ.)


QUA_END = reg.QUA_DATA + 8


def _le16(values: list[float] | np.ndarray) -> bytes:
    """Signed 16-bit little-endian (LSB register first, as the BNO055 lays out its data), saturated."""
    ints = [-32768 if v <= -32768 else 32767 if v >= 32767 else round(v) for v in map(float, values)]
    return struct.pack(f"<{len(ints)}h", *ints)


class FakeBno055:
    """Register model of a BNO055 (page 0 data/status/config, page 1 as plain storage).

    Injectable state (set the attributes, or :meth:`set_heading`):
        quat_wxyz: (4,) unit quaternion (w, x, y, z), sensor (after axis remap) -> fusion frame, Z up.
        gyro_rad_s: (3,) angular rate, rad/s, sensor frame.
        calib: (sys, gyro, acc, mag) calibration levels 0..3.
        sys_err: SYS_ERR code (0 = none); a nonzero code also sets SYS_STATUS to 1 (system error).

    Behaviour: OPR_MODE switches take 7 ms from CONFIG and 19 ms into CONFIG (datasheet Table 3-6); while
    switching and in CONFIG mode the data registers read 0 and config-only writes are ignored (logged in
    ``ignored_writes``). SYS_TRIGGER bit 5 resets the chip: it NACKs for 650 ms, then comes back in CONFIG
    mode with reset values. The fake does not apply AXIS_MAP_* to its state (state is already remapped).
    UNIT_SEL resets to 0x80 here (orientation bit set), different from what the driver writes, so tests see
    that the driver sets it.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self.quat_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self.gyro_rad_s = np.zeros(3)
        self.calib: tuple[int, int, int, int] = (3, 3, 3, 3)
        self.sys_err = 0
        self.mode_log: list[tuple[float, int]] = []  # (time, OPR_MODE value written)
        self.ignored_writes: list[tuple[int, int, int]] = []  # (page, register, value)
        self.resets = 0
        self._reset_registers()
        self._busy_until_s = -math.inf

    def _reset_registers(self) -> None:
        self.page = 0
        self.regs = [bytearray(128), bytearray(128)]
        p0 = self.regs[0]
        p0[reg.CHIP_ID] = reg.CHIP_ID_VALUE
        p0[0x01], p0[0x02], p0[0x03] = 0xFB, 0x32, 0x0F  # accelerometer, magnetometer, gyroscope IDs
        p0[0x04], p0[0x05], p0[0x06] = 0x11, 0x03, 0x15  # SW revision 0x0311, bootloader
        p0[reg.UNIT_SEL] = 0x80
        p0[reg.AXIS_MAP_CONFIG], p0[reg.AXIS_MAP_SIGN] = 0x24, 0x00  # placement P1
        self._mode = reg.Bno055Mode.CONFIG
        self._target = reg.Bno055Mode.CONFIG
        self._ready_at_s = -math.inf

    def set_heading(self, heading_rad: float, pitch_rad: float = 0.0, roll_rad: float = 0.0) -> None:
        """Orientation from Z-Y-X angles: heading counter-clockwise about Z up (right-handed), radians."""
        cy, sy = math.cos(heading_rad / 2), math.sin(heading_rad / 2)
        cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
        cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
        self.quat_wxyz = np.array([
            cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
        ])  # fmt: skip

    @property
    def mode(self) -> reg.Bno055Mode | None:
        """The operating mode in effect, None while a switch is in progress."""
        if self._clock() < self._ready_at_s:
            return None
        self._mode = self._target
        return self._mode

    def _check_awake(self) -> None:
        if self._clock() < self._busy_until_s:
            raise _nack()

    def read(self, register: int, length: int) -> list[int]:
        self._check_awake()
        end = register + length
        if self.page == 1:
            mem = self.regs[1]
        else:
            mem = self._page0_snapshot(with_data=register < QUA_END and end > reg.GYR_DATA)
        return [mem[r] if r < 128 else 0 for r in range(register, end)]

    def _page0_snapshot(self, with_data: bool) -> bytearray:
        mem = bytearray(self.regs[0])
        mode = self.mode
        mem[reg.PAGE_ID] = self.page
        mem[reg.OPR_MODE] = int(mode if mode is not None else self._mode)
        sys_c, gyr_c, acc_c, mag_c = self.calib
        mem[reg.CALIB_STAT] = (sys_c & 3) << 6 | (gyr_c & 3) << 4 | (acc_c & 3) << 2 | (mag_c & 3)
        mem[reg.SYS_ERR] = self.sys_err
        fusion = mode is not None and mode >= reg.Bno055Mode.IMU
        if self.sys_err:
            mem[reg.SYS_STATUS] = 1
        elif mode is None or mode == reg.Bno055Mode.CONFIG:
            mem[reg.SYS_STATUS] = 0
        else:
            mem[reg.SYS_STATUS] = 5 if fusion else 6
        if fusion and with_data:
            mem[reg.GYR_DATA : reg.GYR_DATA + 6] = self._gyro_bytes(mem[reg.UNIT_SEL])
            mem[reg.EUL_DATA : reg.EUL_DATA + 6] = self._euler_bytes(mem[reg.UNIT_SEL])
            mem[reg.QUA_DATA : QUA_END] = _le16(np.asarray(self.quat_wxyz) * reg.QUAT_LSB_PER_UNIT)
        return mem

    def _gyro_bytes(self, unit_sel: int) -> bytes:
        per_rad_s = 900.0 if unit_sel & reg.UNIT_GYRO_RPS else reg.GYRO_LSB_PER_DPS * 180.0 / math.pi
        return _le16(np.asarray(self.gyro_rad_s) * per_rad_s)

    def _euler_bytes(self, unit_sel: int) -> bytes:
        """Heading (clockwise, 0..360 deg: the compass sense, datasheet Table 3-13), roll, pitch."""
        w, x, y, z = (float(v) for v in self.quat_wxyz)
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        heading = (-yaw) % (2 * math.pi)
        scale = 900.0 if unit_sel & reg.UNIT_EULER_RAD else reg.EULER_LSB_PER_DEG * 180.0 / math.pi
        return _le16([heading * scale, roll * scale, pitch * scale])

    def write(self, register: int, data: list[int]) -> None:
        self._check_awake()
        for k, value in enumerate(data):
            self._write_byte(register + k, value)

    def _write_byte(self, register: int, value: int) -> None:
        now = self._clock()
        if register == reg.PAGE_ID:
            self.page = value & 0x01
        elif self.page == 1:
            if self.mode == reg.Bno055Mode.CONFIG:
                self.regs[1][register & 0x7F] = value
            else:
                self.ignored_writes.append((1, register, value))
        elif register == reg.OPR_MODE:
            current = self.mode
            target = reg.Bno055Mode(value & 0x0F)
            self.mode_log.append((now, int(target)))
            if current != target:
                to_config = target == reg.Bno055Mode.CONFIG
                delay = reg.SWITCH_TO_CONFIG_S if to_config else reg.SWITCH_FROM_CONFIG_S
                if current is not None:
                    self._mode = current  # (a switch requested mid-switch starts from the old target)
                self._target, self._ready_at_s = target, now + delay
        elif register == reg.SYS_TRIGGER and value & reg.SYS_TRIGGER_RST_SYS:
            self.resets += 1
            self.sys_err = 0  # a system reset clears the error state
            self._reset_registers()
            self._busy_until_s = now + _RESET_TIME_S
        elif register in _CONFIG_ONLY and self.mode == reg.Bno055Mode.CONFIG:
            self.regs[0][register] = value
        elif register == reg.SYS_TRIGGER:
            self.regs[0][register] = value & 0xC1  # CLK_SEL / RST_INT / SELF_TEST bits are plain storage here
        else:
            self.ignored_writes.append((0, register, value))


# --------------------------------------------------------------------------------------------- MAX17048 model


class FakeMax17048:
    """Register model of a MAX17048: 16-bit big-endian registers in a byte map (reg = MSB, reg + 1 = LSB).

    Injectable state: ``voltage_v`` (cell, V), ``soc_pct`` (%), ``crate_pct_per_h`` (signed, %/h),
    ``status_msb`` (STATUS alert flags). VERSION reads 0x0012 (the 0x001X family Adafruit's driver
    accepts). Read-only registers ignore writes.
    """

    VERSION_VALUE = 0x0012

    def __init__(self, voltage_v: float = 3.85, soc_pct: float = 72.5, crate_pct_per_h: float = -8.0) -> None:
        self.voltage_v = voltage_v
        self.soc_pct = soc_pct
        self.crate_pct_per_h = crate_pct_per_h
        self.status_msb = 0x00
        self.mem = bytearray(256)
        self.mem[gauge.CONFIG : gauge.CONFIG + 2] = b"\x97\x1c"  # reset value of CONFIG
        self.mem[0x18:0x1A] = b"\x96\x00"  # VRESET / ID

    def _snapshot(self) -> bytes:
        mem = bytearray(self.mem)
        vcell = max(0, min(0xFFFF, round(self.voltage_v / gauge.VCELL_V_PER_LSB)))
        soc = max(0, min(0xFFFF, round(self.soc_pct * 256.0)))
        crate = max(-32768, min(32767, round(self.crate_pct_per_h / gauge.CRATE_PCT_PER_H_PER_LSB)))
        mem[gauge.VCELL : gauge.VCELL + 2] = struct.pack(">H", vcell)
        mem[gauge.SOC : gauge.SOC + 2] = struct.pack(">H", soc)
        mem[gauge.VERSION : gauge.VERSION + 2] = struct.pack(">H", self.VERSION_VALUE)
        mem[gauge.CRATE : gauge.CRATE + 2] = struct.pack(">h", crate)
        mem[gauge.STATUS] = self.status_msb
        return bytes(mem)

    def read(self, register: int, length: int) -> list[int]:
        mem = self._snapshot()
        return [mem[(register + k) & 0xFF] for k in range(length)]

    def write(self, register: int, data: list[int]) -> None:
        read_only = {gauge.VCELL, gauge.VCELL + 1, gauge.SOC, gauge.SOC + 1, gauge.VERSION, gauge.VERSION + 1,
                     gauge.CRATE, gauge.CRATE + 1}  # fmt: skip
        for k, value in enumerate(data):
            r = (register + k) & 0xFF
            if r == gauge.STATUS:
                self.status_msb &= value  # alert flags clear by writing 0
            elif r not in read_only:
                self.mem[r] = value
