"""Optional I2C devices on the Pi: a BNO055 pelvis IMU (heading drift correction), a MAX17048 battery gauge.

``bus`` is the one smbus2 adapter, ``bno055`` / ``max17048`` the drivers, ``devices`` the ``[i2c]`` config,
auto-detection and the poller, ``fake_bus`` the software twin for tests and simulation. The heading fusion
that consumes the pelvis readings is :mod:`edge.heading_fusion`.
"""

from __future__ import annotations

from edge.i2c.bno055 import PelvisImuReading
from edge.i2c.devices import I2cConfig, I2cDeviceStats, I2cPoller, open_devices
from edge.i2c.max17048 import BatteryReading

__all__ = ["BatteryReading", "I2cConfig", "I2cDeviceStats", "I2cPoller", "PelvisImuReading", "open_devices"]
