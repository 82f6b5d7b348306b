"""Streaming pose reconstruction: one model window per hop, history inpainting, root trajectory (paper §3.4-3.5).

Every ``hop_frames`` new aligned frames the caller passes the newest :class:`~edge.window.InsoleWindow`
(W frames). With lookahead L, the newest pose emitted is for window frame ``W-1-L``: the frames after it are
future context only. The first ``H = W - L - n`` frames of the window (n = new frames since the last call)
were emitted before; they are given to the sampler as known clean history (inpainting, the model was trained
with such masks), so each call emits exactly the n newly finished frames and consecutive outputs join.

Root trajectory: the displacement regressor predicts each frame's root displacement in the runtime world
frame (its inputs are world-frame foot accelerations and foot-frame gyros, trained with random yaw), so the
displacements are summed as they are, with no rotation: the trajectory shares the world frame's yaw. Each
frame takes the displacement of the window it is emitted from. The trajectory starts at x = y = 0 with the
lowest joint of the first pose on the floor (z = 0). With an ``odometry`` config whose ``fusion`` is on, the
horizontal root then follows the stance feet's odometry on long time scales (:mod:`edge.root_fusion`).

Heading-canonical models (manifest ``canonical_heading``, :mod:`edge.model_frame`): each window's world
accelerations are turned by minus the window's mean foot heading (over its loaded frames with manifest
``heading_from_contact``) before the model, its joints and
displacements turned back after; the history is kept in the world frame and turned into each window's frame.

Hop cross-fade (``model.crossfade_hops``): the inpainted window continues its history, but reads the new
frames with more future than the last window did and places them a little differently; emitted as they are,
the stream steps at every hop seam. The new frames fade in linearly from the last window's estimate of them
(its lookahead, which joins its emitted frames smoothly) to this window's own, reaching it at the hop's last
frame; those blended frames are what the next window takes as its history.

Cold start (``model.cold_start_past_frames``, n): the first window of a stream has no past for its first
frames, where both models read worst. When its foot forces repeat with a stride period P (:func:`gait_period_frames`),
the window is run with a periodic past instead: n frames copied from one period later (frame t < 0 reads frame
t + kP) before its first W - n frames. That pass emits the first W - n - L frames (all with lookahead L, at
window positions n.. where the models read as in steady streaming); the next window takes them as its history
and emits the rest, so a cold start still costs one model pass. No period (standing, irregular motion): the
window runs as before. Restarts later in a stream (a long gap, a clock reset, windows the worker dropped)
start plainly: there the output has to catch up, and the periodic start emits W - n - L frames, not W - L.

Root hold (``odometry.hold_still_s``, ``odometry.hold_airborne_s``): where the feet say the body cannot be
travelling, both feet at zero velocity for hold_still_s (quiet standing) or neither on the ground for
hold_airborne_s (sitting, lying), the regressor's root steps are kept out: its small bias otherwise integrates
(1.3 cm/s while standing at a stream's start, where no foot has a trusted stance to correct it with; the
avatar sinking through the floor while sitting).

Short stream: a stream that ends before its first full window (fewer than W frames since its start, or since
a device clock reset emptied the window buffer) gets its poses at its end (:meth:`StreamingPoseEstimator.finish`),
all from one pass: its n frames padded to W with the last one (:func:`edge.window.pad_frames`), no history, every
frame emitted. That is the window the model was trained on for a take shorter than the window (``s2m.data``
short_takes: the same padding, out of the loss) and the one s2m-eval's torch reconstruction reads. Under
``model.min_stream_frames`` (16, 0.53 s: the shortest take the model was trained on, in the synth_v9/v10 train
splits) it gives none and says so. The shipped model (int8, K = 2, mirror average) on the first n frames of the
held-out synth_v10 locomotion takes read with that padding, MPJPE_legs (in brackets: the same frames inside the
whole take's stream): n = 59: 3.1 cm (2.9), 30: 4.1 (3.3), 16: 5.3 (3.4), 10: 6.2 (3.6), 5: 7.5 (3.7), 1: 10.4
(4.5); the error grows fastest below ~10 frames, and under 16 the padding is more than training ever showed the
model.

Short stream in a gait (``model.short_stream_periodic``): a held last frame is a foot frozen mid-stride, and the
denoiser reads the frames next to it as a walk that stops. Where the n frames keep a gait, a stride period P
shorter than n (:func:`short_stream_period_frames`: the autocorrelation of a cold start, else the heel strikes
of both feet at one rhythm, for a 1 s run clip that holds only one and a half strides, where that gait fills the
stream: two steps and a stop are no gait), the denoiser reads them inside it instead: a
periodic past before them and their periodic continuation after (:func:`periodic_extension_index`,
SHORT_STREAM_PAST_SHARE of the padding before), as inside a walk; the regressor keeps the plain padding. Held-out
synth_v10 runs (all 20 shorter than the window): MPJPE_legs 4.74 -> 4.18 cm, MPJVE_legs 52.0 -> 43.0 cm/s;
the first 45 frames of the test walks 3.48 -> 3.04 cm, 22.5 -> 18.3 cm/s; validation's 6 short takes 4.16 ->
4.04 cm, 27.5 -> 26.0 cm/s, and its walks' first 45 frames 5.02 -> 4.76 cm (docs/results/ablation.md, session 29).

Stream end in a gait (``model.stream_end_periodic``): :meth:`StreamingPoseEstimator.finish` emits the last
window's last L frames too, each with the future the window has (the newest with none), where inside the stream
every frame had L frames of it. Where that window's forces keep a gait (:func:`gait_period_frames`, the cold
start's test), and still repeat one stride back over its last L frames (:func:`gait_goes_on`: a walk that
stops there is no gait to continue), both models read it moved on by L frames instead: its frames from L on,
then L frames of their continuation, frame t >= W reading t - P (:func:`periodic_extension_index`). The first
H - L rows are the history, as in any window; the last frames then sit where every frame of the stream was read,
L from the window's edge. It needs H - L >= hop_frames known frames (a stream's only window has none to move
past; after the worker dropped windows there may be few) and costs nothing: the same one pass. Shipped model, int8, K = 2, synth_v10, paired over takes: validation walks MPJVE_legs 27.04 -> 26.55
cm/s (-0.49 +- 0.16, 95 %), drift 2.37 -> 2.30 % (-0.07 +- 0.06); held-out walks MPJPE_legs 3.09 -> 3.05 cm,
MPJVE_legs 18.11 -> 17.69 cm/s (40/46 takes better), drift 1.09 -> 1.11 % (+0.02 +- 0.04); synth_v12 alike
(docs/results/ablation.md, session 32). A walk that stops at its end keeps no gait and reads as before.

Device clock reset (a bridge reboot: the aligner starts a new time base and the window buffer empties): edge.run
ends the old base as it ends a stream, with :meth:`StreamingPoseEstimator.finish` on its newest frames (up to W),
so its last L frames (and the part hop after its last window) get poses too; the next window is then always a new
base's: its history restarts (a clock restart, also where its times do not go back below the old base's, a reset
by little more than edge.samples.CLOCK_RESET_S), while the root and the pose indices go on.

Mirror average (``model.mirror_pose``, ``model.mirror_root``): every window is also read as its left/right
mirror image (:func:`edge.model_frame.mirror_model_channels`, the history mirrored with it), and the answers,
mirrored back, are averaged with the first: the stream is then exactly mirror-equivariant, and the part of
the models' error that is not symmetric cancels. The pose's mirror pass runs on a second thread when the
process has two CPUs (:func:`mirror_pose_plan`); call :meth:`StreamingPoseEstimator.close` to stop it.

Determinism: the sampler starts every hop from the same fixed noise x_T (``model.noise_seed``), so a replay
gives bit-identical poses. Time comes from the windows' device times (STYLE R9); no clock is read here.
"""

from __future__ import annotations

import itertools
import logging
import os
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from edge.config import OdometryConfig
from edge.model import PoseModel
from edge.model_frame import (
    foot_heading_rad,
    mirror_joints,
    mirror_model_channels,
    mirror_vectors,
    rotate_model_channels,
    rotate_z,
    window_heading_rad,
)
from edge.pose import PoseFrame
from edge.root_fusion import RootFusion
from edge.skeleton import JOINT_INDEX
from edge.window import (
    IX_CONTACT,
    IX_FORCE,
    IX_TRACK_FIXED,
    MODEL_CHANNELS_PER_FOOT,
    SL_GYRO,
    SL_ODOMETRY,
    SL_QUAT,
    InsoleWindow,
)

log = logging.getLogger(__name__)

_FOOT_JOINTS = [JOINT_INDEX[n] for n in ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")]
_FORCE = [IX_FORCE, MODEL_CHANNELS_PER_FOOT + IX_FORCE]  # each foot's total force in window.model_channels()


def gait_period_frames(force_n: np.ndarray, rate_hz: float, min_corr: float, min_s: float = 0.4,
                       max_s: float = 1.5) -> int | None:
    """The stride period of a window's foot forces, frames, or None when they do not repeat.

    Args:
        force_n: (W, 2) each foot's total force, N, at rate_hz.
        min_corr: the least mean (over the feet) Pearson correlation of the force with itself one period
            later; a foot whose force does not vary (standing, lifted) counts as 0.
        min_s, max_s: the stride periods considered, s (a run's ~0.6 s to a slow walk's ~1.4 s), and only lags
            that leave at least 10 frames of overlap.
    """
    W = len(force_n)
    best, best_lag = -np.inf, None
    for lag in range(max(2, round(min_s * rate_hz)), min(round(max_s * rate_hz), W - 10) + 1):
        a, b = force_n[:-lag], force_n[lag:]
        corr = 0.0
        for k in range(force_n.shape[1]):
            sa, sb = float(a[:, k].std()), float(b[:, k].std())
            if sa > 1e-6 and sb > 1e-6:
                corr += float(np.mean((a[:, k] - a[:, k].mean()) * (b[:, k] - b[:, k].mean()))) / (sa * sb)
        corr /= force_n.shape[1]
        if corr > best:
            best, best_lag = corr, lag
    if best_lag is None or best < min_corr:
        return None
    return best_lag if gait_fills(force_n, best_lag) else None


def gait_fills(force_n: np.ndarray, period: int) -> bool:
    """A gait of this stride period (frames) fills the window: every whole period from its end back, and its
    first one (the frames a periodic past copies), spans at least half the window's force range on each foot
    (force_n (F, 2) N). A walk that stops (a still tail) or a lifted foot is not a periodic gait, however well
    its other part correlates or however regularly it struck before."""
    span = np.ptp(force_n, axis=0)  # (2,) N
    if np.any(span < 1e-6):
        return False
    starts = list(range(len(force_n) - period, -1, -period)) + [0]
    return all(np.all(np.ptp(force_n[s : s + period], axis=0) >= 0.5 * span) for s in starts)


# A stream's end goes on in its gait (gait_goes_on) where each foot's force over its last frames differs from one
# stride before by at most this share of its range, on average: over their last 5 frames the held-out synth_v10
# walks read 0.10 / 0.14 (test / validation median) and 0.31 at most (a validation walk of 1.4 s strides); a walk
# whose feet stand still at half the range from 4 of those 5 frames on reads 0.40 on one foot at least (the test's
# 20-40 frame strides); the Indian dance's stamping ends read 0.55. And some foot's force still moves over those frames and the one before, by this share of its
# range (the held-out walks: 0.07 at least; feet standing still, or a force held, do not).
GAIT_END_MATCH = 0.35
GAIT_END_MOVING = 0.05


def gait_goes_on(force_n: np.ndarray, period: int, frames: int) -> bool:
    """The last ``frames`` frames of a gait of this stride period (frames; force_n (F, 2) N) still repeat the
    frames one stride before them (:data:`GAIT_END_MATCH`), and some foot's force still moves over them
    (:data:`GAIT_END_MOVING`): the gait has not stopped at the window's end, however well the window as a whole
    repeats (:func:`gait_period_frames`)."""
    F = len(force_n)
    if period < 1 or not 0 < frames <= F - period:
        return False
    span = np.ptp(force_n, axis=0)  # (2,) N
    if np.any(span < 1e-6) or not np.isfinite(force_n).all():
        return False
    diff = np.abs(force_n[F - frames :] - force_n[F - frames - period : F - period]).mean(axis=0)  # (2,) N
    moving = np.ptp(force_n[F - frames - 1 :], axis=0) >= GAIT_END_MOVING * span  # (2,)
    return bool(np.all(diff <= GAIT_END_MATCH * span) and moving.any())


# A short stream's gait (short_stream_period_frames): a foot strikes when its total force rises above
# STRIKE_ON_N after STRIKE_FRAMES frames below it and stays above for as many (67 ms at 30 Hz: a contact's
# flicker around the threshold is no strike; edge.gait_report debounces its 100 Hz events by 60 ms the same way).
STRIKE_ON_N = 50.0
STRIKE_FRAMES = 2
STRIKE_REGULARITY = 0.25  # a gait's strike intervals (strides, or twice its steps) agree to this share
# Where a short stream's frames sit in the window of their own gait (_run): this share of the padding before
# them, the rest after. Held-out runs, MPJVE_legs at 0 / 0.3 / 0.5: 45.4 / 43.0 / 44.2 cm/s; MPJPE_legs 4.11 /
# 4.18 / 4.35 cm; walks cut to 1.5 s: 19.9 / 18.3 / 18.1 cm/s (docs/results/ablation.md, session 29).
SHORT_STREAM_PAST_SHARE = 0.3


def strike_period_frames(force_n: np.ndarray, rate_hz: float, min_s: float = 0.4,
                         max_s: float = 1.5) -> int | None:
    """The stride period from a window's heel strikes (STRIKE_ON_N, STRIKE_FRAMES), frames, or None.

    Each interval between one foot's strikes measures a stride, each between strikes of alternate feet half
    of one (a step, taken as symmetric). The period is their median. None where both feet do not strike (one
    foot tapping, a hop), where none measures it, where one of them is more than STRIKE_REGULARITY off the
    median, or outside min_s..max_s. For a window too short for :func:`gait_period_frames`, which wants 10
    frames of overlap past its lag: a 1 s run clip holds one and a half strides, 12 of the 20 held-out runs
    only two strikes (one step). That one step is a gait only where it fills the window (:func:`gait_fills`,
    checked by :func:`short_stream_period_frames`): two steps and a stop are not.

    Args:
        force_n: (F, 2) each foot's total force, N, at rate_hz.
    """
    D = STRIKE_FRAMES
    if len(force_n) < 2 * D + 1 or not np.isfinite(force_n).all():
        return None  # too short, or a lost sample, which would read as a lift-off and a strike after it
    loaded = np.asarray(force_n) > STRIKE_ON_N  # (F, 2)
    runs = np.lib.stride_tricks.sliding_window_view(loaded, D, axis=0)  # (F-D+1, 2, D): frames f..f+D-1
    held, free = runs.all(axis=-1), ~runs.any(axis=-1)
    strike = free[:-D] & held[D:]  # row i: unloaded over i..i+D-1, loaded over the D frames after: a strike at i+D
    events = sorted((int(i) + D, int(k)) for i, k in zip(*np.nonzero(strike), strict=True))
    if {k for _, k in events} != {0, 1}:
        return None  # one foot only: tapping, hopping, a foot off the ground
    same = [b[0] - a[0] for k in (0, 1) for a, b in itertools.pairwise([e for e in events if e[1] == k])]
    alternate = [2 * (b[0] - a[0]) for a, b in itertools.pairwise(events) if a[1] != b[1]]
    intervals = np.asarray(same + alternate, dtype=np.float64)  # each an estimate of the stride, frames
    if len(intervals) == 0:
        return None
    period = float(np.median(intervals))
    if np.any(np.abs(intervals - period) > STRIKE_REGULARITY * period):
        return None  # strikes at no steady rhythm (shuffling, turning on the spot): no gait to copy
    frames = round(period)
    return frames if round(min_s * rate_hz) <= frames <= round(max_s * rate_hz) else None


def short_stream_period_frames(force_n: np.ndarray, rate_hz: float, min_corr: float) -> int | None:
    """A short stream's stride period, frames (its n frames' forces, (n, 2) N): the autocorrelation's
    (:func:`gait_period_frames`, as a cold start's), else the heel strikes' (:func:`strike_period_frames`) where
    that gait fills the stream (:func:`gait_fills`); None when neither finds one, or the period is not shorter
    than the stream (no whole stride to copy)."""
    period = gait_period_frames(force_n, rate_hz, min_corr)
    if period is None:
        period = strike_period_frames(force_n, rate_hz)
        if period is not None and not (period < len(force_n) and gait_fills(force_n, period)):
            period = None
    return period if period is not None and period < len(force_n) else None


def periodic_extension_index(n: int, frames: int, period: int, past: int) -> np.ndarray:
    """(frames,) int indices into n frames of a gait with this stride period (0 < period <= n): ``past`` frames
    of it before them (:func:`periodic_past_index`), the n frames, then its continuation (frame t >= n reads
    t - k * period, the least k >= 1 that comes back below n) up to ``frames``."""
    t = np.arange(n, frames - past)
    future = t - period * np.ceil((t - n + 1) / period).astype(np.int64)
    return np.concatenate([periodic_past_index(past, period), np.arange(n), future]).astype(np.int64)


def _hold_frames(hold_s: float, rate_hz: float) -> int:
    """A root hold's duration in frames: 0 only when off (hold_s = 0); one under a frame still holds."""
    return max(1, round(hold_s * rate_hz)) if hold_s > 0.0 else 0


def periodic_past_index(n: int, period: int) -> np.ndarray:
    """(n,) int: for window frames t = -n..-1, the frame t + k * period (the least k >= 1 that reaches 0..)."""
    t = np.arange(-n, 0)
    return t + period * np.ceil(-t / period).astype(np.int64)


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def mirror_pose_plan(mode: str, cpus: int) -> tuple[bool, bool]:
    """(read the pose mirrored too, on a second thread) for ``ModelConfig.mirror_pose`` and ``cpus`` CPUs."""
    if mode == "off":
        return False, False
    return (mode == "on" or cpus >= 2), cpus >= 2


class StreamingPoseEstimator:
    """Stateful, Fusion-shaped: ``update(window) -> list[PoseFrame]`` once per hop, ``reset()`` to restart.

    Counters: ``windows_run`` (model passes), ``restarts`` (passes after the first that had no history: a
    gap longer than the window's history, or a device clock reset), ``clock_restarts`` (the restarts where
    window time went back, or that followed :meth:`finish`: a clock reset, never a gap or windows the worker dropped
    while it caught up),
    ``periodic_starts`` (the passes without history that found a gait period and ran with a periodic past: cold
    starts, and short streams read inside their gait), ``periodic_ends`` (the stream ends read with their gait's
    continuation).
    """

    def __init__(self, model: PoseModel, odometry: OdometryConfig | None = None) -> None:
        self.model = model
        # None (or fusion off): the root is the regressor's path alone.
        self.fusion = RootFusion(odometry, model.manifest.rate_hz) if odometry and odometry.fusion else None
        # Root hold (module doc), frames; 0 = off (also without an odometry config)
        rate = model.manifest.rate_hz
        self.hold_still_frames = _hold_frames(odometry.hold_still_s, rate) if odometry else 0
        self.hold_airborne_frames = _hold_frames(odometry.hold_airborne_s, rate) if odometry else 0
        self.window_frames = model.window_frames
        self.hop_frames = model.cfg.hop_frames
        self.lookahead_frames = model.cfg.lookahead_frames
        self.rate_hz = model.manifest.rate_hz
        # The mirror image's pose pass (edge.config.ModelConfig.mirror_pose), on its own thread with >= 2 CPUs.
        self.mirror_pose, self.mirror_concurrent = mirror_pose_plan(model.cfg.mirror_pose, available_cpus())
        self._mirror_pool = ThreadPoolExecutor(1, thread_name_prefix="mirror-pose") if self.mirror_concurrent else None
        self.reset()

    def close(self) -> None:
        """Stop the mirror pass's thread (if any); the estimator can still run, passes then go one after the other."""
        if self._mirror_pool is not None:
            self._mirror_pool.shutdown(wait=True)
            self._mirror_pool = None

    def warm_up(self) -> None:
        """Run the model once on a still window and discard the result: onnxruntime's first run of a session (and
        the mirror pass's first, on its thread) allocates and is 2-4x slower, measured 40 vs 17-24 ms per hop.
        Changes no state: the stream's first window is then a stream's first window as before."""
        W = self.window_frames
        channels = np.tile(np.asarray(self.model.norm.insole_mean, dtype=np.float32), (W, 1))  # (W, 50) model units
        quat = np.zeros((W, 2, 4), np.float32)
        quat[..., 0] = 1.0  # identity orientation: heading 0
        self._pass(channels, quat, 0, np.zeros((W, self.model.state_dim), np.float32))

    def reset(self) -> None:
        """Forget the history, the trajectory and the counters."""
        self._prev_x0: np.ndarray | None = None  # (W, D) normalised x0 of the last window, world frame
        self._prev_t_s = np.zeros(0)  # (W,) device times of the last window, s
        self._prev_rows = 0  # the leading rows of _prev_x0 that are estimates (the rest were never computed)
        self._last_emit_t_s = -np.inf  # device time of the newest emitted pose, s
        self._last_index = -1  # index of the newest emitted pose
        self.nonfinite_steps = 0  # regressor steps that were not finite, taken as no motion
        self._root_m: np.ndarray | None = None  # regressor root of the newest emitted pose, m, world frame
        self._still_run = 0  # emitted frames in a row with both feet at zero velocity (fixed)
        self._air_run = 0  # ... with neither foot in contact
        self.held_frames = 0  # frames whose root step the hold kept out
        if self.fusion is not None:
            self.fusion.reset()
        self.windows_run = 0
        self.restarts = 0
        self.clock_restarts = 0
        self.periodic_starts = 0
        self.periodic_ends = 0
        # The last update() was the start-up: a pass with no history (the stream's start, or a restart), or the
        # one after a periodic cold start, which finishes the frames that start left. All but the last hop of its
        # poses are old data: the start-up backlog, which edge.pose_worker keeps from the live sinks.
        self.last_start_up = False
        self._periodic_pending = False  # the last pass was a periodic cold start
        self._base_ended = False  # finish() ended the last time base: the next window starts a new one
        self._ended_window: tuple[np.ndarray, np.ndarray] | None = None  # (t_s, feet) of the window it ended with

    def _history(self, t_s: np.ndarray) -> tuple[int, np.ndarray]:
        """(H, known_x0 (W, D)): the window's leading frames already emitted, matched by device time.

        A window after a gap shorter than its history keeps what it shares with the last one; after a longer
        gap or a device clock reset (times went back: the aligner re-anchored; or :meth:`finish` ended the last
        time base) H = 0 and the history restarts.
        """
        W, tol = self.window_frames, 0.5 / self.rate_hz
        known_x0 = np.zeros((W, self.model.state_dim), dtype=np.float32)
        ended, self._base_ended = self._base_ended, False
        if self._prev_x0 is None:
            return 0, known_x0
        went_back = ended or bool(t_s[-1] < self._prev_t_s[-1] - tol)
        if went_back:
            log.info("%s: restarting the pose history", "a new time base after finish()" if ended else
                     f"window time went back {self._prev_t_s[-1] - t_s[-1]:.3f} s")  # fmt: skip
            self._last_emit_t_s = -np.inf
        H = int(np.searchsorted(t_s, self._last_emit_t_s + tol))  # t_s[:H] <= newest emitted time
        pos = np.clip(np.searchsorted(self._prev_t_s, t_s[:H] - tol), 0, W - 1)
        if H and not np.allclose(self._prev_t_s[pos], t_s[:H], rtol=0.0, atol=tol):
            H = 0  # not the frames the last window saw (cannot happen with a WindowBuffer): no history
        if H == 0:
            self.restarts += 1
            self.clock_restarts += went_back
        known_x0[:H] = self._prev_x0[pos[:H]]
        return H, known_x0

    def update(self, window: InsoleWindow, final: bool = False) -> list[PoseFrame]:
        """Run one hop on the newest window; returns the poses of the newly finished frames, oldest first.

        Args:
            window: the newest W frames (``WindowBuffer.latest()``), W = the manifest's window_frames.
            final: the stream ends with this window (a recording's last frame, the run's end): it also emits
                its last L frames, each with the future the window has (the last with none). Without it those
                frames would never be emitted; :meth:`finish`.
        Returns:
            One PoseFrame per window frame up to W-1-L newer than the last emitted pose: ``hop_frames``
            when called every hop; W - L on the first call (W - n - L on a periodic cold start, the rest on
            the next call); [] (and no model run) when there is none.
            ``index`` counts frames by device time, so it jumps over frames lost in a gap.
        Raises:
            ValueError: the window does not have W frames.
        """
        W, L = self.window_frames, self.lookahead_frames
        if window.t_s.shape != (W,):
            raise ValueError(
                f"InsoleWindow has {window.t_s.shape[0]} frames: the model needs window_frames = {W}"
            )
        t_s = window.t_s.astype(np.float64)
        if final:
            L = 0
        if self._base_ended:  # after finish(): a new time base's window, unless it is the one that ended the last
            if self._ended_with(window):
                return []
        elif final:
            if abs(t_s[-1] - self._last_emit_t_s) < 0.5 / self.rate_hz:
                return []  # its last frame is out already
        elif self._prev_x0 is not None and abs(t_s[-1] - self._prev_t_s[-1]) < 0.5 / self.rate_hz:
            return []
        H, known_x0 = self._history(t_s)
        end_period = None
        Lf = self.lookahead_frames
        # the end pass keeps H - Lf known frames: at least a hop's (the worker may have dropped the windows before)
        if final and self.model.cfg.stream_end_periodic and Lf > 0 and H - Lf >= self.hop_frames:
            force_n = window.model_channels()[:, _FORCE]
            if np.isfinite(force_n).all():  # a lost sample is no gait to continue (and would warn in the statistics)
                end_period = gait_period_frames(force_n, self.rate_hz, self.model.cfg.cold_start_min_corr)
            if end_period is not None and not gait_goes_on(force_n, end_period, Lf):
                end_period = None  # the gait stopped in the window's last frames: nothing to continue
        # a stream's start (after reset()) only, see the module doc; a final window emits all of itself at once
        return self._run(window, t_s, H, known_x0, W - L, cold_start=H == 0 and self.windows_run == 0 and not final,
                         end_period=end_period)  # fmt: skip

    def _run(self, window: InsoleWindow, t_s: np.ndarray, H: int, known_x0: np.ndarray, stop: int,
             cold_start: bool, short_period: int | None = None, end_period: int | None = None) -> list[PoseFrame]:  # fmt: skip
        """One pass over ``window`` (W frames) with its first H frames known (known_x0); emits its frames from
        the first not emitted yet up to ``stop`` (exclusive). ``cold_start``: may run a periodic cold start.
        ``short_period``: ``window`` is a short stream's ``stop`` frames padded (:meth:`_finish_short`), whose
        denoiser pass reads them inside their own gait of this stride period, frames, instead. ``end_period``: a
        stream's last window (stop = W, H - lookahead_frames >= hop_frames) whose frames keep a gait of this stride
        period that goes on through its last lookahead_frames frames (:func:`gait_goes_on`):
        both models read it moved on by lookahead_frames frames of that gait's continuation (stream end in a
        gait, module doc)."""
        W = self.window_frames
        L = W - stop  # the frames after stop are only future
        if H == 0 and self.windows_run and self.fusion is not None:
            self.fusion.restart()  # the frames since the last emitted are skipped (or the clock went back)
        self.last_start_up, self._periodic_pending = H == 0 or self._periodic_pending, False
        channels = window.model_channels()  # (W, 50)
        quat = window.feet[:, :, SL_QUAT]  # (W, 2, 4)
        # the pass emits W - n - L frames: more than a hop's, so the next window (a hop on) still has them as its
        # history (with fewer it had none, and the frames between were never emitted)
        n = min(self.model.cfg.cold_start_past_frames, W - L - self.hop_frames - 1)
        period = None
        if cold_start and H == 0 and n > 0:
            period = gait_period_frames(channels[:, _FORCE], self.rate_hz, self.model.cfg.cold_start_min_corr)
        if short_period is not None:
            # [periodic past, the stop frames, periodic future] for the pose; the regressor keeps the plain
            # padding (with the gait's: held-out runs' drift 4.4 -> 5.0 %, walks cut to 1.5 s 3.4 -> 3.0 %)
            past = round(SHORT_STREAM_PAST_SHARE * (W - stop))
            ext = periodic_extension_index(stop, W, short_period, past)
            self.periodic_starts += 1
            x0_ext, disp_m = self._pass(channels[ext], quat[ext], 0, known_x0, disp_window=(channels, quat))
            x0 = np.roll(x0_ext, -past, axis=0)  # the stop frames back at rows 0..; the rest are never emitted
        elif period is not None:
            # one pass over [periodic past, the window's first W - n frames]; it emits their first W - n - L
            # frames, and the next window continues from them as its history (one model pass per call, as always)
            self.periodic_starts += 1
            self._periodic_pending = True
            ext = np.concatenate([periodic_past_index(n, period), np.arange(W - n)])
            x0_past, disp_past = self._pass(channels[ext], quat[ext], 0, known_x0)
            x0, disp_m = np.zeros_like(x0_past), np.zeros_like(disp_past)  # rows W - n.. are never emitted
            x0[: W - n], disp_m[: W - n] = x0_past[n:], disp_past[n:]
            stop = W - n - L
        elif end_period is not None:
            # [the window's frames from Lf on, Lf frames of their gait's continuation]: the newest frames get the
            # future a window inside the stream gives them; the first Lf frames are history, emitted already
            Lf = self.lookahead_frames
            ext = periodic_extension_index(W, W + Lf, end_period, 0)[Lf:]
            self.periodic_ends += 1
            known_end = np.zeros_like(known_x0)
            known_end[: W - Lf] = known_x0[Lf:]
            x0_end, disp_end = self._pass(channels[ext], quat[ext], H - Lf, known_end)
            x0, disp_m = known_x0.copy(), np.zeros((W, 3))
            x0[Lf:], disp_m[Lf:] = x0_end[: W - Lf], disp_end[: W - Lf]
        else:
            x0, disp_m = self._pass(channels, quat, H, known_x0)
        # The root fusion reads this window's own estimate of the standing feet (it has the most future); the
        # cross-fade is for the stream's motion (fused on the blend instead: test locomotion MRPE +0.05 cm).
        fusion_rel_m = self.model.norm.denorm_joints(x0) if self.fusion is not None else None  # (W, 22, 3) m
        if self.model.cfg.crossfade_hops and H > 0:
            self._crossfade(x0, t_s, H, stop)
        joints_rel_m = self.model.norm.denorm_joints(x0)  # (W, 22, 3) root-relative, m
        joints_rel_m[:, 0] = 0.0  # the representation's root is the origin by definition
        if self._root_m is None:  # very first window: start on the floor at the origin
            self._root_m = np.array([0.0, 0.0, -float(joints_rel_m[0, :, 2].min())]) - disp_m[0]
        start = max(H, int(np.searchsorted(t_s, self._last_emit_t_s + 0.5 / self.rate_hz)))
        frames = self._emit(window, joints_rel_m, disp_m, start, stop, fusion_rel_m)
        self._prev_x0, self._prev_t_s = x0, t_s
        self._prev_rows = W - n if period is not None else W  # a periodic pass estimates the first W - n frames
        self.windows_run += 1
        return frames

    def finish(self, window: InsoleWindow) -> list[PoseFrame]:
        """The stream ends with ``window`` (the newest W frames when the source ended): the poses of its frames
        not emitted yet, up to its last frame (``update(window, final=True)``). The last L of them are read with
        less future than the stream's (the newest with none), which the model knows from every window's edge;
        held-out test walks, against holding the last frame for their future: MPJVE_legs -0.3 cm/s, drift
        -0.09 % of distance (docs/results/ablation.md, session 25). Where its forces keep a gait
        (``model.stream_end_periodic``), they read the gait's continuation as their future (module doc, Stream end
        in a gait).

        The stream may go on: the next window is then a new time base's (edge.run ends the old one this way at a
        device clock reset; module doc). Its history restarts, counted as a clock restart, while the root and the
        pose indices go on from this base's last pose; ``window`` passed again emits nothing. Call :meth:`reset`
        to start a new stream from scratch instead.

        A stream that ends before its first full window (``window`` holds the n < W frames since the stream's
        start, or since a device clock reset emptied the window buffer): its frames are read once, with no
        history, and all n are emitted. Padded to W with its last frame (:func:`edge.window.pad_frames`), as the
        model was trained on a take shorter than the window; where they keep a gait (``model.short_stream_periodic``),
        the denoiser reads them inside it instead. Under ``model.min_stream_frames`` frames nothing is emitted
        (logged; module doc, Short stream and Short stream in a gait).
        """
        full = len(window.t_s) >= self.window_frames
        frames = self.update(window, final=True) if full else self._finish_short(window)
        self._base_ended = True  # whatever window comes next starts a new time base
        self._ended_window = (window.t_s.copy(), window.feet.copy())  # a WindowBuffer's windows share its memory
        return frames

    def _ended_with(self, window: InsoleWindow) -> bool:
        """``window`` is the one :meth:`finish` ended the last time base with, passed again: the same frames, times
        and data. Times alone do not tell: a new base that starts on the same frame grid (a device rebooted twice
        within a window) has the same times as a short old one's padding had."""
        if self._ended_window is None:
            return False
        t_s, feet = self._ended_window
        return (window.t_s.shape == t_s.shape and bool(np.array_equal(window.t_s, t_s))
                and bool(np.array_equal(window.feet, feet, equal_nan=True)))  # fmt: skip

    def _finish_short(self, window: InsoleWindow) -> list[PoseFrame]:
        """:meth:`finish` on a window of n < W frames (a start: no history)."""
        W, n, tol = self.window_frames, len(window.t_s), 0.5 / self.rate_hz
        t_s = window.t_s.astype(np.float64)
        if n == 0:
            return []
        if self._ended_with(window) if self._base_ended else abs(float(t_s[-1]) - self._last_emit_t_s) < tol:
            return []  # its last frame is out already
        least = self.model.cfg.min_stream_frames
        if n < least:
            log.warning("the stream ended after %d frames (%.2f s), before its first full window: no poses, "
                        "a stream needs at least %d frames (%.2f s, model.min_stream_frames)",
                        n, n / self.rate_hz, least, least / self.rate_hz)  # fmt: skip
            return []
        if self._prev_x0 is not None:  # a window buffer holds fewer than W frames only after a clock reset
            self.restarts += 1
            self.clock_restarts += self._base_ended or bool(t_s[-1] < self._prev_t_s[-1] - tol)
            self._last_emit_t_s = -np.inf  # a new time base: none of its frames was emitted
        self._base_ended = False
        padded = window.padded(W, self.rate_hz)
        known_x0 = np.zeros((W, self.model.state_dim), dtype=np.float32)
        period = None
        if self.model.cfg.short_stream_periodic:
            period = short_stream_period_frames(window.model_channels()[:, _FORCE], self.rate_hz,
                                                self.model.cfg.cold_start_min_corr)  # fmt: skip
        log.info("the stream ended after %d frames, before its first full window (%d): its frames are read once, "
                 "%s", n, W, f"inside their gait (stride {period} frames)" if period else "padded with the last")  # fmt: skip
        frames = self._run(padded, padded.t_s.astype(np.float64), 0, known_x0, n, cold_start=False,
                           short_period=period)  # fmt: skip
        self._prev_rows = n  # the padding's rows estimate no frame
        return frames

    def _crossfade(self, x0: np.ndarray, t_s: np.ndarray, H: int, stop: int) -> None:
        """In place: the new frames x0[H:stop] (W, D normalised, world frame) fade in from the last window's
        estimate of them (its lookahead) to this window's own, linearly, reaching it at the last frame the last
        window covers.

        Why: inpainting continues the history, but not exactly. This window reads the new frames with more
        future than the last one did and places them a little differently, so the stream stepped at every hop
        seam: held-out walks' leg velocity error 24 vs 18 cm/s at the seam frame against the other four. The
        last window's estimate of the new frames joins its own emitted frames smoothly; the fade spreads the
        difference between the two estimates over the hop instead of one frame step.
        """
        tol = 0.5 / self.rate_hz
        prev_t_s, new_t_s = self._prev_t_s[: self._prev_rows], t_s[H:stop]
        if len(prev_t_s) == 0 or len(new_t_s) == 0:
            return
        pos = np.minimum(np.searchsorted(prev_t_s, new_t_s - tol), len(prev_t_s) - 1)
        covered = np.abs(prev_t_s[pos] - new_t_s) < tol
        m = len(covered) if covered.all() else int(np.argmin(covered))  # the leading new frames it covers
        if m == 0:
            return
        w = (np.arange(1, m + 1, dtype=np.float32) / m)[:, None]  # (m, 1): this window's weight
        x0[H : H + m] = w * x0[H : H + m] + (1.0 - w) * self._prev_x0[pos[:m]]

    def _pass(self, channels: np.ndarray, quat: np.ndarray, known: int, known_x0: np.ndarray,
              disp_window: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """One model pass over a window: channels (W, 50) model units, quat (W, 2, 4) the feet's orientations,
        the first ``known`` frames of known_x0 (W, D; normalised, world frame) given as history. Returns (x0 (W, D)
        normalised, world frame; displacement (W, 3) m/frame, world frame). ``disp_window`` (channels, quat) of
        another window: the one the displacement regressor reads, in its own heading frame (None: the same)."""
        heading = self._heading_rad(channels, quat)
        if heading:
            channels = rotate_model_channels(channels, -heading)
            known_x0 = self._turn(known_x0, -heading)
        norm, mirror_root = self.model.norm, self.model.cfg.mirror_root
        ins = norm.norm_insole(channels)
        known_mask = np.arange(len(channels)) < known
        # The mirror image's reading, mirrored back and averaged with the first (edge.model_frame). Its pose pass
        # draws the same x_T as the first: the average is then exactly mirror-equivariant, and it scored better
        # than a mirrored x_T (validation MPJPE_legs 4.64 vs 4.79 cm).
        ins_m = norm.norm_insole(mirror_model_channels(channels)) if self.mirror_pose or mirror_root else None
        mirrored: Future[np.ndarray] | None = None
        if self.mirror_pose:
            mirror_args = (ins_m, known_mask, self._mirror(known_x0))
            if self._mirror_pool is not None:  # concurrently with the first pass, on the second CPU
                mirrored = self._mirror_pool.submit(self.model.sample, *mirror_args)
        x0 = self.model.sample(ins, known_mask, known_x0)  # (W, D) normalised, = known_x0 on known frames
        if self.mirror_pose:
            x0_m = mirrored.result() if mirrored is not None else self.model.sample(*mirror_args)
            x0 = (0.5 * (x0 + self._mirror(x0_m))).astype(np.float32)
        if heading:
            x0 = self._turn(x0, heading)
        if disp_window is None:
            disp_heading = heading
        else:
            disp_heading = self._heading_rad(*disp_window)
            d_channels = rotate_model_channels(disp_window[0], -disp_heading) if disp_heading else disp_window[0]
            ins = norm.norm_insole(d_channels)
            ins_m = norm.norm_insole(mirror_model_channels(d_channels)) if mirror_root else None
        disp_m = norm.denorm_disp(self.model.displacement(ins)).astype(np.float64)  # (W, 3) m/frame
        if mirror_root:
            disp_mirror = mirror_vectors(norm.denorm_disp(self.model.displacement(ins_m)).astype(np.float64))
            disp_m = 0.5 * (disp_m + disp_mirror)
        if disp_heading:
            disp_m = rotate_z(disp_m, disp_heading)
        return x0, disp_m

    def _heading_rad(self, channels: np.ndarray, quat: np.ndarray) -> float:
        """The heading frame a window is read in (rad; 0.0 for a world-frame model): its feet's mean AHRS heading
        (edge.model_frame), over their loaded frames with manifest ``heading_from_contact``."""
        if not self.model.canonical_heading:
            return 0.0
        return float(window_heading_rad(foot_heading_rad(quat),
                                        channels if self.model.heading_from_contact else None))  # fmt: skip

    def _mirror(self, x_norm: np.ndarray) -> np.ndarray:
        """(W, D) normalised joints -> their mirror image's (in metres: exact for any normalisation)."""
        norm = self.model.norm
        return norm.norm_joints(mirror_joints(norm.denorm_joints(x_norm)))

    def _turn(self, x_norm: np.ndarray, angle_rad: float) -> np.ndarray:
        """(W, D) normalised joints turned about Z by angle (in metres: exact for any normalisation)."""
        norm = self.model.norm
        return norm.norm_joints(rotate_z(norm.denorm_joints(x_norm), angle_rad))

    def _holding(self, window: InsoleWindow, contact: np.ndarray, start: int, stop: int) -> np.ndarray:
        """(stop - start,) bool: the frames whose root step is kept out (root hold, module doc), counting on from
        the frames emitted before."""
        fixed = window.feet[:, :, IX_TRACK_FIXED] > 0.5  # (W, 2)
        held = np.zeros(stop - start, dtype=bool)
        for k, j in enumerate(range(start, stop)):
            self._still_run = self._still_run + 1 if fixed[j].all() else 0
            self._air_run = self._air_run + 1 if not contact[j].any() else 0
            held[k] = (0 < self.hold_still_frames <= self._still_run) or (
                0 < self.hold_airborne_frames <= self._air_run
            )
        self.held_frames += int(held.sum())
        return held

    def _emit(self, window: InsoleWindow, joints_rel_m: np.ndarray, disp_m: np.ndarray, start: int,
              stop: int, fusion_rel_m: np.ndarray | None = None) -> list[PoseFrame]:  # fmt: skip
        """PoseFrames of window frames [start, stop): global joints = root-relative joints + integrated root.
        ``fusion_rel_m`` (W, 22, 3) m: the root-relative joints the root fusion reads (default joints_rel_m)."""
        assert self._root_m is not None
        degraded = bool(window.stale.any())  # any stale frame in the window shaped this hop's poses
        contact = window.feet[:, :, IX_CONTACT] > 0.5  # (W, 2)
        steps = disp_m[start:stop].copy()  # (n, 3) m/frame
        steps[self._holding(window, contact, start, stop)] = 0.0
        bad = ~np.isfinite(steps).all(axis=1)  # the root is a running sum: one NaN step would end the output
        if bad.any():
            self.nonfinite_steps += int(bad.sum())
            steps[bad] = 0.0
        roots = self._root_m + np.cumsum(steps, axis=0)  # (n, 3) m
        foot_rate_dps = np.linalg.norm(window.feet[:, :, SL_GYRO], axis=-1).astype(np.float32)  # (W, 2)
        foot_track = window.feet[:, :, SL_ODOMETRY]  # (W, 2, 7)
        # Height: integrating the vertical displacement open loop drifts (measured: +0.5 m in 19 s). While a foot
        # has pressure contact the floor is known: the lowest foot joint (the toe base, where mocap puts the
        # floor) stands at z = 0. Only flight phases (no contact) keep the integrated height.
        for k, j in enumerate(range(start, stop)):
            if contact[j].any():
                lowest = float(joints_rel_m[j, _FOOT_JOINTS, 2].min())
                shift = -lowest - roots[k, 2]
                roots[k:, 2] += shift
        t0_s = (
            self._last_emit_t_s
            if np.isfinite(self._last_emit_t_s)
            else window.t_s[start] - 1.0 / self.rate_hz
        )
        shown = roots.copy()  # (n, 3) m: the emitted root, fused with the feet's odometry when on
        velocity = steps * self.rate_hz  # (n, 3) m/s: the emitted root's, so it integrates to it
        if self.fusion is not None:
            for k, j in enumerate(range(start, stop)):
                before = self.fusion.correction_m
                shown[k] = self.fusion.update(roots[k], (joints_rel_m if fusion_rel_m is None else fusion_rel_m)[j],
                                              window.feet[j])  # fmt: skip
                velocity[k, :2] += (self.fusion.correction_m - before) * self.rate_hz
        frames = []
        for k, j in enumerate(range(start, stop)):
            frames.append(PoseFrame(
                index=self._last_index + max(1, round((window.t_s[j] - t0_s) * self.rate_hz)) if k == 0
                else frames[-1].index + max(1, round((window.t_s[j] - window.t_s[j - 1]) * self.rate_hz)),
                t_s=float(window.t_s[j]), joints_m=(joints_rel_m[j] + shown[k]).astype(np.float32),
                root_velocity_m_s=velocity[k].astype(np.float32),
                contact=contact[j].copy(), degraded=degraded, foot_rate_dps=foot_rate_dps[j],
                foot_track=foot_track[j].copy(),
            ))  # fmt: skip
        if frames:
            self._root_m, self._last_index, self._last_emit_t_s = roots[-1], frames[-1].index, frames[-1].t_s
        return frames
