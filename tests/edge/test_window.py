"""Two-foot alignment onto the model clock and the bounded window ring buffer."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.config import WindowConfig
from edge.foot_odometry import FootTrack
from edge.orientation import FootState, OrientationFlag
from edge.samples import Side, make_sample
from edge.window import (
    FOOT_VECTOR_SIZE,
    IX_CONTACT,
    IX_FORCE,
    IX_TRACK_EPOCH,
    IX_TRACK_FIXED,
    IX_TRACK_TRUSTED,
    IX_ZERO_VELOCITY,
    SL_ACC_WORLD,
    SL_COP,
    SL_FOOT_POS,
    SL_GYRO,
    SL_PRESSURE,
    SL_QUAT,
    AlignedFrame,
    FootAligner,
    InsoleWindow,
    WindowBuffer,
    foot_vector,
)


def _vec(force: float) -> np.ndarray:
    v = np.zeros(FOOT_VECTOR_SIZE, np.float32)
    v[IX_FORCE] = force
    v[SL_QUAT.start] = 1.0
    v[SL_ACC_WORLD], v[SL_GYRO] = (0.5, -0.2, 3.6), (230.0, 1000.0, 435.0)  # a heel strike's
    v[[IX_ZERO_VELOCITY, IX_TRACK_TRUSTED, IX_TRACK_FIXED]] = 1.0
    return v


def _feed(aligner: FootAligner, events: list[tuple[Side, float, float]]) -> list:
    frames = []
    for side, t, f in events:
        frames += aligner.push(side, t, _vec(f))
    return frames


def test_aligner_interpolates_linear_signal_exactly_at_30hz() -> None:
    a = FootAligner(WindowConfig(rate_hz=30.0))
    events = [(side, k / 100, 10.0 * k / 100 + (0 if side is Side.LEFT else 5)) for k in range(301) for side in Side]
    frames = _feed(a, events)
    assert len(frames) == 91  # 0 .. 3 s inclusive at 30 Hz
    t = np.array([f.t_s for f in frames])
    np.testing.assert_allclose(np.diff(t), 1 / 30, atol=1e-9)
    np.testing.assert_allclose([f.feet[0, IX_FORCE] for f in frames], 10 * t, atol=1e-4)
    np.testing.assert_allclose([f.feet[1, IX_FORCE] for f in frames], 10 * t + 5, atol=1e-4)
    assert not any(f.degraded for f in frames)
    assert [f.index for f in frames] == list(range(91))


def test_aligner_silent_foot_never_blocks_the_other() -> None:
    cfg = WindowConfig(rate_hz=30.0, stale_after_s=0.1)
    a = FootAligner(cfg)
    events = []
    for k in range(500):
        t = k / 100
        events.append((Side.LEFT, t, 100.0))
        if not 1.0 <= t < 3.0:  # right silent for 2 s
            events.append((Side.RIGHT, t, 200.0))
    frames = _feed(a, events)
    assert [f.index for f in frames] == list(range(150))  # every tick of the 5 s (0 .. 4.967 s) has its frame
    stale = np.array([f.stale[1] for f in frames])
    t = np.array([f.t_s for f in frames])
    assert stale[(t > 1.05) & (t < 2.95)].all() and not stale[t < 0.95].any() and not stale[t > 3.05].any()
    assert all(f.feet[1, IX_FORCE] == 200.0 for f in frames)  # held value while stale
    held = np.stack([f.feet[1] for f in frames if f.stale[1]])
    assert not held[:, SL_ACC_WORLD].any() and not held[:, SL_GYRO].any()  # a stale foot is not seen moving
    assert not held[:, [IX_ZERO_VELOCITY, IX_TRACK_TRUSTED, IX_TRACK_FIXED]].any()  # nor anchors the root
    # Latency of a frame never waits for the silent foot beyond stale_after_s (+ one sample).
    assert a.stale_frames[1] == int(stale.sum())


def test_aligner_clock_reset_reanchors_and_keeps_counting() -> None:
    a = FootAligner(WindowConfig())
    first = _feed(a, [(s, k / 100, 1.0) for k in range(200) for s in Side])
    second = _feed(a, [(s, k / 100, 2.0) for k in range(100) for s in Side])  # device clock restarted at 0
    assert a.clock_resets == 1
    idx = [f.index for f in first + second]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)
    assert second and all(f.feet[0, IX_FORCE] == 2.0 for f in second)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(list(Side)), st.one_of(st.floats(-5, 50), st.just(float("nan"))), st.floats(-1e3, 1e3)),
        max_size=300,
    )
)
def test_aligner_any_input_order_never_raises_and_times_increase(events: list) -> None:
    a = FootAligner(WindowConfig())
    frames = _feed(a, events)
    t = [f.t_s for f in frames]
    idx = [f.index for f in frames]
    assert idx == sorted(set(idx))
    assert all(np.isfinite(f.feet).all() for f in frames) or not frames
    assert all(b > c for b, c in zip(t[1:], t[:-1], strict=False)) or a.clock_resets > 0
    # and whatever the clocks did, every window a WindowBuffer hands out has times going forward only
    buf = WindowBuffer(WindowConfig(window_frames=8, capacity_frames=16))
    for f in frames:
        buf.append(f)
        w = buf.latest()
        assert w is None or bool(np.all(np.diff(w.t_s) > 0))
    assert buf.restarts <= a.clock_resets


def test_window_buffer_is_bounded_and_returns_newest_in_order() -> None:
    cfg = WindowConfig(window_frames=4, capacity_frames=10)
    a, buf = FootAligner(cfg), WindowBuffer(cfg)
    assert buf.latest() is None
    for f in _feed(a, [(s, k / 100, float(k)) for k in range(200) for s in Side]):
        buf.append(f)
    assert len(buf) == 10
    w = buf.latest()
    assert w is not None and w.feet.shape == (4, 2, FOOT_VECTOR_SIZE) and w.model_channels().shape == (4, 50)
    assert np.all(np.diff(w.t_s) > 0)
    assert buf.latest(11) is None
    earlier = buf.latest(back=3)  # the window a batch's earlier hop ended with
    assert earlier is not None and np.allclose(earlier.t_s, buf.latest(7).t_s[:4])  # type: ignore[union-attr]
    assert buf.latest(back=6) is not None and buf.latest(back=7) is None  # only what is still buffered


def test_window_buffer_never_mixes_two_time_bases() -> None:
    cfg = WindowConfig(window_frames=20, capacity_frames=60)
    a, buf = FootAligner(cfg), WindowBuffer(cfg)
    for f in _feed(a, [(s, k / 100, 1.0) for k in range(200) for s in Side]):
        buf.append(f)
    assert buf.latest() is not None
    reset = _feed(a, [(s, k / 100, 2.0) for k in range(50) for s in Side])  # device clock restarted at 0
    assert a.clock_resets == 1 and 14 <= len(reset) < 20
    for f in reset:
        buf.append(f)
    assert buf.restarts == 1 and buf.latest() is None  # refilling from the new base
    for f in _feed(a, [(s, k / 100, 2.0) for k in range(50, 100) for s in Side]):
        buf.append(f)
    w = buf.latest()
    assert w is not None and np.all(np.diff(w.t_s) > 0) and np.all(w.feet[:, :, IX_FORCE] == 2.0)


def test_a_new_time_base_hands_back_the_window_the_old_one_ended_with() -> None:
    """At a device clock reset edge.run needs the old base's last window (for its last poses: the estimator's
    finish(), as at a stream's end) before the buffer empties; a base shorter than a window gives what it has."""
    cfg = WindowConfig(window_frames=20, capacity_frames=60)
    buf = WindowBuffer(cfg)

    def frame(k: int, t: float) -> AlignedFrame:
        feet = np.full((2, FOOT_VECTOR_SIZE), k, np.float32)  # which frame it is
        return AlignedFrame(index=k, t_s=t, feet=feet, stale=np.zeros(2, bool))

    assert all(buf.append(frame(k, 10.0 + k / 30)) is None for k in range(30))
    ended = buf.append(frame(30, 0.0))  # the clock restarted at 0
    assert ended is not None and np.allclose(ended.t_s, 10.0 + np.arange(10, 30) / 30)  # the old base's newest W
    assert np.all(ended.feet[:, 0, 0] == np.arange(10, 30))
    assert buf.restarts == 1 and len(buf) == 1 and buf.latest() is None  # the buffer holds the new base only
    assert all(buf.append(frame(30 + k, k / 30)) is None for k in range(1, 7))
    ended = buf.append(frame(37, -5.0))  # another reset, 7 frames into the new base
    assert ended is not None and np.allclose(ended.t_s, np.arange(7) / 30) and buf.restarts == 2


def test_aligner_crosses_a_35_minute_gap_in_one_step_and_emits_what_the_tick_walk_would() -> None:
    import time

    def stream(t0: float, t1: float) -> list[tuple[Side, float, float]]:
        return [(side, round(t, 2), 100.0) for t in np.arange(t0, t1, 0.01) for side in (Side.LEFT, Side.RIGHT)]

    events = stream(0.0, 1.0) + stream(2100.0, 2101.0)  # both feet jump 35 min forward (device clock jump)
    t_start = time.perf_counter()
    frames = _feed(FootAligner(WindowConfig()), events)
    assert time.perf_counter() - t_start < 0.5  # no walk over 63,000 empty ticks
    times = np.array([f.t_s for f in frames])
    before, after = times[times < 1.0], times[times >= 2100.0 - 0.1]
    assert len(before) + len(after) == len(times) and len(after) >= 28  # nothing invented inside the gap
    np.testing.assert_allclose(np.diff(after), 1 / 30, atol=1e-6)
    assert not any(f.stale.any() for f in frames if f.t_s >= 2100.0)
    # Short gaps (one foot late, both silent 0.5 s) are unchanged: frames resume on the first tick with data.
    small = stream(0.0, 1.0) + stream(1.5, 2.0)
    ts = np.array([f.t_s for f in _feed(FootAligner(WindowConfig()), small)])
    assert ts[(ts > 1.0) & (ts < 1.5 - 0.1)].size == 0 and ts[ts >= 1.5].min() < 1.5 + 1 / 30


def _dropout_events(gap: tuple[float, float]) -> list[tuple[Side, float, float]]:
    """Both feet at 100 Hz in time order (a perfect interleaving); the right one silent inside ``gap``; the
    right force is 1000 + the sample number, so a held value says which sample it came from."""
    events = []
    for k in range(101):
        t = k / 100
        events.append((Side.LEFT, t, 100.0 + k))
        if not gap[0] < t < gap[1]:
            events.append((Side.RIGHT, t, 1000.0 + k))
    return events


def test_a_foot_stale_inside_its_dropout_holds_its_last_sample_before_the_tick_never_a_later_one() -> None:
    """Right silent 0.31-0.59 s. Ticks the left foot had already run stale_after_s past held the right's
    sample at 0.30 (force 1030); the last two ticks of the dropout (0.533, 0.567), completed only by the
    right's sample at 0.60, held that one (1060): a value from after the frame's time."""
    frames = _feed(FootAligner(WindowConfig(stale_after_s=0.1)), _dropout_events((0.30, 0.60)))
    stale = [(f.t_s, float(f.feet[1, IX_FORCE])) for f in frames if f.stale[1]]
    assert [round(t, 3) for t, _ in stale] == [0.333, 0.367, 0.4, 0.433, 0.467, 0.5, 0.533, 0.567]
    assert all(force == 1030.0 for _, force in stale), stale


def test_a_foot_whose_data_lags_more_than_stale_after_keeps_a_bounded_buffer() -> None:
    """A foot whose clock runs 10 s behind the other's (e.g. a per-side device clock): every frame has it late
    and stale, and its samples were never dropped from the aligner's buffer (30,000 after 5 min)."""
    a = FootAligner(WindowConfig())
    for k in range(3000):
        a.push(Side.RIGHT, 10.0 + k / 100, _vec(1.0))
        a.push(Side.LEFT, k / 100, _vec(2.0))
    assert a.stale_frames[0] > 800 and all(len(track.samples) < 20 for track in a._tracks)


def test_interpolating_between_q_and_minus_q_gives_that_rotation_not_a_zero_quaternion() -> None:
    """q and -q are one rotation (an AHRS restart may hand out either sign). The component-wise lerp between
    them passed through 0: at the midpoint the frame's quaternion was (0, 0, 0, 0)."""
    q = np.array([0.05, 0.0, 0.0, 0.99875], np.float32)
    q /= np.linalg.norm(q)
    a = FootAligner(WindowConfig(rate_hz=30.0, stale_after_s=0.1))
    frames = []
    for t, sign in ((0.0, 1.0), (1 / 30 - 0.01, 1.0), (1 / 30 + 0.01, -1.0), (0.1, -1.0)):
        for side in Side:
            v = _vec(1.0)
            v[SL_QUAT] = sign * q
            frames += a.push(side, t, v)
    assert [round(f.t_s * 30) for f in frames] == [0, 1, 2, 3]
    for f in frames:
        quat = f.feet[0, SL_QUAT]
        assert abs(float(np.linalg.norm(quat)) - 1.0) < 1e-5 and abs(float(np.dot(quat, q))) > 0.9999, f.t_s


class _TickWalk(FootAligner):
    """The aligner without its gap jump: visits every tick (the reference the jump must agree with)."""

    def _first_tick_after_gap(self, t_k: float, late: list[bool], newest: list[float]) -> int:
        return self._next_index + 1


@st.composite
def _two_feet(draw: st.DrawFn) -> list[tuple[Side, float]]:
    """Per-foot increasing times (100 Hz with jitter, dropouts up to 0.5 s, hours into a recording), arriving
    in any interleaving that keeps each foot's order (each sample early or late by up to 0.2 s)."""
    start = draw(st.sampled_from([0.0, 3.7, 36000.123, 1e8]))
    per_foot = {}
    for side in Side:
        t, times = start + draw(st.floats(0, 0.05)), []
        for _ in range(draw(st.integers(0, 80))):
            t += draw(st.one_of(st.just(0.01), st.floats(0.005, 0.015), st.floats(0.0, 0.5)))
            times.append(t)
        per_foot[side] = times
    skew = {
        s: draw(st.lists(st.floats(0, 0.2), min_size=len(ts), max_size=len(ts))) for s, ts in per_foot.items()
    }
    arrivals = sorted(
        (t + d, s.index, i)
        for s, ts in per_foot.items()
        for i, (t, d) in enumerate(zip(ts, skew[s], strict=True))
    )
    nth = {s: 0 for s in Side}
    events = []
    for _, side_index, _ in arrivals:
        side = Side.LEFT if side_index == 0 else Side.RIGHT
        events.append((side, per_foot[side][nth[side]]))
        nth[side] += 1
    return events


@settings(max_examples=80, deadline=None)
@given(_two_feet(), st.sampled_from([0.05, 0.1, 0.3]), st.sampled_from([25.0, 30.0, 60.0]))
def test_aligner_frames_are_on_the_grid_in_order_and_between_the_right_neighbours(
    events: list[tuple[Side, float]], stale_after_s: float, rate_hz: float
) -> None:
    cfg = WindowConfig(rate_hz=rate_hz, stale_after_s=stale_after_s)
    jump, walk = FootAligner(cfg), _TickWalk(cfg)
    frames, reference = [], []
    for side, t in events:  # a force linear in time: interpolation between the right neighbours is exact
        frames += jump.push(side, t, _vec(10.0 * t))
        reference += walk.push(side, t, _vec(10.0 * t))
    key = [(f.index, f.t_s, tuple(f.stale)) for f in frames]
    assert key == [(f.index, f.t_s, tuple(f.stale)) for f in reference]
    assert all(np.array_equal(f.feet, g.feet) for f, g in zip(frames, reference, strict=True))
    assert all(a.index < b.index and a.t_s < b.t_s for a, b in itertools.pairwise(frames))  # once each, in order
    times = {side: np.array([t for s, t in events if s is side]) for side in Side}
    for f in frames:
        k = (f.t_s - jump._t0) * rate_hz  # type: ignore[operator]
        assert f.index == round(k) and abs(k - round(k)) < 1e-6  # evenly spaced: t_0 + index / rate
        for side in Side:
            if f.stale[side.index]:
                continue
            ts = times[side]
            j = int(np.searchsorted(ts, f.t_s, side="right"))
            lo = ts[j - 1]
            if lo == f.t_s:
                expected = np.float32(10.0 * lo)
            else:  # the samples just before and after the tick, less than stale_after_s apart
                hi = ts[j]
                assert hi - lo <= stale_after_s
                v0, v1 = np.float32(10.0 * lo), np.float32(10.0 * hi)
                expected = v0 + (f.t_s - lo) / (hi - lo) * (np.float64(v1) - v0)
            assert abs(f.feet[side.index, IX_FORCE] - expected) <= 1e-6 * abs(expected) + 1e-5


def test_foot_vector_puts_each_channel_in_its_documented_slot() -> None:
    """The model's 25 channels and the odometry fields, each from its own source (all values distinct): the
    sample's raw IMU never reaches the vector, the orientation stage's world acceleration and gyro do."""
    raw = np.arange(25, dtype=np.float32) + 100.0  # the raw sample: 100..124
    sample = make_sample(Side.RIGHT, 1.5, 150, raw)
    state = FootState(side=Side.RIGHT, t_s=1.5, seq=150, quat_wxyz=np.array([0.5, 0.5, -0.5, 0.5], np.float32),
                      acc_world_g=np.array([0.25, 0.5, -0.75], np.float32),
                      gyro_dps=np.array([-40.0, 50.0, -60.0], np.float32), contact=True, stance=False,
                      flags=OrientationFlag.NONE, sample=sample)  # fmt: skip
    track = FootTrack(np.array([1.25, -2.5, 0.125]), zero_velocity=False, trusted=True, epoch=3, fixed=True)
    v = foot_vector(state, track)
    assert v.shape == (FOOT_VECTOR_SIZE,) and v.dtype == np.float32
    np.testing.assert_array_equal(v[SL_PRESSURE], raw[0:16])
    np.testing.assert_array_equal(v[SL_ACC_WORLD], [0.25, 0.5, -0.75])
    np.testing.assert_array_equal(v[SL_GYRO], [-40.0, 50.0, -60.0])
    assert v[IX_FORCE] == raw[22]
    np.testing.assert_array_equal(v[SL_COP], raw[23:25])
    np.testing.assert_array_equal(v[SL_QUAT], [0.5, 0.5, -0.5, 0.5])
    np.testing.assert_array_equal(v[SL_FOOT_POS], [1.25, -2.5, 0.125])
    flags = (v[IX_CONTACT], v[IX_ZERO_VELOCITY], v[IX_TRACK_TRUSTED], v[IX_TRACK_EPOCH], v[IX_TRACK_FIXED])
    assert flags == (1.0, 0.0, 1.0, 3.0, 1.0)


def test_flags_are_thresholded_after_interpolation_and_the_rest_is_interpolated() -> None:
    """Contact and the odometry flags switch from 0 to 1 between two 100 Hz samples: the 30 Hz tick a third of
    the way from the 0 to the 1 reads 0, the one two thirds of the way reads 1; the force reads the blend."""
    flags = [IX_CONTACT, IX_ZERO_VELOCITY, IX_TRACK_TRUSTED, IX_TRACK_FIXED]
    a = FootAligner(WindowConfig(rate_hz=30.0))
    frames = []
    for k in range(11):  # tick 1 (1/30 s) is 1/3 from sample 3 (flags 0) to 4 (1); tick 2 is 2/3 from 6 (0) to 7 (1)
        for side in Side:
            v = _vec(10.0 * k)
            v[flags] = 1.0 if k in (4, 5) or k >= 7 else 0.0
            frames += a.push(side, k / 100, v)
    by_tick = {round(f.t_s * 30): f for f in frames}
    assert by_tick[1].feet[0, IX_FORCE] == pytest.approx(1000.0 / 30.0, abs=1e-3)
    assert by_tick[2].feet[0, IX_FORCE] == pytest.approx(2000.0 / 30.0, abs=1e-3)
    np.testing.assert_array_equal(by_tick[1].feet[:, flags], 0.0)
    np.testing.assert_array_equal(by_tick[2].feet[:, flags], 1.0)


def test_interpolated_quaternions_are_normalised() -> None:
    """Two samples 120 deg apart (an AHRS restart): the component-wise blend a third of the way
    is 0.88 long; the frame carries that blend normalised (normalised lerp)."""
    half = math.radians(120.0) / 2
    q0, q1 = np.array([1.0, 0.0, 0.0, 0.0]), np.array([math.cos(half), 0.0, 0.0, math.sin(half)])
    blend = (2 * q0 + q1) / 3
    assert abs(float(np.linalg.norm(blend)) - 1.0) > 0.1  # the plain blend is far from unit length
    a = FootAligner(WindowConfig(rate_hz=30.0))
    frames = []
    for k in range(6):  # tick 1 (1/30 s) is 1/3 from sample 3 (q0) to sample 4 (q1)
        for side in Side:
            v = _vec(1.0)
            v[SL_QUAT] = q0 if k <= 3 else q1
            frames += a.push(side, k / 100, v)
    tick = next(f for f in frames if round(f.t_s * 30) == 1)
    np.testing.assert_allclose(tick.feet[0, SL_QUAT], blend / np.linalg.norm(blend), atol=1e-6)


def test_a_padded_window_repeats_its_last_frame_with_times_going_on_along_the_grid() -> None:
    feet = np.random.default_rng(3).normal(size=(5, 2, FOOT_VECTOR_SIZE)).astype(np.float32)
    stale = np.zeros((5, 2), bool)
    stale[-1, 1] = True
    t_s = 2.0 + np.arange(5) / 30
    padded = InsoleWindow(t_s=t_s, feet=feet, stale=stale).padded(8, 30.0)
    np.testing.assert_allclose(padded.t_s, 2.0 + np.arange(8) / 30, atol=1e-12)  # times still increase
    np.testing.assert_array_equal(padded.feet[:5], feet)
    np.testing.assert_array_equal(padded.feet[5:], np.repeat(feet[-1:], 3, axis=0))
    assert padded.stale[5:, 1].all() and not padded.stale[5:, 0].any()
