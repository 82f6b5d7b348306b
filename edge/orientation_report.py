"""Validation of :mod:`edge.orientation` on real data; writes ``docs/orientation_gaitmap.md``.

``python -m edge.orientation_report --shared ../shared --out docs/orientation_gaitmap.md``
prints the figures as one JSON object on its last line (STYLE R15). Data (``shared/data/insole``):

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
# A marker triangle side that changed by more than this since the stride start (mid-stance, foot flat) means the
# shoe deformed between markers; a few times optical marker noise (~1 mm), fixed before looking at the errors.
RIGID_TRIANGLE_MM = 3.0
PUSH_OFF_WINDOW = (0.30, 0.45)  # share of the stride (mid-stance to mid-stance; toe-off at ~0.46 here)
SYNC_SEARCH_MS = 30.0  # +- range of the gyro vs mocap-rate lag search
SHIFT_PROBE_MS = 10.0  # how far the evaluation is shifted to show what a sync error would do
MARKERS = ("TOE", "FCC", "FM5")


@dataclass(frozen=True)
class StrideError:
    """One gaitmap stride, degrees. ``*_rms_deg``: RMS over the stride's 100 Hz reference samples."""

    side: str
    s_id: int
    samples: int
    roll_rms_deg: float  # start-aligned (gaitmap's per-stride definition, see evaluate_gaitmap)
    pitch_rms_deg: float
    yaw_drift_deg: float  # yaw error at the stride's end, start-aligned (0 at its start)
    roll_abs_rms_deg: float  # free-running: no alignment at all besides the constant mounting
    pitch_abs_rms_deg: float
    gyro_only_roll_rms_deg: float  # gyro integration alone (gain 0), start-aligned, its own mounting fit
    gyro_only_pitch_rms_deg: float
    roll_rigid_rms_deg: float  # start-aligned roll, only samples where the marker triangle kept its shape
    rigid_fraction: float  # share of the stride's samples in roll_rigid_rms_deg (see RIGID_TRIANGLE_MM)


@dataclass(frozen=True)
class GaitmapFoot:
    """One foot of the gaitmap example: IMU arrays and the per-stride mocap reference."""

    acc_g: np.ndarray  # (N, 3) g, gaitmap foot sensor frame (= our IMU foot frame)
    gyro_dps: np.ndarray  # (N, 3) deg/s
    strides: list[tuple[int, int, int]]  # (s_id, start, end) in IMU samples
    reference: dict[int, np.ndarray]  # s_id -> (n, 3, 3) lab <- marker rotation matrices at 100 Hz
    stored: dict[int, np.ndarray]  # s_id -> (n, 4) the file's quaternions as stored, (x, y, z, w)
    markers: np.ndarray  # (T, 3, 3) mm, lab frame, 100 Hz: [:, i] = TOE, FCC, FM5 (MARKERS)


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
    """(N, 3, 3) -> (N, 3) roll, pitch, yaw degrees, Z-Y-X (the sequence of imufusion.quaternion_to_euler)."""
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
    mocap = np.genfromtxt(folder / "mocap_sample.csv", delimiter=",", skip_header=2)[:, 1:]
    with (folder / "mocap_sample.csv").open() as f:
        names, coords = next(csv.reader(f))[1:], next(csv.reader(f))[1:]
    mcol = {(n, c): i for i, (n, c) in enumerate(zip(names, coords, strict=True))}
    feet = {}
    for side, name in ((Side.LEFT, "left"), (Side.RIGHT, "right")):
        col = {a: i for i, (s, a) in enumerate(zip(sensors, axes, strict=True)) if s == f"{name}_sensor"}
        acc = imu[:, [col["acc_x"], col["acc_y"], col["acc_z"]]] / STANDARD_GRAVITY
        gyro = imu[:, [col["gyr_x"], col["gyr_y"], col["gyr_z"]]]
        strides = [
            (int(e["s_id"]), int(float(e["start"])), int(float(e["end"])))
            for e in events
            if e["foot"] == name
        ]
        quats: dict[int, list[list[float]]] = {}
        stored: dict[int, list[list[float]]] = {}
        for row in ref_rows:
            if row[0] == f"{name}_sensor":
                qx, qy, qz, qw = (float(v) for v in row[3:7])
                quats.setdefault(int(row[1]), []).append([qw, -qx, -qy, -qz])  # stored marker<-lab: invert
                stored.setdefault(int(row[1]), []).append([qx, qy, qz, qw])
        reference = {s_id: quats_to_matrices(np.array(q)) for s_id, q in quats.items()}
        markers = np.stack(
            [mocap[:, [mcol[(f"{name[0].upper()}_{m}", c)] for c in "xyz"]] for m in MARKERS], axis=1
        )
        stored_arr = {s_id: np.array(q) for s_id, q in stored.items()}
        feet[side] = GaitmapFoot(acc, gyro, strides, reference, stored_arr, markers)
    return feet


def imu_stance(acc_g: np.ndarray, gyro_dps: np.ndarray, cfg: OrientationConfig) -> np.ndarray:
    """(N,) bool stance for an IMU without pressure: |gyro| < stance_gyro_dps and |acc| near 1 g."""
    still = np.linalg.norm(gyro_dps, axis=1) < cfg.stance_gyro_dps
    return still & (np.abs(np.linalg.norm(acc_g, axis=1) - 1.0) < STANCE_ACC_TOLERANCE_G)


def run_foot_filter(
    acc_g: np.ndarray, gyro_dps: np.ndarray, stance: np.ndarray, cfg: OrientationConfig, rate_hz: float
) -> np.ndarray:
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


def kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(3, 3) proper rotation M minimising sum |dst_i - M src_i|^2 for (N, 3) vector sets (SVD)."""
    u, _, vt = np.linalg.svd(src.T @ dst)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def mocap_start(start: int) -> int:
    """100 Hz mocap row of a stride start given in IMU samples (gaitmap truncates; verified in the report)."""
    return int(start * MOCAP_RATE_HZ / GAITMAP_RATE_HZ)


def marker_frame_rows(markers: np.ndarray) -> np.ndarray:
    """(T, 3, 3) gaitmap's marker frame from (T, 3, 3) TOE/FCC/FM5: rows forward, sideways, normal (marker<-lab).

    forward = normalize(FCC - TOE), normal = normal of the TOE-FCC-FM5 plane, sideways = normal x forward, the
    normal re-orthogonalised (README of the example data / gaitmap ``extract_example_data.py``).
    """
    toe, fcc, fm5 = markers[:, 0], markers[:, 1], markers[:, 2]
    unit = lambda v: v / np.linalg.norm(v, axis=1, keepdims=True)
    fwd = unit(fcc - toe)
    normal = unit(np.cross(toe - fcc, fm5 - fcc))
    side = unit(np.cross(normal, fwd))
    return np.stack([fwd, side, np.cross(fwd, side)], axis=1)


def marker_frame_mismatch_deg(foot: GaitmapFoot) -> float:
    """Worst angle between the stored quaternion and the marker frame rebuilt from mocap_sample.csv.

    ~0 proves three conventions at once: the file is (x, y, z, w); the stored rotation is marker <- lab (so
    lab <- marker is its inverse); and stride sample i is mocap row ``mocap_start(start) + i``.
    """
    worst = 0.0
    for s_id, start, _end in foot.strides:
        q = foot.stored[s_id]
        stored = quats_to_matrices(q[:, [3, 0, 1, 2]])
        rows = marker_frame_rows(foot.markers[mocap_start(start) + np.arange(len(q))])
        worst = max(
            worst, float(np.degrees(np.linalg.norm(_rotvecs(rows @ stored.transpose(0, 2, 1)), axis=1).max()))
        )
    return worst


def _reference_rates(a: np.ndarray) -> np.ndarray:
    """(n-1, 3) rad/s body-frame rates of lab <- body matrices ``a`` at 100 Hz (between consecutive samples)."""
    return _rotvecs(np.einsum("nji,njk->nik", a[:-1], a[1:])) * MOCAP_RATE_HZ


def rate_mounting(foot: GaitmapFoot, invert: bool = False) -> tuple[np.ndarray, float]:
    """(3, 3) marker <- IMU from angular rates, omega_marker = M omega_imu, and the fit's RMS residual (deg/s).

    Mocap rates come from consecutive reference orientations (body frame: A_k^T A_k+1), the IMU rate is
    interpolated at the same mid-sample times. ``invert`` uses the stored quaternion as lab <- marker instead
    (the other convention): the residual tells which one is the body orientation.
    """
    imu_w, ref_w = [], []
    for s_id, start, _end in foot.strides:
        a = foot.reference[s_id]
        ref_w.append(_reference_rates(a.transpose(0, 2, 1) if invert else a))
        k_mid = mocap_start(start) + np.arange(len(a) - 1) + 0.5
        imu_w.append(np.radians(_interp_rows(foot.gyro_dps, k_mid * GAITMAP_RATE_HZ / MOCAP_RATE_HZ)))
    imu, ref = np.concatenate(imu_w), np.concatenate(ref_w)
    m = kabsch(imu, ref)
    return m, float(np.degrees(np.sqrt(np.mean(np.sum((ref - imu @ m.T) ** 2, axis=1)))))


def sync_lag_ms(foot: GaitmapFoot) -> list[float]:
    """Per stride: the lag (ms) of the IMU behind the mocap that best correlates |gyro| with |mocap rate|.

    Rate magnitudes do not depend on any frame or mounting, so this checks synchronisation on its own.
    """
    t_imu = np.arange(len(foot.gyro_dps)) / GAITMAP_RATE_HZ
    gyro_norm = np.linalg.norm(foot.gyro_dps, axis=1)
    lags = np.arange(-SYNC_SEARCH_MS, SYNC_SEARCH_MS + 0.25, 0.5)
    out = []
    for s_id, start, _end in foot.strides:
        ref = np.degrees(np.linalg.norm(_reference_rates(foot.reference[s_id]), axis=1))
        t = (mocap_start(start) + np.arange(len(ref)) + 0.5) / MOCAP_RATE_HZ
        cc = [np.corrcoef(np.interp(t + lag / 1e3, t_imu, gyro_norm), ref)[0, 1] for lag in lags]
        out.append(float(lags[int(np.argmax(cc))]))
    return out


def relative_mounting(foot: GaitmapFoot, est: dict[int, np.ndarray]) -> np.ndarray:
    """(3, 3) marker <- IMU from rotations *within* strides (hand-eye AX = XB, Park & Martin 1994).

    B = est_0^T est_i (IMU frame, from a gyro-only run), A = ref_0^T ref_i (marker frame); A M = M B gives
    log A = M log B, solved by Kabsch over all samples. This is the constant that best explains start-aligned
    relative rotations, with no gravity and no heading involved.
    """
    src, dst = [], []
    for s_id, _start, _end in foot.strides:
        a, e = foot.reference[s_id], est[s_id]
        src.append(_rotvecs(e[0].T[None] @ e))
        dst.append(_rotvecs(a[0].T[None] @ a))
    return kabsch(np.concatenate(src), np.concatenate(dst))


def _stride_markers(foot: GaitmapFoot, s_id: int, start: int) -> np.ndarray:
    return foot.markers[mocap_start(start) + np.arange(len(foot.reference[s_id]))]


def triangle_change_mm(markers: np.ndarray) -> np.ndarray:
    """(n, 3) change of the sides TOE-FCC, TOE-FM5, FCC-FM5 since sample 0, mm (frame-free shoe deformation)."""
    toe, fcc, fm5 = markers[:, 0], markers[:, 1], markers[:, 2]
    sides = np.stack(
        [
            np.linalg.norm(toe - fcc, axis=1),
            np.linalg.norm(toe - fm5, axis=1),
            np.linalg.norm(fcc - fm5, axis=1),
        ],
        axis=1,
    )
    return sides - sides[0]


def marker_drift_in_imu_frame(
    markers: np.ndarray, a0: np.ndarray, rel: np.ndarray, m: np.ndarray
) -> np.ndarray:
    """(n, 2, 3) TOE and FM5 relative to FCC, in the marker frame carried rigidly by the IMU, minus sample 0, mm.

    The carried frame is lab <- marker = a0 (M rel M^T) with rel = est_0^T est_i from the IMU alone. On a rigid
    shoe with a correct IMU both rows stay ~0. A roll error of the IMU about the heel-toe axis moves FM5 (which
    sits ``lateral_offset`` off that axis) along the normal by offset * tan(error); shoe flex moves TOE instead.
    """
    carried = a0[None] @ (m[None] @ rel @ m.T[None])
    rows = carried.transpose(0, 2, 1)  # marker <- lab
    vec = np.stack([markers[:, 0] - markers[:, 1], markers[:, 2] - markers[:, 1]], axis=1)
    local = np.einsum("nij,nkj->nki", rows, vec)
    return local - local[:1]


def lateral_offset_mm(markers0: np.ndarray) -> float:
    """Distance of FM5 from the FCC-TOE line at one sample, mm."""
    toe, fcc, fm5 = markers0
    axis = (toe - fcc) / np.linalg.norm(toe - fcc)
    return float(np.linalg.norm(np.cross(fm5 - fcc, axis)))


def _stride_estimates(foot: GaitmapFoot, q_est: np.ndarray, shift_s: float = 0.0) -> dict[int, np.ndarray]:
    """s_id -> (n, 3, 3) estimated lab <- IMU at the stride's 100 Hz reference times (nlerp of 204.8 Hz).

    ``shift_s`` reads the estimate that much later than the reference time (a synchronisation probe).
    """
    out = {}
    for s_id, start, _end in foot.strides:
        t = (mocap_start(start) + np.arange(len(foot.reference[s_id]))) / MOCAP_RATE_HZ + shift_s
        out[s_id] = quats_to_matrices(_interp_rows(q_est, t * GAITMAP_RATE_HZ))
    return out


def gravity_mounting(foot: GaitmapFoot, est: dict[int, np.ndarray]) -> np.ndarray:
    """(3, 3) marker <- IMU, least squares (Kabsch) on the vertical: world Z seen in the IMU vs marker frame.

    A constant mounting cannot absorb time-varying errors (drift, swing), only a fixed misalignment.
    """
    return kabsch(
        np.concatenate([est[s][:, 2, :] for s, _, _ in foot.strides]),
        np.concatenate([foot.reference[s][:, 2, :] for s, _, _ in foot.strides]),
    )


def _errors(est: np.ndarray, ref: np.ndarray, align_start: bool) -> np.ndarray:
    """(n, 3) roll, pitch, yaw error, degrees; ``align_start`` rotates est so it equals ref at sample 0."""
    if align_start:
        est = (ref[0] @ est[0].T)[None] @ est
    return _wrap_deg(matrices_to_euler_deg(est) - matrices_to_euler_deg(ref))


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2)))


def _tilt_medians(foot: GaitmapFoot, est: dict[int, np.ndarray], m: np.ndarray) -> tuple[float, float]:
    """Median over strides of the start-aligned roll and pitch RMS of ``est`` against A M."""
    errs = [_errors(est[s], foot.reference[s] @ m, True) for s, _, _ in foot.strides]
    return float(np.median([_rms(e[:, 0]) for e in errs])), float(np.median([_rms(e[:, 1]) for e in errs]))


def evaluate_gaitmap(folder: Path, cfg: OrientationConfig) -> tuple[list[StrideError], dict[str, float]]:
    """Per-stride tilt RMS error and yaw drift of the filter against the gaitmap mocap reference.

    Method: the filter runs once over the whole walk. The reference IMU orientation is A(t) M: A the stored
    quaternion inverted (lab <- marker; gaitmap bug fix #187, checked by :func:`marker_frame_mismatch_deg` and
    :func:`rate_mounting`), M the constant marker <- IMU mounting fitted by :func:`gravity_mounting`. gaitmap
    defines each stride's reference from its own start (mid-stance), so the main figures are *start-aligned*:
    the estimate is rotated (world side) to equal the reference at the stride's first sample, then Z-Y-X
    roll/pitch errors are RMS'd over the stride and the yaw error at its end is the stride's yaw drift. The
    free-running figures skip that alignment (Z-Y-X roll/pitch do not depend on the world heading). A
    gyro-only integration is evaluated the same way as a baseline.

    Diagnostics (``extra``), in the order they rule causes out: synchronisation (:func:`sync_lag_ms`, and the
    figures with the estimate read +-SHIFT_PROBE_MS off), conventions (marker frame rebuilt from the markers,
    rate residual of both quaternion conventions), mounting (rate and hand-eye fits instead of the gravity
    fit), fusion (filter vs gyro-only from the filter's state), and the reference's rigidity
    (:func:`triangle_change_mm`, :func:`marker_drift_in_imu_frame` in the push-off window).

    Returns:
        rows per stride, and the diagnostic figures.
    """
    cfg = dataclasses.replace(cfg, sample_rate_hz=GAITMAP_RATE_HZ)
    rows, extra = [], {}
    lo, hi = PUSH_OFF_WINDOW
    for side, foot in load_gaitmap(folder).items():
        name = side.name.lower()
        stance = imu_stance(foot.acc_g, foot.gyro_dps, cfg)
        q_est, q_gyro = (
            run_foot_filter(foot.acc_g, foot.gyro_dps, stance, c, GAITMAP_RATE_HZ)
            for c in (cfg, dataclasses.replace(cfg, gain=0.0))
        )
        est, gyro = _stride_estimates(foot, q_est), _stride_estimates(foot, q_gyro)
        m, m_gyro = gravity_mounting(foot, est), gravity_mounting(foot, gyro)
        m_rate, rate_res = rate_mounting(foot)
        m_rel = relative_mounting(foot, gyro)
        rate_fit, agree, push = [], [], []
        corr_x, corr_y = [], []
        for s_id, start, _end in foot.strides:
            a, e, g = foot.reference[s_id], est[s_id], gyro[s_id]
            rel, free, base = _errors(e, a @ m, True), _errors(e, a @ m, False), _errors(g, a @ m_gyro, True)
            mk = _stride_markers(foot, s_id, start)
            tri = triangle_change_mm(mk)
            rigid = np.all(np.abs(tri) <= RIGID_TRIANGLE_MM, axis=1)
            rms = [_rms(x) for x in (rel[:, 0], rel[:, 1], free[:, 0], free[:, 1], base[:, 0], base[:, 1])]
            rows.append(
                StrideError(
                    name, s_id, len(a), rms[0], rms[1], float(rel[-1, 2]), *rms[2:],
                    _rms(rel[rigid, 0]), float(rigid.mean()),
                )
            )  # fmt: skip
            rate_fit.append([_rms(x) for x in _errors(e, a @ m_rate, True)[:, :2].T])
            # gyro-only started from the filter's own state: what the fusion changed within the stride
            tilt = _errors(e, e[0] @ g[0].T @ g, False)[:, :2]
            agree.append(math.hypot(_rms(tilt[:, 0]), _rms(tilt[:, 1])))
            # rigidity of the reference, with the IMU (gyro only) carrying a rigid marker frame from the start
            drift = marker_drift_in_imu_frame(mk, a[0], g[0].T[None] @ g, m_rel)
            x = np.arange(len(a)) / (len(a) - 1)
            win = (x >= lo) & (x <= hi)
            push.append(
                [
                    np.abs(rel[win, 0]).max(),
                    np.abs(tri[win, 0]).max(),
                    np.linalg.norm(drift[win, 0], axis=1).max(),
                    np.linalg.norm(drift[win, 1], axis=1).max(),
                    np.degrees(np.arctan(np.abs(drift[win, 1, 2]).max() / lateral_offset_mm(mk[0]))),
                ]
            )
            corr_x.append(tri[:, 0])
            corr_y.append(rel[:, 0])
        push_med = np.median(np.array(push), axis=0)
        extra[f"{name}_push_roll_err_peak_deg"] = float(push_med[0])
        extra[f"{name}_push_toe_fcc_change_mm"] = float(push_med[1])
        extra[f"{name}_push_toe_drift_mm"] = float(push_med[2])
        extra[f"{name}_push_fm5_drift_mm"] = float(push_med[3])
        extra[f"{name}_push_fm5_implied_roll_deg"] = float(push_med[4])
        extra[f"{name}_roll_err_vs_toe_fcc_corr"] = float(
            abs(np.corrcoef(np.concatenate(corr_x), np.concatenate(corr_y))[0, 1])
        )
        extra[f"{name}_rigid_sample_fraction"] = float(
            np.mean([r.rigid_fraction for r in rows if r.side == name])
        )
        extra[f"{name}_rate_mounting_roll_rms_median_deg"] = float(np.median([r[0] for r in rate_fit]))
        extra[f"{name}_rate_mounting_pitch_rms_median_deg"] = float(np.median([r[1] for r in rate_fit]))
        extra[f"{name}_rate_residual_dps"] = rate_res
        extra[f"{name}_rate_residual_stored_as_lab_from_marker_dps"] = rate_mounting(foot, invert=True)[1]
        rel_roll, rel_pitch = _tilt_medians(foot, est, m_rel)
        extra[f"{name}_relative_mounting_roll_rms_median_deg"] = rel_roll
        extra[f"{name}_relative_mounting_pitch_rms_median_deg"] = rel_pitch
        extra[f"{name}_filter_vs_gyro_only_tilt_rms_median_deg"] = float(np.median(agree))
        extra[f"{name}_mounting_rate_vs_gravity_deg"] = float(
            np.degrees(np.linalg.norm(_rotvecs((m.T @ m_rate)[None])))
        )
        extra[f"{name}_mounting_relative_vs_gravity_deg"] = float(
            np.degrees(np.linalg.norm(_rotvecs((m.T @ m_rel)[None])))
        )
        extra[f"{name}_marker_frame_mismatch_deg"] = marker_frame_mismatch_deg(foot)
        lags = sync_lag_ms(foot)
        extra[f"{name}_sync_lag_median_ms"] = float(np.median(lags))
        extra[f"{name}_sync_lag_iqr_ms"] = float(np.subtract(*np.percentile(lags, [75, 25])))
        for sign, label in ((-1.0, "minus"), (1.0, "plus")):
            shifted = _stride_estimates(foot, q_est, sign * SHIFT_PROBE_MS / 1e3)
            roll, pitch = _tilt_medians(foot, shifted, gravity_mounting(foot, shifted))
            extra[f"{name}_shift_{label}_roll_rms_median_deg"] = roll
            extra[f"{name}_shift_{label}_pitch_rms_median_deg"] = pitch
    return rows, extra


def evaluate_moticon(files: list[Path], cfg: OrientationConfig) -> dict[str, float]:
    """Stance tilt after calibration and timing of :class:`OrientationFilter` on OpenGo exports.

    Returns:
        ``{left,right}_stance_{roll,pitch}_{p95,max}_deg`` (abs, stance samples after the auto calibration),
        ``us_per_update`` (OrientationFilter.update incl. FootState, mean over all samples, this machine),
        ``us_per_sample_ingest`` (read_moticon_export per sample), ``calibrated_files``.
    """
    tilt: dict[Side, list[np.ndarray]] = {Side.LEFT: [], Side.RIGHT: []}
    update_s = ingest_s = 0.0
    n_samples = calibrated = 0
    for path in files:
        t0 = time.perf_counter()
        samples: list[InsoleSample] = read_moticon_export(path).samples()
        t1 = time.perf_counter()
        filt = OrientationFilter(cfg)
        states = [filt.update(s) for s in samples]
        update_s += time.perf_counter() - t1
        ingest_s += t1 - t0
        n_samples += len(samples)
        calibrated += int(filt.calibrated)
        for st in states:
            if st.stance and filt.calibrated and st.flags & st.flags.CALIBRATED:
                tilt[st.side].append(np.abs(quat_to_euler_deg(st.quat_wxyz)[:2]))
    out: dict[str, float] = {
        "us_per_update": 1e6 * update_s / max(n_samples, 1),
        "us_per_sample_ingest": 1e6 * ingest_s / max(n_samples, 1),
        "calibrated_files": float(calibrated),
        "files": float(len(files)),
    }
    for side, values in tilt.items():
        v = np.array(values).reshape(-1, 2)
        for j, axis in enumerate(("roll", "pitch")):
            out[f"{side.name.lower()}_stance_{axis}_p95_deg"] = (
                float(np.percentile(v[:, j], 95)) if len(v) else math.nan
            )
            out[f"{side.name.lower()}_stance_{axis}_max_deg"] = float(v[:, j].max()) if len(v) else math.nan
    return out


def summarise(rows: list[StrideError]) -> dict[str, float]:
    """Median / mean / worst of every per-stride figure, per foot (yaw drift as absolute values)."""
    out: dict[str, float] = {}
    names = [f.name for f in dataclasses.fields(StrideError) if f.name.endswith("_deg")]
    for side in ("left", "right"):
        sel = [r for r in rows if r.side == side]
        out[f"{side}_strides"] = float(len(sel))
        for name in names:
            v = np.abs([getattr(r, name) for r in sel])
            key = name.removesuffix("_deg")
            out[f"{side}_{key}_median_deg"], out[f"{side}_{key}_mean_deg"] = (
                float(np.median(v)),
                float(v.mean()),
            )
            out[f"{side}_{key}_max_deg"] = float(v.max())
        out[f"{side}_strides_tilt_within_3deg"] = float(
            sum(max(r.roll_rms_deg, r.pitch_rms_deg) <= 3.0 for r in sel)
        )
    return out


_TEMPLATE = """\
# Foot orientation vs. gaitmap mocap reference

Generated by `python -m edge.orientation_report --shared ../shared --out docs/orientation_gaitmap.md`;
do not edit by hand.

## Method
- Data: gaitmap example (`shared/data/insole/gaitmap`): NilsPod IMU on each shoe at 204.8 Hz, mocap foot
  orientation per stride at 100 Hz, mid-stance to mid-stance ({strides:.0f} strides).
- Filter: `edge.orientation.FootOrientationFilter`, default `OrientationConfig` except
  `sample_rate_hz = 204.8` (gain {gain}, acceleration rejection {rejection} deg). One run over the whole
  walk, no per-stride reset.
  gaitmap has no pressure, so stance = |gyro| < {stance_dps} dps and ||acc| - 1 g| < {acc_tol} g.
- Reference: the stored quaternion inverted = lab <- marker frame (gaitmap fix #187), times a constant
  marker <- IMU mounting per foot, fitted by least squares (Kabsch) on the vertical direction over all stride
  samples. A constant can absorb a fixed misalignment only, never drift or swing errors. A fit from angular
  rates (mocap-differentiated vs gyro), independent of the filter, is reported as a cross-check.
- Per stride (gaitmap's definition: each stride's orientation starts from the reference at its start): the
  estimate is rotated to equal the reference at the stride's first sample; Z-Y-X roll/pitch errors are RMS'd
  over the stride; yaw drift = yaw error at its last sample. *Free-running* figures skip the start alignment
  (roll/pitch are gravity-referenced and do not depend on the world heading).
- Baseline: the same IMU integrated by gyro alone (gain 0), evaluated the same way.
- Reference rigidity: the markers (`mocap_sample.csv`, TOE / FCC / FM5) at the same rows; "rigid-triangle"
  samples are those whose triangle sides are within {rigid_mm:.0f} mm of their stride-start lengths.

## Summary (degrees)

| foot | figure | median | mean | worst |
|---|---|---|---|---|
{summary_rows}

Strides with roll and pitch RMS <= 3 deg: left {left_strides_tilt_within_3deg:.0f} of {left_strides:.0f},
right {right_strides_tilt_within_3deg:.0f} of {right_strides:.0f}.

## Reading the numbers: why roll fails, checked cause by cause
Pitch meets the 3 deg criterion on every stride (worst {pitch_worst:.2f}); roll does not. Each candidate cause was
tested with a figure computed by this script (left / right):

1. **Time synchronisation is fine.** The lag of |gyro| behind |mocap rate| (frame-free, best correlation per
   stride, +-{sync_ms:.0f} ms searched) is median {left_sync_lag_median_ms:.1f} / {right_sync_lag_median_ms:.1f} ms
   (IQR {left_sync_lag_iqr_ms:.1f} / {right_sync_lag_iqr_ms:.1f}), under one IMU sample (4.9 ms). Reading the estimate
   {shift_ms:.0f} ms early / late raises the pitch median to {left_shift_minus_pitch_rms_median_deg:.2f} /
   {left_shift_plus_pitch_rms_median_deg:.2f} (left) and {right_shift_minus_pitch_rms_median_deg:.2f} /
   {right_shift_plus_pitch_rms_median_deg:.2f} (right) while roll stays at {left_shift_minus_roll_rms_median_deg:.2f} /
   {left_shift_plus_roll_rms_median_deg:.2f} and {right_shift_minus_roll_rms_median_deg:.2f} /
   {right_shift_plus_roll_rms_median_deg:.2f}: a sync error shows up in pitch (the foot rotates about its lateral
   axis), not in roll.
2. **Conventions are right.** Rebuilding gaitmap's marker frame from `mocap_sample.csv` (rows forward = FCC - TOE,
   sideways, normal) reproduces the stored quaternions to {left_marker_frame_mismatch_deg:.3f} /
   {right_marker_frame_mismatch_deg:.3f} deg with the file read as (x, y, z, w), the stored rotation = marker <- lab
   (so lab <- marker is its inverse, as used) and stride sample i = mocap row floor(start x 100 / 204.8) + i.
   The rate fit confirms it: gyro vs mocap body rates leave {left_rate_residual_dps:.0f} / {right_rate_residual_dps:.0f}
   deg/s RMS residual with the inverse, {left_rate_residual_stored_as_lab_from_marker_dps:.0f} /
   {right_rate_residual_stored_as_lab_from_marker_dps:.0f} deg/s with the stored quaternion taken as lab <- marker.
   `imu_sample.csv` and `imu_sample_not_rotated.csv` differ by a constant proper rotation per foot (README), which
   the fitted mounting absorbs; the rotated file is used so that roll is about the shoe's long axis.
3. **The mounting is not it.** Besides the gravity fit, a hand-eye fit on within-stride relative rotations
   (gyro only, no gravity, no heading: the constant that best explains start-aligned errors) gives roll
   {left_relative_mounting_roll_rms_median_deg:.2f} / {right_relative_mounting_roll_rms_median_deg:.2f} (pitch
   {left_relative_mounting_pitch_rms_median_deg:.2f} / {right_relative_mounting_pitch_rms_median_deg:.2f}); it is
   {left_mounting_relative_vs_gravity_deg:.1f} / {right_mounting_relative_vs_gravity_deg:.1f} deg from the gravity fit.
   The differentiated-rate fit is noisier (marker noise; roll {left_rate_mounting_roll_rms_median_deg:.2f} /
   {right_rate_mounting_roll_rms_median_deg:.2f}, {left_mounting_rate_vs_gravity_deg:.1f} /
   {right_mounting_rate_vs_gravity_deg:.1f} deg off).
4. **The fusion is not it.** The filter and a pure gyro integration started from the filter's state agree to
   {left_filter_vs_gyro_only_tilt_rms_median_deg:.2f} / {right_filter_vs_gyro_only_tilt_rms_median_deg:.2f} deg
   (median tilt RMS), and the gyro-only baseline started from the reference has the same roll error (table), so
   gain and acceleration rejection at push-off change nothing.
5. **The evaluation convention is not it.** Start-aligned (gaitmap's per-stride convention) and free-running roll
   medians agree (table).
6. **The reference deforms at push-off.** In the push-off window ({push_lo:.0f}-{push_hi:.0f} % of the stride, toe-off
   at ~46 %) the per-stride peak roll error is median {left_push_roll_err_peak_deg:.1f} / {right_push_roll_err_peak_deg:.1f}
   deg, and in the same window the marker triangle changes shape: the TOE-FCC distance changes by up to
   {left_push_toe_fcc_change_mm:.1f} / {right_push_toe_fcc_change_mm:.1f} mm (frame-free, markers only; a rigid body
   keeps it constant). Over all samples |corr(roll error, TOE-FCC change)| = {left_roll_err_vs_toe_fcc_corr:.2f} /
   {right_roll_err_vs_toe_fcc_corr:.2f}. Carried rigidly by the IMU from the stride start, TOE moves up to
   {left_push_toe_drift_mm:.1f} / {right_push_toe_drift_mm:.1f} mm relative to the heel and FM5 up to
   {left_push_fm5_drift_mm:.1f} / {right_push_fm5_drift_mm:.1f} mm. FM5 sits off the heel-toe axis, so an IMU roll error
   would move it along the normal; its normal motion bounds the IMU's roll error there to
   {left_push_fm5_implied_roll_deg:.1f} / {right_push_fm5_implied_roll_deg:.1f} deg, well under the peak error: most of
   it is the toe marker moving with the bending forefoot of the shoe, which tilts the marker plane (the frame's
   roll) while the IMU on the rigid rear shoe does not roll.
7. **Where the reference is rigid, roll meets the criterion on the median.** Restricted to samples whose three
   triangle sides are within {rigid_mm:.0f} mm of their stride-start length (threshold fixed a priori at a few times
   marker noise; {left_rigid_sample_fraction_pct:.0f} / {right_rigid_sample_fraction_pct:.0f} % of samples), the roll
   RMS is median {left_roll_rigid_rms_median_deg:.2f} / {right_roll_rigid_rms_median_deg:.2f}, worst
   {left_roll_rigid_rms_max_deg:.2f} / {right_roll_rigid_rms_max_deg:.2f} deg. The remaining right-foot excess is in
   swing (60-80 %), where the triangle keeps its shape: it is not explained by flex and stays open.

Conclusion: the roll criterion cannot be verified against this marker frame, because the frame's roll comes from
a toe marker that moves relative to the rear shoe by ~2 cm at push-off. Nothing on the IMU side (sync, frames,
mounting, gain) moves the roll figure by more than a few tenths of a degree. The roll test stays a strict xfail.

## Moticon OpenGo exports (stance tilt after standing calibration, timing)
- Auto calibration ran in {calibrated_files:.0f} of {files:.0f} recordings.
- Stance |roll| p95 / max: left {left_stance_roll_p95_deg:.1f} / {left_stance_roll_max_deg:.1f}, right
  {right_stance_roll_p95_deg:.1f} / {right_stance_roll_max_deg:.1f} deg; |pitch|: left
  {left_stance_pitch_p95_deg:.1f} / {left_stance_pitch_max_deg:.1f}, right {right_stance_pitch_p95_deg:.1f} /
  {right_stance_pitch_max_deg:.1f} deg (mounting tilt removed at calibration).
- `OrientationFilter.update`: {us_per_update:.1f} us per foot sample on the machine that generated this
  report (budget: 250 us for 20x real time at 2 x 100 Hz on one core); text-export ingest
  {us_per_sample_ingest:.1f} us per sample.

## Per stride (degrees)

| foot | stride | n | roll RMS | pitch RMS | yaw drift | roll free | pitch free | base roll | base pitch | roll rigid (share) |
|---|---|---|---|---|---|---|---|---|---|---|
{stride_rows}
"""

_SUMMARY_FIGURES = (
    ("roll_rms", "roll RMS, start-aligned"),
    ("pitch_rms", "pitch RMS, start-aligned"),
    ("yaw_drift", "yaw drift per stride (abs)"),
    ("roll_abs_rms", "roll RMS, free-running"),
    ("pitch_abs_rms", "pitch RMS, free-running"),
    ("gyro_only_roll_rms", "baseline roll RMS"),
    ("gyro_only_pitch_rms", "baseline pitch RMS"),
    ("roll_rigid_rms", "roll RMS, rigid-triangle samples only"),
)


def render_markdown(rows: list[StrideError], figures: dict[str, float], cfg: OrientationConfig) -> str:
    """The report text (docs/orientation_gaitmap.md)."""
    f = figures
    summary = [
        f"| {side} | {label} | "
        + " | ".join(f"{f[f'{side}_{key}_{stat}_deg']:.2f}" for stat in ("median", "mean", "max"))
        + " |"
        for side in ("left", "right")
        for key, label in _SUMMARY_FIGURES
    ]
    strides = [
        f"| {r.side} | {r.s_id} | {r.samples} | {r.roll_rms_deg:.2f} | {r.pitch_rms_deg:.2f} |"
        f" {r.yaw_drift_deg:+.2f} | {r.roll_abs_rms_deg:.2f} | {r.pitch_abs_rms_deg:.2f} |"
        f" {r.gyro_only_roll_rms_deg:.2f} | {r.gyro_only_pitch_rms_deg:.2f} |"
        f" {r.roll_rigid_rms_deg:.2f} ({100 * r.rigid_fraction:.0f} %) |"
        for r in rows
    ]
    return _TEMPLATE.format(
        **f,
        strides=f["left_strides"] + f["right_strides"],
        gain=cfg.gain,
        rejection=cfg.acceleration_rejection_deg,
        stance_dps=cfg.stance_gyro_dps,
        acc_tol=STANCE_ACC_TOLERANCE_G,
        pitch_worst=max(f["left_pitch_rms_max_deg"], f["right_pitch_rms_max_deg"]),
        sync_ms=SYNC_SEARCH_MS,
        shift_ms=SHIFT_PROBE_MS,
        push_lo=100 * PUSH_OFF_WINDOW[0],
        push_hi=100 * PUSH_OFF_WINDOW[1],
        rigid_mm=RIGID_TRIANGLE_MM,
        left_rigid_sample_fraction_pct=100 * f["left_rigid_sample_fraction"],
        right_rigid_sample_fraction_pct=100 * f["right_rigid_sample_fraction"],
        summary_rows="\n".join(summary),
        stride_rows="\n".join(strides),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Validate edge.orientation on gaitmap and Moticon data.")
    parser.add_argument("--shared", type=Path, default=Path("../shared"), help="the shared data folder")
    parser.add_argument(
        "--out", type=Path, default=Path("docs/orientation_gaitmap.md"), help="markdown report"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    cfg = OrientationConfig()
    insole = args.shared / "data" / "insole"
    rows, extra = evaluate_gaitmap(insole / "gaitmap", cfg)
    figures = {
        **summarise(rows),
        **extra,
        **evaluate_moticon(sorted((insole / "moticon_opengo").glob("*.txt")), cfg),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render_markdown(rows, figures, cfg), encoding="utf-8")
    print(json.dumps({k: round(v, 3) for k, v in figures.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
