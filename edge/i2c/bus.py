"""The narrow I2C bus interface, and the one smbus2 adapter (STYLE R8: only this module imports ``smbus2``).

Drivers (``edge.i2c.bno055``, ``edge.i2c.max17048``) talk to an :class:`I2cBus`: exactly the four smbus2
calls they use. ``smbus2.SMBus`` satisfies it structurally; ``edge.i2c.fake_bus.FakeI2cBus`` is the software
twin used by the tests and the heading-drift simulation.

Errors are the kernel's: a device that does not acknowledge raises ``OSError`` (errno 121 EREMOTEIO on the
Raspberry Pi's i2c-bcm2835, 6 ENXIO on some other adapters), a bus fault ``OSError`` (5 EIO / 110 ETIMEDOUT).
Drivers let them propagate; the poller (``edge.i2c.devices``) counts them and retries.
"""

from __future__ import annotations

from typing import Protocol

import smbus2

from edge.errors import SourceError

# smbus2 refuses block transfers longer than this (SMBus 2.0 I2C_SMBUS_BLOCK_MAX).
BLOCK_MAX_BYTES = 32


class I2cBus(Protocol):
    """What the drivers need from a bus. Addresses are 7-bit; registers and values are 0..255."""

    def read_byte_data(self, i2c_addr: int, register: int) -> int:
        """One register byte."""
        ...

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None:
        """Write one register byte."""
        ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]:
        """``length`` (<= 32) bytes from ``register`` on (the device auto-increments the address)."""
        ...

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: list[int]) -> None:
        """Write ``data`` (<= 32 bytes) from ``register`` on."""
        ...

    def close(self) -> None:
        """Release the bus (file descriptor)."""
        ...


def device_path(number: int) -> str:
    """The Linux character device of I2C bus ``number``."""
    return f"/dev/i2c-{number}"


def open_bus(number: int) -> I2cBus:
    """Open ``/dev/i2c-<number>`` through smbus2.

    Raises:
        SourceError: the device node is missing (I2C not enabled), access is denied (user not in the ``i2c``
            group), or another OS error; the message names the path and the fix.
    """
    path = device_path(number)
    try:
        return smbus2.SMBus(number)
    except FileNotFoundError as e:
        raise SourceError(
            f"I2C bus {path} does not exist (enable I2C: raspi-config, or dtparam=i2c_arm=on in config.txt)"
        ) from e
    except PermissionError as e:
        raise SourceError(f"permission denied on I2C bus {path} (add the user to the 'i2c' group)") from e
    except OSError as e:
        raise SourceError(f"cannot open I2C bus {path}: {e.strerror or e}") from e
