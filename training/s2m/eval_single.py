"""Single recordings end to end for s2m-eval: one mocap clip with ground truth (``--clip``), real OpenGo walks
without it (``--moticon``: cadence and step times vs the export's heel-strike events), BVH export.

Both go through the runtime's reader, AHRS and aligner (:func:`s2m.dataset.runtime_frames`, the
:class:`edge.run.Pipeline` path that built the training data) and any :class:`s2m.evaluate.TakeReconstructor`.
"""

from __future__ import annotations

import logging
import math
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.config import EdgeConfig
from edge.errors import EdgeError
from edge.model_frame import foot_heading_rad
from edge.window import IX_FORCE, SL_ODOMETRY, SL_QUAT
from s2m.metrics import (
    cadence_spm,
    global_joints_m,
    heel_strikes_s,
    jitter_m_s3,
    match_offsets_s,
    step_times_s,
    take_metrics,
)

if TYPE_CHECKING:
    from s2m.evaluate import Reconstruction, TakeReconstructor

log = logging.getLogger(__name__)


class RecordingError(EdgeError):
    """A recording that cannot be evaluated (names the file and the reason)."""


def reconstruct_clip(bvh: Path, recon: TakeReconstructor, seed: int = 0) -> dict[str, Any]:
    """One mocap clip end to end, the :func:`s2m.dataset.build_take` path: synthetic OpenGo export ->
    edge.run.Pipeline (reader, AHRS, aligner) -> aligned ground truth -> model -> metrics."""
    from s2m.dataset import align_take, runtime_frames
    from s2m.synth import SynthConfig, load_clips, overrange_reason, synthesize, write_recording

    clip = load_clips([bvh])[0]  # with its manifest row where it has one: rest frame dropped, fps, units
    with tempfile.TemporaryDirectory() as tmp:
        export = Path(tmp) / f"{clip.name}.txt"
        rec = synthesize(clip, SynthConfig(seed=seed))
        defect = overrange_reason(rec)
        if defect is not None:  # evaluated all the same (the user asked for this clip), but said so
            log.warning("%s: %s; s2m-dataset leaves such takes out", bvh, defect)
        write_recording(rec, export, seed=seed)
        take = align_take(clip, *runtime_frames(export, EdgeConfig(), rec.imu_quat_wxyz, rec.rate_hz, rec.gyro_bias_dps), ahrs_from_truth=True)
    if take is None:
        raise RecordingError(f"{bvh}: fewer than 10 frames with both insoles after the runtime pipeline")
    r = recon.reconstruct([take.insole], [take.foot_heading], [take.foot_track])[0]
    metrics = take_metrics(r.joints_m, take.joints, r.root_disp_m, take.root_disp, take.insole, recon.fps)
    return {"clip": str(bvh), "frames": len(take.insole), "model": recon.label, **metrics}


def moticon_take(path: Path) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Real OpenGo export through the runtime: (F, 50) insole frames with both feet present, the file
    time (s) of the first kept frame, (F, 2) each foot's AHRS heading, rad, and (F, 2, 7) its odometry."""
    from s2m.dataset import runtime_frames

    t, feet, stale = runtime_frames(path, EdgeConfig())
    both = ~stale.any(axis=1)
    if both.sum() < 10:
        raise RecordingError(f"{path}: fewer than 10 frames with both insoles")
    first, last = int(np.argmax(both)), len(both) - int(np.argmax(both[::-1]))
    insole = feet[first:last, :, :25].reshape(last - first, 50).astype(np.float32)
    heading = foot_heading_rad(feet[first:last, :, SL_QUAT]).astype(np.float32)
    return insole, float(t[first]), heading, feet[first:last, :, SL_ODOMETRY].astype(np.float32)


def force_landings_s(insole: np.ndarray, fps: float, threshold_n: float = 30.0, min_unloaded_s: float = 0.15
                     ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(left, right) times (s from frame 0) a foot is loaded again after at least ``min_unloaded_s`` below
    ``threshold_n``: every landing the insole saw, whether or not the file marks it as a step event."""
    out = []
    for foot in range(2):
        loaded = insole[:, 25 * foot + IX_FORCE] > threshold_n
        edges = np.flatnonzero(loaded[1:] & ~loaded[:-1]) + 1  # first loaded frame after an unloaded one
        starts = np.flatnonzero(~loaded[1:] & loaded[:-1]) + 1
        keep = [e for e in edges if (before := starts[starts < e]).size and e - before[-1] >= min_unloaded_s * fps]
        out.append(np.asarray(keep, dtype=np.float64) / fps)
    return out[0], out[1]


def gait_check(path: Path, recon: TakeReconstructor, out: Path, tolerance: float = 0.05,
               match_s: float = 0.3) -> dict[str, Any]:  # fmt: skip
    """Cadence and step times of the reconstructed feet vs the export's heel-strike events; writes a BVH.

    The file's events (Moticon's gait report) cover the steady walk only: the steps that start and stop it
    are in the force data (a foot unloaded, then loaded again) but carry no event. So cadence and step time are
    compared over the events' span (+-``match_s``), and every strike the reconstruction has outside it must
    match, within ``match_s``, a landing of that foot in the force data; one that does not is a step drawn
    while the subject stands (``phantom_strikes``) and fails the check.
    """
    from edge.moticon_export import read_moticon_export
    from edge.samples import STEP_LEFT_HEEL_STRIKE, STEP_RIGHT_HEEL_STRIKE

    insole, t0, heading, track = moticon_take(path)
    r = recon.reconstruct([insole], [heading], [track])[0]
    events = read_moticon_export(path).step_events
    ref = [np.array([e.t_s for e in events if e.code == c]) for c in (STEP_LEFT_HEEL_STRIKE, STEP_RIGHT_HEEL_STRIKE)]
    det = [s + t0 for s in heel_strikes_s(r.joints_m, recon.fps)]
    landings = [s + t0 for s in force_landings_s(insole, recon.fps)]
    ref_all = np.concatenate(ref)
    lo, hi = (ref_all.min() - match_s, ref_all.max() + match_s) if ref_all.size else (math.inf, -math.inf)
    inside = [d[(d >= lo) & (d <= hi)] for d in det]
    outside = [d[(d < lo) | (d > hi)] for d in det]
    phantom = sum(int(np.sum(np.min(np.abs(o[:, None] - land[None, :]), axis=1, initial=np.inf) > match_s))
                  if land.size else o.size for o, land in zip(outside, landings, strict=True))  # fmt: skip
    det_all = np.concatenate(inside)
    cad_ref, cad_det = cadence_spm(ref_all), cadence_spm(det_all)
    st_ref, st_det = (
        float(np.mean(d)) if (d := step_times_s(a)).size else math.nan for a in (ref_all, det_all)
    )
    offs = np.concatenate([match_offsets_s(a, b) for a, b in zip(ref, det, strict=True)])
    bvh = out / f"{path.stem}.bvh"
    write_reconstruction_bvh(r, recon.fps, bvh, path.stem)
    cad_err, st_err = cad_det / cad_ref - 1.0, st_det / st_ref - 1.0
    ok = abs(cad_err) <= tolerance and abs(st_err) <= tolerance and phantom == 0  # NaN fails
    return {"file": path.name, "frames": len(insole), "strikes_ref": int(ref_all.size), "strikes_det": int(det_all.size),
            "strikes_outside_walk": int(sum(o.size for o in outside)), "phantom_strikes": phantom,
            "cadence_ref_spm": round(cad_ref, 2), "cadence_det_spm": round(cad_det, 2), "cadence_err_pct": round(100 * cad_err, 2),
            "step_time_ref_s": round(st_ref, 4), "step_time_det_s": round(st_det, 4), "step_time_err_pct": round(100 * st_err, 2),
            "matched": int(offs.size), "median_offset_s": round(float(np.median(offs)), 3) if offs.size else None,
            "jitter_m_s3": round(jitter_m_s3(global_joints_m(r.joints_m, _root_disp(r)), recon.fps), 1),  # no truth
            "pass": bool(ok), "bvh": str(bvh)}  # fmt: skip


def _root_disp(r: Reconstruction) -> np.ndarray:
    """(F, 3) the reconstruction's root displacement per frame, m; zeros when it has none."""
    return r.root_disp_m if r.root_disp_m is not None else np.zeros((len(r.joints_m), 3), np.float32)


def write_reconstruction_bvh(r: Reconstruction, fps: float, path: Path, name: str) -> None:
    """A reconstruction as a canonical-skeleton BVH (Y up); the lower foot joints rest ~2 cm above y = 0."""
    from s2m.bvh import clip_to_bvh, write_bvh
    from s2m.motion import MotionClip

    world = global_joints_m(r.joints_m, _root_disp(r))
    world[..., 2] -= np.percentile(world[:, [4, 8], 2].min(axis=1), 5) - 0.02
    pos = world[..., [1, 2, 0]].astype(np.float32)  # mocap (x, y, z) = world (y, z, x)
    write_bvh(clip_to_bvh(MotionClip(name, "moticon", "walk", fps, pos, name)), path)
