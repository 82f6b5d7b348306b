"""``bridge-sim``: a software insole bridge on a pseudo-terminal, speaking protocol v1 with injectable faults.

It streams any source (``--source URL``, e.g. ``replay:FILE``, or ``synthetic:SECONDS``) in real time or
``--speed N`` x faster, answers HELLO_REQUEST and CONFIG like the firmware, prints the pty path (one line) and
keeps a stable symlink (``--link``) to the current pty slave, which a ``--disconnect`` fault removes and
repoints. The simulator itself is :class:`firmware_bridge.sim_device.BridgeSimulator` (re-exported here) and
takes any iterable of samples, so tests inject streams directly.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import sys
from collections.abc import Iterable, Iterator

import numpy as np

from edge.config import EdgeConfig, SourceConfig
from edge.errors import EdgeError
from edge.samples import InsoleSample, Side, make_sample
from edge.sources import InsoleSource, open_source
from firmware_bridge import protocol as p
from firmware_bridge.sim_device import (
    DEFAULT_LINK,
    BadValue,
    BadValueRecord,
    BridgeIdentity,
    BridgeSimulator,
    ClockJump,
    FaultPlan,
    SimStats,
    TimeWindow,
)

__all__ = [
    "DEFAULT_LINK",
    "BadValue",
    "BadValueRecord",
    "BridgeIdentity",
    "BridgeSimulator",
    "ClockJump",
    "FaultPlan",
    "SimStats",
    "TimeWindow",
    "fault_plan",
    "iter_source",
    "main",
    "synthetic_samples",
]

log = logging.getLogger(__name__)


def synthetic_samples(
    duration_s: float, rate_hz: float = 100.0, cadence_hz: float = 0.9
) -> Iterator[InsoleSample]:
    """A deterministic, plausible walking-like two-foot stream (left then right per instant), for demos and tests.

    Pressure peaks at the heel then the toes in stance, force ~ sum of cell loads, CoP moves heel -> toe, IMU
    swings in the swing phase; the right foot runs half a gait cycle behind.
    """
    heel, toes = np.zeros(16, np.float32), np.zeros(16, np.float32)
    heel[0:6], toes[8:16] = 1.0, 1.0
    for k in range(round(duration_s * rate_hz)):
        t = k / rate_hz
        for side, shift in ((Side.LEFT, 0.0), (Side.RIGHT, 0.5)):
            phase = (t * cadence_hz + shift) % 1.0
            stance = phase < 0.6
            roll = phase / 0.6 if stance else 0.0
            load = math.sin(math.pi * roll) * 12.0 if stance else 0.0
            pressure = (heel * (1.0 - roll) + toes * roll) * load
            force = float(np.sum(pressure) * 11.0)
            cop = (roll - 0.5, 0.05) if force >= 50.0 else (0.0, 0.0)
            swing = 0.0 if stance else math.sin(math.pi * (phase - 0.6) / 0.4)
            channels = np.concatenate(
                [pressure, [-0.19 + 0.8 * swing, 0.02, 0.98], [5.0, 350.0 * swing, -3.0], [force], cop]
            ).astype(np.float32)
            yield make_sample(side, t, k, channels)


def iter_source(source: InsoleSource, poll_s: float = 0.1) -> Iterator[InsoleSample]:
    """All samples of an (unopened) source until it is exhausted; opens and closes it."""
    with source:
        while not source.exhausted:
            yield from source.read(poll_s)


def _window_arg(text: str) -> TimeWindow:
    try:
        return TimeWindow.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def _jump_arg(text: str) -> ClockJump:
    try:
        return ClockJump.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="bridge-sim", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--source", default="", help="replay:FILE, udp:PORT, synthetic:SECONDS ('' = bundled recording)"
    )
    ap.add_argument("--speed", type=float, default=1.0, help="N x real time; 0 = as fast as the host reads")
    ap.add_argument(
        "--link", default=DEFAULT_LINK, help=f"stable symlink to the current pty (default {DEFAULT_LINK})"
    )
    ap.add_argument("--rate-hz", type=int, default=100, help="rate of the source samples (default 100)")
    for flag, what in (
        ("drop", "drop sample frames"),
        ("corrupt", "corrupt each transmitted byte"),
        ("duplicate", "send sample frames twice"),
        ("reorder", "swap a frame with the foot's next"),
        ("bad-values", "replace sample values: NaN force, 1e9 N/cm2, 1e3 g, 1e9 N in turn,"),
    ):
        ap.add_argument(f"--{flag}", type=float, default=0.0, metavar="P", help=f"{what} with probability P")
    ap.add_argument(
        "--delay-burst",
        action="append",
        default=[],
        type=_window_arg,
        metavar="AT_S:DUR_S",
        help="hold sample frames for DUR_S, then release them at once (repeatable)",
    )
    ap.add_argument(
        "--disconnect",
        action="append",
        default=[],
        type=_window_arg,
        metavar="AT_S:DUR_S",
        help="close the pty and remove the link for DUR_S (repeatable)",
    )
    ap.add_argument(
        "--silent-foot",
        action="append",
        default=[],
        nargs=2,
        metavar=("r|l", "AT_S:DUR_S"),
        help="one insole sends nothing for DUR_S (repeatable)",
    )
    ap.add_argument(
        "--reboot",
        action="append",
        default=[],
        type=_window_arg,
        metavar="AT_S:DUR_S",
        help="the firmware restarts: silent for DUR_S, then HELLO with a new session, sequence numbers and "
        "clock from 0, streaming off until the host's CONFIG (repeatable; add --disconnect AT_S:DUR_S for USB)",
    )
    ap.add_argument(
        "--clock-jump",
        action="append",
        default=[],
        type=_jump_arg,
        metavar="AT_S:JUMP_S",
        help="the device clock steps by JUMP_S seconds at AT_S (negative = backwards; repeatable)",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--clock-start-us", type=int, default=0, help="initial device clock (test the 2**32 wrap)"
    )
    ap.add_argument(
        "--protocol-version", type=int, default=p.PROTOCOL_VERSION, help="version to claim in HELLO"
    )
    ap.add_argument(
        "--no-wait", action="store_true", help="stream at once instead of waiting for CONFIG start"
    )
    ap.add_argument("--log-level", default="WARNING")
    return ap


def fault_plan(argv: list[str]) -> FaultPlan:
    """The FaultPlan that ``bridge-sim`` would run with ``argv`` (argparse exits 2 on bad fault flags)."""
    ap = _parser()
    return _faults(ap, ap.parse_args(argv))


def _faults(ap: argparse.ArgumentParser, args: argparse.Namespace) -> FaultPlan:
    silent = []
    for side_text, window_text in args.silent_foot:
        if side_text not in ("l", "r"):
            ap.error(f"--silent-foot {side_text!r}: expected r or l")
        try:
            silent.append((Side(side_text), TimeWindow.parse(window_text)))
        except ValueError as e:
            ap.error(f"--silent-foot: {e}")
    for name in ("drop", "corrupt", "duplicate", "reorder", "bad_values"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            ap.error(f"--{name.replace('_', '-')} {getattr(args, name)}: expected a probability 0..1")
    return FaultPlan(
        drop_p=args.drop,
        corrupt_p=args.corrupt,
        duplicate_p=args.duplicate,
        reorder_p=args.reorder,
        delay_bursts=tuple(args.delay_burst),
        disconnects=tuple(args.disconnect),
        silent=tuple(silent),
        seed=args.seed,
        reboots=tuple(args.reboot),
        clock_jumps=tuple(args.clock_jump),
        bad_values_p=args.bad_values,
    )


def main(argv: list[str] | None = None) -> int:
    """Console script ``bridge-sim``: prints the pty path (one line), exits 0 when the source ends."""
    ap = _parser()
    args = ap.parse_args(argv)
    faults = _faults(ap, args)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("bridge-sim %(levelname)s %(message)s"))
    logging.getLogger("firmware_bridge").addHandler(handler)
    logging.getLogger("firmware_bridge").setLevel(args.log_level.upper())
    try:
        if args.source.startswith("synthetic:"):
            samples: Iterable[InsoleSample] = synthetic_samples(
                float(args.source.partition(":")[2]), args.rate_hz
            )
        else:
            cfg = dataclasses.replace(EdgeConfig(), source=SourceConfig(url=args.source, speed=0.0))
            samples = iter_source(open_source(args.source, cfg))
        identity = BridgeIdentity(protocol_version=args.protocol_version, native_rate_hz=args.rate_hz)
        sim = BridgeSimulator(
            samples,
            link_path=args.link,
            speed=args.speed,
            faults=faults,
            identity=identity,
            clock_start_us=args.clock_start_us,
            wait_for_start=not args.no_wait,
        )
    except (EdgeError, ValueError, ImportError) as e:  # ImportError: a source module not installed
        print(f"bridge-sim: {e}", file=sys.stderr)
        return 1
    sim.start()
    try:
        try:
            sim.wait_ready(10.0)
            print(sim.pty_path, flush=True)
        except TimeoutError:
            pass  # the pty could not be made: sim.error says why, below
        while not sim.join(0.5):
            pass
    except KeyboardInterrupt:
        sim.stop()
        sim.join(5.0)
        return 130
    if sim.error is not None:
        print(f"bridge-sim: {sim.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
