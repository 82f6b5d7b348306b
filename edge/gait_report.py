"""The spatio-temporal gait report of a run: heel strikes and toe-offs at the insoles' sample rate, and per
stride its time, stance, swing, double support and length, summarised per foot with left/right symmetry.

Why here and not from the poses: a researcher's gait parameters are timings of the foot on the floor, which the
insole measures directly at 100 Hz (10 ms steps); the 30 Hz pose stream would quantise them to 33 ms and add
the model's error. The stride length is the foot odometry's (:mod:`edge.foot_odometry`), as on the OSC gait
output (:mod:`edge.gait`).

Definitions (per foot, from the total force at every sample):

- *contact*: on once the force exceeds ``gait.contact_on_n``, off once it falls below ``gait.contact_off_n``
  (below ``contact_on_n`` if the contact never loaded past ``contact_off_n``), each change confirmed only when
  it has lasted ``gait.min_phase_s``; a shorter flicker is no event. An event is stamped at the first sample
  of its change, so the debounce delays it, never moves it. The OpenGo's own gait report marks its toe-offs
  later in the unloading than its heel strikes in the loading (about 120 N against 50 N on the real walks):
  the insole's cells end short of the toe tip, so the last push-off is not all on them. The orientation
  stage's contact (``FootState.contact``: > 30 N, no debounce) serves the AHRS and the odometry, which want a
  light touch early; as gait events it flickers and reads toe-offs 50 ms late (docs/results/ablation.md,
  session 28).
- *heel strike* (contact on) and *toe-off* (contact off). A gap in a foot's data longer than
  ``MAX_GAP_S`` (or its clock going back) forgets the foot's state: no event or stride spans a gap.
- *stride*: from one heel strike of a foot to its next, with one toe-off between, lasting
  ``gait.min_stride_s``..``2 * gait.max_step_s`` (longer is standing between steps, not a stride). *stance* =
  heel strike to toe-off, *swing* = toe-off to the next heel strike, stance share = stance / stride.
- *double support*: the share of a stride during which both feet are in contact: the other foot's contact
  intervals within this foot's stance (NaN when the other foot's data does not cover it).
- *stride length*: the horizontal distance between the foot's odometry positions at its first landing (the
  track turning *fixed*) in each of the stride's two stances, when the second is trusted and of the first's
  epoch (:func:`edge.gait.landing_stride_m`, the rule of the OSC gait output). It is known once the next
  stance has landed, so a stride is complete at the heel strike after next (or at :meth:`report`).
- *step time*: from a foot's heel strike to the other foot's next (the left and right step times differ in an
  asymmetric gait even where the stride times, each the sum of two steps, agree).
- *cadence*: steps per minute, 2 x 60 / the mean stride time of both feet.
- *steady strides*: what the summary is over: each foot's strides within ``gait.steady_tolerance`` of its
  median stride time (:class:`GaitReport`); all of them are kept in the report's strides.
- *symmetry index* of a parameter: 100 (L - R) / ((L + R) / 2), % (0 = symmetric; Robinson et al. 1987).

Fusion-shaped stateful stage (STYLE R9): ``GaitReportBuilder(cfg)``, ``update(state, track)`` once per sample
after orientation and odometry, ``reset()``; ``report()`` at any time. Memory: the strides in one array (48 bytes
each, 0.3 MB per hour of walking, bounded), per foot its last few contacts and landings.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from edge.config import GaitConfig
from edge.foot_odometry import FootTrack
from edge.gait import landing_stride_m
from edge.orientation import FootState
from edge.samples import CLOCK_RESET_S

MAX_GAP_S = 0.25  # a longer silence of one foot: its contact state and open stride are unknown, forgotten
_MAX_STRIDES = 500_000  # bounded memory (27 MB): a longer capture keeps its first strides (the rest counted as dropped)


class _Rows:
    """A growing float64 table, n x ``width``, in one array (48 bytes a stride instead of ~300 as objects: a
    backpack day of walking, ~7000 strides an hour, adds 0.3 MB an hour)."""

    def __init__(self, width: int) -> None:
        self._a = np.empty((64, width), np.float64)
        self.n = 0

    def append(self, row: tuple[float, ...]) -> None:
        if self.n == len(self._a):
            self._a = np.concatenate([self._a, np.empty_like(self._a)])
        self._a[self.n] = row
        self.n += 1

    def rows(self) -> np.ndarray:
        return self._a[: self.n]


class GaitEventKind(Enum):
    HEEL_STRIKE = "heel_strike"
    TOE_OFF = "toe_off"


@dataclass(frozen=True, slots=True)
class GaitEvent:
    """A foot's contact change: ``side`` 0 left / 1 right, ``t_s`` device time of its first sample, s."""

    side: int
    kind: GaitEventKind
    t_s: float


class ContactEvents:
    """One foot's heel strikes and toe-offs from its total force (hysteresis + debounce; module docstring).
    Times must increase; the caller resets it across a gap."""

    def __init__(self, cfg: GaitConfig, side: int) -> None:
        self.cfg, self.side = cfg, side
        self.reset()

    def reset(self) -> None:
        self.contact: bool | None = None  # confirmed state; None until the first sample
        self._pending_since: float | None = None  # first sample of an unconfirmed change
        self._peak_n = 0.0  # the highest force since the contact began

    def update(self, t_s: float, force_n: float) -> GaitEvent | None:
        """The event this sample confirms, if any (stamped at its change's first sample)."""
        if not math.isfinite(force_n):
            return None
        cfg = self.cfg
        if self.contact:
            self._peak_n = max(self._peak_n, force_n)
            # off below contact_off_n once the contact has been loaded past it, else below contact_on_n
            off_n = cfg.contact_off_n if self._peak_n >= cfg.contact_off_n else min(cfg.contact_on_n, cfg.contact_off_n)
            raw = force_n >= off_n
        else:
            raw = force_n > cfg.contact_on_n
        if self.contact is None:
            self.contact = raw  # the first sample: a state, no event (what came before it is unknown)
            return None
        if raw == self.contact:
            self._pending_since = None
            return None
        if self._pending_since is None:
            self._pending_since = t_s
        if t_s - self._pending_since + 1e-9 < cfg.min_phase_s:
            return None
        self.contact, since, self._pending_since, self._peak_n = raw, self._pending_since, None, force_n
        return GaitEvent(self.side, GaitEventKind.HEEL_STRIKE if raw else GaitEventKind.TOE_OFF, since)


@dataclass(frozen=True, slots=True)
class Stride:
    """One stride of one foot; times in s (device time), lengths in m (NaN: not measured)."""

    side: int
    heel_strike_s: float
    toe_off_s: float
    next_heel_strike_s: float
    double_support_s: float  # NaN when the other foot's data did not cover the stride
    length_m: float
    step_s: float = math.nan  # this heel strike to the other foot's next one (NaN: none seen within the stride)

    @property
    def time_s(self) -> float:
        return self.next_heel_strike_s - self.heel_strike_s

    @property
    def stance_s(self) -> float:
        return self.toe_off_s - self.heel_strike_s

    @property
    def swing_s(self) -> float:
        return self.next_heel_strike_s - self.toe_off_s


def _mean_sd(values: list[float]) -> dict[str, float | int | None]:
    """Mean, sample sd and count of the finite values; None for what is not defined (JSON has no NaN)."""
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "sd": None, "n": 0}
    return {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if v.size > 1 else None, "n": int(v.size)}


def symmetry_index_pct(left: float | None, right: float | None) -> float | None:
    """100 (L - R) / ((L + R) / 2), %: 0 for a symmetric gait; None when either is missing or both are 0."""
    if left is None or right is None or not (math.isfinite(left) and math.isfinite(right)) or left + right == 0:
        return None
    return 100.0 * (left - right) / (0.5 * (left + right))


@dataclass(frozen=True)
class GaitReport:
    """The strides of a run (both feet, in order of their heel strikes) and their summary (:meth:`as_dict`).

    The summary is over each foot's *steady* strides: those within ``steady_tolerance`` (a share) of the foot's
    median stride time. Turns, starts, stops and shuffles (a 2-3 s stride at a walkway's end, a 0.5 s half-step)
    would otherwise dominate the variability (PhysioNet's 2-min control walks: stride time CV 4-22 % over all
    strides, 2.8-5.0 % over the steady ones); every stride stays in :attr:`strides`."""

    strides: tuple[Stride, ...]
    heel_strikes: tuple[int, int]  # per foot, every heel strike detected (also those in no stride)
    dropped_strides: int = 0
    steady_tolerance: float = 0.2

    def steady(self, side: int) -> list[Stride]:
        """The foot's strides within ``steady_tolerance`` of its median stride time."""
        s = [x for x in self.strides if x.side == side]
        if not s:
            return []
        median = float(np.median([x.time_s for x in s]))
        return [x for x in s if abs(x.time_s - median) <= self.steady_tolerance * median]

    def per_foot(self, side: int) -> dict[str, Any]:
        s = self.steady(side)
        times = _mean_sd([x.time_s for x in s])
        return {
            "strides": sum(x.side == side for x in self.strides),
            "steady_strides": len(s),
            "heel_strikes": self.heel_strikes[side],
            "stride_time_s": times,
            "stride_time_cv_pct": 100.0 * times["sd"] / times["mean"] if times["sd"] is not None else None,
            "stance_time_s": _mean_sd([x.stance_s for x in s]),
            "swing_time_s": _mean_sd([x.swing_s for x in s]),
            "stance_pct": _mean_sd([100.0 * x.stance_s / x.time_s for x in s]),
            "double_support_pct": _mean_sd([100.0 * x.double_support_s / x.time_s for x in s]),
            "step_time_s": _mean_sd([x.step_s for x in s]),
            "stride_length_m": _mean_sd([x.length_m for x in s]),
            "speed_m_s": _mean_sd([x.length_m / x.time_s for x in s]),
        }

    STRIDE_COLUMNS = ("foot", "heel_strike_s", "toe_off_s", "next_heel_strike_s", "stride_s", "stance_s",
                      "swing_s", "double_support_s", "step_s", "length_m", "steady")  # fmt: skip

    def stride_rows(self) -> list[tuple[Any, ...]]:
        """One row per stride (:attr:`STRIDE_COLUMNS`: times s, length m, "" where not measured, steady 0/1),
        in order of the heel strikes: the per-stride table a gait study runs its statistics on."""
        steady = {id(x) for side in (0, 1) for x in self.steady(side)}

        def num(v: float) -> str:
            return f"{v:.4f}" if math.isfinite(v) else ""

        return [("left" if x.side == 0 else "right", num(x.heel_strike_s), num(x.toe_off_s), num(x.next_heel_strike_s),
                 num(x.time_s), num(x.stance_s), num(x.swing_s), num(x.double_support_s), num(x.step_s),
                 num(x.length_m),
                 int(id(x) in steady)) for x in self.strides]  # fmt: skip

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (None where nothing was measured): per foot the mean, sd and n of each parameter, the
        cadence (steps/min) and the left/right symmetry indices."""
        feet = {"left": self.per_foot(0), "right": self.per_foot(1)}
        mean_stride = _mean_sd([x.time_s for side in (0, 1) for x in self.steady(side)])["mean"]
        sym = {k: symmetry_index_pct(feet["left"][k]["mean"], feet["right"][k]["mean"])
               for k in ("stride_time_s", "step_time_s", "stance_time_s", "swing_time_s", "stride_length_m")}  # fmt: skip
        return {"strides": len(self.strides), "dropped_strides": self.dropped_strides,
                "cadence_spm": 120.0 / mean_stride if mean_stride else None,
                **feet, "symmetry_index_pct": sym}  # fmt: skip


_KEEP = 8  # per foot: recent contacts and landings kept (a stride spans two or three of each)


@dataclass
class _Foot:
    """One foot's recent history since its data last restarted (a gap or a clock reset)."""

    events: ContactEvents
    last_t_s: float = -math.inf
    covered_from_s: float = math.inf  # its data is continuous since
    heel_strikes: list[float] = field(default_factory=list)  # recent, s
    toe_offs: list[float] = field(default_factory=list)  # recent, s
    contacts: list[tuple[float, float]] = field(default_factory=list)  # recent (on, off) s; still on: off = inf
    landings: list[tuple[float, np.ndarray, bool, int]] = field(default_factory=list)  # (t_s, xy m, trusted, epoch)
    was_fixed: bool = False
    base: int = 0  # its device clock's restarts so far (the time base its times are in; never cleared)

    def restart(self, t_s: float) -> None:
        self.events.reset()
        self.covered_from_s = t_s
        for history in (self.heel_strikes, self.toe_offs, self.contacts, self.landings):
            history.clear()
        self.was_fixed = False


class GaitReportBuilder:
    """Accumulates both feet's strides over a run (module docstring)."""

    def __init__(self, cfg: GaitConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._lock = threading.Lock()  # update() on the I/O thread, report() also from a take's close
        self._feet = [_Foot(ContactEvents(self.cfg, 0)), _Foot(ContactEvents(self.cfg, 1))]
        self._strides = _Rows(8)  # side, heel strike, toe-off, next heel strike, double support s, length m, step s,
        # time base
        self._heel_strikes = [_Rows(2), _Rows(2)]  # per foot, every heel strike's time, s, and time base
        self._dropped = 0

    def update(self, state: FootState, track: FootTrack | None = None) -> GaitEvent | None:
        """One sample of one foot after orientation (and its odometry track); the event it confirmed."""
        with self._lock:
            return self._update(state, track)

    def _update(self, state: FootState, track: FootTrack | None) -> GaitEvent | None:
        foot = self._feet[state.side.index]
        t_s = state.t_s
        dt = t_s - foot.last_t_s
        if -CLOCK_RESET_S < dt <= 0.0:
            return None  # a repeated or reordered sample: nothing new
        if not 0.0 < dt <= MAX_GAP_S:  # the first sample, a gap, or a restarted clock (dt <= -CLOCK_RESET_S)
            self._close_open_stride(state.side.index)
            foot.restart(t_s)
            foot.base += int(dt <= -CLOCK_RESET_S)
        foot.last_t_s = t_s
        if track is not None:
            if track.fixed and not foot.was_fixed:
                foot.landings.append((t_s, np.asarray(track.position_m[:2], np.float64), track.trusted, track.epoch))
                del foot.landings[:-_KEEP]
            foot.was_fixed = track.fixed
        first = foot.events.contact is None
        event = foot.events.update(t_s, float(state.sample.force_n))
        if first and foot.events.contact:
            foot.contacts.append((t_s, math.inf))  # standing at its first sample: in contact since then
        if event is not None:
            self._event(foot, event)
        return event

    def _event(self, foot: _Foot, event: GaitEvent) -> None:
        if event.kind is GaitEventKind.TOE_OFF:
            if foot.contacts and math.isinf(foot.contacts[-1][1]):
                foot.contacts[-1] = (foot.contacts[-1][0], event.t_s)
            foot.toe_offs.append(event.t_s)
            del foot.toe_offs[:-_KEEP]
            return
        if self._heel_strikes[event.side].n < _MAX_STRIDES:
            self._heel_strikes[event.side].append((event.t_s, foot.base))
        foot.contacts.append((event.t_s, math.inf))
        del foot.contacts[:-_KEEP]
        foot.heel_strikes.append(event.t_s)
        del foot.heel_strikes[:-_KEEP]
        if len(foot.heel_strikes) >= 3:  # the stride two strikes back now has its second stance's landing
            self._add_stride(event.side, *foot.heel_strikes[-3:])

    def _close_open_stride(self, side: int) -> None:
        """The stride ending at the newest heel strike, with what its second stance landed so far."""
        hs = self._feet[side].heel_strikes
        if len(hs) >= 2:
            self._add_stride(side, hs[-2], hs[-1], math.inf)

    def _add_stride(self, side: int, start_s: float, end_s: float, next_end_s: float) -> None:
        foot, cfg = self._feet[side], self.cfg
        toe_offs = [t for t in foot.toe_offs if start_s < t < end_s]
        if len(toe_offs) != 1 or not cfg.min_stride_s <= end_s - start_s <= 2.0 * cfg.max_step_s:
            return  # a flicker between strides, or standing between two steps: no stride
        first = next((x for x in foot.landings if start_s <= x[0] < end_s), None)
        second = next((x for x in foot.landings if end_s <= x[0] < next_end_s), None)
        length = math.nan
        if first is not None and second is not None:
            measured = landing_stride_m(first[1], first[3], second[1], second[2], second[3])
            length = measured if measured is not None else math.nan
        if self._strides.n >= _MAX_STRIDES:
            self._dropped += 1
        else:
            self._strides.append((side, start_s, toe_offs[0], end_s,
                                  self._double_support_s(side, start_s, toe_offs[0]), length,
                                  self._step_s(side, start_s, end_s), foot.base))  # fmt: skip

    def _step_s(self, side: int, start_s: float, end_s: float) -> float:
        """From this foot's heel strike at ``start_s`` to the other foot's first within the stride; NaN if none."""
        other = [t for t in self._feet[1 - side].heel_strikes if start_s < t < end_s]
        return other[0] - start_s if other else math.nan

    def _double_support_s(self, side: int, start_s: float, end_s: float) -> float:
        """How long the other foot was in contact too during this foot's stance ``start_s``..``end_s`` (both
        double-support phases of the stride lie in it: the loading response and the pre-swing)."""
        other = self._feet[1 - side]
        if other.covered_from_s > start_s or other.last_t_s < end_s - MAX_GAP_S:
            return math.nan  # the other foot's data does not cover this stride
        return sum(max(0.0, min(off, end_s) - max(on, start_s)) for on, off in other.contacts)

    def time_base(self) -> int:
        """The device clock restarts seen so far (either foot's): the time base new samples are in."""
        with self._lock:
            return max(f.base for f in self._feet)

    def report(self, start_s: float = -math.inf, end_s: float = math.inf,
               spans: list[tuple[int, float, float]] | None = None) -> GaitReport:  # fmt: skip
        """Every stride so far (the open ones with what their second stance has landed by now), or those from
        ``start_s`` to ``end_s`` (device time, s: a recorded take's), and the heel strikes among them. ``spans``
        (time base, start s, end s), if given, instead: a take that a device clock restart split (the same
        device times of another base are not the take's)."""
        spans = [(-1, start_s, end_s)] if spans is None else spans  # base -1: any
        with self._lock:
            n, dropped = self._strides.n, self._dropped
            for side in (0, 1):
                self._close_open_stride(side)
            every, parts, strikes = self._strides.rows(), [], [0, 0]
            for base, a, b in spans:
                rows = every[(every[:, 1] >= a) & (every[:, 3] <= b) & ((every[:, 7] == base) | (base == -1))]
                parts.append(rows[np.argsort(rows[:, 1], kind="stable")])
                for side, h in enumerate(self._heel_strikes):
                    t, hb = h.rows()[:, 0], h.rows()[:, 1]
                    strikes[side] += int(np.count_nonzero((t >= a) & (t <= b) & ((hb == base) | (base == -1))))
            rows = np.concatenate(parts) if parts else every[:0]
            self._strides.n, self._dropped = n, dropped  # report() changes nothing: the run goes on
        strides = tuple(Stride(int(r[0]), *(float(v) for v in r[1:7])) for r in rows)
        return GaitReport(strides, (strikes[0], strikes[1]), dropped, self.cfg.steady_tolerance)
