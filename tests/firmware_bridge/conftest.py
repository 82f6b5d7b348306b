"""Fixtures for the bridge tests: a simulator on a real pty, always stopped and joined (bounded waits)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from firmware_bridge.sim import BridgeSimulator


@pytest.fixture
def start_sim(tmp_path: Path) -> Iterator[Callable[..., BridgeSimulator]]:
    """``start_sim(samples, **kwargs)`` runs a BridgeSimulator linked at tmp_path/'bridge' in a thread."""
    sims: list[BridgeSimulator] = []

    def start(samples: Any, **kwargs: Any) -> BridgeSimulator:
        kwargs.setdefault("link_path", tmp_path / "bridge")
        sim = BridgeSimulator(samples, **kwargs).start()
        sims.append(sim)
        sim.wait_ready(5.0)
        return sim

    yield start
    for sim in sims:
        sim.stop()
        assert sim.join(5.0), "simulator thread did not stop"
        assert sim.error is None, f"simulator failed: {sim.error!r}"
