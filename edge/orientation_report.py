"""Validation of :mod:`edge.orientation` on real data; writes ``docs/orientation_gaitmap.md``.

``python -m edge.orientation_report --shared ../shared --out docs/orientation_gaitmap.md`` prints the figures as
one JSON object on its last line (STYLE R15). Data (``shared/data/insole``):

- gaitmap: NilsPod foot IMUs (204.8 Hz, acc m/s^2, gyro deg/s, X shoe tip, Y left, Z up) with a mocap
  reference orientation per stride (100 Hz, mid-stance to mid-stance). See :func:`evaluate_gaitmap` for how
  the frames are aligned.
- moticon_opengo: OpenGo text exports (100 Hz, both feet), for stance tilt and the µs-per-update timing.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.config import OrientationConfig
from edge.moticon_export import read_moticon_export
from edge.orientation import FootOrientationFilter, OrientationFilter, quat_to_euler_deg
from edge.samples import InsoleSample, Side

log = logging.getLogger(__name__)

GAITMAP_RATE_HZ = 204.8
MOCAP_RATE_HZ = 100.0
STANDARD_GRAVITY = 9.80665  # m/s^2 per g (gaitmap accelerations are m/s^2)
STANCE_ACC_TOLERANCE_G = 0.15  # gaitmap has no pressure: stance = low gyro and |acc| within this of 1 g


@dataclass(frozen=True)
class StrideError:
    """One gaitmap stride: RMS tilt errors over its samples and the yaw drift start -> end, degrees."""

    side: str
    s_id: int
    samples: int
    roll_rms_deg: float
    pitch_rms_deg: float
    yaw_drift_deg: float


@dataclass(frozen=True)
class GaitmapFoot:
    """One foot of the gaitmap example: IMU arrays and the per-stride mocap reference."""

    acc_g: np.ndarray  # (N, 3) g, gaitmap foot sensor frame (= our IMU foot frame)
    gyro_dps: np.ndarray  # (N, 3) deg/s
    strides: list[tuple[int, int, int]]  # (s_id, start, end) in IMU samples
    reference: dict[int, np.ndarray]  # s_id -> (n, 3, 3) lab <- marker rotation matrices at 100 Hz


def quats_to_matrices(q_wxyz: np.ndarray) -> np.ndarray:
    """(N, 4) (w, x, y, z) -> (N, 3, 3) rotation matrices (vectorised; imufusion converts one at a time)."""
    q = q_wxyz / np.linalg.norm(q_wxyz, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )


def matrices_to_euler_deg(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N, 3) roll, pitch, yaw degrees, Z-Y-X (same sequence as imufusion.quaternion_to_euler)."""
    roll = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    pitch = -np.arcsin(np.clip(r[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    return np.degrees(np.stack([roll, pitch, yaw], axis=1))


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def load_gaitmap(folder: Path) -> dict[Side, GaitmapFoot]:
    """Read imu_sample.csv, stride_events_sample.csv and orientation_sample.csv of the gaitmap example."""
    imu = np.genfromtxt(folder / "imu_sample.csv", delimiter=",", skip_header=2)[:, 1:]
    with (folder / "imu_sample.csv").open() as f:
        sensors, axes = next(csv.reader(f))[1:], next(csv.reader(f))[1:]
    events = list(csv.DictReader((folder / "stride_events_sample.csv").open()))
    ref_rows = list(csv.reader((folder / "orientation_sample.csv").open()))[1:]
    feet = {}
    for side, name in ((Side.LEFT, "left"), (Side.RIGHT, "right")):
        col = {a: i for i, (s, a) in enumerate(zip(sensors, axes, strict=True)) if s == f"{name}_sensor"}
        acc = imu[:, [col["acc_x"], col["acc_y"], col["acc_z"]]] / STANDARD_GRAVITY
        gyro = imu[:, [col["gyr_x"], col["gyr_y"], col["gyr_z"]]]
        strides = [(int(e["s_id"]), int(float(e["start"])), int(float(e["end"]))) for e in events if e["foot"] == name]
        quats: dict[int, list[list[float]]] = {}
        for row in ref_rows:
            if row[0] == f"{name}_sensor":
                qx, qy, qz, qw = (float(v) for v in row[3:7])
                quats.setdefault(int(row[1]), []).append([qw, -qx, -qy, -qz])  # stored marker<-lab: invert
        reference = {s_id: quats_to_matrices(np.array(q)) for s_id, q in quats.items()}
        feet[side] = GaitmapFoot(acc, gyro, strides, reference)
    return feet


def imu_stance(acc_g: np.ndarray, gyro_dps: np.ndarray, cfg: OrientationConfig) -> np.ndarray:
    """(N,) bool stance for an IMU without pressure: |gyro| < stance_gyro_dps and |acc| near 1 g."""
    still = np.linalg.norm(gyro_dps, axis=1) < cfg.stance_gyro_dps
    return still & (np.abs(np.linalg.norm(acc_g, axis=1) - 1.0) < STANCE_ACC_TOLERANCE_G)


def run_foot_filter(acc_g: np.ndarray, gyro_dps: np.ndarray, stance: np.ndarray, cfg: OrientationConfig,
                    rate_hz: float) -> np.ndarray:
    """(N, 4) float64 quaternions (w, x, y, z), IMU foot frame -> world, one per sample at ``rate_hz``."""
    filt = FootOrientationFilter(cfg)
    out = np.empty((len(acc_g), 4))
    for i in range(len(acc_g)):
        filt.update(i / rate_hz, acc_g[i], gyro_dps[i], bool(stance[i]))
        out[i] = filt.quat_wxyz
    return out


def _rotvecs(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) -> (N, 3) rotation vectors, rad (the rotations here are small: no pi singularity)."""
    angle = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    axis = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    scale = np.where(angle > 1e-9, angle / (2.0 * np.sin(np.maximum(angle, 1e-9))), 0.5)
    return axis * scale[:, None]


def _interp_rows(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Linear interpolation of (N, k) ``values`` at fractional row indices ``idx``."""
    i0 = np.clip(np.floor(idx).astype(int), 0, len(values) - 2)
    w = (idx - i0)[:, None]
    return (1.0 - w) * values[i0] + w * values[i0 + 1]


def estimate_mounting(foot: GaitmapFoot) -> np.ndarray:
    """(3, 3) rotation marker <- IMU from angular rates (Kabsch): omega_marker = M @ omega_imu.

    The mocap rates come from consecutive reference orientations (body frame: A_k^T A_k+1); the IMU rate is
    interpolated at the same mid-sample times. This uses no output of the filter under test.
    """
    imu_w, ref_w = [], []
    for s_id, start, _end in foot.strides:
        a = foot.reference[s_id]
        ref_w.append(_rotvecs(np.einsum("nji,njk->nik", a[:-1], a[1:])) * MOCAP_RATE_HZ)
        k_mid = int(start * MOCAP_RATE_HZ / GAITMAP_RATE_HZ) + np.arange(len(a) - 1) + 0.5
        imu_w.append(np.radians(_interp_rows(foot.gyro_dps, k_mid * GAITMAP_RATE_HZ / MOCAP_RATE_HZ)))
    h = np.concatenate(imu_w).T @ np.concatenate(ref_w)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def evaluate_gaitmap(folder: Path, cfg: OrientationConfig) -> list[StrideError]:
    """Per-stride tilt RMS error and yaw drift of the filter against the gaitmap mocap reference.

    Method: the filter runs once over the whole walk (no per-stride reset: roll/pitch are absolute, referenced
    to gravity). The reference IMU orientation is R_lab<-imu(t) = A(t) M with A the stored quaternion inverted
    (lab <- marker, gaitmap #187) and M the constant marker <- IMU mounting from :func:`estimate_mounting`.
    Z-Y-X roll and pitch do not depend on the heading of the world frame, so they compare directly; yaw is
    only relative (no magnetometer), so each stride reports the change of the yaw error from its first to
    its last sample (the drift accumulated over the stride, the reference aligned at the stride's start).
    """
    cfg = dataclasses.replace(cfg, sample_rate_hz=GAITMAP_RATE_HZ)
    rows = []
    for side, foot in load_gaitmap(folder).items():
        stance = imu_stance(foot.acc_g, foot.gyro_dps, cfg)
        q_est = run_foot_filter(foot.acc_g, foot.gyro_dps, stance, cfg, GAITMAP_RATE_HZ)
        mounting = estimate_mounting(foot)
        for s_id, start, _end in foot.strides:
            ref = foot.reference[s_id] @ mounting  # (n, 3, 3) lab <- IMU
            k = int(start * MOCAP_RATE_HZ / GAITMAP_RATE_HZ) + np.arange(len(ref))
            q = _interp_rows(q_est, k * GAITMAP_RATE_HZ / MOCAP_RATE_HZ)  # nlerp: samples ~5 ms apart
            err = _wrap_deg(matrices_to_euler_deg(quats_to_matrices(q)) - matrices_to_euler_deg(ref))
            rows.append(StrideError(
                side=side.name.lower(), s_id=s_id, samples=len(ref),
                roll_rms_deg=float(np.sqrt(np.mean(err[:, 0] ** 2))),
                pitch_rms_deg=float(np.sqrt(np.mean(err[:, 1] ** 2))),
                yaw_drift_deg=float(_wrap_deg(err[-1, 2] - err[0, 2])),
            ))  # fmt: skip
    return rows
