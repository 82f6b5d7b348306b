"""edge.pose_stream: one pose per input frame after warm-up, history inpainting, continuous root, determinism."""

from __future__ import annotations

import dataclasses
import itertools
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from edge.config import OdometryConfig, WindowConfig
from edge.model import PoseModel, load_manifest
from edge.pose import PoseFrame
from edge.pose_stream import StreamingPoseEstimator
from edge.skeleton import JOINT_INDEX
from edge.window import (
    FOOT_VECTOR_SIZE,
    IX_CONTACT,
    IX_TRACK_FIXED,
    IX_TRACK_TRUSTED,
    SL_FOOT_POS,
    SL_GYRO,
    SL_ODOMETRY,
    AlignedFrame,
    InsoleWindow,  # fmt: skip
    WindowBuffer,
    pad_frames,
)
from tests.edge.test_model import TINY_RUN, TINY_WINDOW, tiny_model_dir  # noqa: F401 - shared fixture

RATE_HZ = 30.0
WINDOW = WindowConfig(rate_hz=RATE_HZ, window_frames=TINY_WINDOW)


# One model pass per window (no mirror average), for the tests that follow the passes' inputs and outputs.
ONE_PASS = dataclasses.replace(TINY_RUN, mirror_pose="off", mirror_root=False)


def _estimator(model_dir: Path, precision: str = "float", run: Any = TINY_RUN) -> StreamingPoseEstimator:
    run = dataclasses.replace(run, precision=precision)  # type: ignore[arg-type]
    return StreamingPoseEstimator(PoseModel(load_manifest(model_dir, rate_hz=RATE_HZ), run, WINDOW))


def _frames(model: PoseModel, n: int, seed: int = 0, skip: range = range(0)) -> list[AlignedFrame]:
    """n aligned frames on the 30 Hz grid (index k at t = k / 30), insole channels drawn around the stats."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        if k in skip:
            continue
        feet = np.zeros((2, FOOT_VECTOR_SIZE), np.float32)
        ch = model.norm.insole_mean + model.norm.insole_std * rng.normal(size=50)
        feet[:, :25] = ch.reshape(2, 25)
        feet[:, IX_CONTACT] = [(k // 10) % 2, 1 - (k // 10) % 2]
        out.append(AlignedFrame(index=k, t_s=k / RATE_HZ, feet=feet, stale=np.zeros(2, bool)))
    return out


def _feed(est: StreamingPoseEstimator, frames: list[AlignedFrame]) -> tuple[list[PoseFrame], WindowBuffer]:
    """Feed frames through a WindowBuffer as edge.run does: update once the window is full, then every hop_frames
    frames; a device clock reset (a frame's time going back) first finishes the old time base's last window."""
    buf, poses, since = WindowBuffer(WINDOW), [], 0
    for f in frames:
        ended = buf.append(f)
        if ended is not None:
            poses += est.finish(ended)
        since += 1
        window = buf.latest()
        if window is not None and (est.windows_run == 0 or since >= est.hop_frames):
            poses += est.update(window)
            since = 0
    return poses, buf


def _stream(est: StreamingPoseEstimator, frames: list[AlignedFrame]) -> list[PoseFrame]:
    """:func:`_feed`'s poses."""
    return _feed(est, frames)[0]


def test_stream_one_pose_per_frame_after_warmup(tiny_model_dir: Path) -> None:  # noqa: F811
    est = _estimator(tiny_model_dir)
    frames = _frames(est.model, 60)
    poses = _stream(est, frames)
    L = TINY_RUN.lookahead_frames
    assert [p.index for p in poses] == list(range(60 - L))
    assert [p.t_s for p in poses] == [f.t_s for f in frames[: 60 - L]]
    assert all(p.joints_m.shape == (22, 3) and np.isfinite(p.joints_m).all() for p in poses)
    assert est.windows_run == 1 + (60 - TINY_WINDOW) // TINY_RUN.hop_frames and est.restarts == 0
    np.testing.assert_array_equal(poses[15].contact, frames[15].feet[:, IX_CONTACT] > 0.5)


@pytest.mark.parametrize("extra", [0, 3])  # the stream ends on a hop's last frame / 3 frames into the next
def test_finish_emits_the_last_frames_once_and_continues_the_stream(tiny_model_dir: Path,  # noqa: F811
                                                                    extra: int) -> None:  # fmt: skip
    est = _estimator(tiny_model_dir)
    n = TINY_WINDOW + 2 * TINY_RUN.hop_frames + extra
    frames = _frames(est.model, n)
    poses = _stream(est, frames)
    L = TINY_RUN.lookahead_frames
    assert poses[-1].index == n - 1 - L - extra  # what the hops emitted: the lookahead (and the part hop) wait
    buf = WindowBuffer(WINDOW)
    for f in frames:
        buf.append(f)
    window = buf.latest()
    assert window is not None
    tail = est.finish(window)
    assert [p.index for p in tail] == list(range(poses[-1].index + 1, n))  # every frame to the end, once
    assert all(np.isfinite(p.joints_m).all() for p in tail)
    roots = np.stack([p.root_m for p in poses + tail]).astype(np.float64)
    # the root goes on from the stream's, no jump: the tiny model's largest frame step here is 0.017 m (measured)
    assert np.abs(np.diff(roots[:, :2], axis=0)).max() < 0.05
    assert est.finish(window) == [] and est.update(window) == []  # nothing is emitted twice


def _to_the_end(est: StreamingPoseEstimator, frames: list[AlignedFrame]) -> list[PoseFrame]:
    """:func:`_stream`, then the source's end as edge.run ends it: the newest window of at most W frames
    (fewer when the stream ended before its first full window) to finish()."""
    poses, buf = _feed(est, frames)
    last = buf.latest(min(len(buf), TINY_WINDOW))
    return poses + (est.finish(last) if last is not None else [])


def test_a_stream_shorter_than_the_window_is_read_once_padded_as_training_pads_it(tiny_model_dir: Path,  # noqa: F811
                                                                                  monkeypatch) -> None:  # fmt: skip
    """A stream that ends before its first full window (W = 24 here) gets a pose for every frame it has, from one
    pass over its frames padded with the last (edge.window.pad_frames: s2m training's short takes), no history:
    the same poses as its first window gave when s2m-eval held a short take at its last frame to fill it."""
    n = 20
    est = _estimator(tiny_model_dir, run=ONE_PASS)
    frames = _frames(est.model, n)
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    sample = est.model.sample
    monkeypatch.setattr(est.model, "sample", lambda ins, known, x0: seen.append((ins, known)) or sample(ins, known, x0))
    poses = _to_the_end(est, frames)
    assert [p.index for p in poses] == list(range(n)) and [p.t_s for p in poses] == [f.t_s for f in frames]
    assert all(p.joints_m.shape == (22, 3) and np.isfinite(p.joints_m).all() for p in poses)
    assert est.windows_run == 1 and est.periodic_starts == 0 and est.last_start_up
    ((ins, known),) = seen
    channels = np.stack([f.feet[:, :25].reshape(-1) for f in frames])
    np.testing.assert_array_equal(ins, est.model.norm.norm_insole(pad_frames(channels, TINY_WINDOW)))
    assert not known.any()  # a start: no history
    np.testing.assert_array_equal(poses[7].contact, frames[7].feet[:, IX_CONTACT] > 0.5)
    assert est.finish(_to_window(frames)) == [] and est.windows_run == 1  # once
    held = _estimator(tiny_model_dir, run=ONE_PASS)  # the take held at its last frame until the window is full
    pad = [AlignedFrame(k, k / RATE_HZ, frames[-1].feet, frames[-1].stale) for k in range(n, TINY_WINDOW)]
    first = held.update(_to_window(frames + pad))
    assert held.periodic_starts == 0 and len(first) >= n
    for a, b in zip(poses, first[:n], strict=True):
        np.testing.assert_array_equal(a.joints_m, b.joints_m)


def _to_window(frames: list[AlignedFrame]) -> InsoleWindow:
    buf = WindowBuffer(WINDOW)
    for f in frames:
        buf.append(f)
    window = buf.latest(min(len(buf), TINY_WINDOW))
    assert window is not None
    return window


def test_a_short_stream_then_another_on_the_same_time_grid_both_get_their_poses(tiny_model_dir: Path) -> None:  # noqa: F811
    """A device that reboots twice within a window: a 20-frame time base, then a 22-frame one whose times start at
    0 again. The second's times equal the first's padding; it is a new base all the same (other data), and
    gets its poses. Only the very window finish() ended with, passed again, gives none."""
    est = _estimator(tiny_model_dir, run=ONE_PASS)
    first, second = _to_window(_frames(est.model, 20)), _to_window(_frames(est.model, 22, seed=1))
    assert np.array_equal(second.t_s, first.padded(TINY_WINDOW, RATE_HZ).t_s[:22])
    assert len(est.finish(first)) == 20 and est.finish(first) == []
    poses = est.finish(second)
    assert len(poses) == 22 and est.clock_restarts == 1 and est.windows_run == 2
    assert est.finish(second) == []


def test_a_stream_under_min_stream_frames_gets_no_poses_and_says_how_many_it_needs(tiny_model_dir: Path,  # noqa: F811
                                                                                    caplog) -> None:  # fmt: skip
    est = _estimator(tiny_model_dir)
    least = est.model.cfg.min_stream_frames
    assert least == 16 < TINY_WINDOW  # the shipped default (edge.config.ModelConfig)
    frames = _frames(est.model, least)
    with caplog.at_level(logging.WARNING, logger="edge.pose_stream"):
        assert est.finish(_to_window(frames[: least - 1])) == []
    assert est.windows_run == 0 and "15 frames" in caplog.text and "at least 16 frames" in caplog.text
    assert [p.index for p in est.finish(_to_window(frames))] == list(range(least))


def test_a_stream_that_ends_shortly_after_a_clock_reset_or_a_long_gap_gets_its_last_frames(
    tiny_model_dir: Path,  # noqa: F811
) -> None:
    # A device clock reset empties the window buffer: the stream ends 18 frames into the new clock, < W.
    est = _estimator(tiny_model_dir)
    before = _frames(est.model, 40)
    after = [dataclasses.replace(f, index=40 + f.index) for f in _frames(est.model, 18, seed=1)]  # times from 0
    poses = _to_the_end(est, before + after)
    old, new = poses[:40], poses[40:]
    assert [p.t_s for p in old] == [f.t_s for f in before]  # the old clock's lookahead frames too (were lost)
    assert [p.t_s for p in new] == [f.t_s for f in after] and len(new) == 18
    assert [p.index for p in poses] == list(range(58))  # output frames count on
    assert est.restarts == 1 and est.clock_restarts == 1 and all(np.isfinite(p.joints_m).all() for p in new)
    # A gap longer than the window (2 s, no frame): the last window holds frames from before it; every frame
    # after it still gets its pose.
    est = _estimator(tiny_model_dir)
    poses = _to_the_end(est, _frames(est.model, 106, skip=range(40, 100)))
    assert [p.index for p in poses] == list(range(40)) + list(range(100, 106))


def test_after_finish_the_next_window_is_a_new_time_base_even_where_its_times_overlap_the_old(
    tiny_model_dir: Path,  # noqa: F811
) -> None:
    """edge.run ends a time base with finish() at a device clock reset. A reset by little more than
    edge.samples.CLOCK_RESET_S (1 s) leaves the new base's first window (2 s with the shipped model) ending after
    the old base's last frame; read against the old base's times, its first frames looked emitted already (their
    times matched the old base's on the 30 Hz grid) and got no poses. The tiny model's window is 0.8 s: a reset by
    0.5 s here."""
    est = _estimator(tiny_model_dir)
    old = _frames(est.model, 40)
    back = 15  # frames (0.5 s): the new base's clock starts at the old base's frame 25
    new = [dataclasses.replace(f, index=40 + f.index, t_s=f.t_s + (40 - back) / RATE_HZ)
           for f in _frames(est.model, 40, seed=1)]  # fmt: skip
    poses = _to_the_end(est, old + new)
    assert [p.t_s for p in poses] == [f.t_s for f in old + new]  # every frame of both bases, once, in order
    assert [p.index for p in poses] == list(range(80))
    assert est.restarts == 1 and est.clock_restarts == 1 and all(np.isfinite(p.joints_m).all() for p in poses)


@pytest.mark.parametrize("posture", ["standing", "sitting"])
def test_root_holds_while_the_feet_say_the_body_cannot_travel(tiny_model_dir: Path, posture: str) -> None:  # noqa: F811
    model = _estimator(tiny_model_dir).model
    frames = _frames(model, 90)
    for f in frames:
        if posture == "standing":  # both loaded and at zero velocity (a stream's start: no trusted stance)
            f.feet[:, IX_CONTACT] = f.feet[:, IX_TRACK_FIXED] = 1.0
        else:  # both unloaded, moving a little
            f.feet[:, IX_CONTACT] = 0.0
    first = round({"standing": 0.5, "sitting": 1.0}[posture] * RATE_HZ) - 1  # that many frames in a row, counted
    roots = {}
    for name, odo in (("hold", OdometryConfig()), ("off", OdometryConfig(hold_still_s=0.0, hold_airborne_s=0.0))):
        est = StreamingPoseEstimator(model, odo)
        poses = _stream(est, frames)
        roots[name] = np.stack([p.root_m for p in poses]).astype(np.float64)
        vel = np.stack([p.root_velocity_m_s for p in poses]).astype(np.float64)
        later = np.array([p.index for p in poses]) >= first
        if name == "hold":
            assert est.held_frames == later.sum() > 0
            np.testing.assert_array_equal(vel[later], 0.0)
    axes = slice(0, 2) if posture == "standing" else slice(0, 3)  # standing, the floor still sets the height
    assert np.abs(roots["hold"][first:, axes] - roots["hold"][first - 1, axes]).max() == 0.0  # not a millimetre
    assert np.abs(roots["off"][first:, axes] - roots["off"][first - 1, axes]).max() > 1e-3  # the regressor moves


def test_stream_root_is_integrated_displacement_across_hops(tiny_model_dir: Path) -> None:  # noqa: F811
    est = _estimator(tiny_model_dir)
    poses = _stream(est, _frames(est.model, 60))
    roots = np.stack([p.root_m for p in poses]).astype(np.float64)
    vel = np.stack([p.root_velocity_m_s for p in poses]).astype(np.float64)
    # Horizontally the root is the integrated displacement, with no jump at hop seams.
    np.testing.assert_allclose(np.diff(roots[:, :2], axis=0), vel[1:, :2] / RATE_HZ, atol=1e-5)
    assert roots[0, :2].tolist() == [0.0, 0.0]
    # Vertically, frames with pressure contact stand on the floor: the lowest foot joint at z = 0.
    feet = [3, 4, 7, 8]
    for p in poses:
        if p.contact.any():
            assert p.joints_m[feet, 2].min() == pytest.approx(0.0, abs=1e-5)


def test_a_flight_phase_goes_on_from_the_height_the_last_contact_set(tiny_model_dir: Path) -> None:  # noqa: F811
    """No foot loaded for 10 frames (a run's flight), from mid-hop on (hops emit frames 22-25, 26-29, 30-33, ...):
    the root's height is integrated from the floor the last contact frame put it on, step by step, not from where
    the unfloored integral had got to."""
    est = _estimator(tiny_model_dir)
    frames = _frames(est.model, 60)
    for f in frames[32:42]:
        f.feet[:, IX_CONTACT] = 0.0
    poses = _stream(est, frames)
    assert [p.index for p in poses[30:43]] == list(range(30, 43))
    roots = np.stack([p.root_m for p in poses]).astype(np.float64)
    vel = np.stack([p.root_velocity_m_s for p in poses]).astype(np.float64)
    np.testing.assert_allclose(np.diff(roots[31:42, 2]), vel[32:42, 2] / RATE_HZ, atol=1e-5)
    assert np.abs(np.diff(roots[:, 2])).max() > 1e-3  # contact frames do move the height (onto the floor)


def test_poses_carry_each_frames_foot_rate_and_odometry(tiny_model_dir: Path) -> None:  # noqa: F811
    """What the foot lock and the stride sink read from a pose: the norm of each foot's gyro and its odometry
    fields, of the pose's own frame."""
    est = _estimator(tiny_model_dir)
    frames = _frames(est.model, 40)
    for f in frames:
        f.feet[:, SL_FOOT_POS] = np.array([[1.0, 2.0, 3.0], [-1.0, -2.0, -3.0]]) * f.index  # no flag set: unfused
    poses = _stream(est, frames)
    assert len(poses) > 20
    for p in poses:
        f = frames[p.index]
        np.testing.assert_allclose(p.foot_rate_dps, np.linalg.norm(f.feet[:, SL_GYRO], axis=-1), rtol=1e-6)
        assert p.foot_rate_dps.min() > 1.0  # the frames' gyro channels are drawn around the stats: not 0
        np.testing.assert_array_equal(p.foot_track, f.feet[:, SL_ODOMETRY])


def test_fused_root_velocity_integrates_to_the_fused_root(tiny_model_dir: Path) -> None:  # noqa: F811
    """With root fusion the root leaves the regressor's path; its velocity must follow (a receiver that
    integrates /loco/root/velocity gets the same trajectory as /loco/root/pos)."""
    est = _estimator(tiny_model_dir)
    model = est.model
    est = StreamingPoseEstimator(model, OdometryConfig(fusion_tau_s=0.1))
    frames = _frames(model, 90)
    for f in frames:  # the standing foot's odometry walks 1 m/s forward: the regressor's path does not
        stand = int(f.feet[1, IX_CONTACT] > 0.5)
        f.feet[stand, IX_TRACK_FIXED] = f.feet[stand, IX_TRACK_TRUSTED] = 1.0
        f.feet[:, SL_FOOT_POS.start] = f.t_s  # both feet's odometry x, m
    poses = _stream(est, frames)
    roots = np.stack([p.root_m for p in poses]).astype(np.float64)
    vel = np.stack([p.root_velocity_m_s for p in poses]).astype(np.float64)
    np.testing.assert_allclose(np.diff(roots[:, :2], axis=0), vel[1:, :2] / RATE_HZ, atol=1e-5)
    assert est.fusion is not None and np.abs(est.fusion.correction_m).max() > 0.1


def test_stream_history_is_previous_output(tiny_model_dir: Path) -> None:  # noqa: F811
    est = _estimator(tiny_model_dir, run=dataclasses.replace(ONE_PASS, crossfade_hops=False))
    calls: list[dict[str, Any]] = []
    sample = est.model.sample

    def spy(ins: np.ndarray, known: np.ndarray, known_x0: np.ndarray) -> np.ndarray:
        out = sample(ins, known, known_x0)
        calls.append({"known": known.copy(), "known_x0": known_x0.copy(), "x0": out})
        return out

    est.model.sample = spy  # type: ignore[method-assign]
    _stream(est, _frames(est.model, TINY_WINDOW + 2 * TINY_RUN.hop_frames))
    hop, H = TINY_RUN.hop_frames, TINY_WINDOW - TINY_RUN.lookahead_frames - TINY_RUN.hop_frames
    assert not calls[0]["known"].any() and len(calls) == 3
    for prev, cur in itertools.pairwise(calls):
        assert cur["known"].sum() == H and cur["known"][:H].all()
        np.testing.assert_array_equal(cur["known_x0"][:H], prev["x0"][hop : hop + H])
        np.testing.assert_array_equal(cur["x0"][:H], prev["x0"][hop : hop + H])  # inpainted frames kept


def _constant_window_model(est: StreamingPoseEstimator) -> list[np.ndarray]:
    """Make est's pose pass say the same value c on every new frame of its c-th window (the history kept):
    every window disagrees with the last by 1, the case of a stream that steps at its hop seams."""
    known_seen: list[np.ndarray] = []

    def sample(ins: np.ndarray, known: np.ndarray, known_x0: np.ndarray) -> np.ndarray:
        known_seen.append(known_x0[known].copy())
        return np.where(known[:, None], known_x0, float(len(known_seen))).astype(np.float32)

    est.model.sample = sample  # type: ignore[method-assign]
    return known_seen


def _emitted_state(est: StreamingPoseEstimator, poses: list[PoseFrame]) -> np.ndarray:
    """(n,) the normalised value of one joint channel in each emitted pose (root-relative, as the model says)."""
    j = JOINT_INDEX["LeftToeBase"]
    rel = np.stack([p.joints_m - p.root_m for p in poses])[:, j, 0]  # X
    return (rel - est.model.norm.joints_mean[3 * j]) / est.model.norm.joints_std[3 * j]


def test_hop_crossfade_spreads_each_windows_change_over_its_hop(tiny_model_dir: Path) -> None:  # noqa: F811
    """Windows that disagree by 1: without the cross-fade the stream steps by 1 at each seam and stands still
    between; with it (lookahead = hop: the last window covers every new frame) it moves 1 / hop per frame and
    reaches each window's own value at the hop's last frame, and that blend is the next window's history."""
    hop = 4
    run = dataclasses.replace(ONE_PASS, lookahead_frames=hop, cold_start_past_frames=0)
    steps = {}
    for crossfade in (False, True):
        est = _estimator(tiny_model_dir, run=dataclasses.replace(run, crossfade_hops=crossfade))
        known_seen = _constant_window_model(est)
        poses = _stream(est, _frames(est.model, TINY_WINDOW + 6 * hop))
        state = _emitted_state(est, poses)
        steady = state[TINY_WINDOW - hop - 1 :]  # from the first window's last frame on
        steps[crossfade] = np.diff(steady)
        np.testing.assert_allclose(steady[::hop], np.arange(1, len(steady[::hop]) + 1), atol=1e-4)
        if crossfade:  # the history given to the last window: the blended frames as emitted
            H = TINY_WINDOW - 2 * hop
            j = 3 * JOINT_INDEX["LeftToeBase"]
            np.testing.assert_allclose(known_seen[-1][-hop:, j], state[-2 * hop : -hop], atol=1e-4)
            assert known_seen[-1].shape[0] == H
    np.testing.assert_allclose(steps[False], np.tile([1.0, 0, 0, 0], len(steps[False]) // hop), atol=1e-4)
    np.testing.assert_allclose(steps[True], 1.0 / hop, atol=1e-4)


def test_hop_crossfade_blends_only_frames_the_last_window_estimated(tiny_model_dir: Path) -> None:  # noqa: F811
    """Lookahead shorter than the hop: only the first L new frames have an earlier estimate (fade over those),
    the rest are the window's own; after a periodic cold start, whose pass estimates only the window's first
    W - n frames, the next window fades over those frames only."""
    hop, L, W = TINY_RUN.hop_frames, TINY_RUN.lookahead_frames, TINY_WINDOW
    est = _estimator(tiny_model_dir, run=dataclasses.replace(ONE_PASS, cold_start_past_frames=0))
    _constant_window_model(est)
    state = _emitted_state(est, _stream(est, _frames(est.model, W + 3 * hop)))
    c = 3.0  # the third window's new frames: half-way from window 2's value on the first, then its own
    np.testing.assert_allclose(state[W - L + hop : W - L + 2 * hop], [c - 0.5, c, c, c], atol=1e-4)
    # the periodic pass's rows past W - n were never computed: not blended in
    x0 = np.full((W, est.model.state_dim), 5.0, np.float32)
    est._prev_x0, est._prev_t_s, est._prev_rows = np.zeros_like(x0), np.arange(W) / RATE_HZ, W - 10
    later = np.arange(W) / RATE_HZ + 20 / RATE_HZ  # a window 20 frames on: its frames 0..3 are the last's 20..23
    est._crossfade(x0, later, 0, 4)
    np.testing.assert_array_equal(x0, 5.0)


def test_root_fusion_reads_each_windows_own_feet_not_the_crossfade(tiny_model_dir: Path) -> None:  # noqa: F811
    """The cross-fade changes the emitted joints, not the fused root: the fusion places the root from the
    window's own estimate of the standing feet (the one with the most future)."""
    roots = {}
    for crossfade in (False, True):
        run = dataclasses.replace(ONE_PASS, crossfade_hops=crossfade, cold_start_past_frames=0)
        model = PoseModel(load_manifest(tiny_model_dir, rate_hz=RATE_HZ), run, WINDOW)
        est = StreamingPoseEstimator(model, OdometryConfig(fusion_tau_s=0.1))
        _constant_window_model(est)  # new frames that do not depend on the history: the same either way
        frames = _frames(model, 60)
        for f in frames:  # the standing foot's odometry walks 1 m/s forward
            stand = int(f.feet[1, IX_CONTACT] > 0.5)
            f.feet[stand, IX_TRACK_FIXED] = f.feet[stand, IX_TRACK_TRUSTED] = 1.0
            f.feet[:, SL_FOOT_POS.start] = f.t_s
        poses = _stream(est, frames)
        roots[crossfade] = np.stack([p.root_m for p in poses])
        joints = np.stack([p.joints_m - p.root_m for p in poses])
        roots[(crossfade, "joints")] = joints
        assert est.fusion is not None and np.abs(est.fusion.correction_m).max() > 0.1
    np.testing.assert_allclose(roots[True][:, :2], roots[False][:, :2], atol=1e-6)
    assert np.abs(roots[(True, "joints")] - roots[(False, "joints")]).max() > 1e-3  # the stream did change


def test_stream_is_deterministic(tiny_model_dir: Path) -> None:  # noqa: F811
    runs = [
        _stream(_estimator(tiny_model_dir), _frames(_estimator(tiny_model_dir).model, 40)) for _ in range(2)
    ]
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a.joints_m, b.joints_m)


def test_stream_gap_indices_follow_device_time(tiny_model_dir: Path) -> None:  # noqa: F811
    est = _estimator(tiny_model_dir)
    poses = _stream(est, _frames(est.model, 100, skip=range(40, 68)))  # no frame for 0.93 s
    assert all(p.index == round(p.t_s * RATE_HZ) for p in poses)
    idx = [p.index for p in poses]
    assert idx == sorted(set(idx)) and idx[-1] == 100 - 1 - TINY_RUN.lookahead_frames
    assert not set(range(40, 68)) & set(idx) and est.restarts == 0  # windows still share emitted frames


def _window_at(first_frame: int) -> InsoleWindow:
    feet = np.zeros((TINY_WINDOW, 2, FOOT_VECTOR_SIZE), np.float32)
    t_s = (first_frame + np.arange(TINY_WINDOW)) / RATE_HZ
    return InsoleWindow(t_s=t_s, feet=feet, stale=np.zeros((TINY_WINDOW, 2), bool))


def test_stream_long_gap_or_clock_reset_restarts_history(tiny_model_dir: Path) -> None:  # noqa: F811
    est, L = _estimator(tiny_model_dir), TINY_RUN.lookahead_frames
    est.update(_window_at(0))
    assert est.last_start_up  # the stream's start: its poses but the last hop are the start-up backlog
    hop = TINY_RUN.hop_frames
    first = est.update(_window_at(hop))
    assert first and not est.last_start_up
    later = est.update(_window_at(100))  # shares no frame with the last window: no history
    assert est.restarts == 1 and est.clock_restarts == 0 and len(later) == TINY_WINDOW - L and est.last_start_up
    assert later[0].index == 100 and later[0].index - first[-1].index == 100 - (hop + TINY_WINDOW - L - 1)
    np.testing.assert_allclose(
        later[0].root_m - first[-1].root_m, later[0].root_velocity_m_s / RATE_HZ, atol=1e-5
    )
    reset = est.update(_window_at(-50))  # device clock restarted: times went back
    assert est.restarts == 2 and est.clock_restarts == 1
    assert len(reset) == TINY_WINDOW - L and reset[0].index == later[-1].index + 1


def test_stream_stale_frame_marks_hop_degraded(tiny_model_dir: Path) -> None:  # noqa: F811
    est = _estimator(tiny_model_dir)
    frames = _frames(est.model, 40)
    frames[30] = dataclasses.replace(frames[30], stale=np.array([True, False]))
    poses = _stream(est, frames)
    assert not any(p.degraded for p in poses[:22])  # from windows that ended before frame 30
    assert poses[-1].degraded


def test_stream_wrong_window_length_and_repeat_window(tiny_model_dir: Path) -> None:  # noqa: F811
    est = _estimator(tiny_model_dir)
    feet = np.zeros((TINY_WINDOW, 2, FOOT_VECTOR_SIZE), np.float32)
    window = InsoleWindow(
        t_s=np.arange(TINY_WINDOW) / RATE_HZ, feet=feet, stale=np.zeros((TINY_WINDOW, 2), bool)
    )
    assert len(est.update(window)) == TINY_WINDOW - TINY_RUN.lookahead_frames
    assert est.update(window) == []  # no new frame: nothing to emit, no model run
    short = InsoleWindow(t_s=window.t_s[:10], feet=feet[:10], stale=window.stale[:10])
    with pytest.raises(ValueError, match="needs window_frames = 24"):
        est.update(short)


def test_stream_int8_close_to_float(tiny_model_dir: Path) -> None:  # noqa: F811
    f32, i8 = _estimator(tiny_model_dir), _estimator(tiny_model_dir, "int8")
    frames = _frames(f32.model, 48)
    a, b = _stream(f32, frames), _stream(i8, frames)
    rel = [(p.joints_m - p.root_m) for p in a], [(p.joints_m - p.root_m) for p in b]
    err_m = np.mean([np.linalg.norm(x - y, axis=-1).mean() for x, y in zip(*rel, strict=True)])
    spread_m = np.mean([np.linalg.norm(x, axis=-1).mean() for x in rel[0]])
    assert 0.0 < err_m < 0.03 * spread_m  # measured 0.010 x the spread (onnxruntime 1.32, the tiny model)


# ---- cold start with a periodic past ---------------------------------------------------------------------------


def _gait_forces(frames: int, period: int, stop_at: int | None = None) -> np.ndarray:
    """(frames, 2) N: each foot loaded 62 % of every stride (a walk's stance), the feet half a stride apart;
    still from frame stop_at."""
    k = np.arange(frames, dtype=np.float64)
    if stop_at is not None:
        k = np.minimum(k, stop_at)
    phase = np.stack([k / period, k / period + 0.5], axis=1) % 1.0
    return np.where(phase < 0.62, np.sin(np.pi * phase / 0.62), 0.0) * 800.0


def test_gait_period_is_the_stride_and_only_a_gait_has_one() -> None:
    from edge.pose_stream import gait_period_frames

    for period in (20, 33, 40):  # a run, a walk, a slow walk at 30 Hz
        assert gait_period_frames(_gait_forces(60, period), RATE_HZ, 0.7) in (period - 1, period, period + 1)
    rng = np.random.default_rng(0)
    assert gait_period_frames(np.full((60, 2), 400.0), RATE_HZ, 0.7) is None  # standing
    assert gait_period_frames(rng.normal(400.0, 50.0, (60, 2)), RATE_HZ, 0.7) is None  # no rhythm
    assert gait_period_frames(_gait_forces(60, 33, stop_at=40), RATE_HZ, 0.7) is None  # a walk that stops
    lifted = _gait_forces(60, 33)
    lifted[:, 1] = 0.0
    assert gait_period_frames(lifted, RATE_HZ, 0.7) is None  # one foot never loaded


def test_periodic_past_reads_the_window_one_period_later() -> None:
    from edge.pose_stream import periodic_past_index

    for n, period in ((25, 33), (25, 20), (8, 13)):
        idx = periodic_past_index(n, period)
        t = np.arange(-n, 0)
        assert idx.shape == (n,) and idx.min() >= 0 and idx.max() < period + n
        assert np.all((idx - t) % period == 0) and np.all(idx - t > 0)


def test_strike_period_is_the_stride_between_one_foots_heel_strikes_or_two_steps() -> None:
    from edge.pose_stream import strike_period_frames

    for frames, period in ((30, 21), (40, 33)):  # a 1 s run clip (1.5 strides), a walk: each foot strikes once or twice
        assert strike_period_frames(_gait_forces(frames, period), RATE_HZ) in (period - 1, period, period + 1)
    # 36 frames of a 33-frame walk: the right foot strikes at 17, the left at 33, neither twice: twice the step
    assert strike_period_frames(_gait_forces(36, 33), RATE_HZ) in (32, 33, 34)
    assert strike_period_frames(np.full((40, 2), 400.0), RATE_HZ) is None  # standing: no strike
    assert strike_period_frames(_gait_forces(14, 33), RATE_HZ) is None  # no whole step yet
    flicker = _gait_forces(40, 21)
    flicker[[5, 27], 0] = 0.0  # one frame's dropout mid-stance: no strike (67 ms debounce)
    assert strike_period_frames(flicker, RATE_HZ) in (20, 21, 22)
    rng = np.random.default_rng(0)
    assert strike_period_frames(rng.choice([0.0, 800.0], (40, 2)), RATE_HZ) is None  # loads at random
    shuffle = np.zeros((45, 2))
    for a, b in ((3, 8), (15, 20), (40, 45)):  # one foot's strikes 12 and 25 frames apart: no steady rhythm
        shuffle[a:b, 0] = 600.0
    assert strike_period_frames(shuffle, RATE_HZ) is None
    fast = np.zeros((40, 2))
    for a in (3, 9, 15, 21, 27, 33):  # a strike every 6 frames (0.2 s): quicker than any stride
        fast[a : a + 3, 0] = 600.0
    assert strike_period_frames(fast, RATE_HZ) is None
    broken = _gait_forces(40, 21)
    broken[10:14] = np.nan  # lost samples mid-stance: not a lift-off and a strike, no period
    assert strike_period_frames(broken, RATE_HZ) is None


def test_periodic_extension_puts_a_streams_frames_inside_their_own_gait() -> None:
    from edge.pose_stream import periodic_extension_index, short_stream_period_frames

    for n, frames, period, past in ((30, 60, 21, 9), (26, 60, 26, 0), (20, 24, 13, 1), (40, 60, 33, 20)):
        idx = periodic_extension_index(n, frames, period, past)
        t = np.arange(-past, frames - past)  # each row's time, frames, relative to the stream's first frame
        assert idx.shape == (frames,) and idx.min() >= 0 and idx.max() < n
        np.testing.assert_array_equal(idx[past : past + n], np.arange(n))
        assert np.all((idx - t) % period == 0)  # every row a whole number of strides from its own time
        assert np.all(np.abs(idx - t)[t >= n] <= period + (frames - past - n))
    # no gait: two steps and a stop (a still tail), one foot tapping while the other stands
    assert short_stream_period_frames(_gait_forces(40, 22, stop_at=24), RATE_HZ, 0.7) is None
    tapping = np.full((40, 2), 600.0)
    tapping[:, 0] = 0.0
    tapping[[3, 4, 5, 6, 23, 24, 25, 26], 0] = 500.0
    assert short_stream_period_frames(tapping, RATE_HZ, 0.7) is None
    # a stream shorter than its stride has none to copy
    assert short_stream_period_frames(_gait_forces(30, 40), RATE_HZ, 0.7) is None
    assert short_stream_period_frames(_gait_forces(30, 21), RATE_HZ, 0.7) in (20, 21, 22)


def test_a_short_stream_that_keeps_a_gait_is_read_inside_it(tiny_model_dir: Path) -> None:  # noqa: F811
    """A stream that ends before its first full window with a gait in its forces: the denoiser reads its n
    frames with a periodic past and future around them (SHORT_STREAM_PAST_SHARE of the padding before), each
    pose the pass's row for its frame; the displacement regressor reads the plain padding (last frame held)."""
    from edge.pose_stream import SHORT_STREAM_PAST_SHARE, periodic_extension_index, short_stream_period_frames
    from edge.window import IX_FORCE

    n, W, stride = 20, TINY_WINDOW, 13
    est = _estimator(tiny_model_dir, run=ONE_PASS)
    frames = _frames(est.model, n)
    for f, row in zip(frames, _gait_forces(n, stride), strict=True):
        f.feet[:, IX_FORCE] = row
    samples: list[tuple[np.ndarray, np.ndarray]] = []
    disp_inputs: list[np.ndarray] = []
    sample, displacement = est.model.sample, est.model.displacement
    est.model.sample = lambda ins, known, x0: samples.append((ins, sample(ins, known, x0))) or samples[-1][1]  # type: ignore[method-assign]
    est.model.displacement = lambda ins: disp_inputs.append(ins) or displacement(ins)  # type: ignore[method-assign]
    poses = _to_the_end(est, frames)
    channels = np.stack([f.feet[:, :25].reshape(-1) for f in frames])
    period = short_stream_period_frames(channels[:, [IX_FORCE, 25 + IX_FORCE]], RATE_HZ,
                                        est.model.cfg.cold_start_min_corr)  # fmt: skip
    assert period in (12, 13, 14)  # strikes at 7 (right) and 14 (left): twice the step
    past = round(SHORT_STREAM_PAST_SHARE * (W - n))
    assert [p.index for p in poses] == list(range(n)) and est.windows_run == 1 and est.periodic_starts == 1
    ((ins, x0),) = samples
    norm = est.model.norm
    np.testing.assert_allclose(ins, norm.norm_insole(channels[periodic_extension_index(n, W, period, past)]), atol=1e-6)
    (disp_in,) = disp_inputs
    np.testing.assert_allclose(disp_in, norm.norm_insole(pad_frames(channels, W)), atol=1e-6)
    rel = norm.denorm_joints(x0)[past : past + n]  # (n, 22, 3): the pass's rows for the stream's frames
    for p, r in zip(poses, rel, strict=True):
        np.testing.assert_allclose(p.joints_m[1:] - p.joints_m[0], r[1:], atol=1e-5)
    # with both mirror averages (the shipped setting): the regressor's two reads are the padding and its mirror
    from edge.model_frame import mirror_model_channels

    mirrored = _estimator(tiny_model_dir, run=dataclasses.replace(TINY_RUN, mirror_pose="on"))
    reads: list[np.ndarray] = []
    m_disp = mirrored.model.displacement
    mirrored.model.displacement = lambda ins: reads.append(ins) or m_disp(ins)  # type: ignore[method-assign]
    both = _to_the_end(mirrored, frames)
    assert [p.index for p in both] == list(range(n)) and mirrored.periodic_starts == 1
    assert all(np.isfinite(p.joints_m).all() and np.isfinite(p.root_m).all() for p in both)
    padded = pad_frames(channels, W)
    np.testing.assert_allclose(reads[0], norm.norm_insole(padded), atol=1e-6)
    np.testing.assert_allclose(reads[1], norm.norm_insole(mirror_model_channels(padded)), atol=1e-6)
    # off: the plain padding for both models, as a stream without a gait
    off = _estimator(tiny_model_dir, run=dataclasses.replace(ONE_PASS, short_stream_periodic=False))
    seen: list[np.ndarray] = []
    plain_sample = off.model.sample
    off.model.sample = lambda ins, known, x0: seen.append(ins) or plain_sample(ins, known, x0)  # type: ignore[method-assign]
    assert len(_to_the_end(off, frames)) == n and off.periodic_starts == 0
    np.testing.assert_allclose(seen[0], norm.norm_insole(pad_frames(channels, W)), atol=1e-6)


def _spy_passes(est: StreamingPoseEstimator) -> tuple[list[tuple[np.ndarray, ...]], list[np.ndarray], list[np.ndarray]]:
    """Record est's model passes: (ins, known, known_x0, x0) of every denoiser pass, and the displacement
    regressor's inputs and outputs."""
    calls: list[tuple[np.ndarray, ...]] = []
    disp_in: list[np.ndarray] = []
    disp_out: list[np.ndarray] = []
    sample, displacement = est.model.sample, est.model.displacement

    def spy_sample(ins: np.ndarray, known: np.ndarray, known_x0: np.ndarray) -> np.ndarray:
        out = sample(ins, known, known_x0)
        calls.append((ins.copy(), known.copy(), known_x0.copy(), out))
        return out

    def spy_disp(ins: np.ndarray) -> np.ndarray:
        disp_in.append(ins.copy())
        disp_out.append(displacement(ins))
        return disp_out[-1]

    est.model.sample, est.model.displacement = spy_sample, spy_disp  # type: ignore[method-assign]
    return calls, disp_in, disp_out


def test_cold_start_on_a_gait_runs_a_periodic_past_first(tiny_model_dir: Path) -> None:  # noqa: F811
    """The first window of a periodic gait runs once, over [periodic past, its first W - n frames], and emits
    their first W - n - L frames; the next window takes them as its history and emits the rest."""
    from edge.pose_stream import periodic_past_index
    from edge.window import IX_FORCE

    n, period, W, L = 8, 13, TINY_WINDOW, TINY_RUN.lookahead_frames
    hop = TINY_RUN.hop_frames
    run = dataclasses.replace(ONE_PASS, cold_start_past_frames=n)
    est = StreamingPoseEstimator(PoseModel(load_manifest(tiny_model_dir, rate_hz=RATE_HZ), run, WINDOW))
    frames = _frames(est.model, W + hop)
    force = _gait_forces(W + hop, period)
    for f, row in zip(frames, force, strict=True):
        f.feet[:, IX_FORCE] = row
    calls, _, disps = _spy_passes(est)
    buf = WindowBuffer(WINDOW)
    for f in frames[:W]:
        buf.append(f)
    window0 = buf.latest()
    assert window0 is not None
    first = est.update(window0)
    k = W - n - L
    assert len(calls) == 1 and est.periodic_starts == 1 and [p.index for p in first] == list(range(k))
    assert est.last_start_up
    ins_p, known_p, _, x0_p = calls[0]
    assert not known_p.any()
    ins_w = est.model.norm.norm_insole(window0.model_channels())
    np.testing.assert_allclose(ins_p[:n], ins_w[periodic_past_index(n, period)], rtol=0, atol=1e-6)  # one period on
    np.testing.assert_allclose(ins_p[n:], ins_w[: W - n], rtol=0, atol=1e-6)
    roots = np.stack([p.root_m for p in first]).astype(np.float64)
    past_disp = est.model.norm.denorm_disp(disps[0])  # (W, 3) m/frame of the periodic pass
    np.testing.assert_allclose(np.diff(roots[:, :2], axis=0), past_disp[n + 1 : n + k, :2], atol=1e-5)
    # the next window: the emitted frames are its history, it emits the rest up to W + hop - 1 - L
    for f in frames[W:]:
        buf.append(f)
    window1 = buf.latest()
    assert window1 is not None
    second = est.update(window1)
    assert [p.index for p in second] == list(range(k, W + hop - L)) and est.restarts == 0
    assert est.last_start_up  # it finishes the start's frames: the start-up backlog too (edge/pose_worker.py)
    for f in _frames(est.model, W + 2 * hop)[W + hop :]:
        buf.append(f)
    window2 = buf.latest()
    assert window2 is not None and len(est.update(window2)) == hop and not est.last_start_up
    _, known_1, known_x0_1, _ = calls[1]
    H = k - hop  # window 1 starts hop frames later
    assert known_1.sum() == H and known_1[:H].all()
    np.testing.assert_array_equal(known_x0_1[:H], x0_p[n + hop : n + k])
    # off, or a window without a rhythm: the plain cold start
    plain = StreamingPoseEstimator(PoseModel(load_manifest(tiny_model_dir, rate_hz=RATE_HZ),
                                             dataclasses.replace(run, cold_start_past_frames=0), WINDOW))  # fmt: skip
    assert len(plain.update(window0)) == W - L and plain.periodic_starts == 0
    noise = StreamingPoseEstimator(PoseModel(load_manifest(tiny_model_dir, rate_hz=RATE_HZ), run, WINDOW))
    assert len(_stream(noise, _frames(noise.model, W))) == W - L and noise.periodic_starts == 0


def test_a_stream_that_ends_in_a_gait_reads_its_last_frames_with_the_gaits_continuation(
        tiny_model_dir: Path) -> None:  # noqa: F811
    """finish() on a window whose forces keep a gait: both models read it moved on by L frames, the last L a
    copy of the frames one stride back; its first H - L rows are the history, and each pose is the pass's row
    for its frame. Off, without a gait, or with no history (the stream's only window): the window as it is."""
    from edge.pose_stream import periodic_extension_index
    from edge.window import IX_FORCE

    W, L, hop, period = TINY_WINDOW, TINY_RUN.lookahead_frames, TINY_RUN.hop_frames, 13
    run = dataclasses.replace(ONE_PASS, cold_start_past_frames=0, crossfade_hops=False)  # poses = the pass's rows
    n = W + 2 * hop + 1  # the last hop is one frame in: the final window emits 1 + L frames

    def gait_frames(model: PoseModel) -> list[AlignedFrame]:
        frames = _frames(model, n)
        for f, row in zip(frames, _gait_forces(n, period), strict=True):
            f.feet[:, IX_FORCE] = row
        return frames

    def spied(cfg: Any) -> tuple[StreamingPoseEstimator, list[tuple[np.ndarray, ...]], list[np.ndarray],
                                 list[np.ndarray]]:  # fmt: skip
        est = StreamingPoseEstimator(PoseModel(load_manifest(tiny_model_dir, rate_hz=RATE_HZ), cfg, WINDOW))
        return (est, *_spy_passes(est))

    est, calls, disps, outs = spied(run)
    frames = gait_frames(est.model)
    poses = _to_the_end(est, frames)
    assert [p.index for p in poses] == list(range(n)) and est.periodic_ends == 1
    window = np.stack([f.feet[:, :25].reshape(-1) for f in frames[n - W :]])  # the final window's channels
    norm = est.model.norm
    ext = periodic_extension_index(W, W + L, period, 0)[L:]
    np.testing.assert_array_equal(ext[-L:], np.arange(W, W + L) - period)  # one stride back
    ins, known, known_x0, x0 = calls[-1]
    np.testing.assert_allclose(ins, norm.norm_insole(window[ext]), atol=1e-6)
    np.testing.assert_allclose(disps[-1], norm.norm_insole(window[ext]), atol=1e-6)  # the regressor's read too
    H = W - 1 - L  # the frames of the final window the hops emitted
    assert known.sum() == H - L and known[: H - L].all()
    _, _, _, x0_before = calls[-2]  # the window before started one frame earlier (the last hop is one frame in)
    np.testing.assert_array_equal(known_x0[: H - L], x0_before[1 + L : 1 + H])
    rel = norm.denorm_joints(x0)[H - L : W - L]  # the pass's rows for the frames it emits, H.. of the window
    tail = poses[n - (W - H) :]
    assert len(tail) == W - H == 1 + L
    for p, r in zip(tail, rel, strict=True):
        np.testing.assert_allclose(p.joints_m[1:] - p.joints_m[0], r[1:], atol=1e-5)
    steps = norm.denorm_disp(outs[-1])[H - L : W - L]  # the root's steps, from the same rows
    roots = np.stack([p.root_m for p in poses[n - (W - H) - 1 :]]).astype(np.float64)
    np.testing.assert_allclose(np.diff(roots[:, :2], axis=0), steps[:, :2], atol=1e-5)
    # off; a stream without a gait; a stream whose only window is its last (no history to move past)
    off, off_calls, _, _ = spied(dataclasses.replace(run, stream_end_periodic=False))
    assert len(_to_the_end(off, gait_frames(off.model))) == n and off.periodic_ends == 0
    np.testing.assert_allclose(off_calls[-1][0], norm.norm_insole(window), atol=1e-6)
    noise, _, _, _ = spied(run)
    assert len(_to_the_end(noise, _frames(noise.model, n))) == n and noise.periodic_ends == 0
    single, single_calls, _, _ = spied(run)
    buf = WindowBuffer(WINDOW)
    for f in gait_frames(single.model)[:W]:
        buf.append(f)
    last = buf.latest()
    assert last is not None and len(single.finish(last)) == W and single.periodic_ends == 0
    np.testing.assert_allclose(single_calls[-1][0], norm.norm_insole(last.model_channels()), atol=1e-6)


def test_a_gait_goes_on_at_the_end_only_while_its_last_frames_repeat_the_stride_before() -> None:
    """gait_goes_on: a steady gait does; feet that stand still, or forces held, over the last frames do not,
    however well the window as a whole repeats (gait_period_frames still finds the stride)."""
    from edge.pose_stream import gait_goes_on, gait_period_frames

    for period in (20, 33, 40):
        walk = _gait_forces(60, period)
        assert gait_period_frames(walk, RATE_HZ, 0.7) == period and gait_goes_on(walk, period, 5)
        standing = walk.copy()
        standing[-4:] = 400.0  # both feet down at half the range from 4 of the last 5 frames on
        assert gait_period_frames(standing, RATE_HZ, 0.7) is not None and not gait_goes_on(standing, period, 5)
        held = _gait_forces(60, period, stop_at=54)  # each foot's force held from frame 54 on
        assert not gait_goes_on(held, period, 5)
        noisy = walk + np.random.default_rng(period).normal(0.0, 20.0, walk.shape)  # 2.5 % of the range
        assert gait_goes_on(noisy, period, 5)
    assert not gait_goes_on(_gait_forces(60, 33), 33, 28)  # no stride before the frames: nothing to compare
    lost = _gait_forces(60, 33)
    lost[-1, 0] = np.nan
    assert not gait_goes_on(lost, 33, 5)


@pytest.mark.parametrize("case", ["stops", "windows dropped", "windows dropped, a hop left", "on a hop, then a new time base"])
def test_a_stream_end_reads_its_gaits_continuation_only_where_it_goes_on(tiny_model_dir: Path,  # noqa: F811
                                                                        case: str) -> None:  # fmt: skip
    """The stream end in a gait, with the shipped settings (mirror average, cross-fade): the walk that stops in
    its last frames, and the final window that keeps less than a hop of history once the worker dropped the
    windows before it, read the window as it is (with a hop of it left, the continuation); a stream that ends
    exactly on a hop reads its continuation, and
    a new time base after it goes on, its indices after the first's, and ends in its gait too."""
    from edge.window import IX_FORCE

    W, L, hop, period = TINY_WINDOW, TINY_RUN.lookahead_frames, TINY_RUN.hop_frames, 13
    est = StreamingPoseEstimator(PoseModel(load_manifest(tiny_model_dir, rate_hz=RATE_HZ),
                                           dataclasses.replace(TINY_RUN, mirror_pose="on", cold_start_past_frames=0),
                                           WINDOW))  # fmt: skip
    known: list[int] = []  # the known frames of each denoiser pass (the mirror's pass too)
    sample = est.model.sample
    est.model.sample = lambda ins, k, x0: known.append(int(k.sum())) or sample(ins, k, x0)  # type: ignore[method-assign]
    # the last hop on the last frame; or the final window 17 / 16 frames on from the first, the hops between lost
    n = {"windows dropped": W + 17, "windows dropped, a hop left": W + 16}.get(case, W + 3 * hop)
    frames = _frames(est.model, n)
    forces = _gait_forces(n, period, stop_at=n - 4 if case == "stops" else None)
    for f, row in zip(frames, forces, strict=True):
        f.feet[:, IX_FORCE] = row
    if case.startswith("windows dropped"):
        buf, wins = WindowBuffer(WINDOW), {}
        for f in frames:
            buf.append(f)
            wins[f.index] = buf.latest()
        first = est.update(wins[W - 1])  # emits frames 0..W - L - 1
        tail = est.finish(wins[n - 1])  # the hops between never ran: the final window starts at frame n - W
        H = W - L - (n - W)
        if case == "windows dropped":
            assert 0 < H - L < hop and est.periodic_ends == 0 and known[-1] == H
        else:
            assert H - L == hop and est.periodic_ends == 1 and known[-1] == H - L
        assert [p.index for p in first + tail] == list(range(n))
        return
    poses = _to_the_end(est, frames)
    assert [p.index for p in poses] == list(range(n))
    assert all(np.isfinite(p.joints_m).all() and np.isfinite(p.root_m).all() for p in poses)
    if case == "stops":
        assert est.periodic_ends == 0 and known[-1] == W - L  # the plain pass: H = W - L frames emitted before
        return
    assert est.periodic_ends == 1 and known[-1] == W - 2 * L  # H = W - L emitted, L of them moved past
    later = [AlignedFrame(f.index, f.t_s - 5.0, f.feet.copy(), f.stale.copy()) for f in frames]  # clock reset
    more = _to_the_end(est, later)
    assert [p.index for p in more] == list(range(n, 2 * n)) and est.periodic_ends == 2 and est.clock_restarts == 1


def test_a_cold_start_with_a_long_periodic_past_still_emits_every_frame(tiny_model_dir: Path) -> None:  # noqa: F811
    """cold_start_past_frames above what the window can spare (the tiny model's 24-frame window, the default 25):
    the periodic past is cut so that its pass emits more than a hop's frames, which the next window takes as its
    history; with fewer the next window had none and the frames between were never emitted."""
    from edge.window import IX_FORCE

    W = TINY_WINDOW
    est = _estimator(tiny_model_dir, run=dataclasses.replace(ONE_PASS, cold_start_past_frames=W))
    n = W + 3 * TINY_RUN.hop_frames
    frames = _frames(est.model, n)
    for f, row in zip(frames, _gait_forces(n, 13), strict=True):
        f.feet[:, IX_FORCE] = row
    poses = _to_the_end(est, frames)
    assert est.periodic_starts == 1 and est.restarts == 0
    assert [p.index for p in poses] == list(range(n))


def test_mirror_pose_plan_uses_a_second_cpu_or_stays_off_on_one() -> None:
    from edge.pose_stream import mirror_pose_plan

    assert mirror_pose_plan("auto", 1) == (False, False)  # one core: the latency of one pass, as before
    assert mirror_pose_plan("auto", 4) == (True, True)
    assert mirror_pose_plan("on", 1) == (True, False)  # asked for: the two passes one after the other
    assert mirror_pose_plan("on", 2) == (True, True)
    assert mirror_pose_plan("off", 8) == (False, False)


def test_mirror_pass_on_a_second_thread_gives_the_same_poses(tiny_model_dir: Path,  # noqa: F811
                                                             monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    import edge.pose_stream as ps

    run = dataclasses.replace(TINY_RUN, mirror_pose="on")
    out = {}
    for cpus in (1, 2):
        monkeypatch.setattr(ps, "available_cpus", lambda n=cpus: n)
        est = _estimator(tiny_model_dir, run=run)
        assert (est._mirror_pool is not None) == (cpus == 2)
        out[cpus] = np.stack([p.joints_m for p in _stream(est, _frames(est.model, 40))])
        est.close()
        assert est._mirror_pool is None
        assert len(est.update(_latest(est, _frames(est.model, TINY_WINDOW)))) > 0  # after close: one thread
    np.testing.assert_array_equal(out[1], out[2])
    plain = _estimator(tiny_model_dir, run=ONE_PASS)
    assert np.abs(np.stack([p.joints_m for p in _stream(plain, _frames(plain.model, 40))]) - out[1]).max() > 1e-3


def _latest(est: StreamingPoseEstimator, frames: list[AlignedFrame]) -> InsoleWindow:
    est.reset()
    buf = WindowBuffer(WINDOW)
    for f in frames:
        buf.append(f)
    window = buf.latest()
    assert window is not None
    return window


def test_warm_up_changes_nothing_the_stream_then_emits(tiny_model_dir: Path) -> None:  # noqa: F811
    cold, warm = _estimator(tiny_model_dir), _estimator(tiny_model_dir)
    warm.warm_up()
    assert warm.windows_run == 0 and warm._prev_x0 is None
    a, b = (np.stack([p.joints_m for p in _stream(e, _frames(e.model, 40))]) for e in (cold, warm))
    np.testing.assert_array_equal(a, b)
