"""The output chain after the model: One Euro smoothing (PoseSmoother) and the still-foot gate of the foot lock.

The stand-still case is the one the real walks showed (docs/results/ablation.md): both insoles loaded and quiet
while the model draws a step. Through edge-run's chain the feet must stay put and the step must not show.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from edge.config import EdgeConfig, FootLockConfig, SmoothingConfig
from edge.foot_lock import LEGS, FootLock
from edge.pose import PoseFrame
from edge.pose_filter import PoseFinish, PoseSmoother
from tests.edge.walk_fixture import ground_truth

RATE_HZ = 30.0
LEFT_LEG = list(LEGS[0][1:])  # knee, ankle, toe
LEFT_ANKLE, LEFT_TOE = LEGS[0][2], LEGS[0][3]


def _standing(n: int, rate_dps: float | None, step_m: float = 0.2) -> list[PoseFrame]:
    """Quiet standing on both feet while the 'model' swings the left leg forward ``step_m`` and back
    (1.0-1.8 s); the insoles say both feet are loaded and turning at ``rate_dps`` (None: no IMU)."""
    base = ground_truth(1)[0]
    out = []
    for i in range(n):
        t = i / RATE_HZ
        j = base.joints_m.astype(np.float64).copy()
        if 1.0 <= t <= 1.8:
            j[LEFT_LEG, 0] += step_m * np.sin(np.pi * (t - 1.0) / 0.8) ** 2
        rate = None if rate_dps is None else np.full(2, rate_dps, np.float32)
        out.append(PoseFrame(i, t, j.astype(np.float32), np.zeros(3, np.float32), np.ones(2, bool),
                             foot_rate_dps=rate))  # fmt: skip
    return out


def _excursion_m(frames: list[PoseFrame]) -> tuple[float, float]:
    """(max world travel of the left toe, max change of left ankle x relative to the root), m."""
    toe = np.array([f.joints_m[LEFT_TOE, :2] for f in frames], np.float64)
    ahead = np.array([f.joints_m[LEFT_ANKLE, 0] - f.joints_m[0, 0] for f in frames], np.float64)
    return float(np.linalg.norm(toe - toe[0], axis=1).max()), float(np.abs(ahead - ahead[0]).max())


def test_still_feet_keep_a_drawn_step_out_of_the_output() -> None:
    raw = _standing(90, rate_dps=1.0)
    assert _excursion_m(raw)[1] > 0.19  # the phantom step is there before the chain
    finish = PoseFinish(EdgeConfig())
    out = [finish.update(f) for f in raw]
    toe_m, ahead_m = _excursion_m(out)
    assert toe_m < 0.005 and ahead_m < 0.02, (toe_m, ahead_m)


@pytest.mark.parametrize("rate_dps", [None, 40.0])
def test_feet_that_may_move_still_follow_the_model(rate_dps: float | None) -> None:
    """No IMU, or a foot turning at 40 deg/s: the pins creep and the body share applies as before the gate."""
    finish = PoseFinish(EdgeConfig())
    out = [finish.update(f) for f in _standing(90, rate_dps)]
    assert _excursion_m(out)[1] > 0.05


def test_still_gate_needs_settle_time_and_reports_state() -> None:
    lock = FootLock(FootLockConfig(still_settle_s=0.1))
    frames = _standing(10, rate_dps=1.0)
    states = [lock.update(f) is not None and lock.still.tolist() for f in frames]
    assert states[0] == [False, False]  # loaded, quiet, but not yet for 0.1 s
    assert states[-1] == [True, True]
    lock.update(dataclasses.replace(frames[-1], t_s=frames[-1].t_s + 1 / RATE_HZ,
                                    foot_rate_dps=np.array([50.0, 1.0], np.float32)))  # fmt: skip
    assert lock.still.tolist() == [False, True]
    off = FootLock(FootLockConfig(still_gyro_dps=0.0))
    for f in frames:
        off.update(f)
    assert not off.still.any()


def _noisy_still(n: int, noise_m: float, seed: int = 0) -> list[PoseFrame]:
    base, rng = ground_truth(1)[0], np.random.default_rng(seed)
    return [dataclasses.replace(base, index=i, t_s=i / RATE_HZ,
                                joints_m=(base.joints_m + rng.normal(0, noise_m, (22, 3))).astype(np.float32))
            for i in range(n)]  # fmt: skip


def _jerk(frames: list[PoseFrame]) -> float:
    j = np.array([f.joints_m[1:] - f.joints_m[0] for f in frames], np.float64)
    return float(np.linalg.norm(np.diff(j, n=3, axis=0), axis=-1).mean() * RATE_HZ**3)


def test_smoother_cuts_jitter_of_a_joint_at_rest() -> None:
    raw = _noisy_still(300, 0.005)
    # white noise at 30 Hz: the default 16 Hz cutoff leaves two thirds of its jerk (0.66), 8 Hz half (0.50),
    # a 2 Hz cutoff a fifth (0.22)
    for cfg, cut in ((SmoothingConfig(), 0.72), (SmoothingConfig(min_cutoff_hz=8.0), 0.55),
                     (SmoothingConfig(min_cutoff_hz=2.0, beta_hz_per_m_s=1.0), 0.25)):  # fmt: skip
        smooth = PoseSmoother(cfg)
        out = [smooth.update(f) for f in raw]
        assert _jerk(out[30:]) < cut * _jerk(raw[30:]), cfg
    np.testing.assert_array_equal([f.joints_m[0] for f in out], [f.joints_m[0] for f in raw])  # root untouched


def _lag_m(cfg: SmoothingConfig, speed_m_s: float = 3.0) -> float:
    """Lag of a foot moving at ``speed_m_s`` relative to the root (a swing) after 1 s, m."""
    base = ground_truth(1)[0]
    smooth = PoseSmoother(cfg)
    lag = 0.0
    for i in range(30):
        j = base.joints_m.astype(np.float64).copy()
        j[LEFT_ANKLE, 0] += speed_m_s * i / RATE_HZ
        out = smooth.update(dataclasses.replace(base, index=i, t_s=i / RATE_HZ, joints_m=j.astype(np.float32)))
        lag = float(j[LEFT_ANKLE, 0] - out.joints_m[LEFT_ANKLE, 0])
    return lag


def test_smoother_lag_follows_the_one_euro_cutoff() -> None:
    """Steady-state lag of a first-order low-pass at cutoff f is v / (2 pi f), f = min_cutoff + beta * v
    (to within the discretisation at 30 Hz); a larger beta follows a fast limb more closely."""
    for cfg in (SmoothingConfig(), SmoothingConfig(beta_hz_per_m_s=10.0)):
        f_hz = cfg.min_cutoff_hz + cfg.beta_hz_per_m_s * 3.0
        assert _lag_m(cfg) == pytest.approx(3.0 / (2 * np.pi * f_hz), rel=0.35), cfg
    assert _lag_m(SmoothingConfig(beta_hz_per_m_s=10.0)) < 0.02 < _lag_m(SmoothingConfig())


def test_smoother_passes_bad_frames_and_restarts_after_a_gap() -> None:
    raw = _noisy_still(20, 0.005)
    smooth = PoseSmoother(SmoothingConfig())
    for f in raw[:10]:
        smooth.update(f)
    bad = dataclasses.replace(raw[10], joints_m=np.full((22, 3), np.nan, np.float32))
    assert smooth.update(bad) is bad
    late = dataclasses.replace(raw[11], t_s=raw[11].t_s + 2.0)
    assert smooth.update(late) is late and smooth.restarts == 1  # a 2 s gap: start over from the new pose
    assert PoseSmoother(SmoothingConfig(enabled=False)).update(raw[0]) is raw[0]
