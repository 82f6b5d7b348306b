"""Simulated 10-minute walk for the pelvis-IMU heading fusion: insoles alone vs insoles + BNO055.

Run it: ``.venv/bin/python -m tests.edge.heading_sim [bias_deg_s]`` prints the metrics as JSON (last line).

Ground truth: a walk at 30 Hz along straight segments (15-45 s, 1.1-1.5 m/s) joined by smooth turns
(+-45..180 deg at <= 75 deg/s, walking on) and short standing pauses, starting with 3 s of standing. A
parametric 22-joint skeleton: pelvis yaw swings +-8 deg (scaled with speed) at the stride frequency
(0.9 Hz at 1.3 m/s), legs and arms swing in counter-phase, the torso keeps the body heading.

Insoles alone (what the runtime outputs today): the same walk seen in the insole world frame, whose yaw
drifts by ``delta(t) = b*t + s*(psi(t) - psi(0))``:

- ``b`` = residual z-gyro bias that reaches the heading. Basis: LSM6DSL zero-rate offsets of +-2..3 dps
  (edge/config.py) are re-estimated in stance to a residual of ~0.1-0.2 dps (noise + temperature drift
  between stances), and heading hold removes yaw integration while the loaded foot is still (~60 % of the
  gait cycle), leaving ~0.04-0.08 deg/s. Nominal 0.05 deg/s = 30 deg per 10 min; tests also run 0.02 and 0.1.
- ``s`` = gyro sensitivity error in turns, 1 % (LSM6DSL sensitivity tolerance): a 90 deg turn adds 0.9 deg.

The trajectory integrates the true per-frame displacements rotated by ``delta`` (displacement magnitudes are
exact: the model's speed error is a separate error the IMU cannot fix, so position drift here isolates the
heading). The pose model's own hip-yaw error is added: AR(1) noise, 2 deg std, 0.5 s correlation.

Pelvis IMU: a :class:`FakeBno055` on a :class:`FakeI2cBus` read by the real :class:`Bno055` driver through
the real :class:`I2cPoller` at 50 Hz on a host clock 1000 s ahead of device time, with 0.5 % of transfers
failing (EIO, retried). Its heading = true body heading + ITS swing (+-10 deg, 60 deg out of phase with the
hip line: a belt-mounted unit does not follow the model's hip line exactly) + a mount offset of 143 deg (so
the headings cross +-180 deg all the time) + 0.3 deg white noise + a slow magnetic disturbance (3 deg at a
97 s period) + an 8 deg / 8 s-sigma transient when walking past "steel" at t = 400 s. Poses are handed over
in hops of 5 frames, 0.19 s after their frame (5-frame lookahead + compute; the fusion assumes 0.167 s).
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import sys
from dataclasses import dataclass

import numpy as np

from edge.heading_fusion import HeadingFusion, HeadingFusionStatus
from edge.i2c.bno055 import Bno055, Bno055Mode
from edge.i2c.devices import I2cConfig, I2cDevices, I2cPoller
from edge.i2c.fake_bus import FakeBno055, FakeClock, FakeI2cBus
from edge.pose import PoseFrame

RATE_HZ = 30.0
HOP = 5
HOST_OFFSET_S = 1000.0
POSE_LAG_S = 0.19  # actual hand-over delay of the newest frame of a hop (the fusion is told 0.167 s)
DEG = math.pi / 180.0


@dataclass(frozen=True)
class WalkTruth:
    """Ground truth at 30 Hz. Arrays (N,): t_s (device time), heading_rad (body, unwrapped), speed_m_s,
    phase_rad (stride phase), swing_rad (true pelvis yaw swing); root_m (N, 3); joints_m (N, 22, 3)."""

    t_s: np.ndarray
    heading_rad: np.ndarray
    speed_m_s: np.ndarray
    phase_rad: np.ndarray
    swing_rad: np.ndarray
    root_m: np.ndarray
    joints_m: np.ndarray


def _schedule(duration_s: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame commanded (speed m/s, yaw rate rad/s)."""
    n = int(duration_s * RATE_HZ)
    speed, yaw_rate = np.zeros(n), np.zeros(n)
    k = int(3.0 * RATE_HZ)  # standing start (calibration)
    segment = 0
    while k < n:
        seg_speed = rng.uniform(1.1, 1.5)
        m = int(rng.uniform(15.0, 45.0) * RATE_HZ)
        speed[k : k + m] = seg_speed
        k += m
        turn = rng.choice([-180.0, -135.0, -90.0, -45.0, 45.0, 90.0, 135.0, 180.0]) * DEG
        turn_s = max(abs(turn) / (75.0 * DEG) * 1.5, 1.0)  # raised cosine: peak rate = 1.5 * mean <= 75 deg/s
        m = int(turn_s * RATE_HZ)
        shape = 1.0 - np.cos(2.0 * np.pi * (np.arange(m) + 0.5) / m)  # mean 1
        yaw_rate[k : k + m] = (turn / turn_s * shape)[: max(0, min(m, n - k))]
        speed[k : k + m] = 1.0
        k += m
        segment += 1
        if segment % 4 == 0:
            k += int(4.0 * RATE_HZ)  # standing pause (speed 0)
    return speed, yaw_rate


def _lowpass(x: np.ndarray, tau_s: float) -> np.ndarray:
    a = 1.0 / (1.0 + tau_s * RATE_HZ)
    out = np.empty_like(x)
    acc = x[0]
    for i, v in enumerate(x):
        acc += a * (v - acc)
        out[i] = acc
    return out


def skeleton(root_m: np.ndarray, heading_rad: np.ndarray, pelvis_yaw_rad: np.ndarray, phase_rad: np.ndarray,
             speed_m_s: np.ndarray) -> np.ndarray:  # fmt: skip
    """(N, 22, 3) joints: lower body turned by ``pelvis_yaw_rad``, upper body by ``heading_rad``, limbs swing
    with ``phase_rad`` (amplitude with speed)."""
    n = len(root_m)
    amp = np.clip(speed_m_s / 1.3, 0.0, 1.3)
    sl, sr = amp * np.sin(phase_rad), amp * np.sin(phase_rad + np.pi)
    lift_l = amp * np.maximum(0, np.cos(phase_rad)) * 0.06
    lift_r = amp * np.maximum(0, -np.cos(phase_rad)) * 0.06
    z = np.zeros(n)

    def pts(*xyz: object) -> np.ndarray:
        return np.stack([np.broadcast_to(np.asarray(c, dtype=np.float64), (n,)) for c in xyz], axis=-1)

    lower = {  # hips, knees, ankles, toes (body frame: x forward, y left, z up; m from the root)
        1: pts(0, 0.09, -0.07), 2: pts(0.12 * sl, 0.09, -0.50), 3: pts(0.30 * sl, 0.09, -0.88 + lift_l),
        4: pts(0.30 * sl + 0.15, 0.09, -0.93 + lift_l),
        5: pts(0, -0.09, -0.07), 6: pts(0.12 * sr, -0.09, -0.50), 7: pts(0.30 * sr, -0.09, -0.88 + lift_r),
        8: pts(0.30 * sr + 0.15, -0.09, -0.93 + lift_r),
    }  # fmt: skip
    upper = {  # spine, neck, head, shoulders, arms (arms swing against the same-side leg)
        9: pts(z, 0, 0.10), 10: pts(z, 0, 0.25), 11: pts(z, 0, 0.40), 12: pts(0.01, 0, 0.55),
        13: pts(0.04, 0, 0.68), 14: pts(0, 0.05, 0.50), 15: pts(0, 0.18, 0.48),
        16: pts(-0.12 * sl, 0.20, 0.22), 17: pts(-0.2 * sl, 0.20, -0.02), 18: pts(0, -0.05, 0.50),
        19: pts(0, -0.18, 0.48),
        20: pts(-0.12 * sr, -0.20, 0.22), 21: pts(-0.2 * sr, -0.20, -0.02),
    }  # fmt: skip
    joints = np.zeros((n, 22, 3))
    joints[:, 0] = root_m
    for yaw, group in ((pelvis_yaw_rad, lower), (heading_rad, upper)):
        c, s = np.cos(yaw), np.sin(yaw)
        for j, local in group.items():
            joints[:, j, 0] = root_m[:, 0] + c * local[:, 0] - s * local[:, 1]
            joints[:, j, 1] = root_m[:, 1] + s * local[:, 0] + c * local[:, 1]
            joints[:, j, 2] = root_m[:, 2] + local[:, 2]
    return joints


def walk(duration_s: float = 600.0, seed: int = 0) -> WalkTruth:
    """The ground-truth walk."""
    rng = np.random.default_rng(seed)
    speed_cmd, yaw_rate = _schedule(duration_s, rng)
    speed = _lowpass(speed_cmd, 0.5)
    dt = 1.0 / RATE_HZ
    heading = np.cumsum(yaw_rate) * dt
    stride_hz = 0.9 * np.sqrt(np.clip(speed / 1.3, 0.0, 2.0))
    phase = np.cumsum(2.0 * np.pi * stride_hz * dt)
    swing = 8.0 * DEG * np.clip(speed / 1.3, 0.0, 1.3) * np.sin(phase)
    step = np.stack([np.cos(heading), np.sin(heading)], axis=1) * speed[:, None] * dt
    root = np.zeros((len(speed), 3))
    root[:, :2] = np.cumsum(step, axis=0) - step[0]
    root[:, 2] = 0.95 + 0.015 * np.clip(speed / 1.3, 0, 1.3) * np.cos(2.0 * phase)
    t_s = np.arange(len(speed)) * dt
    joints = skeleton(root, heading, heading + swing, phase, speed)
    return WalkTruth(t_s, heading, speed, phase, swing, root, joints)


def insole_frames(
    truth: WalkTruth,
    bias_deg_s: float,
    scale_error: float = 0.01,
    model_noise_deg: float = 2.0,
    seed: int = 1,
) -> list[PoseFrame]:
    """What the runtime outputs with insoles alone: the walk in a drifting world frame (see module doc)."""
    rng = np.random.default_rng(seed)
    n, dt = len(truth.t_s), 1.0 / RATE_HZ
    delta = bias_deg_s * DEG * truth.t_s + scale_error * (truth.heading_rad - truth.heading_rad[0])
    a = math.exp(-dt / 0.5)
    eps = np.zeros(n)
    white = rng.normal(0.0, model_noise_deg * DEG * math.sqrt(1 - a * a), n)
    for i in range(1, n):
        eps[i] = a * eps[i - 1] + white[i]
    steps = np.diff(truth.root_m[:, :2], axis=0, prepend=truth.root_m[:1, :2])
    c, s = np.cos(delta), np.sin(delta)
    root = truth.root_m.copy()
    turned = np.stack([c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1]], axis=1)
    root[:, :2] = truth.root_m[0, :2] + np.cumsum(turned, axis=0)
    joints = skeleton(root, truth.heading_rad + delta, truth.heading_rad + delta + truth.swing_rad + eps,
                      truth.phase_rad, truth.speed_m_s)  # fmt: skip
    vel = np.gradient(root, dt, axis=0)
    contact_l = np.sin(truth.phase_rad) < 0.3
    contact_r = np.sin(truth.phase_rad + np.pi) < 0.3
    return [PoseFrame(index=i, t_s=float(truth.t_s[i]), joints_m=joints[i].astype(np.float32),
                      root_velocity_m_s=vel[i].astype(np.float32),
                      contact=np.array([contact_l[i], contact_r[i]]))
            for i in range(n)]  # fmt: skip


@dataclass(frozen=True)
class ImuModel:
    """The pelvis IMU's heading error terms (see module doc)."""

    mount_deg: float = 143.0
    swing_deg: float = 10.0
    swing_phase_deg: float = 60.0
    noise_deg: float = 0.3
    mag_slow_deg: float = 3.0
    mag_slow_period_s: float = 97.0
    mag_bump_deg: float = 8.0
    mag_bump_t_s: float = 400.0
    mag_bump_sigma_s: float = 8.0
    bus_error_rate: float = 0.005
    dropout_s: tuple[float, float] | None = None  # device-time window in which the BNO055 is unplugged

    def heading_rad(self, truth: WalkTruth, t_s: float, rng: np.random.Generator) -> float:
        i = min(max(round(t_s * RATE_HZ), 0), len(truth.t_s) - 1)
        speed = min(max(truth.speed_m_s[i] / 1.3, 0.0), 1.3)
        swing = self.swing_deg * speed * math.sin(truth.phase_rad[i] + self.swing_phase_deg * DEG)
        mag = self.mag_slow_deg * math.sin(2 * math.pi * t_s / self.mag_slow_period_s)
        mag += self.mag_bump_deg * math.exp(-0.5 * ((t_s - self.mag_bump_t_s) / self.mag_bump_sigma_s) ** 2)
        err = self.mount_deg + swing + mag + rng.normal(0.0, self.noise_deg)
        return float(truth.heading_rad[i] + err * DEG)


@dataclass(frozen=True)
class Metrics:
    """Heading and position error vs ground truth of one output stream."""

    final_yaw_err_deg: float  # |circular mean| of the hip-line yaw error over the last 10 s
    rms_yaw_err_deg: float  # over the whole walk, frame by frame (includes the pose model's own 2 deg noise)
    rms_drift_deg: float  # RMS of the 10 s moving mean of the yaw error: the slow part, i.e. the drift
    max_yaw_err_deg: float
    final_pos_err_m: float  # horizontal root position error at the end
    max_pos_err_m: float


def metrics(frames: list[PoseFrame], truth: WalkTruth) -> Metrics:
    yaw = np.array([f.root_yaw_rad for f in frames])
    err = np.angle(np.exp(1j * (yaw - (truth.heading_rad + truth.swing_rad))))
    last = int(10.0 * RATE_HZ)
    final = abs(float(np.angle(np.mean(np.exp(1j * err[-last:])))))
    slow = np.convolve(err, np.ones(last) / last, mode="valid")  # (no wrap issue: |err| stays < 180 deg here)
    pos = np.array([f.joints_m[0, :2] for f in frames], dtype=np.float64)
    pos_err = np.linalg.norm(pos - truth.root_m[:, :2], axis=1)
    return Metrics(
        final_yaw_err_deg=math.degrees(final),
        rms_yaw_err_deg=math.degrees(float(np.sqrt(np.mean(err**2)))),
        rms_drift_deg=math.degrees(float(np.sqrt(np.mean(slow**2)))),
        max_yaw_err_deg=math.degrees(float(np.abs(err).max())),
        final_pos_err_m=float(pos_err[-1]),
        max_pos_err_m=float(pos_err.max()),
    )


@dataclass
class SimRun:
    """One simulated run: truth, both outputs, per-hop statuses and the poller's device stats."""

    truth: WalkTruth
    insole: list[PoseFrame]
    fused: list[PoseFrame]
    statuses: list[HeadingFusionStatus]
    hop_times_s: list[float]  # device time of each hop's newest frame
    poller: I2cPoller
    fusion: HeadingFusion


def simulate(
    bias_deg_s: float = 0.05,
    duration_s: float = 600.0,
    imu: ImuModel | None = None,
    cfg: I2cConfig | None = None,
    seed: int = 0,
) -> SimRun:
    """Run the walk through FakeBno055 -> Bno055 driver -> I2cPoller -> HeadingFusion, hop by hop."""
    imu = imu or ImuModel()
    cfg = cfg or I2cConfig()
    truth = walk(duration_s, seed)
    frames = insole_frames(truth, bias_deg_s, seed=seed + 1)
    rng = np.random.default_rng(seed + 2)
    clock = FakeClock(HOST_OFFSET_S)
    chip = FakeBno055(clock.now)
    bus = FakeI2cBus({0x28: chip})
    driver = Bno055(bus, 0x28, mode=Bno055Mode.NDOF, sleep=clock.sleep)
    poller = I2cPoller(cfg, I2cDevices(bus, driver, None), clock=clock.now)
    fusion = HeadingFusion(cfg)
    fused: list[PoseFrame] = []
    statuses: list[HeadingFusionStatus] = []
    hop_times: list[float] = []
    poll_dt = 0.5 / cfg.pelvis_poll_hz  # offer polls at twice the rate: the poller keeps its own cadence
    next_poll = HOST_OFFSET_S
    for start in range(0, len(frames), HOP):
        hop = frames[start : start + HOP]
        now_s = HOST_OFFSET_S + hop[-1].t_s + POSE_LAG_S
        while next_poll <= now_s:
            t_dev = next_poll - HOST_OFFSET_S
            unplugged = imu.dropout_s is not None and imu.dropout_s[0] <= t_dev < imu.dropout_s[1]
            if unplugged:
                bus.detach(0x28)
            elif poller.next_due_s() <= next_poll:  # the chip's state only matters when it is read
                bus.attach(0x28, chip)
                chip.set_heading(imu.heading_rad(truth, t_dev, rng))
                if rng.random() < imu.bus_error_rate:
                    bus.fail_next(1, 0x28, errno.EIO)
            clock.t_s = max(clock.t_s, next_poll)
            poller.poll(clock.now())
            next_poll += poll_dt
        result = fusion.update(hop, poller.drain_pelvis(), now_s=now_s)
        fused.extend(result.frames)
        statuses.append(result.status)
        hop_times.append(hop[-1].t_s)
    return SimRun(truth, frames, fused, statuses, hop_times, poller, fusion)


def report(run: SimRun, bias_deg_s: float) -> dict[str, object]:
    ins, fus = metrics(run.insole, run.truth), metrics(run.fused, run.truth)
    corr = np.array([math.degrees(s.correction_rad) for s in run.statuses])
    return {
        "bias_deg_s": bias_deg_s,
        "duration_s": float(run.truth.t_s[-1]),
        "distance_m": float(np.sum(run.truth.speed_m_s) / RATE_HZ),
        "insole_only": dataclasses.asdict(ins),
        "fused": dataclasses.asdict(fus),
        "final_yaw_ratio": fus.final_yaw_err_deg / max(ins.final_yaw_err_deg, 1e-9),
        "rms_yaw_ratio": fus.rms_yaw_err_deg / max(ins.rms_yaw_err_deg, 1e-9),
        "rms_drift_ratio": fus.rms_drift_deg / max(ins.rms_drift_deg, 1e-9),
        "final_pos_ratio": fus.final_pos_err_m / max(ins.final_pos_err_m, 1e-9),
        "max_correction_step_deg_per_hop": float(np.abs(np.diff(corr)).max()),
        "imu": [dataclasses.asdict(s) for s in run.poller.stats()],
    }


def main(argv: list[str]) -> int:
    bias = float(argv[0]) if argv else 0.05
    print(json.dumps(report(simulate(bias), bias)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
