"""Test helper shared by the bridge, host-driver and serial-source tests."""

from __future__ import annotations

import time
from collections.abc import Callable

from edge.samples import InsoleSample
from firmware_bridge.sim import BridgeSimulator


def read_until_finished(
    read: Callable[[float], list[InsoleSample]], sim: BridgeSimulator, timeout_s: float = 15.0
) -> list[InsoleSample]:
    """Call ``read(0.05)`` until the simulator has finished and the link went quiet (bounded by timeout_s)."""
    out: list[InsoleSample] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = read(0.05)
        out += got
        if sim.finished and not got:
            return out
    raise AssertionError(f"simulator not finished within {timeout_s} s")
