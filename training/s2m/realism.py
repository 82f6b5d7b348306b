"""Realism of synthetic insole walking against real recordings (``s2m-realism``).

Compares synthetic walks (shared mocap, category ``walk``, through :func:`s2m.synth.synthesize`) with the three
real Moticon OpenGo walks (normal / slow / fast) and the PhysioNet gaitpdb vertical forces. Every recording
goes through the same gait-cycle code (:mod:`s2m.gait_cycles`): heel strikes from force-threshold crossings,
cycles normalised to 0-100 %, left and right feet pooled (their exported axes mirror each other, so the
channels are directly comparable). The real Moticon subject's weight is unknown: it is estimated as the mean
of left + right force over whole gait cycles (= body weight in steady walking) and, for reference, from quiet
standing. Writes a markdown report with PNG plots; prints every figure as one JSON object on its last line.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edge.cli import INPUT_ERRORS, fail, file_problem
from edge.moticon_export import read_moticon_export
from edge.samples import Side
from s2m import gait_cycles as gc
from s2m.imu_paired import evaluate_paired
from s2m.motion import MotionClip
from s2m.synth import DEFAULT_SHARED, LAYOUT_RELPATH, SynthConfig, SynthRecording, flag_error, synthesize
from s2m.synth_force import ContactParams

log = logging.getLogger(__name__)

REAL_WALKS = {"normal": "230927_102114.txt", "slow": "230927_102137.txt", "fast": "230927_102231.txt"}
TARGETS = {"force_corr": 0.90, "cop_x_corr": 0.85, "gyro_pitch_corr": 0.85, "acc_corr": 0.70,
           "stance_pp": 4.0, "peak_rel": 0.15, "cell_rel": 0.30, "cadence_rel": 0.10}  # fmt: skip
THRESHOLD_BW = 0.07  # heel strike / toe off: force crosses 7 % of body weight
WAVE_CHANNELS = {"force_bw": gc.FORCE, "acc_x": 16, "acc_y": 17, "acc_z": 18,
                 "gyro_x": 19, "gyro_y": 20, "gyro_z": 21}  # fmt: skip


@dataclass(frozen=True)
class Walk:
    """One recording's cycles and what is known about it."""

    name: str
    cycles: gc.CycleSet
    body_weight_n: float
    speed_m_s: float | None = None
    note: str = ""
    feet: tuple[gc.FootSeries, ...] = ()


def _two_pass_cycles(feet: list[gc.FootSeries], bw_guess_n: float | None) -> tuple[gc.CycleSet, float]:
    """Cycles with a threshold of 7 % BW; BW from the mean total force over the cycles when not given."""
    if bw_guess_n is not None:
        return gc.cycle_set(feet, bw_guess_n, THRESHOLD_BW * bw_guess_n), bw_guess_n
    bw = cycle_mean_total_force(feet, 50.0)
    if not np.isfinite(bw):
        raise ValueError("no gait cycles found to estimate body weight")
    return gc.cycle_set(feet, bw, THRESHOLD_BW * bw), bw


def cycle_mean_total_force(feet: list[gc.FootSeries], threshold_n: float) -> float:
    """Body weight estimate: mean of left + right force over whole cycles of the first foot, N."""
    left, right = feet[0].channels[:, gc.FORCE], feet[1].channels[:, gc.FORCE]
    n = min(left.size, right.size)
    cyc = gc.find_cycles(left[:n], threshold_n, feet[0].rate_hz)
    if cyc.count == 0:
        return float("nan")
    total = left[:n] + right[:n]
    return float(np.mean(np.concatenate([total[a:b] for a, b in zip(cyc.starts, cyc.ends, strict=True)])))


def standing_force(feet: list[gc.FootSeries], threshold_n: float) -> float:
    """Mean left + right force before the first toe off of either foot (quiet standing), N."""
    first_off = []
    for f in feet:
        _, offs = gc.contact_runs(f.channels[:, gc.FORCE], threshold_n, f.rate_hz)
        first_off.append(offs[0] if offs.size else f.channels.shape[0])
    end = int(min(first_off) - 0.3 * feet[0].rate_hz)
    if end < 20:
        return float("nan")
    return float(np.mean(feet[0].channels[:end, gc.FORCE] + feet[1].channels[:end, gc.FORCE]))


def real_feet(path: Path) -> list[gc.FootSeries]:
    """Both feet of a real export on one uniform grid (empty cells interpolated), left then right."""
    rec = read_moticon_export(path)
    arrays = [rec.foot_array(s) for s in (Side.LEFT, Side.RIGHT)]
    t0 = max(a[0][0] for a in arrays)
    t1 = min(a[0][-1] for a in arrays)
    out = []
    for t, ch in arrays:
        grid = np.arange(round((t1 - t0) * rec.rate_hz) + 1) / rec.rate_hz + t0
        out.append(gc.FootSeries(rec.rate_hz, np.stack([np.interp(grid, t, ch[:, c]) for c in range(25)], 1)))
    return out


def synth_feet(rec: SynthRecording) -> list[gc.FootSeries]:
    """Both feet of a synthetic recording as the export would deliver them (empty rows interpolated)."""
    ch = rec.channels()
    out = []
    for k in range(2):
        keep = rec.row_kept & rec.present[k]
        out.append(gc.to_uniform(rec.t_s[keep], ch[k, keep], rec.rate_hz))
    n = min(o.channels.shape[0] for o in out)
    return [gc.FootSeries(o.rate_hz, o.channels[:n]) for o in out]


def physionet_walks(folder: Path) -> list[Walk]:
    """PhysioNet gaitpdb control walks: per-foot total force (N) at 100 Hz, weight from demographics.csv."""
    demo = {}
    with (folder / "demographics.csv").open(encoding="utf-8-sig") as f:
        for row in csv.DictReader(f):
            demo[row["ID"]] = row
    walks = []
    for path in sorted(folder.glob("Ga*_*.txt")):
        data = np.loadtxt(path)
        info = demo.get(path.stem.split("_")[0], {})
        weight = float(info.get("Weight (kg)", "nan") or "nan")
        speed = float(info.get("Speed_01 (m/sec)", "nan") or "nan")
        feet = []
        for col in (17, 18):  # left total, right total (N)
            ch = np.zeros((data.shape[0], 25))
            ch[:, gc.FORCE] = data[:, col]
            feet.append(gc.FootSeries(100.0, ch))
        bw_sensor = cycle_mean_total_force(feet, 50.0)
        cycles, _ = _two_pass_cycles(feet, bw_sensor)
        note = (
            f"weight {weight:.0f} kg; force normalised by cycle-mean force {bw_sensor:.0f} N"
            f" ({bw_sensor / (weight * 9.80665):.2f} x weight: the 8 sensors under-read)"
        )
        walks.append(Walk(path.stem, cycles, bw_sensor, speed if np.isfinite(speed) else None, note))
    return walks


def real_walks(folder: Path) -> tuple[dict[str, Walk], dict[str, float]]:
    """The three real Moticon walks with estimated body weight; also returns the standing estimates (N)."""
    walks, standing = {}, {}
    for tag, fname in REAL_WALKS.items():
        feet = real_feet(folder / fname)
        cycles, bw = _two_pass_cycles(feet, None)
        standing[tag] = standing_force(feet, THRESHOLD_BW * bw)
        walks[tag] = Walk(
            tag, cycles, bw, None, f"BW estimated {bw:.0f} N from cycle-mean force", tuple(feet)
        )
    return walks, standing


def synthetic_walks(clips: list[MotionClip], cfg: SynthConfig) -> list[Walk]:
    """Synthesise each clip and cut its cycles (BW = mass x g, known)."""
    bw = cfg.mass_kg * 9.80665
    out = []
    for clip in clips:
        rec = synthesize(clip, cfg)
        feet = synth_feet(rec)
        cycles = gc.cycle_set(feet, bw, THRESHOLD_BW * bw)
        if cycles.count:
            out.append(Walk(clip.name, cycles, bw, rec.speed_m_s, feet=tuple(feet)))
        else:
            log.info("%s: no steady gait cycle, skipped", clip.name)
    return out


def compare(real: gc.CycleSet, syn: gc.CycleSet) -> dict[str, float]:
    """All comparison figures of one real walk against pooled synthetic cycles."""
    out: dict[str, float] = {}
    rm, sm = real.cycle.mean(0), syn.cycle.mean(0)
    for name, c in WAVE_CHANNELS.items():
        out[f"{name}_corr"] = gc.correlation(rm[:, c], sm[:, c])
        out[f"{name}_rms"] = gc.rms(rm[:, c], sm[:, c])
    out["cop_x_corr"] = gc.correlation(real.stance_cop_x.mean(0), syn.stance_cop_x.mean(0))
    out["cop_x_rms"] = gc.rms(real.stance_cop_x.mean(0), syn.stance_cop_x.mean(0))
    out["stance_real"] = float(real.stance_fraction.mean())
    out["stance_syn"] = float(syn.stance_fraction.mean())
    out["peak_bw_real"] = float(real.peak_force_bw.mean())
    out["peak_bw_syn"] = float(syn.peak_force_bw.mean())
    out["cadence_real"] = real.cadence_spm
    out["cadence_syn"] = syn.cadence_spm
    share_r = cell_share(real)
    share_s = cell_share(syn)
    top = np.argsort(share_r)[::-1][:12]
    rel = np.where(share_r[top] > 0, share_s[top] / np.maximum(share_r[top], 1e-12) - 1.0, share_s[top] > 0)
    out["cells_within"] = int(np.sum(np.abs(rel) <= TARGETS["cell_rel"]))
    out["cells_worst_rel"] = float(np.max(np.abs(rel)))
    return out


def cell_share(cycles: gc.CycleSet) -> np.ndarray:
    """(16,) each cell's share of the summed mean pressure over all cycles."""
    mean = cycles.mean_pressure.mean(axis=0)
    return mean / max(float(mean.sum()), 1e-9)


# Each acceptance target: (its name in :func:`hits`, the figure of :func:`compare` it reads).
FIGURES = (("force", "force_bw_corr"), ("cop_x", "cop_x_corr"), ("gyro_pitch", "gyro_y_corr"),
           ("acc_x", "acc_x_corr"), ("acc_y", "acc_y_corr"), ("acc_z", "acc_z_corr"),
           ("stance", "stance_syn"), ("peak_force", "peak_bw_syn"), ("cells", "cells_within"))  # fmt: skip


def margins(fig: dict[str, float]) -> dict[str, float]:
    """How far each figure of one comparison lies inside its acceptance target (>= 0: met; correlations in
    correlation, stance in percentage points, peak force as a fraction of the real peak, cells in cells)."""
    t = TARGETS
    return {
        "force": fig["force_bw_corr"] - t["force_corr"],
        "cop_x": fig["cop_x_corr"] - t["cop_x_corr"],
        "gyro_pitch": fig["gyro_y_corr"] - t["gyro_pitch_corr"],
        "acc_x": fig["acc_x_corr"] - t["acc_corr"],
        "acc_y": fig["acc_y_corr"] - t["acc_corr"],
        "acc_z": fig["acc_z_corr"] - t["acc_corr"],
        "stance": t["stance_pp"] - abs(fig["stance_syn"] - fig["stance_real"]) * 100,
        "peak_force": t["peak_rel"] - abs(fig["peak_bw_syn"] / fig["peak_bw_real"] - 1.0),
        "cells": float(fig["cells_within"] - 12),
    }


def hits(fig: dict[str, float]) -> dict[str, bool]:
    """Which acceptance targets one comparison meets."""
    return {k: m >= 0.0 for k, m in margins(fig).items()}


def reference_points(reals: dict[str, Walk], synth: list[Walk]) -> dict[str, dict[str, object]]:
    """Each real walk's targets read against single recordings instead of the pooled synthesis: per real walk,

    - ``best_take``: per target, the best single cadence-matched synthetic take (its figure, take and whether it
      meets the target alone; ``cadence_matched`` False where no take is within the cadence band and the 3
      nearest stand in). Not a bound on the pooled figure: pooling averages out each take's own deviations, so
      the pool can beat every take (and takes on either side of a band can average into it);
    - ``same_subject``: per other real walk (the same person at another speed, standing in for the synthesis),
      its figures and hits: how much of a target is the subject's own change of gait with speed.
    """
    out: dict[str, dict[str, object]] = {}
    for tag, walk in reals.items():
        matched, in_band = match_cadence(walk, synth)
        figs = [(w.name, compare(walk.cycles, w.cycles)) for w in matched]
        best = {}
        for target, key in FIGURES:
            # a NaN margin (a constant waveform) must lose to any number, wherever it stands in the list
            name, fig = max(figs, key=lambda nf: float(np.nan_to_num(margins(nf[1])[target], nan=-np.inf)))
            best[target] = {"take": name, "value": fig[key], "hit": margins(fig)[target] >= 0.0}
        same = {}
        for other, w in reals.items():
            if other != tag:
                fig = compare(walk.cycles, w.cycles)
                same[other] = {"values": {t: fig[k] for t, k in FIGURES}, "hits": hits(fig)}
        out[tag] = {"best_take": best, "cadence_matched": in_band, "same_subject": same}
    return out


def match_cadence(real: Walk, synth: list[Walk]) -> tuple[list[Walk], bool]:
    """Synthetic walks within ±10 % of the real cadence; if none, the 3 nearest (flagged False)."""
    c = real.cycles.cadence_spm
    inside = [w for w in synth if abs(w.cycles.cadence_spm / c - 1.0) <= TARGETS["cadence_rel"]]
    if inside:
        return inside, True
    return sorted(synth, key=lambda w: abs(w.cycles.cadence_spm - c))[:3], False


def evaluate(clips: list[MotionClip], shared: Path, cfg: SynthConfig) -> dict[str, object]:
    """Every realism figure (JSON-ready) plus the pooled cycle sets needed for plotting (key ``_sets``)."""
    reals, standing = real_walks(shared / "data/insole/moticon_opengo")
    synth = synthetic_walks(clips, cfg)
    if not synth:
        raise ValueError("no synthetic walk produced a steady gait cycle")
    physio = physionet_walks(shared / "data/insole/physionet_gaitpdb")
    physio_set = gc.merge([w.cycles for w in physio])
    result: dict[str, object] = {"walks": {}}
    sets: dict[str, object] = {"physionet": physio_set, "real": {}, "synthetic": {}}
    for tag, walk in reals.items():
        matched, ok = match_cadence(walk, synth)
        pooled = gc.merge([w.cycles for w in matched])
        fig = compare(walk.cycles, pooled)
        fig.update({
            "bw_cycle_mean_n": walk.body_weight_n, "bw_standing_n": standing[tag],
            "real_cycles": walk.cycles.count, "synthetic_cycles": pooled.count,
            "synthetic_clips": len(matched), "cadence_matched": ok,
            "force_corr_physionet_vs_real": gc.correlation(walk.cycles.cycle.mean(0)[:, gc.FORCE],
                                                           physio_set.cycle.mean(0)[:, gc.FORCE]),
        })  # fmt: skip
        fig["hits"] = hits(fig)
        result["walks"][tag] = fig  # type: ignore[index]
        sets["real"][tag] = walk.cycles  # type: ignore[index]
        sets["synthetic"][tag] = pooled  # type: ignore[index]
    all_syn = gc.merge([w.cycles for w in synth])
    result["physionet"] = {
        "walks": len(physio), "cycles": physio_set.count, "cadence_spm": physio_set.cadence_spm,
        "stance": float(physio_set.stance_fraction.mean()), "peak_bw": float(physio_set.peak_force_bw.mean()),
        "force_corr_vs_synthetic": gc.correlation(physio_set.cycle.mean(0)[:, gc.FORCE],
                                                  all_syn.cycle.mean(0)[:, gc.FORCE]),
    }  # fmt: skip
    result["synthetic"] = {
        "clips": len(clips), "clips_with_cycles": len(synth), "cycles": all_syn.count,
        "cadence_spm": [round(w.cycles.cadence_spm, 1) for w in synth],
        "speed_m_s": [round(w.speed_m_s or 0.0, 2) for w in synth],
        "foot_progression_deg": foot_progression_summary(clips),
    }  # fmt: skip
    result["reference"] = reference_points(reals, synth)
    result["imu_paired"] = evaluate_paired(shared, cfg.foot_cutoff_hz, cfg.imu)
    turned = cfg.foot_progression_offset_deg
    result["config"] = (
        f"mass {cfg.mass_kg:.0f} kg, insole size {cfg.insole_size or 'fitted to the foot'}, seed {cfg.seed}"
        + (f", insole turned {turned:g} deg toe-out" if turned else "")
    )
    result["_sets"] = sets
    result["_walks"] = {"synthetic": synth, "physionet": physio, "real": list(reals.values())}
    return result


def foot_progression_summary(clips: list[MotionClip]) -> dict[str, float]:
    """Median and quartiles of the mocap feet's progression angle (+ toe-out, deg) over the clips' feet."""
    from s2m import mocap

    angles = np.array([a for c in clips for a in mocap.foot_progression_deg(c.positions_m, c.fps)])
    angles = angles[np.isfinite(angles)]
    if not angles.size:
        return {"feet": 0}
    q1, med, q3 = np.percentile(angles, [25, 50, 75])
    return {"feet": int(angles.size), "median": float(med), "q1": float(q1), "q3": float(q3)}


def walk_clips(mocap_dir: Path, category: str = "walk") -> tuple[list[MotionClip], dict[str, str]]:
    """The shared mocap takes of one manifest category, loaded with the project's loader (floor levelled),
    without those whose planted feet slide (:func:`s2m.mocap.sliding_feet_reason`, as in the dataset):
    returns (clips, {excluded take: why})."""
    from s2m import mocap

    manifest = mocap.read_manifest(mocap_dir)
    clips, excluded = [], {}
    for rel, e in sorted(manifest.items()):
        if e.category != category:
            continue
        clip = mocap.load_clip(mocap_dir / rel, e)
        defect = mocap.sliding_feet_reason(clip)
        if defect is not None:
            excluded[clip.name] = defect
            log.info("%s: %s, excluded", clip.name, defect)
            continue
        clips.append(clip)
    return clips, excluded


def played_at(clips: list[MotionClip], factors: tuple[float, ...]) -> list[MotionClip]:
    """Each clip once per playback-speed factor (1: as recorded; others renamed ``name@xF``)."""
    from s2m.augment import change_speed

    return [c if f == 1.0 else dataclasses.replace(change_speed(c, f), name=f"{c.name}@x{f:g}")
            for f in factors for c in clips]  # fmt: skip


def _speeds(text: str) -> tuple[float, ...]:
    try:
        out = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated factors like 0.8,1,1.25, got {text!r}") from None
    if not out or min(out) <= 0.0:
        raise argparse.ArgumentTypeError(f"playback speeds must be > 0, got {text!r}")
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI: ``s2m-realism [--shared DIR] [--out docs/realism.md] [--seed S] [--mass KG]``."""
    ap = argparse.ArgumentParser(prog="s2m-realism", description="Synthetic vs real insole walking report.")
    ap.add_argument("--shared", type=Path, default=DEFAULT_SHARED, help="the shared/ folder")
    ap.add_argument("--out", type=Path, default=Path("docs/realism.md"), help="markdown report path")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mass", type=float, default=70.0, help="synthetic body mass, kg")
    ap.add_argument("--insole-size", type=int, default=None)
    ap.add_argument("--foot-progression-offset", type=float, default=0.0, metavar="DEG",
                    help="insole turned toe-out from the mocap foot segment, deg (SynthConfig)")  # fmt: skip
    ap.add_argument("--zmp-cop", type=float, default=ContactParams().zmp_cop, metavar="S",
                    help="how far a foot alone moves its CoP to the ZMP, 0..1 (ContactParams.zmp_cop)")  # fmt: skip
    ap.add_argument("--playback-speeds", type=_speeds, default=(1.0,), metavar="F,F,...",
                    help="each walk also played this many times faster (s2m.augment.change_speed, as the "
                         "dataset augments), e.g. 0.8,1,1.25; default 1 (the mocap as recorded)")  # fmt: skip
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(name)s: %(message)s"
    )
    from s2m.realism_report import write_report

    if problem := file_problem(args.out):  # before the synthesis, not after it
        ap.error(f"--out {args.out}: {problem}")
    if not (args.shared / "data/mocap/manifest.csv").is_file():
        ap.error(f"--shared {args.shared}: no data/mocap/manifest.csv there (expected the shared/ folder)")
    try:
        cfg = SynthConfig(mass_kg=args.mass, insole_size=args.insole_size, seed=args.seed,
                          layout_path=args.shared / LAYOUT_RELPATH,
                          foot_progression_offset_deg=args.foot_progression_offset,
                          contact=ContactParams(zmp_cop=args.zmp_cop))  # fmt: skip
    except ValueError as e:
        ap.error(flag_error(e))
    try:
        clips, excluded = walk_clips(args.shared / "data/mocap")
        clips = played_at(clips, args.playback_speeds)
        result = evaluate(clips, args.shared, cfg)
        if args.playback_speeds != (1.0,):
            played = ", ".join(f"x{f:g}" for f in args.playback_speeds)
            result["config"] += f", every walk played at {played} (s2m.augment.change_speed)"
        result["synthetic"]["excluded"] = excluded  # type: ignore[index]
        write_report(result, args.out, args.shared)
    except INPUT_ERRORS as e:  # a shared file missing or malformed (named with its line), a full disk
        return fail("s2m-realism", e)
    print(json.dumps({k: v for k, v in result.items() if not k.startswith("_")}, default=_json_default))
    return 0


def _json_default(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serialisable: {type(o)}")


if __name__ == "__main__":
    raise SystemExit(main())
