"""Markdown report of :func:`s2m.realism.evaluate` (tables, PNG plots, per-channel statistics)."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from s2m import gait_cycles as gc
from s2m.realism import FIGURES, TARGETS, Walk, cell_share
from s2m.realism_plots import plot_cadence_speed, plot_cell_share, plot_waveforms

log = logging.getLogger(__name__)

_CHANNEL_NAMES = [*(f"pressure_{i}" for i in range(1, 17)), "acc_x", "acc_y", "acc_z",
                  "gyro_x", "gyro_y", "gyro_z", "total_force", "cop_x", "cop_y"]  # fmt: skip

_LIMITS = """\
## What limits realism

- **The IMU chain is checked on paired real data, and it is not what limits the IMU figures.** With the
  kinematics known (gaitmap: markers and a real IMU on the same shoes, section above) the chain reads mean-cycle
  acc X / Y / Z and gyro Y corr 0.98 / 0.83 / 0.94 and 1.00 (both feet), far above what the Moticon comparison
  reaches through other subjects' gaits (normal walk 0.91 / 0.58 / 0.79 and 0.97). What limits those is the
  mocap's gait and foot model: which CMU walk, the foot's roll and toe-out, the timing of swing against the
  force threshold (the fast walk's synthetic acc X / Z and gyro Y read best 3 % of the cycle earlier), not the
  differentiation. The gaitmap sensor sits on the shoe's lateral side, not in an insole, and is one subject: it
  tests the chain, not the in-shoe mounting. Its one choice this data can check is the Savitzky-Golay window of
  the two derivatives: every window wider than a central difference (3) agrees less (table above), so the window
  is 3 since session 33 (it was 7: acc X / Y / Z 0.95 / 0.72 / 0.87). On the Moticon walks the change moves
  figures by up to 0.05 and hits and misses the same targets: normal acc Y 0.57 -> 0.58 and acc Z 0.77 -> 0.79,
  fast acc Z 0.69 -> 0.65 (sharper swing peaks, but late), slow acc Y 0.77 -> 0.72. The synthetic swing's acc
  content above 15 Hz rises from 0.05 g to 0.14 g; the real walks' is 0.13-0.31 g. The 16 Hz foot low-pass
  stays: the paired data would take 25 Hz (acc Y +0.03), but CMU's markers are noisier, and 25 Hz costs the
  Moticon slow walk acc Y 0.72 -> 0.66, a new miss.
- **The heel strike is now where the force first crosses 7 % BW, and the synthetic strikes no longer pulse.**
  The cycle detection used to drop contacts shorter than 0.15 s before merging swings shorter than 0.1 s, so a
  dip early in a contact moved that contact's heel strike to after the dip (and the stance CoP ended on the
  first swing sample, often CoP 0). That hid an artefact: at about a third of the synthetic strikes the load
  swung to the landing foot and back within 30-60 ms (a 100-450 N pulse), because the point-mass ZMP that
  shares the load between the feet is the COM's second derivative and rings at the mocap low-pass. Measured
  right, the old synthesis missed 12 figures, not 7 (slow stance 0.75, slow gyro pitch 0.57, normal and fast
  acc Z 0.55 / 0.64), and every synthetic IMU feature sat 2-4 % of the cycle late against the force threshold:
  the load moved between the feet too slowly, so the force passed 7 % BW early in the landing and let go late
  at toe-off (stance +3 pp). Two changes: the ZMP is low-passed at 5 Hz (`ContactParams.zmp_cutoff_hz`,
  chosen on the synthetic pulses alone: 6 of 176 strikes keep one, 113 of 293 did), and each foot's share
  goes as (contact x lever-rule share)^1.5 (`ContactParams.share_exponent`, an empirical sharpening chosen on
  the PhysioNet force waveforms of 8 other subjects, corr 0.981 at 1 -> 0.987 at 1.5, not on these walks).
  Stance now reads 0.62 / 0.63 / 0.61 (real 0.62 / 0.65 / 0.60) and the IMU lag is 0-1 % in the normal walk
  (2-3 % in the fast one); the ZMP filter alone left 11 misses, the sharper share alone (raw ZMP) brings the
  pulses back (121 of 303 rises).
  The figures quoted in the items below were measured with the earlier detection.
- **One real subject, many synthetic ones.** The real walks are one person in shoes (size 7 insoles); the
  synthetic side pools 10+ CMU subjects, so its mean waveform is smoother and its per-cell loading is a
  population guess. The per-cell weights were scaled once on the real *normal* walk: its 12/12 cell hit is
  in-sample; slow and fast are the honest check (same subject, other speeds).
- **Slow walking is barely in the mocap.** Only one CMU `walk` take matches the real slow cadence (~59 steps/min)
  within ±10 %, so the slow-walk figures rest on a handful of cycles of one other person.
  Slowed-down normal walks do not stand in for it: with every walk also played x0.8 and x1.25 (the dataset's
  playback-speed augmentation; `s2m-realism --playback-speeds 0.8,1,1.25`) the slow walk is matched by 4 takes
  (18 cycles) instead of 1, and 9 figures miss instead of 7: slow gyro pitch 0.86 -> 0.75, slow acc Z stays
  negative (-0.23), normal acc Z 0.70 -> 0.54 and normal cells 12 -> 11 / 12. A time-stretched gait keeps its
  shape and scales its accelerations by the factor squared; real slow walking changes its shape (a longer
  double support, a flatter force curve), so the augmentation widens the cadence range the model sees, not
  its realism.
- **Mocap COM and foot kinematics are low-passed** (8 Hz COM, 16 Hz feet) to keep marker noise out of second
  derivatives. The COM cut-off was 14 Hz until session 27, and marker noise, differentiated twice, put a
  random spike into every synthetic cycle: a walk's mean per-cycle force peak stood 1.12x above the peak of
  its mean cycle (median over the shared walks), where the 11 real walks (Moticon and PhysioNet) read
  1.01-1.06x, and the normal walk's peak force / BW was +17 % (1.33 vs 1.14). 8 Hz is the highest cut-off whose
  scatter falls inside the real range (14 / 10 / 8 / 6 Hz: 1.116 / 1.076 / 1.059 / 1.042), chosen on that
  alone; the peak then reads 1.19 / 1.11 / 1.22 against 1.14 / 1.05 / 1.43, and the mean waveforms and the IMU
  timing do not move (best lags unchanged; the 14 Hz had been chosen against a ~3 % IMU lag that the ZMP share
  now removes). Running peaks drop 2.53 -> 2.39 BW. The fast peak (-14 %) is the narrow hit. The
  real fast walk still has a ~1.3 BW first peak at 10 % and a ~0.35 BW mid-stance valley that no CMU walk
  reaches (per-clip force corr 0.73-0.90 against it; the CMU fast walks load more slowly and dip only to
  ~0.7 BW); deriving GRF from foot kinematics was not attempted. Raising the foot cut-off (25/40 Hz) lowers the
  acc correlations (marker noise). The sensor point's velocity is held at zero while it stands still
  (the zero-velocity condition of foot-mounted inertial navigation) and differentiated with Savitzky-Golay
  filters: stance reads gravity only, no marker jitter.
- **Support vs. cell contact.** A mocap sole's stance height wanders by a few mm from step to step (CMU walks:
  the lowest cell 3-5 mm up in parts of mid-stance). The body's weight used to be scaled by the sharp cell
  contact, so such a stance read 0.6-0.8 BW; it is now gated by a lenient support contact (15 mm) and the sharp
  one only distributes the load over the cells.
- **Heel-strike timing and the impact transient.** Heel strikes carry a spring-damper impact (20 Hz, zeta 0.4,
  literature shoe/heel-pad values); only its part above the mocap's 16 Hz low-pass is added (the smoothed mocap
  already brings the foot to rest, so the full pulse would stop it twice). Its midfoot transmission (0.25) is a
  geometric guess, and larger values still lower the acc agreement: in the real walks the
  large acc Z / acc X burst comes ~40 ms after the force threshold, in the synthetic ones the heel arrives at
  the threshold sample (soft-contact force tail, smoothed mocap). Toe-off bursts (real acc Z up to 2.7-5 g) are
  not modelled beyond the kinematics. Slow-walk acc Z is the weakest channel: the only slow CMU take (5 cycles)
  has almost none of the real swing structure, and its figures swing by +-0.3 with any change that moves its
  heel-strike detection by one sample.
- **Mocap whose planted foot slides is left out.** Three Li et al. 2018 exp-map walks (walking_48/49/50) move
  the lower foot at 34-74 % of the root's speed (every other walk: <= 13 %; `s2m.mocap.foot_skate_ratio`), so
  their synthetic soles load while sliding (stance 0.45-0.54, per-clip normal acc Y/Z corr 0.1-0.5). With them
  in, normal acc Y/Z read 0.45/0.65; without, 0.60/0.70. `s2m-dataset` leaves them out too (20 s of the 42 min of mocap).
- **Every CMU take has the same trunk now.** The cgspeed and Li et al. conversions had dropped the ASF thorax
  bone: neck, head and shoulders ~12 cm low (`s2m.mocap.restore_thorax` puts it back). Their segment masses,
  and so the COM, sit higher now, and their synthetic heel strikes move by up to 1 % of the cadence. Two
  subject-35 walks (35_05, 35_28: 100.8 -> 101.7 steps/min) thereby leave the normal walk's +-10 % window
  (82.6-101.0): 15 clips instead of 17, and normal acc Z reads 0.679 instead of 0.702. The set changed, not
  how any clip's IMU is made; no other figure moved by more than 0.05 (slow acc X 0.553 -> 0.505, the one slow
  take 27_01 being a cgspeed file), and fast cells went 8 -> 9 / 12.
- **Remaining acc Y gap (normal).** Sideways acceleration is small (|mean| < 0.3 g) and shaped by foot roll,
  which mocap does not measure (next item); per clip it ranges 0.25-0.70 against the real walk.
- **The real insole force is not the true ground reaction force.** Quiet standing reads 10-20 % below the
  cycle-mean force of the same recording (see body-weight table), i.e. the sensor response is non-linear /
  hysteretic; synthesis uses an ideal linear sensor (force = m (g + a_com,y)). Not modelled: one subject's
  standing/cycle ratio is too little to fit a response curve honestly. In walking the OpenGo reads force-plate
  vGRF peaks within -3.7..+0.9 % and the mid-stance valley within -2.2..-1.8 % (Cramer et al. 2022, Sensors
  22:2203), so the real fast walk's deep valley is its subject's gait, not the sensor.
- **Foot roll is a coupling model, not measured.** Only ankle, toe base and knee are known. Roll is now half the
  damped shank-plane roll plus a subtalar coupling: inversion = 0.35 x |sole pitch| (the oblique MTP break axis,
  ~20° off transverse, makes plantarflexion about it an inversion of the rear foot; the same coupling inverts
  the toe-up foot at heel strike). Push-off inversion turns the IMU but not the contact geometry (the foot rolls
  about the MTP axis, the metatarsal heads stay down). This gives the heel-strike eversion / push-off inversion
  pattern of gyro X and acc Y, but no separate loading-response pronation and no mocap-measured toe-out.
- **Cell weights are still the normal-walk fit.** The per-cell weights (synth_force.CELL_WEIGHT) were scaled on
  the real normal walk in the previous revision and were not re-derived from the literature here; the push-off
  inversion now shifts slow/fast cell shares (fast 9 -> 8 / 12).
- **Where the load sits along a foot: the ZMP.** A foot that carries the body alone has its CoP at the body's
  zero-moment point (whole-body angular momentum is small in walking), so its cells are tilted heel <-> toe
  until their CoP reaches the ZMP's position along the foot (`ContactParams.zmp_cop`, between an even split and
  a 90 % share it fades in; lifted cells stay unloaded). CoP X correlation went from 0.916 / 0.972 / 0.897 to
  0.968 / 0.962 / 0.977 (normal / slow / fast) and slow cells 8 -> 9 / 12; normal keeps 12 / 12 (worst cell
  25 % off, was 8 %); no other figure moved by more than 0.01.
  The tilt is capped (`zmp_tilt_max_per_m`, 10 / m: the load ratio across the foot stays within ~e^2.4) because
  a point-mass ZMP overshoots the toes at push-off: 20 / m or 40 / m pile the load onto the hallux and heel cells
  (cells 8 / 7 / 10 and 3 / 7 / 7). Refitting the cell weights on the normal walk with the tilt brings slow to
  12 / 12 but drops normal acc Z to 0.68-0.69 (heel-strike detection moves by a sample), so they were not refit.
  Fast cells stay at 8 / 12 for one reason the tilt cannot touch: the real fast walk's heel carries a 1.3 BW
  loading peak that the CMU fast walks do not have (heel cells at 0.6-0.7 of the real share).
"""


def channel_stats(feet: list[gc.FootSeries]) -> tuple[np.ndarray, np.ndarray]:
    """(50,) mean and std of left 25 then right 25 channels over pooled (left, right) feet pairs."""
    left = np.concatenate([f.channels for f in feet[0::2]])
    right = np.concatenate([f.channels for f in feet[1::2]])
    both = np.concatenate([left, right], axis=1)
    return both.mean(axis=0), both.std(axis=0)


# Each acceptance target's row: label, the real walk's own figure shown beside the synthetic one, target text.
_ROWS = {
    "force": ("force/BW waveform corr", None, f"≥ {TARGETS['force_corr']}"),
    "cop_x": ("CoP X (stance) corr", None, f"≥ {TARGETS['cop_x_corr']}"),
    "gyro_pitch": ("gyro Y (pitch) corr", None, f"≥ {TARGETS['gyro_pitch_corr']}"),
    "acc_x": ("acc X corr", None, f"≥ {TARGETS['acc_corr']}"),
    "acc_y": ("acc Y corr", None, f"≥ {TARGETS['acc_corr']}"),
    "acc_z": ("acc Z corr", None, f"≥ {TARGETS['acc_corr']}"),
    "stance": ("stance fraction", "stance_real", "±4 pp"),
    "peak_force": ("peak force / BW", "peak_bw_real", "±15 %"),
    "cells": ("cells within ±30 % (top 12)", None, "12"),
}


def _fmt(v: object) -> str:
    if isinstance(v, bool):
        return "**hit**" if v else "miss"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def _acceptance_table(walks: dict[str, dict]) -> list[str]:
    tags = list(walks)
    out = ["| figure | target | " + " | ".join(f"{t}: synthetic (real)" for t in tags) + " |",
           "|---|---|" + "---|" * len(tags)]  # fmt: skip
    for hit, key in FIGURES:
        label, real_key, target = _ROWS[hit]
        cells = []
        for t in tags:
            w = walks[t]
            value = _fmt(w[key]) + (f" ({_fmt(w[real_key])})" if real_key else "")
            cells.append(f"{value} {_fmt(w['hits'][hit])}")
        out.append(f"| {label} | {target} | " + " | ".join(cells) + " |")
    return out


def _reference_lines(walks: dict[str, dict], reference: dict[str, dict]) -> list[str]:
    """The reference table (:func:`s2m.realism.reference_points`) and which misses no single recording meets."""
    tags = list(walks)
    labels = {hit: row[0] for hit, row in _ROWS.items()}
    out = [
        (
            "Each real walk against one cadence-matched synthetic take at a time (the best take per figure), and "
            "against the same subject's other real walks standing in for the synthesis. These are reference "
            "points, not bounds: the pooled synthesis averages out each take's own deviations and can beat "
            "every single take."
        ),
        "",
        "| figure | " + " | ".join(f"{t}: best single take | {t}: same subject" for t in tags) + " |",
        "|---|" + "---|---|" * len(tags),
    ]
    for target, _ in FIGURES:
        cells = []
        for t in tags:
            best = reference[t]["best_take"][target]
            cells.append(f"{_fmt(best['value'])} {_fmt(best['hit'])} ({best['take']})")
            same = reference[t]["same_subject"]
            cells.append(", ".join(f"{o} {_fmt(v['values'][target])} {_fmt(v['hits'][target])}"
                                   for o, v in same.items()))  # fmt: skip
        out.append(f"| {labels[target]} | " + " | ".join(cells) + " |")
    misses = [(t, k) for t in tags for k, ok in walks[t]["hits"].items() if not ok]
    no_take = [(t, k) for t, k in misses if not reference[t]["best_take"][k]["hit"]]
    no_real = [(t, k) for t, k in misses
               if reference[t]["same_subject"] and not any(v["hits"][k] for v in reference[t]["same_subject"].values())]  # fmt: skip
    both = [m for m in no_take if m in no_real]

    def named(ms: list[tuple[str, str]]) -> str:
        return ", ".join(f"{t} {labels[k]}" for t, k in ms) or "none"

    pooled_only = [(t, k) for t in tags for k, ok in walks[t]["hits"].items()
                   if ok and not reference[t]["best_take"][k]["hit"]]  # fmt: skip
    out += [
        "",
        (
            f"Of the {len(misses)} misses of the pooled synthesis, {len(no_take)} are missed by every single "
            f"matched take as well ({named(no_take)}); {len(no_real)} are missed by each of the same subject's "
            f"other walks ({named(no_real)}); {len(both)} by both ({named(both)}). The pooled synthesis meets "
            f"{len(pooled_only)} targets that no single take meets ({named(pooled_only)})."
        ),
    ]
    return out


def _paired_lines(paired: dict) -> list[str]:
    """The gaitmap check (:func:`s2m.imu_paired.evaluate_paired`): per axis and foot, and the window sweep."""
    feet = ("left", "right")
    out = [
        (
            "gaitmap's example walk has three optical markers and a real IMU on each shoe (`s2m.imu_paired`). The "
            f"markers go through the synthesis's own chain (foot low-pass {paired['foot_cutoff_hz']:g} Hz, "
            f"Savitzky-Golay window {paired['savgol_window']}, stance velocity hold) and are compared with the real "
            "IMU of the same steps: this tests the chain alone, with the kinematics known. Per foot, the IMU's "
            "mounting and its position from the heel marker are fitted once over the walk (least squares)."
        ),
        "",
        "| axis | " + " | ".join(f"{f}: mean-cycle corr | {f}: per-sample corr | {f}: RMS" for f in feet) + " |",
        "|---|" + "---|---|---|" * len(feet),
    ]
    for axis in ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z"):
        unit = "g" if axis.startswith("acc") else "deg/s"
        cells = [f"{paired[f][f'{axis}_cycle_corr']:.3f} | {paired[f][f'{axis}_sample_corr']:.3f} | "
                 f"{paired[f][f'{axis}_rms']:.2f} {unit}" for f in feet]  # fmt: skip
        out.append(f"| {axis} | " + " | ".join(cells) + " |")
    arms = "; ".join(
        f"{f} {paired[f]['lever_x_cm']:+.1f} / {paired[f]['lever_y_cm']:+.1f} / {paired[f]['lever_z_cm']:+.1f} cm "
        f"(mounting {paired[f]['mount_deg']:.0f} deg)"
        for f in feet
    )
    sweep = "; ".join(
        f"{w}: " + " / ".join(f"{v:.3f}" for v in corr.values()) for w, corr in paired["window_sweep"].items()
    )
    out += [
        "",
        (
            f"Fitted IMU position from the heel marker (toes / left / up): {arms}; "
            f"{int(paired['left']['cycles'])} / {int(paired['right']['cycles'])} cycles. Mean-cycle acc X / Y / Z "
            f"corr (both feet) by Savitzky-Golay window: {sweep}."
        ),
    ]
    return out


def _progression_text(fpa: dict) -> str:
    """The "What limits realism" item on toe-out, with this run's mocap foot progression angles."""
    if not fpa.get("feet"):
        return ""
    return (
        "- **Toe-out is not in the mocap.** The mocap ankle -> toe-base segments point "
        f"{fpa['median']:+.1f} deg from the direction of travel at the median (quartiles {fpa['q1']:+.1f} / "
        f"{fpa['q3']:+.1f}, + = toe-out, {fpa['feet']} planted feet; `s2m.mocap.foot_progression_deg`), healthy "
        "feet 5-13 deg out: the segment is not the foot's long axis. Turning the insole toe-out by the difference "
        "(`s2m-realism --foot-progression-offset 12`, `SynthConfig.foot_progression_offset_deg`) was measured "
        "and is not the default: normal acc Y 0.60 -> 0.70 and gyro X 0.42 -> 0.59, but normal acc Z 0.70 -> "
        "0.67, fast acc Y 0.75 -> 0.69 and slow acc Y 0.68 -> 0.60 (9 misses instead of 7). The real subject's "
        "own toe-out is unknown, and one subject cannot tell a foot-axis error from roll."
    )


def _other_table(walks: dict[str, dict]) -> list[str]:
    keys = ["cadence_real", "cadence_syn", "cadence_matched", "real_cycles", "synthetic_cycles", "synthetic_clips",
            "bw_cycle_mean_n", "bw_standing_n", "force_bw_rms", "cop_x_rms", "acc_x_rms", "acc_y_rms", "acc_z_rms",
            "gyro_x_corr", "gyro_x_rms", "gyro_y_rms", "gyro_z_corr", "gyro_z_rms", "cells_worst_rel",
            "force_corr_physionet_vs_real"]  # fmt: skip
    tags = list(walks)
    out = ["| figure | " + " | ".join(tags) + " |", "|---|" + "---|" * len(tags)]
    out += [f"| {k} | " + " | ".join(_fmt(walks[t][k]) for t in tags) + " |" for k in keys]
    return out


def _stats_table(
    shared: Path, syn: tuple[np.ndarray, np.ndarray], real: tuple[np.ndarray, np.ndarray]
) -> list[str]:
    ref = json.loads((shared / "data/reference/underpressure_channel_stats.json").read_text(encoding="utf-8"))
    chans = ref["channels"]
    out = [
        "| channel | UnderPressure mean (std) | synthetic walks | real Moticon walks |",
        "|---|---|---|---|",
    ]
    for i, side in enumerate(("left", "right")):
        for j, name in enumerate(_CHANNEL_NAMES):
            key = f"{side}_{name}"
            k = 25 * i + j
            up = chans.get(key)
            up_s = f"{up['mean']:.2f} ({up['std']:.2f})" if up else "n/a"
            if name.startswith("acc"):
                up_s += " (world frame, not comparable)"
            out.append(
                f"| {key} | {up_s} | {syn[0][k]:.2f} ({syn[1][k]:.2f}) | {real[0][k]:.2f} ({real[1][k]:.2f}) |"
            )
    return out


def _excluded_text(excluded: dict[str, str]) -> str:
    """' except ...' naming the walks left out of the comparison and why (empty when none was)."""
    if not excluded:
        return ""
    return " except " + "; ".join(f"{name} ({why})" for name, why in sorted(excluded.items()))


def write_report(result: dict, out_md: Path, shared: Path) -> None:
    """Write ``out_md`` and its PNGs under ``<out_md stem>/`` (e.g. docs/realism.md + docs/realism/*.png)."""
    img_dir = out_md.parent / out_md.stem
    img_dir.mkdir(parents=True, exist_ok=True)
    sets = result["_sets"]
    synth: list[Walk] = result["_walks"]["synthetic"]
    physio: list[Walk] = result["_walks"]["physionet"]
    reals: list[Walk] = result["_walks"]["real"]
    plot_waveforms(sets["real"], sets["synthetic"], sets["physionet"], img_dir / "waveforms.png")
    plot_cadence_speed([(w.speed_m_s or 0.0, w.cycles.cadence_spm) for w in synth],
                       [(w.speed_m_s, w.cycles.cadence_spm) for w in physio if w.speed_m_s],
                       {t: s.cadence_spm for t, s in sets["real"].items()}, img_dir / "cadence_speed.png")  # fmt: skip
    plot_cell_share({t: cell_share(s) for t, s in sets["real"].items()},
                    {t: cell_share(s) for t, s in sets["synthetic"].items()}, img_dir / "cell_share.png")  # fmt: skip
    walks = result["walks"]
    syn_stats = channel_stats([f for w in synth for f in w.feet])
    real_stats = channel_stats([f for w in reals for f in w.feet])
    pn = result["physionet"]
    rel = img_dir.name
    lines = [
        "# Realism of synthetic insole walking",
        "",
        (
            "Generated by `s2m-realism` (training/s2m/realism.py); do not edit by hand. Synthetic: every shared CMU "
            f"take of category `walk` ({result['synthetic']['clips']} takes, {result['synthetic']['cycles']} steady "
            f"cycles){_excluded_text(result['synthetic'].get('excluded', {}))}, {result['config']}. Real: the three Moticon OpenGo walks (normal/slow/fast, one subject, "
            f"size 7) and {pn['walks']} PhysioNet gaitpdb control walks ({pn['cycles']} cycles)."
        ),
        "",
        (
            "Method: heel strike / toe off where a foot's force crosses 7 % of body weight; steady cycles only "
            "(0.6-2.6 s, within 25 % of the median); left and right pooled (their exported axes mirror each other); "
            "waveforms normalised to 0-100 % of the cycle (CoP X: of stance, because CoP is 0 in swing). Each real "
            "walk is compared with the synthetic takes whose cadence is within ±10 % of it. Correlations are "
            "Pearson correlations of the mean cycle waveforms."
        ),
        "",
        (
            "**Body weight of the real subject is unknown**: estimated as the mean left+right force over whole gait "
            "cycles (= body weight in steady walking). Quiet standing at the start of each recording reads lower "
            "(table below); synthetic walks use the known mass."
        ),
        "",
        "## Acceptance figures",
        "",
        *_acceptance_table(walks),
        "",
        "## Reference points: single takes and the subject's other walks",
        "",
        *_reference_lines(walks, result["reference"]),
        "",
        f"![waveforms]({rel}/waveforms.png)",
        "",
        "## Other figures",
        "",
        *_other_table(walks),
        "",
        (
            f"PhysioNet (force only): cadence {pn['cadence_spm']:.1f} steps/min, stance {pn['stance']:.3f}, peak "
            f"{pn['peak_bw']:.2f} x cycle-mean force; force waveform vs all synthetic cycles: corr "
            f"{pn['force_corr_vs_synthetic']:.3f}. PhysioNet's 8 sensors under-read body weight, so its force is "
            "normalised by its own cycle-mean force."
        ),
        "",
        f"![cadence vs speed]({rel}/cadence_speed.png) ![cell share]({rel}/cell_share.png)",
        "",
        "## The IMU chain on paired real data (gaitmap)",
        "",
        *_paired_lines(result["imu_paired"]),
        "",
        _LIMITS + _progression_text(result["synthetic"].get("foot_progression_deg", {})),
        "",
        "## Per-channel mean (std) vs UnderPressure",
        "",
        (
            "UnderPressure mixes activities (walking, standing, running...) of 9 subjects; the synthetic and real "
            "columns are walking recordings only, so expect lower pressure/force means in UnderPressure."
        ),
        "",
        *_stats_table(shared, syn_stats, real_stats),
        "",
    ]
    out_md.write_text("\n".join(lines), encoding="utf-8")
    log.info("wrote %s and %s/*.png", out_md, img_dir)
