"""bridge-sim: fault parsing, injectable streams, rate configuration, and the console script over a pty."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Self

import pytest

from edge.config import SerialConfig
from edge.samples import IngestHealth, InsoleSample, Side
from firmware_bridge.host_driver import BridgeDriver
from firmware_bridge.sim import (
    BridgeIdentity,
    BridgeSimulator,
    ClockJump,
    FaultPlan,
    TimeWindow,
    fault_plan,
    iter_source,
    synthetic_samples,
)
from tests.bridge_helpers import read_until_finished

StartSim = Callable[..., BridgeSimulator]
SIM_CMD = [sys.executable, "-c", "import sys; from firmware_bridge.sim import main; sys.exit(main())"]


def drain(driver: BridgeDriver, sim: BridgeSimulator, timeout_s: float = 15.0) -> list[InsoleSample]:
    return read_until_finished(driver.poll, sim, timeout_s)


@pytest.mark.parametrize("text", ["1", "a:1", "1:0", "-1:2", "1:inf", ""])
def test_time_window_parse_bad_text_raises_naming_it(text: str) -> None:
    with pytest.raises(ValueError, match="expected AT_S:DUR_S"):
        TimeWindow.parse(text)


def test_time_window_parse_and_contains() -> None:
    w = TimeWindow.parse("2.5:1")
    assert (w.at_s, w.dur_s) == (2.5, 1.0) and w.contains(2.5) and w.contains(3.49) and not w.contains(3.5)


@pytest.mark.parametrize("text", ["1", "a:1", "1:0", "-1:2", "1:inf", "1:3000", ""])
def test_clock_jump_parse_bad_text_raises_naming_it(text: str) -> None:
    with pytest.raises(ValueError, match="expected AT_S:JUMP_S"):
        ClockJump.parse(text)


def test_cli_fault_flags_build_the_fault_plan() -> None:
    plan = fault_plan(["--reboot", "2:0.5", "--clock-jump", "3:-10", "--clock-jump", "4:10", "--bad-values", "0.1",
                       "--disconnect", "1:1", "--silent-foot", "r", "5:2", "--drop", "0.2", "--seed", "9"])  # fmt: skip
    assert plan == FaultPlan(drop_p=0.2, disconnects=(TimeWindow(1, 1),), silent=((Side.RIGHT, TimeWindow(5, 2)),),
                             seed=9, reboots=(TimeWindow(2, 0.5),), clock_jumps=(ClockJump(3, -10), ClockJump(4, 10)),
                             bad_values_p=0.1)  # fmt: skip


def test_synthetic_samples_are_plausible_and_alternate_feet() -> None:
    samples = list(synthetic_samples(2.0))
    assert len(samples) == 400 and all(s.is_plausible() for s in samples)
    assert [s.side for s in samples[:4]] == [Side.LEFT, Side.RIGHT, Side.LEFT, Side.RIGHT]
    assert max(s.force_n for s in samples) > 500 and min(s.force_n for s in samples) == 0


class ListSource:
    """An in-memory InsoleSource: delivers its samples in two reads, then is exhausted."""

    def __init__(self, samples: list[InsoleSample]) -> None:
        self.samples, self.opened, self.closed, self._reads = samples, False, False, 0

    def open(self) -> None:
        self.opened = True

    def read(self, timeout_s: float) -> list[InsoleSample]:
        half = len(self.samples) // 2
        self._reads += 1
        return self.samples[:half] if self._reads == 1 else self.samples[half:] if self._reads == 2 else []

    def close(self) -> None:
        self.closed = True

    @property
    def exhausted(self) -> bool:
        return self._reads >= 2

    @property
    def health(self) -> IngestHealth:
        return IngestHealth()

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def test_sim_streams_an_injected_source_as_fast_as_possible(start_sim: StartSim) -> None:
    source = ListSource(list(synthetic_samples(3.0)))
    sim = start_sim(iter_source(source), speed=0.0)
    with BridgeDriver(str(sim.link_path), SerialConfig()) as driver:
        got = drain(driver, sim)
    assert len(got) == 600 and source.opened and source.closed
    assert sim.stats.tx_overflow_frames == 0 and sim.stats.samples_sent == [300, 300]


def test_sim_config_rate_decimates_the_stream(start_sim: StartSim) -> None:
    sim = start_sim(synthetic_samples(1.0), speed=10.0)
    with BridgeDriver(str(sim.link_path), SerialConfig(sample_rate_hz=25)) as driver:
        assert driver.device_info is not None
        got = drain(driver, sim)
    left = [s for s in got if s.side is Side.LEFT]
    assert [s.seq for s in left] == list(range(25))
    assert [round(s.t_s, 3) for s in left[:3]] == [0.0, 0.04, 0.08]


def test_bridge_sim_cli_prints_pty_serves_the_link_and_exits_0(tmp_path: Path) -> None:
    link = tmp_path / "insole-bridge"
    cmd = SIM_CMD + ["--source", "synthetic:1", "--speed", "5", "--link", str(link), "--seed", "4"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        pty_path = proc.stdout.readline().strip()
        assert pty_path.startswith("/dev/pts/") and os.path.realpath(link) == pty_path
        driver = BridgeDriver(str(link), SerialConfig())
        driver.open()
        got: list[InsoleSample] = []
        deadline = time.monotonic() + 15.0
        while proc.poll() is None and time.monotonic() < deadline:
            got += driver.poll(0.05)
        driver.close()
        assert proc.wait(timeout=5.0) == 0
    finally:
        proc.kill()
        proc.wait(timeout=5.0)
    assert len(got) == 200 and not link.exists()


@pytest.mark.parametrize(
    ("args", "code", "fragment"),
    [
        (["--silent-foot", "x", "1:1"], 2, "expected r or l"),
        (["--disconnect", "soon"], 2, "expected AT_S:DUR_S"),
        (["--drop", "1.5"], 2, "expected a probability"),
        (["--bad-values", "2"], 2, "--bad-values 2.0: expected a probability"),
        (["--reboot", "later"], 2, "expected AT_S:DUR_S"),
        (["--clock-jump", "2:0"], 2, "expected AT_S:JUMP_S"),
        (["--source", "ftp:somewhere"], 1, "unknown scheme"),
        (["--source", "replay:/nonexistent/walk.txt"], 1, "bridge-sim: "),
    ],
)
def test_bridge_sim_cli_bad_input_exits_nonzero_with_message(
    tmp_path: Path, args: list[str], code: int, fragment: str
) -> None:
    cmd = SIM_CMD + ["--link", str(tmp_path / "link"), "--no-wait"] + args
    result = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=30)
    assert result.returncode == code and fragment in result.stderr


def test_overlapping_fault_windows_keep_the_longest_outage(tmp_path: Path) -> None:
    """A second window that starts inside the first one must not end the outage early."""
    faults = FaultPlan(disconnects=(TimeWindow(2.0, 3.0), TimeWindow(3.0, 1.0)),
                       reboots=(TimeWindow(2.0, 3.0), TimeWindow(3.0, 1.0)))  # fmt: skip
    sim = BridgeSimulator([], link_path=tmp_path / "link", faults=faults)
    sim._open_pty()
    try:
        for st in (1.0, 2.0, 3.0, 4.0, 4.5):
            sim._apply_windows(st)
        assert sim._master is None and not os.path.lexists(tmp_path / "link")  # still unplugged at 4.5 s
        assert len(sim.stats.session_ids) == 1  # still rebooting at 4.5 s
        sim._apply_windows(5.0)
        assert sim._master is not None and os.path.lexists(tmp_path / "link")
        assert len(sim.stats.session_ids) == 2
        assert sim.stats.disconnects == 1 and sim.stats.reboots == 1  # one outage of each, as the host sees
    finally:
        sim._close_pty()


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"speed": float("nan")}, "speed = nan"),
        ({"speed": float("inf")}, "speed = inf"),
        ({"identity": BridgeIdentity(native_rate_hz=0)}, "native_rate_hz = 0"),
        ({"identity": BridgeIdentity(native_rate_hz=70000)}, "native_rate_hz = 70000"),
    ],
)
def test_sim_rejects_unusable_speed_and_rate_up_front(kwargs: dict[str, object], fragment: str) -> None:
    """Not a ZeroDivisionError at the host's first CONFIG (rate 0) or a NaN stream clock (speed nan)."""
    with pytest.raises(ValueError, match=fragment):
        BridgeSimulator([], **kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("args", [["--rate-hz", "0"], ["--speed", "nan"]])
def test_bridge_sim_cli_bad_rate_or_speed_exits_1_before_serving(tmp_path: Path, args: list[str]) -> None:
    cmd = SIM_CMD + ["--link", str(tmp_path / "link"), "--no-wait", "--source", "synthetic:1"] + args
    result = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=30)
    assert result.returncode == 1 and "bridge-sim: " in result.stderr and result.stdout == ""
