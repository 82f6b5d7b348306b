"""Maxim (Analog Devices) MAX17048 1-cell Li+ fuel gauge driver (the backpack battery), over ``I2cBus``.

Register map (MAX17048/MAX17049 datasheet, Table "Register Summary"), checked against Adafruit's
CircuitPython ``adafruit_max1704x.py`` and several C drivers found by code search: VCELL 0x02 (78.125 uV/LSB
per cell), SOC 0x04 (1/256 %/LSB), MODE 0x06, VERSION 0x08 (0x001X), HIBRT 0x0A, CONFIG 0x0C, CRATE 0x16
(signed, 0.208 %/h per LSB), STATUS 0x1A (alert flags in the high byte).

Registers are 16-bit BIG-endian (MSB at the register address). SMBus "read word" is little-endian, so this
driver reads 2-byte blocks and assembles MSB first. The chip is powered by the cell: with no battery it
does not answer at all (OSError), which auto-detection reports as "absent".
"""

from __future__ import annotations

from dataclasses import dataclass

from edge.errors import SourceError
from edge.i2c.bus import I2cBus

ADDRESS = 0x36  # fixed

VCELL = 0x02
SOC = 0x04
MODE = 0x06
VERSION = 0x08
HIBRT = 0x0A
CONFIG = 0x0C
CRATE = 0x16
STATUS = 0x1A

VCELL_V_PER_LSB = 78.125e-6
SOC_PCT_PER_LSB = 1.0 / 256.0
CRATE_PCT_PER_H_PER_LSB = 0.208
VERSION_MASK, VERSION_FAMILY = 0xFFF0, 0x0010

# STATUS high-byte alert flags.
ALERT_RESET = 0x01  # RI: the chip was (re)powered and is not configured
ALERT_VOLTAGE_HIGH = 0x02
ALERT_VOLTAGE_LOW = 0x04
ALERT_VOLTAGE_RESET = 0x08
ALERT_SOC_LOW = 0x10
ALERT_SOC_CHANGE = 0x20


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """One fuel-gauge sample.

    Attributes:
        t_s: time of the read on the poller's clock, s.
        voltage_v: cell voltage, V.
        soc_pct: state of charge, % (ModelGauge; may read slightly above 100 when full).
        charge_rate_pct_per_h: signed SOC rate, %/h (negative = discharging).
        alerts: STATUS high byte (``ALERT_*`` flags).
    """

    t_s: float
    voltage_v: float
    soc_pct: float
    charge_rate_pct_per_h: float
    alerts: int = 0

    @property
    def low(self) -> bool:
        """The gauge raised its low-voltage or low-SOC alert."""
        return bool(self.alerts & (ALERT_VOLTAGE_LOW | ALERT_SOC_LOW))


class Max17048:
    """Driver for the MAX17048. Calls raise ``OSError`` on bus errors; :meth:`init` raises
    :class:`~edge.errors.SourceError` when VERSION is not a MAX1704x."""

    def __init__(self, bus: I2cBus, address: int = ADDRESS) -> None:
        self.bus = bus
        self.address = address

    def _u16(self, register: int) -> int:
        msb, lsb = self.bus.read_i2c_block_data(self.address, register, 2)
        return msb << 8 | lsb

    def _s16(self, register: int) -> int:
        value = self._u16(register)
        return value - 0x10000 if value & 0x8000 else value

    @staticmethod
    def probe(bus: I2cBus, address: int = ADDRESS) -> bool:
        """True when VERSION reads 0x001X (bus errors, e.g. no battery, -> False)."""
        try:
            return Max17048(bus, address).version() & VERSION_MASK == VERSION_FAMILY
        except OSError:
            return False

    def version(self) -> int:
        return self._u16(VERSION)

    def init(self) -> None:
        """Verify the chip (nothing to configure: the gauge runs from power-up).

        Raises:
            OSError: bus error. SourceError: VERSION is not 0x001X.
        """
        version = self.version()
        if version & VERSION_MASK != VERSION_FAMILY:
            where = f"MAX17048 at 0x{self.address:02x}"
            raise SourceError(f"{where}: VERSION reads 0x{version:04x}, expected 0x001X")

    def read(self, t_s: float) -> BatteryReading:
        """VCELL, SOC, CRATE and STATUS, stamped ``t_s``. Raises OSError on a bus error."""
        status_msb = self.bus.read_i2c_block_data(self.address, STATUS, 1)[0]
        return BatteryReading(
            t_s=t_s,
            voltage_v=self._u16(VCELL) * VCELL_V_PER_LSB,
            soc_pct=self._u16(SOC) * SOC_PCT_PER_LSB,
            charge_rate_pct_per_h=self._s16(CRATE) * CRATE_PCT_PER_H_PER_LSB,
            alerts=status_msb,
        )
