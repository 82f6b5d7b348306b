"""serial:PORT source over a real pty against the bridge simulator: the InsoleSource contract and its health."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from edge.config import EdgeConfig, SerialConfig
from edge.errors import PortNotOpenError, SourceError
from edge.samples import InsoleSample, Side
from edge.sources import InsoleSource, open_source
from edge.sources.serial_source import SerialSource
from firmware_bridge.sim import BridgeSimulator, FaultPlan, TimeWindow, synthetic_samples
from tests.bridge_helpers import read_until_finished as read_samples_until_finished

FAST = SerialConfig(reconnect_period_s=0.1)
SimFactory = Callable[..., BridgeSimulator]


@pytest.fixture
def sim_factory(tmp_path: Path) -> Iterator[Callable[..., BridgeSimulator]]:
    sims: list[BridgeSimulator] = []

    def start(seconds: float, speed: float, faults: FaultPlan | None = None) -> BridgeSimulator:
        sim = BridgeSimulator(
            synthetic_samples(seconds),
            link_path=tmp_path / "bridge",
            speed=speed,
            faults=faults or FaultPlan(),
        )
        sims.append(sim.start())
        sim.wait_ready(5.0)
        return sim

    yield start
    for sim in sims:
        sim.stop()
        assert sim.join(5.0)


def read_until_finished(source: SerialSource, sim: BridgeSimulator, timeout_s: float = 15.0) -> list[InsoleSample]:
    return read_samples_until_finished(source.read, sim, timeout_s)


def test_open_source_serial_url_gives_serial_source_satisfying_protocol() -> None:
    source = open_source("serial:/dev/ttyACM9", EdgeConfig())
    assert isinstance(source, SerialSource) and isinstance(source, InsoleSource)
    assert source.port == "/dev/ttyACM9" and not source.exhausted


def test_serial_source_read_before_open_raises_port_not_open() -> None:
    with pytest.raises(PortNotOpenError, match="/dev/ttyACM9"):
        SerialSource("/dev/ttyACM9", FAST).read(0.0)


def test_serial_source_open_missing_port_raises_source_error() -> None:
    with pytest.raises(SourceError, match="/nonexistent/bridge"):
        SerialSource("/nonexistent/bridge", FAST).open()


def test_serial_source_clean_stream_health_counts_samples(sim_factory: SimFactory) -> None:
    sim = sim_factory(1.0, 10.0)
    with SerialSource(str(sim.link_path), FAST) as source:
        got = read_until_finished(source, sim)
        health = source.health.as_dict()
    source.close()  # a second close is harmless
    assert len(got) == 200
    assert health == {
        "samples": [100, 100],
        "lost": [0, 0],
        "duplicates": [0, 0],
        "rejected": 0,
        "reconnects": 0,
        "implausible": [0, 0],
        "saturated": [0, 0],
        "reboots": 0,
    }


def test_serial_source_faults_fill_health_and_read_never_raises(sim_factory: SimFactory) -> None:
    faults = FaultPlan(drop_p=0.05, duplicate_p=0.05, reorder_p=0.02, corrupt_p=0.001, seed=2)
    sim = sim_factory(3.0, 10.0, faults)
    with SerialSource(str(sim.link_path), FAST) as source:
        got = read_until_finished(source, sim)
        h = source.health
    assert all(s.is_plausible() for s in got)
    assert h.samples == [sum(1 for s in got if s.side is side) for side in Side]
    assert min(h.lost) > 0 and min(h.duplicates) > 0 and h.rejected > 0
    link = source.driver.counters
    assert h.duplicates == [f.duplicates + f.reorders for f in link.feet]


def test_serial_source_reconnects_and_returns_empty_while_port_is_gone(sim_factory: SimFactory) -> None:
    sim = sim_factory(2.5, 1.0, FaultPlan(disconnects=(TimeWindow(0.8, 0.6),)))
    source = SerialSource(str(sim.link_path), FAST)
    source.open()
    empty_reads_while_gone = 0
    got: list[InsoleSample] = []
    deadline = time.monotonic() + 10.0
    while not sim.finished and time.monotonic() < deadline:
        start = time.monotonic()
        batch = source.read(0.05)
        assert time.monotonic() - start < 0.5  # bounded even while reconnecting
        if not Path(str(sim.link_path)).exists():
            empty_reads_while_gone += not batch
        got += batch
    source.close()
    assert empty_reads_while_gone > 0
    assert source.health.reconnects == 1 and min(source.health.lost) >= 50
    assert max(s.t_s for s in got) > 2.0  # data flowed again after the reconnect
