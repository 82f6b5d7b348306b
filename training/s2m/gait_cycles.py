"""Gait-cycle analysis of insole recordings: heel strikes from force thresholds, cycle-normalised waveforms.

Works on one foot's uniformly sampled channels (Step2Motion per-foot order: 16 pressure N/cm², acc XYZ g,
gyro XYZ deg/s, force N, CoP XY), real or synthetic alike, so both go through the same code.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

FORCE = 22
COP_X = 23
ACC = slice(16, 19)
GYRO = slice(19, 22)
PRESSURE = slice(0, 16)
CYCLE_POINTS = 101  # 0..100 % of the gait cycle
STANCE_POINTS = 51  # 0..100 % of stance


@dataclass(frozen=True)
class FootSeries:
    """One foot on a uniform time grid.

    Attributes:
        rate_hz: sample rate.
        channels: (N, 25) per-foot channels; rows the export left empty are linearly interpolated.
    """

    rate_hz: float
    channels: np.ndarray


def to_uniform(t_s: np.ndarray, channels: np.ndarray, rate_hz: float = 100.0) -> FootSeries:
    """Put present samples (times ``t_s`` (N,), channels (N, 25)) on a uniform grid by linear interpolation."""
    if t_s.size < 2:
        raise ValueError(f"need at least 2 samples, got {t_s.size}")
    grid = np.arange(round((t_s[-1] - t_s[0]) * rate_hz) + 1) / rate_hz + t_s[0]
    out = np.stack([np.interp(grid, t_s, channels[:, c]) for c in range(channels.shape[1])], axis=1)
    return FootSeries(rate_hz, out)


@dataclass(frozen=True)
class Cycles:
    """Gait cycles of one foot (heel strike to next heel strike).

    Attributes:
        starts, ends: (K,) sample index of the heel strike opening / closing each cycle.
        toe_offs: (K,) sample index of the toe off inside each cycle.
    """

    starts: np.ndarray
    ends: np.ndarray
    toe_offs: np.ndarray

    @property
    def count(self) -> int:
        return int(self.starts.size)

    def durations_s(self, rate_hz: float) -> np.ndarray:
        return (self.ends - self.starts) / rate_hz

    def stance_fraction(self) -> np.ndarray:
        return (self.toe_offs - self.starts) / np.maximum(self.ends - self.starts, 1)


def contact_runs(force_n: np.ndarray, threshold_n: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Heel-strike and toe-off indices: upward / downward crossings of ``threshold_n``, debounced.

    Swings shorter than 0.1 s are merged away first (a dropout inside one contact, e.g. a heel-impact bounce,
    keeps the contact's first crossing as its heel strike), then contacts shorter than 0.15 s are dropped
    (sensor flicker).
    """
    above = force_n > threshold_n
    edges = np.flatnonzero(np.diff(above.astype(np.int8))) + 1
    on = [e for e in edges if above[e]]
    off = [e for e in edges if not above[e]]
    runs: list[list[int]] = []
    for s in on:
        later = [o for o in off if o > s]
        if not later:
            break
        o = later[0]
        if runs and s - runs[-1][1] < 0.1 * rate_hz:
            runs[-1][1] = o  # merge with the previous contact
        else:
            runs.append([s, o])
    runs = [r for r in runs if r[1] - r[0] >= 0.15 * rate_hz]
    return np.array([r[0] for r in runs], dtype=int), np.array([r[1] for r in runs], dtype=int)


def find_cycles(force_n: np.ndarray, threshold_n: float, rate_hz: float, tolerance: float = 0.25) -> Cycles:
    """Steady gait cycles: heel strike to heel strike with one toe off, duration 0.6-2.6 s and within
    ``tolerance`` of the median duration (drops starts, stops and turns that break the rhythm)."""
    hs, to = contact_runs(force_n, threshold_n, rate_hz)
    starts, ends, toes = [], [], []
    for a, b in itertools.pairwise(hs):
        inside = to[(to > a) & (to < b)]
        if inside.size == 1 and 0.6 * rate_hz <= b - a <= 2.6 * rate_hz:
            starts.append(a)
            ends.append(b)
            toes.append(int(inside[0]))
    cyc = Cycles(np.array(starts, dtype=int), np.array(ends, dtype=int), np.array(toes, dtype=int))
    if cyc.count == 0:
        return cyc
    dur = cyc.ends - cyc.starts
    keep = np.abs(dur / np.median(dur) - 1.0) <= tolerance
    return Cycles(cyc.starts[keep], cyc.ends[keep], cyc.toe_offs[keep])


def normalise(x: np.ndarray, start: int, end: int, points: int) -> np.ndarray:
    """Resample ``x[start:end + 1]`` (along axis 0) to ``points`` samples (0..100 %)."""
    seg = x[start : end + 1]
    src = np.linspace(0.0, 1.0, seg.shape[0])
    dst = np.linspace(0.0, 1.0, points)
    if seg.ndim == 1:
        return np.interp(dst, src, seg)
    return np.stack([np.interp(dst, src, seg[:, c]) for c in range(seg.shape[1])], axis=1)


@dataclass(frozen=True)
class CycleSet:
    """Cycle-normalised data pooled over feet and recordings.

    Attributes:
        cycle: (K, 101, 25) channels over the gait cycle (force divided by body weight).
        stance_cop_x: (K, 51) CoP X over stance only (heel strike to the last sample above the threshold).
        stance_fraction: (K,); duration_s: (K,); peak_force_bw: (K,).
        mean_pressure: (K, 16) mean cell pressure over each cycle, N/cm^2.
    """

    cycle: np.ndarray
    stance_cop_x: np.ndarray
    stance_fraction: np.ndarray
    duration_s: np.ndarray
    peak_force_bw: np.ndarray
    mean_pressure: np.ndarray

    @property
    def count(self) -> int:
        return int(self.cycle.shape[0])

    @property
    def cadence_spm(self) -> float:
        """Steps per minute (two steps per stride)."""
        return float(120.0 / np.mean(self.duration_s)) if self.count else float("nan")


def cycle_set(series: list[FootSeries], body_weight_n: float, threshold_n: float) -> CycleSet:
    """Segment and normalise every steady cycle of the given feet."""
    cyc, cop, sf, dur, peak, mp = [], [], [], [], [], []
    for s in series:
        ch = s.channels.astype(np.float64).copy()
        found = find_cycles(ch[:, FORCE], threshold_n, s.rate_hz)
        ch[:, FORCE] /= body_weight_n
        for a, b, t in zip(found.starts, found.ends, found.toe_offs, strict=True):
            cyc.append(normalise(ch, a, b, CYCLE_POINTS))
            cop.append(normalise(ch[:, COP_X], a, t - 1, STANCE_POINTS))  # t: first swing sample, CoP 0
            sf.append((t - a) / (b - a))
            dur.append((b - a) / s.rate_hz)
            peak.append(ch[a:b, FORCE].max())
            mp.append(ch[a:b, PRESSURE].mean(axis=0))
    if not cyc:
        empty = np.zeros((0,))
        return CycleSet(np.zeros((0, CYCLE_POINTS, 25)), np.zeros((0, STANCE_POINTS)), empty, empty, empty,
                        np.zeros((0, 16)))  # fmt: skip
    return CycleSet(np.stack(cyc), np.stack(cop), np.array(sf), np.array(dur), np.array(peak), np.stack(mp))


def merge(sets: list[CycleSet]) -> CycleSet:
    """Pool several cycle sets."""
    return CycleSet(*(np.concatenate([getattr(s, f) for s in sets]) for f in
                      ("cycle", "stance_cop_x", "stance_fraction", "duration_s", "peak_force_bw",
                       "mean_pressure")))  # fmt: skip


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two waveforms (NaN if either is constant)."""
    a, b = a - a.mean(), b - b.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 0 else float("nan")


def rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS difference of two waveforms."""
    return float(np.sqrt(np.mean((a - b) ** 2)))
