"""Gait features from pressure contacts and the root velocity: cadence, per-foot phase, walking speed.

Fusion-shaped stateful stage (STYLE R9): ``GaitTracker(cfg)``, ``update(...)`` once per output frame with the
frame's device time, ``reset()``. Definitions:

- *onset*: a foot's contact turning on (heel strike); a *step* is any onset, a *stride* two onsets of one foot.
- *cadence*: steps per minute over the last ``window_steps`` onsets; 0 once no onset came for ``max_step_s``.
- *phase*: per foot, time since its last onset over its last stride period, in [0, 1) (0 = heel strike); held
  at the last value while standing (no onset for ``max_step_s``) and 0 before a foot's second onset.
- *speed*: horizontal root speed, m/s, low-passed with time constant ``speed_tau_s``.
- *stride length*: per foot, the horizontal distance between its last two landings in its odometry
  (:mod:`edge.foot_odometry`: the start of a zero-velocity period whose track is trusted, and the one before);
  0 before a foot's first such stride or without odometry. An untrusted landing (or a new odometry epoch)
  measures nothing.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from edge.config import GaitConfig
from edge.window import IX_TRACK_EPOCH, IX_TRACK_FIXED, IX_TRACK_TRUSTED, SL_ODOMETRY

log = logging.getLogger(__name__)

_BELOW_ONE = math.nextafter(1.0, 0.0)


@dataclass(frozen=True, slots=True)
class GaitState:
    """Gait features of one frame: cadence (steps/min), phase (left, right) in [0, 1), speed (m/s), stride
    length (left, right) of each foot's last measured stride (m, 0 = none yet)."""

    cadence_spm: float
    phase: tuple[float, float]
    speed_m_s: float
    stride_m: tuple[float, float] = (0.0, 0.0)


def landing_stride_m(prev_xy_m: np.ndarray, prev_epoch: int, xy_m: np.ndarray, trusted: bool,
                     epoch: int) -> float | None:  # fmt: skip
    """The stride a foot's landing at ``xy_m`` (horizontal odometry position, m) measures from its previous
    landing at ``prev_xy_m``: their distance, m, if this landing is trusted (the track between them integrated
    whole) and of the previous one's epoch (one frame offset); else None (no measurement)."""
    xy, prev = np.asarray(xy_m, np.float64)[:2], np.asarray(prev_xy_m, np.float64)[:2]
    if not trusted or epoch != prev_epoch or not (np.all(np.isfinite(xy)) and np.all(np.isfinite(prev))):
        return None
    return float(np.hypot(*(xy - prev)))


class GaitTracker:
    """Tracks cadence, gait phase and speed (see the module docstring)."""

    def __init__(self, cfg: GaitConfig) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._onsets: deque[float] = deque(maxlen=self.cfg.window_steps + 1)
        self._last_onset: list[float | None] = [None, None]
        self._stride_s: list[float | None] = [None, None]
        self._was_contact = [False, False]
        self._phase = [0.0, 0.0]
        self._speed = 0.0
        self._t_s: float | None = None
        self._was_still = [False, False]
        self._landing_xy: list[np.ndarray | None] = [None, None]  # odometry position of each foot's last landing
        self._landing_epoch = [-1, -1]
        self._stride_m = [0.0, 0.0]

    def update(self, t_s: float, contact: np.ndarray, root_velocity_m_s: np.ndarray,
               foot_track: np.ndarray | None = None) -> GaitState:  # fmt: skip
        """One frame: ``contact`` (2,) bool left/right, ``root_velocity_m_s`` (3,) world frame (Z up),
        ``foot_track`` (2, 7) the frame's foot odometry (:attr:`edge.pose.PoseFrame.foot_track`) or None."""
        if self._t_s is not None and t_s < self._t_s:  # device clock went back (bridge reboot): start over
            self.reset()
        first = self._t_s is None
        dt = 0.0 if self._t_s is None else max(t_s - self._t_s, 0.0)
        self._t_s = t_s
        for side in (0, 1):
            on = bool(contact[side])
            if on and not self._was_contact[side]:
                self._onset(side, t_s)
            self._was_contact[side] = on
            self._phase[side] = self._foot_phase(side, t_s)
            if foot_track is not None:
                self._landing(side, foot_track[side])
        v = np.asarray(root_velocity_m_s, dtype=np.float64)
        speed = math.hypot(v[0], v[1]) if np.all(np.isfinite(v[:2])) else self._speed
        tau = self.cfg.speed_tau_s
        alpha = 1.0 if first or tau <= 0 else 1.0 - math.exp(-dt / tau)
        self._speed += alpha * (speed - self._speed)
        return GaitState(self._cadence(t_s), (self._phase[0], self._phase[1]), self._speed,
                         (self._stride_m[0], self._stride_m[1]))  # fmt: skip

    def _landing(self, side: int, track: np.ndarray) -> None:
        still = bool(track[IX_TRACK_FIXED - SL_ODOMETRY.start] >= 0.5)
        if still and not self._was_still[side]:
            xy = np.asarray(track[:2], dtype=np.float64)
            last = self._landing_xy[side]
            trusted = bool(track[IX_TRACK_TRUSTED - SL_ODOMETRY.start] >= 0.5)
            epoch = math.floor(float(track[IX_TRACK_EPOCH - SL_ODOMETRY.start]))
            if last is not None:
                stride = landing_stride_m(last, self._landing_epoch[side], xy, trusted, epoch)
                self._stride_m[side] = stride if stride is not None else self._stride_m[side]
            self._landing_xy[side], self._landing_epoch[side] = xy, epoch
        self._was_still[side] = still

    def _onset(self, side: int, t_s: float) -> None:
        last = self._last_onset[side]
        if last is not None and t_s - last <= 2.0 * self.cfg.max_step_s:
            self._stride_s[side] = t_s - last
        self._last_onset[side] = t_s
        if self._onsets and t_s - self._onsets[-1] > self.cfg.max_step_s:
            self._onsets.clear()  # the steps before a pause (cadence 0 there) are not this walk's
        self._onsets.append(t_s)

    def _foot_phase(self, side: int, t_s: float) -> float:
        last, stride = self._last_onset[side], self._stride_s[side]
        if last is None or stride is None or stride <= 0.0 or t_s - last > self.cfg.max_step_s:
            return self._phase[side]
        return min(max((t_s - last) / stride, 0.0), _BELOW_ONE)

    def _cadence(self, t_s: float) -> float:
        if len(self._onsets) < 2 or t_s - self._onsets[-1] > self.cfg.max_step_s:
            return 0.0
        span = self._onsets[-1] - self._onsets[0]
        return 60.0 * (len(self._onsets) - 1) / span if span > 0 else 0.0
