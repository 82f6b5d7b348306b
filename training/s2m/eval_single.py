"""Single recordings end to end for s2m-eval: one mocap clip with ground truth (``--clip``), real OpenGo walks
without it (``--moticon``: cadence and step times vs the export's heel-strike events), BVH export.

Both go through the runtime's reader, AHRS and aligner (:func:`s2m.dataset.runtime_frames`, the
:class:`edge.run.Pipeline` path that built the training data) and any :class:`s2m.evaluate.TakeReconstructor`.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from edge.config import EdgeConfig
from edge.errors import EdgeError
from s2m.metrics import cadence_spm, heel_strikes_s, match_offsets_s, step_times_s, take_metrics

if TYPE_CHECKING:
    from s2m.evaluate import Reconstruction, TakeReconstructor


class RecordingError(EdgeError):
    """A recording that cannot be evaluated (names the file and the reason)."""


def reconstruct_clip(bvh: Path, recon: TakeReconstructor, seed: int = 0) -> dict[str, Any]:
    """One mocap clip end to end, the :func:`s2m.dataset.build_take` path: synthetic OpenGo export ->
    edge.run.Pipeline (reader, AHRS, aligner) -> aligned ground truth -> model -> metrics."""
    from s2m.dataset import align_take, runtime_frames
    from s2m.mocap import load_clip
    from s2m.synth import SynthConfig, synthesize, write_recording

    clip = load_clip(bvh)
    with tempfile.TemporaryDirectory() as tmp:
        export = Path(tmp) / f"{clip.name}.txt"
        write_recording(synthesize(clip, SynthConfig(seed=seed)), export, seed=seed)
        take = align_take(clip, *runtime_frames(export, EdgeConfig()))
    if take is None:
        raise RecordingError(f"{bvh}: fewer than 10 frames with both insoles after the runtime pipeline")
    r = recon.reconstruct([take.insole])[0]
    metrics = take_metrics(r.joints_m, take.joints, r.root_disp_m, take.root_disp, take.insole, recon.fps)
    return {"clip": str(bvh), "frames": len(take.insole), "model": recon.label, **metrics}


def moticon_take(path: Path) -> tuple[np.ndarray, float]:
    """Real OpenGo export through the runtime: (F, 50) insole frames with both feet present, and the file
    time (s) of the first kept frame."""
    from s2m.dataset import runtime_frames

    t, feet, stale = runtime_frames(path, EdgeConfig())
    both = ~stale.any(axis=1)
    if both.sum() < 10:
        raise RecordingError(f"{path}: fewer than 10 frames with both insoles")
    first, last = int(np.argmax(both)), len(both) - int(np.argmax(both[::-1]))
    return feet[first:last, :, :25].reshape(last - first, 50).astype(np.float32), float(t[first])


def gait_check(path: Path, recon: TakeReconstructor, out: Path, tolerance: float = 0.05) -> dict[str, Any]:
    """Cadence and step times of the reconstructed feet vs the export's heel-strike events; writes a BVH."""
    from edge.moticon_export import read_moticon_export
    from edge.samples import STEP_LEFT_HEEL_STRIKE, STEP_RIGHT_HEEL_STRIKE

    insole, t0 = moticon_take(path)
    r = recon.reconstruct([insole])[0]
    events = read_moticon_export(path).step_events
    ref = {
        c: np.array([e.t_s for e in events if e.code == c])
        for c in (STEP_LEFT_HEEL_STRIKE, STEP_RIGHT_HEEL_STRIKE)
    }
    left, right = (s + t0 for s in heel_strikes_s(r.joints_m, recon.fps))
    ref_all, det_all = np.concatenate(list(ref.values())), np.concatenate([left, right])
    cad_ref, cad_det = cadence_spm(ref_all), cadence_spm(det_all)
    st_ref, st_det = (
        float(np.mean(d)) if (d := step_times_s(a)).size else math.nan for a in (ref_all, det_all)
    )
    offs = np.concatenate([match_offsets_s(ref[STEP_LEFT_HEEL_STRIKE], left),
                           match_offsets_s(ref[STEP_RIGHT_HEEL_STRIKE], right)])  # fmt: skip
    bvh = out / f"{path.stem}.bvh"
    write_reconstruction_bvh(r, recon.fps, bvh, path.stem)
    cad_err, st_err = cad_det / cad_ref - 1.0, st_det / st_ref - 1.0
    return {"file": path.name, "frames": len(insole), "strikes_ref": int(ref_all.size), "strikes_det": int(det_all.size),
            "cadence_ref_spm": round(cad_ref, 2), "cadence_det_spm": round(cad_det, 2), "cadence_err_pct": round(100 * cad_err, 2),
            "step_time_ref_s": round(st_ref, 4), "step_time_det_s": round(st_det, 4), "step_time_err_pct": round(100 * st_err, 2),
            "matched": int(offs.size), "median_offset_s": round(float(np.median(offs)), 3) if offs.size else None,
            "pass": bool(abs(cad_err) <= tolerance and abs(st_err) <= tolerance), "bvh": str(bvh)}  # NaN fails  # fmt: skip


def write_reconstruction_bvh(r: Reconstruction, fps: float, path: Path, name: str) -> None:
    """A reconstruction as a canonical-skeleton BVH (Y up); the lower foot joints rest ~2 cm above y = 0."""
    from s2m.bvh import clip_to_bvh, write_bvh
    from s2m.metrics import global_joints_m
    from s2m.motion import MotionClip

    disp = r.root_disp_m if r.root_disp_m is not None else np.zeros((len(r.joints_m), 3), np.float32)
    world = global_joints_m(r.joints_m, disp)
    world[..., 2] -= np.percentile(world[:, [4, 8], 2].min(axis=1), 5) - 0.02
    pos = world[..., [1, 2, 0]].astype(np.float32)  # mocap (x, y, z) = world (y, z, x)
    write_bvh(clip_to_bvh(MotionClip(name, "moticon", "walk", fps, pos, name)), path)
