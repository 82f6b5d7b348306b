"""Validation of :mod:`edge.foot_odometry` on real data; writes ``docs/odometry.md``.

``python -m edge.odometry_report --shared ../shared --out docs/odometry.md``

- gaitmap: NilsPod foot IMUs on both shoes (204.8 Hz) with mocap, per stride (mid-stance to mid-stance) the
  heel marker's displacement. The walk has no pressure, so stance is the gyro/acc stance of
  :func:`edge.orientation_report.imu_stance`; orientation is :class:`edge.orientation.FootOrientationFilter`,
  integration :class:`edge.foot_odometry.FootIntegrator`, at the native rate and decimated to the OpenGo's
  100 Hz (the mean over each output period: a sensor's digital low-pass averages, it does not point-sample).
  Per stride, and over the whole walk (2 x 20 m with a turn; the heel marker's lab path as reference,
  aligned to the odometry at the first stride only).
- Moticon OpenGo exports (no reference): the runtime pipeline as edge-run runs it (pressure stance). Both feet
  walk the same path, so their odometry should agree on the distance; their stride lengths should fit the
  walking speeds (slow / normal / fast).

The last stdout line is every figure as one JSON object.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import json
import logging
import math
from pathlib import Path

import numpy as np

from edge.config import EdgeConfig, OdometryConfig, OrientationConfig
from edge.foot_odometry import FootIntegrator, is_still
from edge.model import PoseModel
from edge.moticon_export import read_moticon_export
from edge.orientation import FootOrientationFilter
from edge.orientation_report import GaitmapFoot, imu_stance, load_gaitmap
from edge.pose_stream import StreamingPoseEstimator
from edge.run import Pipeline
from edge.samples import Side
from edge.window import IX_TRACK_TRUSTED, IX_ZERO_VELOCITY, SL_FOOT_POS, WindowBuffer

GAITMAP_RATE_HZ = 204.8


def reference_strides(folder: Path) -> dict[tuple[str, int], float]:
    """(foot, s_id) -> horizontal heel-marker displacement over the stride, m (position_sample.csv's last row)."""
    last: dict[tuple[str, int], tuple[float, float]] = {}
    with (folder / "position_sample.csv").open() as f:
        for row in list(csv.reader(f))[1:]:
            last[(row[0].removesuffix("_sensor"), int(row[1]))] = (float(row[3]), float(row[4]))
    return {k: math.hypot(*v) for k, v in last.items()}


def integrate_foot(acc_g: np.ndarray, gyro_dps: np.ndarray, rate_hz: float, odo: OdometryConfig) -> np.ndarray:
    """(N, 3) odometry positions, m, of one foot IMU at ``rate_hz`` (gyro/acc stance, no pressure)."""
    ocfg = dataclasses.replace(OrientationConfig(), sample_rate_hz=rate_hz)
    stance = imu_stance(acc_g, gyro_dps, ocfg)
    filt, integ = FootOrientationFilter(ocfg), FootIntegrator(odo)
    out = np.empty((len(acc_g), 3))
    for i in range(len(acc_g)):
        t = i / rate_hz
        filt.update(t, acc_g[i], gyro_dps[i], bool(stance[i]))
        acc_w = filt.acc_world_g
        out[i] = integ.update(t, acc_w, bool(stance[i]), is_still(acc_w, filt.gyro_dps, odo), True).position_m
    return out


def decimate(values: np.ndarray, rate_hz: float) -> np.ndarray:
    """(N, k) gaitmap samples -> (M, k) at ``rate_hz``: the exact mean over each output period (a 100 Hz IMU's
    digital low-pass averages, it does not point-sample); below 100 Hz, the 100 Hz stream sampled linearly
    (as the aligner samples it).

    The mean is the difference of the signal's piecewise-linear running integral at the period's borders,
    divided by the period. Averaging the 2 or 3 native samples (204.8 Hz) that fall in each 10 ms period
    instead weighs a period by the samples it happens to hold: the integrated gyro then gains a systematic
    yaw drift (measured on the right foot of the gaitmap walk: -9.3 deg over the walk, against -3.9 deg with
    the exact mean and -2.6 deg at the native rate).
    """
    if rate_hz < 100.0:
        hundred = decimate(values, 100.0)
        t, tn = np.arange(len(hundred)) / 100.0, np.arange(0.0, (len(hundred) - 1) / 100.0, 1.0 / rate_hz)
        return np.stack([np.interp(tn, t, hundred[:, k]) for k in range(values.shape[1])], axis=1)
    t = np.arange(len(values)) / GAITMAP_RATE_HZ
    running = np.vstack([np.zeros((1, values.shape[1])), np.cumsum((values[1:] + values[:-1]) * (0.5 / GAITMAP_RATE_HZ), axis=0)])
    tn = np.arange(0.0, t[-1] - 1.0 / rate_hz, 1.0 / rate_hz)
    lo, hi = np.maximum(tn - 0.5 / rate_hz, 0.0), np.minimum(tn + 0.5 / rate_hz, t[-1])  # the first period is half
    at = lambda tq: np.stack([np.interp(tq, t, running[:, k]) for k in range(values.shape[1])], axis=1)
    return (at(hi) - at(lo)) / (hi - lo)[:, None]


@dataclasses.dataclass(frozen=True)
class GaitmapWalk:
    """One foot's odometry on the gaitmap walk against the mocap.

    Attributes:
        strides: (s_id, reference m, odometry m) per stride (the heel marker's displacement as reference).
        end_error_xy_m: (2,) odometry minus heel marker at the last stride end, m, lab frame, the odometry
            turned and shifted onto the marker at the first stride only.
        end_error_m: its length, m.
        path_m: the heel marker's path over the strides' borders, m.
        heading_error_deg: direction of the last stride, odometry minus mocap, after that alignment.
    """

    strides: list[tuple[int, float, float]]
    end_error_xy_m: np.ndarray
    end_error_m: float
    path_m: float
    heading_error_deg: float


def gaitmap_walk(folder: Path, rate_hz: float, odo: OdometryConfig) -> dict[str, GaitmapWalk]:
    """Each foot ('left', 'right') of the gaitmap walk, its IMU at ``rate_hz``."""
    ref = reference_strides(folder)
    out = {}
    feet: dict[Side, GaitmapFoot] = load_gaitmap(folder)
    for side, foot in feet.items():
        name = side.name.lower()
        acc, gyro = foot.acc_g, foot.gyro_dps
        if rate_hz != GAITMAP_RATE_HZ:
            acc, gyro = decimate(acc, rate_hz), decimate(gyro, rate_hz)
        pos = integrate_foot(acc, gyro, rate_hz, odo)[:, :2]
        strides = []
        for s_id, start, end in foot.strides:
            i0, i1 = round(start / GAITMAP_RATE_HZ * rate_hz), round(end / GAITMAP_RATE_HZ * rate_hz)
            if i1 < len(pos) and (name, s_id) in ref:
                strides.append((s_id, ref[(name, s_id)], float(np.hypot(*(pos[i1] - pos[i0])))))
        borders = [start for _, start, _ in foot.strides] + [foot.strides[-1][2]]
        p = pos[[min(round(b / GAITMAP_RATE_HZ * rate_hz), len(pos) - 1) for b in borders]]
        m = foot.markers[[int(b * 100 / GAITMAP_RATE_HZ) for b in borders], 1, :2] / 1000.0  # heel (FCC), m
        turn = _angle(m[1] - m[0]) - _angle(p[1] - p[0])
        c, s = math.cos(turn), math.sin(turn)
        aligned = (p - p[0]) @ np.array([[c, s], [-s, c]]) + m[0]
        heading = math.degrees(_angle(aligned[-1] - aligned[-2]) - _angle(m[-1] - m[-2]))
        out[name] = GaitmapWalk(
            strides=strides,
            end_error_xy_m=aligned[-1] - m[-1],
            end_error_m=float(np.linalg.norm(aligned[-1] - m[-1])),
            path_m=float(np.sum(np.linalg.norm(np.diff(m, axis=0), axis=1))),
            heading_error_deg=(heading + 180.0) % 360.0 - 180.0,
        )
    return out


def _angle(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def gaitmap_strides(folder: Path, rate_hz: float, odo: OdometryConfig) -> list[tuple[str, int, float, float]]:
    """(foot, s_id, reference m, odometry m) per stride, the IMU at ``rate_hz``."""
    return [(name, *row) for name, walk in gaitmap_walk(folder, rate_hz, odo).items() for row in walk.strides]


def stride_figures(rows: list[tuple[str, int, float, float]], tag: str) -> dict[str, float]:
    """Error figures of (foot, s_id, reference, odometry) strides: abs and signed, % of the reference length."""
    ref = np.array([r[2] for r in rows])
    est = np.array([r[3] for r in rows])
    err = est - ref
    return {
        f"{tag}_strides": float(len(rows)),
        f"{tag}_abs_err_cm": 100 * float(np.mean(np.abs(err))),
        f"{tag}_abs_err_pct": 100 * float(np.mean(np.abs(err) / ref)),
        f"{tag}_median_abs_err_pct": 100 * float(np.median(np.abs(err) / ref)),
        f"{tag}_worst_err_cm": 100 * float(np.max(np.abs(err))),
        f"{tag}_distance_err_pct": 100 * float(err.sum() / ref.sum()),
    }


def moticon_walk(path: Path) -> dict[str, float]:
    """The runtime pipeline on one export: per foot distance and stride length from its odometry."""
    pipe = Pipeline(EdgeConfig())
    frames = pipe.process(read_moticon_export(path).samples())
    feet = np.stack([f.feet for f in frames])  # (F, 2, 35)
    out: dict[str, float] = {"seconds": float(frames[-1].t_s - frames[0].t_s)}
    for f, side in enumerate(("left", "right")):
        zv, trusted = feet[:, f, IX_ZERO_VELOCITY] > 0.5, feet[:, f, IX_TRACK_TRUSTED] > 0.5
        pos = feet[:, f, SL_FOOT_POS][:, :2].astype(np.float64)
        starts = np.flatnonzero(zv & ~np.r_[False, zv[:-1]])  # first frame of each zero-velocity period
        lengths = [float(np.hypot(*(pos[s] - pos[p]))) for p, s in itertools.pairwise(starts) if trusted[s]]
        out[f"{side}_strides"] = float(len(lengths))
        out[f"{side}_stride_m"] = float(np.median(lengths)) if lengths else math.nan
        out[f"{side}_distance_m"] = float(sum(lengths))
    both = out["left_distance_m"] + out["right_distance_m"]
    out["left_right_distance_diff_pct"] = 200 * (out["left_distance_m"] - out["right_distance_m"]) / both if both else math.nan
    feet_end = [float(np.hypot(*(feet[-1, f, SL_FOOT_POS][:2] - feet[0, f, SL_FOOT_POS][:2]))) for f in (0, 1)]
    out["feet_start_end_m"] = float(np.mean(feet_end))
    for fusion in (False, True):
        root = _stream_roots(frames, dataclasses.replace(pipe.cfg.odometry, fusion=fusion), pipe.cfg)
        out[f"root_{'fused' if fusion else 'regressor'}_start_end_m"] = float(np.hypot(*(root[-1] - root[0])))
        out[f"root_{'fused' if fusion else 'regressor'}_path_m"] = float(np.sum(np.linalg.norm(np.diff(root[::3], axis=0), axis=1)))
    return out


def _stream_roots(frames: list, odometry: OdometryConfig, cfg: EdgeConfig) -> np.ndarray:
    """(P, 2) horizontal root of the bundled model's poses, streamed over the frames as edge-run streams."""
    model = PoseModel.from_config(cfg.model, cfg.window)
    estimator, buf = StreamingPoseEstimator(model, odometry), WindowBuffer(cfg.window)
    W, hop, roots = model.window_frames, cfg.model.hop_frames, []
    for i, frame in enumerate(frames):
        buf.append(frame)
        window = buf.latest(W) if i + 1 >= W and (i + 1 - W) % hop == 0 else None
        if window is not None:
            roots.extend(p.joints_m[0, :2] for p in estimator.update(window) if np.all(np.isfinite(p.joints_m[0])))
    estimator.close()
    return np.array(roots, dtype=np.float64)


_TEMPLATE = """# Foot odometry on real data

Generated by `python -m edge.odometry_report --shared ../shared --out docs/odometry.md`; do not edit by hand.
What it checks: `edge.foot_odometry` (each foot dead-reckoned between zero-velocity stances, linear de-drift at
each landing), the input of the runtime's root fusion (`edge.root_fusion`).

## gaitmap: strides against the mocap reference
A real walk (2 x 20 m, one healthy subject, NilsPod IMUs on both shoes at 204.8 Hz), {n} strides from
mid-stance to mid-stance, each compared with the heel marker's horizontal displacement. No pressure: stance is
|gyro| < {stance_dps} deg/s and | |acc| - 1 g | < 0.15 g. Orientation: `FootOrientationFilter` (gain {gain}).

| IMU rate | mean abs error | mean abs error, % of stride | median, % | worst | distance (sum of strides) |
|---|---|---|---|---|---|
| 204.8 Hz (native) | {native_abs_err_cm:.1f} cm | {native_abs_err_pct:.1f} % | {native_median_abs_err_pct:.1f} % | {native_worst_err_cm:.1f} cm | {native_distance_err_pct:+.2f} % |
| 100 Hz (OpenGo rate) | {hz100_abs_err_cm:.1f} cm | {hz100_abs_err_pct:.1f} % | {hz100_median_abs_err_pct:.1f} % | {hz100_worst_err_cm:.1f} cm | {hz100_distance_err_pct:+.2f} % |
| 30 Hz (the model's rate: why odometry runs before resampling) | {hz30_abs_err_cm:.1f} cm | {hz30_abs_err_pct:.1f} % | {hz30_median_abs_err_pct:.1f} % | {hz30_worst_err_cm:.1f} cm | {hz30_distance_err_pct:+.2f} % |

Mean stride {mean_stride_m:.2f} m. Single strides scatter by a few cm (the AHRS's 2-4 deg roll error during
swing, `docs/orientation_gaitmap.md`, leaks gravity that the linear de-drift removes only in part); the walk's
distance, their sum, is what the root fusion inherits.

**The whole walk** (the odometry turned and shifted onto the heel marker at the first stride only, then left
alone; path {left_path_m:.1f} m left, {right_path_m:.1f} m right):

| IMU rate | left: end error | right: end error | both feet: the mean of their end errors | heading of the last stride, left / right |
|---|---|---|---|---|
| 204.8 Hz | {native_left_end_error_m:.2f} m ({native_left_end_error_pct:.2f} % of the path) | {native_right_end_error_m:.2f} m ({native_right_end_error_pct:.2f} %) | {native_both_end_error_m:.2f} m ({native_both_end_error_pct:.2f} %) | {native_left_heading_error_deg:+.1f} / {native_right_heading_error_deg:+.1f} deg |
| 100 Hz | {hz100_left_end_error_m:.2f} m ({hz100_left_end_error_pct:.2f} %) | {hz100_right_end_error_m:.2f} m ({hz100_right_end_error_pct:.2f} %) | {hz100_both_end_error_m:.2f} m ({hz100_both_end_error_pct:.2f} %) | {hz100_left_heading_error_deg:+.1f} / {hz100_right_heading_error_deg:+.1f} deg |

This walk is the closest we have to the paper's in-the-wild drift test (4 x a 7.5 m jog out and back, 60 m,
ended 0.75 m = 1.25 % of the path from its start): out and back with a reference. The root fusion averages the two
feet's estimates, so a root between them inherits the mean of their end errors (the "both feet" column); the
figure is the odometry's, the root's long-term anchor, not the pose model's.

What is left after the strides' lengths is heading: a foot AHRS has no magnetometer, and each foot's yaw
wanders by a few degrees over the walk (at the native rate the last stride points {native_left_heading_error_deg:+.1f} /
{native_right_heading_error_deg:+.1f} deg off the mocap's, left / right), which 20 m of walking turns into decimetres. The two
feet wander independently, so their mean errs less than the worse foot. The belt
IMU's heading fusion (`edge/heading_fusion.py`) steers the root's heading, not the feet's.

The 100 Hz rows average the 204.8 Hz samples exactly over each 10 ms period (the running integral's
difference). An earlier revision of this report averaged the 2 or 3 samples that fall in each period; that
decimation itself drifted the right foot's heading (-11.3 deg at the last stride, 1.87 m = 4.8 % end error),
which this report had put down to the turn.

## Moticon OpenGo exports (no reference): both feet should agree
The runtime pipeline as edge-run runs it (pressure stance). Strides: landing to landing of one foot.

| file | seconds | left strides | right strides | median stride left / right | distance left / right | left - right |
|---|---|---|---|---|---|---|
{moticon_rows}

The three walks look like one course walked at three speeds. The root of the bundled model streamed over them
(int8, K = 2, as edge-run runs it), start to end, against the feet's odometry (the mean of both feet's start
to end):

| file | feet's odometry | root, regressor alone | root, fused with the odometry (edge-run's default) | fused root's path length |
|---|---|---|---|---|
{root_rows}

Against the feet's odometry the regressor alone reads the walks {regressor_vs_feet}; the fused root reads
them {fused_vs_feet}. Its path is {fused_path_excess} longer than its start-to-end distance: the root's sway
and the pull at each step (a fusion that followed whichever foot stood made it 50 %, edge/root_fusion.py).
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Validate edge.foot_odometry on gaitmap and Moticon data.")
    parser.add_argument("--shared", type=Path, default=Path("../shared"), help="the shared data folder")
    parser.add_argument("--out", type=Path, default=Path("docs/odometry.md"), help="markdown report")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    insole = args.shared / "data" / "insole"
    odo = OdometryConfig()
    figures: dict[str, float] = {}
    rows_100: list[tuple[str, int, float, float]] = []
    for tag, rate in (("native", GAITMAP_RATE_HZ), ("hz100", 100.0), ("hz30", 30.0)):
        walk = gaitmap_walk(insole / "gaitmap", rate, odo)
        rows = [(name, *row) for name, w in walk.items() for row in w.strides]
        rows_100 = rows if tag == "hz100" else rows_100
        figures.update(stride_figures(rows, tag))
        for name, w in walk.items():
            figures[f"{tag}_{name}_end_error_m"] = w.end_error_m
            figures[f"{tag}_{name}_end_error_pct"] = 100 * w.end_error_m / w.path_m
            figures[f"{tag}_{name}_heading_error_deg"] = w.heading_error_deg
            figures[f"{name}_path_m"] = w.path_m
        # A root between the feet (edge.root_fusion averages the feet's estimates) inherits their mean error.
        both = float(np.linalg.norm(np.mean([w.end_error_xy_m for w in walk.values()], axis=0)))
        figures[f"{tag}_both_end_error_m"] = both
        figures[f"{tag}_both_end_error_pct"] = 100 * both / float(np.mean([w.path_m for w in walk.values()]))
    figures["mean_stride_m"] = float(np.mean([r[2] for r in rows_100]))
    moticon_rows, root_rows = [], []
    for path in sorted((insole / "moticon_opengo").glob("*.txt")):
        w = moticon_walk(path)
        figures.update({f"{path.stem}_{k}": v for k, v in w.items()})
        moticon_rows.append(
            f"| {path.name} | {w['seconds']:.1f} | {w['left_strides']:.0f} | {w['right_strides']:.0f} |"
            f" {w['left_stride_m']:.2f} / {w['right_stride_m']:.2f} m |"
            f" {w['left_distance_m']:.2f} / {w['right_distance_m']:.2f} m | {w['left_right_distance_diff_pct']:+.1f} % |"
        )
        root_rows.append(
            f"| {path.name} | {w['feet_start_end_m']:.2f} m | {w['root_regressor_start_end_m']:.2f} m |"
            f" {w['root_fused_start_end_m']:.2f} m | {w['root_fused_path_m']:.2f} m |"
        )
    stems = [p.stem for p in sorted((insole / "moticon_opengo").glob("*.txt"))]

    def versus_feet(root: str) -> str:
        return " / ".join(f"{100 * (figures[f'{s}_{root}_start_end_m'] / figures[f'{s}_feet_start_end_m'] - 1):+.1f} %" for s in stems)

    text = _TEMPLATE.format(**figures, n=int(figures["hz100_strides"]), stance_dps=OrientationConfig().stance_gyro_dps,
                            gain=OrientationConfig().gain, moticon_rows="\n".join(moticon_rows),
                            root_rows="\n".join(root_rows), regressor_vs_feet=versus_feet("root_regressor"),
                            fused_vs_feet=versus_feet("root_fused"),
                            fused_path_excess=" / ".join(f"{100 * (figures[f'{s}_root_fused_path_m'] / figures[f'{s}_root_fused_start_end_m'] - 1):.1f} %"
                                                         for s in stems))  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(json.dumps({k: round(v, 4) for k, v in figures.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
