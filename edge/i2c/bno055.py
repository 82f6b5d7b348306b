"""Bosch BNO055 9-axis fusion IMU driver (the pelvis IMU), over :class:`edge.i2c.bus.I2cBus`.

Register map and scales are the datasheet's (BST-BNO055-DS000, §4.2 register map, §3.6.5 output units);
checked here against Bosch Sensortec's own C driver header ``bno055.h`` (UNIT_SEL bit positions, GYRO_DIV_DPS
= EULER_DIV_DEG = 16, DEFAULT_AXIS 0x24) and Adafruit_CircuitPython_BNO055 ``adafruit_bno055.py`` (register
addresses, quaternion 1/2^14, gyro 0.0010908 rad/s per LSB = 1/16 dps, Euler 1/16 deg, calibration bit
layout, "Datasheet table 3.6" mode-switch waits). Placement P0..P7 remap values: datasheet Table 3-11/3-12
(same values in Adafruit's Arduino driver and several others).

Conventions (STYLE R2): quaternions (w, x, y, z) as the chip reports them (sensor frame after axis remap ->
the chip's fusion frame, Z up). ``heading_rad`` is the yaw of the sensor X axis about Z up, counter-clockwise
positive (right-handed), from the quaternion. The chip's own Euler heading register runs the other way
(clockwise, 0..360 deg, datasheet Table 3-13 "turning clockwise increases values"); the quaternion-vs-Euler
sign difference is the one reported in bdholt1/ros2_bno055_sensor issue #3.

Raspberry Pi note: the BNO055 stretches the I2C clock, which the Pi's hardware controller handles badly
(Adafruit's BNO055 guide, "I2C problems"); errors then show as OSError and are retried by the poller. A slower
bus (``dtparam=i2c_arm_baudrate=50000``) or a software bus (``dtoverlay=i2c-gpio``) avoids most of them.
"""

from __future__ import annotations

import enum
import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from edge.errors import SourceError
from edge.i2c.bus import I2cBus

ADDRESSES = (0x28, 0x29)  # COM3 (ADR pin) low / high

# Page 0 registers (datasheet Table 4-2).
CHIP_ID = 0x00
CHIP_ID_VALUE = 0xA0
PAGE_ID = 0x07
GYR_DATA = 0x14  # X/Y/Z, LSB first, 6 bytes
EUL_DATA = 0x1A  # heading, roll, pitch, LSB first, 6 bytes
QUA_DATA = 0x20  # w, x, y, z, LSB first, 8 bytes
CALIB_STAT = 0x35  # sys<7:6> gyr<5:4> acc<3:2> mag<1:0>, each 0..3
SYS_STATUS = 0x39  # 0 idle, 1 system error, 2-4 initialising / self test, 5 fusion running, 6 no fusion
SYS_ERR = 0x3A
UNIT_SEL = 0x3B
OPR_MODE = 0x3D
PWR_MODE = 0x3E
SYS_TRIGGER = 0x3F
AXIS_MAP_CONFIG = 0x41
AXIS_MAP_SIGN = 0x42

PWR_MODE_NORMAL = 0x00
SYS_TRIGGER_RST_SYS = 0x20
SYS_STATUS_ERROR = 1
# UNIT_SEL bits (bno055.h *_UNIT__POS): 0 acc mg, 1 gyro rad/s, 2 Euler rad, 4 temp F, 7 Android orientation.
UNIT_GYRO_RPS = 0x02
UNIT_EULER_RAD = 0x04
UNIT_SEL_VALUE = 0x00  # m/s^2, deg/s, degrees, Celsius, Windows orientation: the scales below assume it

# Output scales (datasheet §3.6.5): LSB per unit.
QUAT_LSB_PER_UNIT = float(1 << 14)
GYRO_LSB_PER_DPS = 16.0
EULER_LSB_PER_DEG = 16.0

# Mode switching times (datasheet Table 3-6): any mode -> CONFIG 19 ms, CONFIG -> any mode 7 ms.
SWITCH_TO_CONFIG_S = 0.019
SWITCH_FROM_CONFIG_S = 0.007
_WAIT_MARGIN_S = 0.003  # waited on top of the datasheet's times
_RESET_WAIT_S = 0.65  # power-on reset (SYS_TRIGGER.RST_SYS), then poll CHIP_ID
_RESET_TIMEOUT_S = 1.5

# Axis placement -> (AXIS_MAP_CONFIG, AXIS_MAP_SIGN), datasheet Table 3-11/3-12; P1 is the reset default.
PLACEMENTS: dict[str, tuple[int, int]] = {
    "P0": (0x21, 0x04), "P1": (0x24, 0x00), "P2": (0x24, 0x06), "P3": (0x21, 0x02),
    "P4": (0x24, 0x03), "P5": (0x21, 0x01), "P6": (0x21, 0x07), "P7": (0x24, 0x05),
}  # fmt: skip

_QUAT_NORM_TOLERANCE = 0.05  # |q| off 1 by more: fusion not running (CONFIG / switching reads zeros)


class Bno055Mode(enum.IntEnum):
    """OPR_MODE values (datasheet Table 3-5). The driver uses IMU (gyro + acc: relative heading) or NDOF
    (+ magnetometer: absolute heading, disturbed by nearby iron)."""

    CONFIG = 0x00
    ACCONLY = 0x01
    MAGONLY = 0x02
    GYRONLY = 0x03
    ACCMAG = 0x04
    ACCGYRO = 0x05
    MAGGYRO = 0x06
    AMG = 0x07
    IMU = 0x08
    COMPASS = 0x09
    M4G = 0x0A
    NDOF_FMC_OFF = 0x0B
    NDOF = 0x0C


@dataclass(frozen=True, slots=True)
class PelvisImuReading:
    """One fused orientation sample of the pelvis IMU.

    Attributes:
        t_s: time of the read on the poller's clock (``time.perf_counter`` by default), s. NOT device time.
        quat_wxyz: (4,) float64 unit quaternion (w, x, y, z), sensor -> the chip's fusion frame (Z up).
        heading_rad: yaw of the sensor X axis about Z up, counter-clockwise, rad, in (-pi, pi].
        gyro_rad_s: (3,) float64 angular rate, rad/s, sensor frame.
        calib_sys, calib_gyro, calib_acc, calib_mag: CALIB_STAT levels 0 (uncalibrated) .. 3 (fully).
        epoch: how many times the driver (re)initialised the chip; headings of different epochs are not
            comparable in IMU mode (the chip restarts its heading at 0).
    """

    t_s: float
    quat_wxyz: np.ndarray
    heading_rad: float
    gyro_rad_s: np.ndarray
    calib_sys: int
    calib_gyro: int
    calib_acc: int
    calib_mag: int
    epoch: int = 0


def heading_from_quat(quat_wxyz: np.ndarray) -> float:
    """Yaw (Z-Y-X) of a (w, x, y, z) quaternion: the sensor X axis' direction about Z up, CCW, rad."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Bno055:
    """Driver for one BNO055. Calls raise ``OSError`` on bus errors (the caller retries) and
    :class:`~edge.errors.SourceError` (also an OSError) when the chip is not a BNO055 or ignores its setup.

    Args:
        bus: the I2C bus.
        address: 0x28 or 0x29.
        mode: fusion mode to run, ``Bno055Mode.NDOF`` (absolute heading) or ``Bno055Mode.IMU`` (relative).
        placement: chip mounting "P0".."P7" (datasheet §3.4), so that the remapped Z axis points up.
        sleep: waits for mode switches and reset (``time.sleep``; tests pass a virtual clock's sleep).
    """

    def __init__(
        self,
        bus: I2cBus,
        address: int = ADDRESSES[0],
        mode: Bno055Mode = Bno055Mode.NDOF,
        placement: str = "P1",
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if placement not in PLACEMENTS:
            raise ValueError(f"BNO055 placement {placement!r}: expected one of {', '.join(PLACEMENTS)}")
        if mode < Bno055Mode.IMU:
            raise ValueError(f"BNO055 mode {mode!r}: expected a fusion mode (IMU .. NDOF)")
        self.bus = bus
        self.address = address
        self.mode = mode
        self.placement = placement
        self._sleep = sleep
        self.epoch = 0

    @staticmethod
    def probe(bus: I2cBus, address: int) -> bool:
        """True when a device at ``address`` answers with the BNO055 chip ID (bus errors -> False)."""
        try:
            return bus.read_byte_data(address, CHIP_ID) == CHIP_ID_VALUE
        except OSError:
            return False

    def _where(self) -> str:
        return f"BNO055 at 0x{self.address:02x}"

    def init(self) -> None:
        """Verify the chip, configure units and axis placement in CONFIG mode, start the fusion mode.

        Raises:
            OSError: bus error. SourceError: wrong chip ID, or the configuration did not read back (writes
                outside CONFIG mode are ignored by the chip).
        """
        chip = self.bus.read_byte_data(self.address, CHIP_ID)
        if chip != CHIP_ID_VALUE:
            raise SourceError(f"{self._where()}: CHIP_ID reads 0x{chip:02x}, expected 0x{CHIP_ID_VALUE:02x}")
        self.bus.write_byte_data(self.address, PAGE_ID, 0x00)
        if self.bus.read_byte_data(self.address, SYS_STATUS) == SYS_STATUS_ERROR:
            self.reset()
        self.set_mode(Bno055Mode.CONFIG)
        axis_map, axis_sign = PLACEMENTS[self.placement]
        for register, value in ((PWR_MODE, PWR_MODE_NORMAL), (UNIT_SEL, UNIT_SEL_VALUE),
                                (AXIS_MAP_CONFIG, axis_map), (AXIS_MAP_SIGN, axis_sign)):  # fmt: skip
            self.bus.write_byte_data(self.address, register, value)
        got = (self.bus.read_byte_data(self.address, UNIT_SEL),
               *self.bus.read_i2c_block_data(self.address, AXIS_MAP_CONFIG, 2))  # fmt: skip
        if got != (UNIT_SEL_VALUE, axis_map, axis_sign):
            read = "/".join(f"0x{v:02x}" for v in got)
            wrote = f"0x{UNIT_SEL_VALUE:02x}/0x{axis_map:02x}/0x{axis_sign:02x}"
            raise SourceError(
                f"{self._where()} ignored its configuration: "
                f"UNIT_SEL/AXIS_MAP_CONFIG/AXIS_MAP_SIGN read {read}, wrote {wrote}"
            )
        self.set_mode(self.mode)
        self.epoch += 1

    def set_mode(self, mode: Bno055Mode) -> None:
        """Write OPR_MODE and wait the datasheet's switching time (19 ms into CONFIG, 7 ms out of it).

        Other modes are entered through CONFIG (Adafruit's driver found the direct switch unreliable).
        """
        self.bus.write_byte_data(self.address, OPR_MODE, Bno055Mode.CONFIG)
        self._sleep(SWITCH_TO_CONFIG_S + _WAIT_MARGIN_S)
        if mode != Bno055Mode.CONFIG:
            self.bus.write_byte_data(self.address, OPR_MODE, int(mode))
            self._sleep(SWITCH_FROM_CONFIG_S + _WAIT_MARGIN_S)

    def reset(self) -> None:
        """System reset (SYS_TRIGGER.RST_SYS), then wait until CHIP_ID answers again (<= 1.5 s)."""
        try:
            self.bus.write_byte_data(self.address, SYS_TRIGGER, SYS_TRIGGER_RST_SYS)
        except OSError:
            pass  # the chip may NACK the very write that resets it
        self._sleep(_RESET_WAIT_S)
        waited = _RESET_WAIT_S
        while not self.probe(self.bus, self.address):
            if waited >= _RESET_TIMEOUT_S:
                raise SourceError(f"{self._where()}: no answer {_RESET_TIMEOUT_S} s after reset")
            self._sleep(0.05)
            waited += 0.05
        self.bus.write_byte_data(self.address, PAGE_ID, 0x00)

    def system_status(self) -> tuple[int, int]:
        """(SYS_STATUS, SYS_ERR): 5 = fusion running; 1 = system error, then SYS_ERR says which."""
        status, error = self.bus.read_i2c_block_data(self.address, SYS_STATUS, 2)
        return status, error

    def read(self, t_s: float) -> PelvisImuReading | None:
        """Gyro + quaternion (one 20-byte burst from GYR_DATA) and CALIB_STAT.

        Returns:
            The reading stamped ``t_s``, or None when the quaternion is not unit (fusion not running: CONFIG
            mode, a mode switch, or a reset in progress read all zeros).
        Raises:
            OSError: bus error. SourceError: after :meth:`init`, the chip is no longer in its fusion mode (it
                reset itself, or lost its mode): the poller re-initialises it after 3 in a row.
        """
        raw = bytes(self.bus.read_i2c_block_data(self.address, GYR_DATA, QUA_DATA + 8 - GYR_DATA))
        calib = self.bus.read_byte_data(self.address, CALIB_STAT)
        # Plain floats, numpy only for the result: ~3x cheaper on the Pi than numpy on 4-vectors.
        w, x, y, z = (v / QUAT_LSB_PER_UNIT for v in struct.unpack_from("<4h", raw, QUA_DATA - GYR_DATA))
        q_norm = math.sqrt(w * w + x * x + y * y + z * z)
        if abs(q_norm - 1.0) > _QUAT_NORM_TOLERANCE:
            mode = self.bus.read_byte_data(self.address, OPR_MODE) & 0x0F if self.epoch > 0 else self.mode
            if mode != self.mode:
                raise SourceError(f"{self._where()}: OPR_MODE reads 0x{mode:02x}, not {self.mode.name} (reset?)")
            return None
        quat = np.array([w, x, y, z]) / q_norm
        rad_s_per_lsb = math.pi / 180.0 / GYRO_LSB_PER_DPS
        gyro = np.array(struct.unpack_from("<3h", raw, 0), dtype=np.float64) * rad_s_per_lsb
        return PelvisImuReading(
            t_s=t_s,
            quat_wxyz=quat,
            heading_rad=heading_from_quat(quat),
            gyro_rad_s=gyro,
            calib_sys=calib >> 6 & 3,
            calib_gyro=calib >> 4 & 3,
            calib_acc=calib >> 2 & 3,
            calib_mag=calib & 3,
            epoch=self.epoch,
        )

    def read_euler_deg(self) -> np.ndarray:
        """(3,) float64 the chip's Euler registers: heading (clockwise, 0..360), roll, pitch, degrees."""
        raw = bytes(self.bus.read_i2c_block_data(self.address, EUL_DATA, 6))
        return np.array(struct.unpack("<3h", raw), dtype=np.float64) / EULER_LSB_PER_DEG
