"""The kinematics -> IMU chain checked on paired real data: gaitmap's shoe markers against its shoe IMUs.

The Moticon comparison (:mod:`s2m.realism`) sets synthetic walks of CMU subjects against one real subject: it
cannot tell the synthesis chain's errors from the two gaits' differences. gaitmap's example walk has both at
once for the same feet: three optical markers on each shoe (TOE, FCC heel, FM5; 100 Hz) and a real IMU on the
same shoe (204.8 Hz, synchronised). Here the markers go through the synthesis's own chain -- the foot low-pass
(:func:`s2m.synth_kinematics.lowpass` at ``SynthConfig.foot_cutoff_hz``) and :func:`s2m.synth_imu.imu_at_point`
(Savitzky-Golay derivatives, the stance velocity hold, specific force in the body frame) -- and the result is
compared with what the real IMU read, per sample and as mean gait-cycle waveforms (initial contact to initial
contact, as the Moticon figures are cut).

Two constants per foot are not in the data and are fitted, once, by least squares over the walk: the IMU's
mounting on the shoe (angular rates: mocap body rate = M gyro, :func:`edge.orientation_report.kabsch`) and its
position relative to the heel marker (the lever-arm terms of rigid-body acceleration are linear in it).
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.orientation_report import GAITMAP_RATE_HZ, MOCAP_RATE_HZ, kabsch, load_gaitmap
from edge.samples import Side
from s2m import gait_cycles as gc
from s2m.synth_imu import ImuParams, imu_at_point
from s2m.synth_kinematics import GRAVITY_M_S2, angular_rate_body, lowpass, smooth_derivative

log = logging.getLogger(__name__)

GAITMAP_RELPATH = "data/insole/gaitmap"
AXES = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
REAL_ANTI_ALIAS_HZ = 45.0  # the real IMU is low-passed below the 100 Hz grid's Nyquist before it is resampled
EDGE_ROWS = 20  # rows left out at each end of the walk (filter and derivative edges)
CYCLE_ROWS = (60, 200)  # a gait cycle (initial contact to the next) of 0.6-2.0 s at 100 Hz
SWEEP_WINDOWS = (3, 5, 7, 9)  # Savitzky-Golay windows (samples at 100 Hz) the report compares


@dataclass(frozen=True)
class PairedFoot:
    """One shoe of the gaitmap walk, its markers through the synthesis chain and its real IMU, both at 100 Hz.

    Attributes:
        synthetic_acc_g, synthetic_gyro_dps: (T, 3) the chain's IMU at the fitted point, body (marker foot) axes.
        real_acc_g, real_gyro_dps: (T, 3) the real IMU in the same axes (fitted mounting applied).
        lever_arm_m: (3,) fitted IMU position from the heel marker, body axes (X toes, Y left, Z up), m.
        mount_deg: angle of the fitted mounting rotation, IMU axes -> marker foot axes (gaitmap pre-rotated its
            IMU to a nominal shoe frame; the marker plane and the sensor still differ by 26-30 deg, mostly roll).
        initial_contacts: (K,) rows of gaitmap's mocap initial contacts.
    """

    synthetic_acc_g: np.ndarray
    synthetic_gyro_dps: np.ndarray
    real_acc_g: np.ndarray
    real_gyro_dps: np.ndarray
    lever_arm_m: np.ndarray
    mount_deg: float
    initial_contacts: np.ndarray


def marker_body_frames(markers_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heel-marker position and foot rotation from (T, 3, 3) TOE / FCC / FM5 markers (mm, lab frame, Z up).

    Returns:
        heel_m: (T, 3) heel marker, m, in the synthesis's world (Y up: lab (x, y, z) -> (x, z, -y)).
        rotation: (T, 3, 3) world-from-body, body X heel -> toe, Z the marker plane's upward normal, Y = Z x X
            (left): the axes of :func:`s2m.synth_imu.imu_at_point`'s foot frame.
    """
    m = markers_mm / 1000.0
    m = np.stack([m[..., 0], m[..., 2], -m[..., 1]], axis=-1)
    toe, heel, fm5 = m[:, 0], m[:, 1], m[:, 2]
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)
    x = unit(toe - heel)
    normal = unit(np.cross(toe - heel, fm5 - heel))  # FM5 is lateral: this points down on the right foot
    normal = normal * np.sign(np.median(normal[:, 1]))
    y = unit(np.cross(normal, x))
    return heel, np.stack([x, y, np.cross(x, y)], axis=2)


def _skew(v: np.ndarray) -> np.ndarray:
    """(T, 3) -> (T, 3, 3) cross-product matrices: skew(a) @ b = a x b."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], z], 1)], axis=1)  # fmt: skip


def fit_lever_arm(
    heel_m: np.ndarray, rotation: np.ndarray, acc_body_g: np.ndarray, rate_hz: float, params: ImuParams
) -> np.ndarray:
    """(3,) body-frame offset r of the IMU from the heel marker, m, least squares over the rows given.

    A point fixed to a rigid body reads R^T (a_heel + g) + alpha x r + omega x (omega x r) (body frame), linear in
    r; the derivatives are the chain's own (Savitzky-Golay), without the stance velocity hold (the heel marker's
    own stance speed is not the sensor's).
    """
    d = lambda x: smooth_derivative(x, rate_hz, params.savgol_window, params.savgol_order)
    specific = np.einsum("tji,tj->ti", rotation, d(d(heel_m)) + np.array([0.0, GRAVITY_M_S2, 0.0]))
    omega = angular_rate_body(rotation, rate_hz)
    lever = _skew(d(omega)) + np.einsum("tij,tjk->tik", _skew(omega), _skew(omega))
    rows = slice(EDGE_ROWS, len(heel_m) - EDGE_ROWS)
    target = (acc_body_g * GRAVITY_M_S2 - specific)[rows].reshape(-1)
    return np.linalg.lstsq(lever[rows].reshape(-1, 3), target, rcond=None)[0]


def _on_mocap_rows(x: np.ndarray, rows: int) -> np.ndarray:
    """(N, 3) 204.8 Hz IMU samples -> (rows, 3) at the 100 Hz mocap rows (anti-aliased, linear)."""
    smooth = lowpass(x, GAITMAP_RATE_HZ, REAL_ANTI_ALIAS_HZ)
    at = np.arange(rows) * GAITMAP_RATE_HZ / MOCAP_RATE_HZ
    return np.stack([np.interp(at, np.arange(len(x)), c) for c in smooth.T], axis=1)


def _initial_contacts(folder: Path, side: Side) -> np.ndarray:
    name = "left" if side is Side.LEFT else "right"
    with (folder / "stride_events_sample.csv").open(newline="") as f:
        ic = {round(float(e["ic"]) * MOCAP_RATE_HZ / GAITMAP_RATE_HZ) for e in csv.DictReader(f) if e["foot"] == name}
    return np.array(sorted(ic), dtype=np.int64)


def paired_feet(folder: Path, foot_cutoff_hz: float, params: ImuParams | None = None) -> dict[Side, PairedFoot]:
    """Both shoes of the gaitmap walk through the synthesis chain (markers low-passed at ``foot_cutoff_hz``)."""
    p = params or ImuParams()
    out = {}
    for side, foot in load_gaitmap(folder).items():
        rows = len(foot.markers)
        flat = lowpass(foot.markers.reshape(rows, -1), MOCAP_RATE_HZ, foot_cutoff_hz)
        heel, rotation = marker_body_frames(flat.reshape(foot.markers.shape))
        real_acc, real_gyro = _on_mocap_rows(foot.acc_g, rows), _on_mocap_rows(foot.gyro_dps, rows)
        mount = kabsch(np.radians(real_gyro), angular_rate_body(rotation, MOCAP_RATE_HZ))  # body <- IMU
        real_acc, real_gyro = real_acc @ mount.T, real_gyro @ mount.T
        lever = fit_lever_arm(heel, rotation, real_acc, MOCAP_RATE_HZ, p)
        acc, gyro = imu_at_point(heel + np.einsum("tij,j->ti", rotation, lever), rotation, MOCAP_RATE_HZ, p)
        angle = float(np.degrees(np.arccos(np.clip((np.trace(mount) - 1.0) / 2.0, -1.0, 1.0))))
        out[side] = PairedFoot(acc, gyro, real_acc, real_gyro, lever, angle, _initial_contacts(folder, side))
    return out


def cycle_waveforms(signal: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """(K, 101, C) ``signal`` (T, C) cut at consecutive initial contacts, each cycle resampled to 0..100 %."""
    cycles = []
    for a, b in itertools.pairwise(contacts):
        if CYCLE_ROWS[0] <= b - a <= CYCLE_ROWS[1] and b < len(signal):
            at = np.linspace(a, b, gc.CYCLE_POINTS)
            cycles.append(np.stack([np.interp(at, np.arange(len(signal)), c) for c in signal.T], axis=1))
    return np.array(cycles).reshape(-1, gc.CYCLE_POINTS, signal.shape[1])


def figures(foot: PairedFoot) -> dict[str, float]:
    """Per axis: ``<axis>_sample_corr`` (every row of the walk but the edges), ``<axis>_cycle_corr`` (mean
    waveforms, the Moticon figures' method) and ``<axis>_rms`` (per row; g or deg/s); plus the fitted constants."""
    syn = np.concatenate([foot.synthetic_acc_g, foot.synthetic_gyro_dps], axis=1)
    real = np.concatenate([foot.real_acc_g, foot.real_gyro_dps], axis=1)
    rows = slice(EDGE_ROWS, len(syn) - EDGE_ROWS)
    cs, cr = cycle_waveforms(syn, foot.initial_contacts), cycle_waveforms(real, foot.initial_contacts)
    out: dict[str, float] = {"cycles": float(len(cs))}
    for i, axis in enumerate(AXES):
        out[f"{axis}_sample_corr"] = gc.correlation(syn[rows, i], real[rows, i])
        out[f"{axis}_cycle_corr"] = gc.correlation(cs[:, :, i].mean(0), cr[:, :, i].mean(0)) if len(cs) else np.nan
        out[f"{axis}_rms"] = gc.rms(syn[rows, i], real[rows, i])
    out.update({f"lever_{k}_cm": float(v * 100.0) for k, v in zip("xyz", foot.lever_arm_m, strict=True)})
    out["mount_deg"] = foot.mount_deg
    return out


def evaluate_paired(shared: Path, foot_cutoff_hz: float, params: ImuParams | None = None) -> dict[str, object]:
    """The gaitmap walk through the chain (JSON-ready): ``left`` / ``right`` :func:`figures` of the chain as
    configured, and ``window_sweep``: {Savitzky-Golay window: mean over the feet of each axis's cycle corr},
    for the windows of ``SWEEP_WINDOWS`` (the chain's one smoothing choice that this data can check)."""
    p = params or ImuParams()
    feet = paired_feet(shared / GAITMAP_RELPATH, foot_cutoff_hz, p)
    out: dict[str, object] = {side.name.lower(): figures(foot) for side, foot in feet.items()}
    sweep = {}
    for window in SWEEP_WINDOWS:
        figs = [figures(f) for f in paired_feet(shared / GAITMAP_RELPATH, foot_cutoff_hz,
                                                dataclasses.replace(p, savgol_window=window)).values()]  # fmt: skip
        sweep[str(window)] = {a: float(np.mean([f[f"{a}_cycle_corr"] for f in figs])) for a in AXES[:3]}
    out["window_sweep"] = sweep
    out["foot_cutoff_hz"] = foot_cutoff_hz
    out["savgol_window"] = p.savgol_window
    return out
