"""Gait-cycle analysis and realism figures: known signals give known answers; real files give sane ones."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from s2m import gait_cycles as gc
from s2m.realism import (
    Walk,
    compare,
    hits,
    main,
    margins,
    played_at,
    real_feet,
    real_walks,
    reference_points,
    synth_feet,
)
from s2m.synth import LAYOUT_RELPATH, SynthConfig, synthesize

from edge.moticon_export import read_moticon_export
from edge.samples import Side
from tests.training.synth_clips import accelerating_clip, standing_clip

RATE = 100.0


def _gait_force(stride_s: float, stance: float, cycles: int, bw_n: float = 700.0) -> np.ndarray:
    """A double-hump force of one foot: ``cycles`` strides, contact for ``stance`` of each, 0 in swing."""
    n = int(stride_s * RATE)
    on = int(stance * n)
    phase = np.linspace(0.0, 1.0, on)
    hump = bw_n * (np.sin(np.pi * phase) * (1.0 - 0.25 * np.sin(2 * np.pi * phase) ** 2) + 0.05)
    one = np.zeros(n)
    one[:on] = hump
    return np.concatenate([np.zeros(30), np.tile(one, cycles), np.zeros(30)])


def _series(force: np.ndarray) -> gc.FootSeries:
    ch = np.zeros((force.size, 25))
    ch[:, gc.FORCE] = force
    ch[:, gc.COP_X] = np.where(force > 50, np.linspace(-0.3, 0.3, force.size), 0.0)
    ch[:, :16] = force[:, None] / 100.0 * np.linspace(1.0, 2.0, 16)
    return gc.FootSeries(RATE, ch)


def test_find_cycles_known_gait_gives_stride_and_stance() -> None:
    force = _gait_force(1.2, 0.62, 6)
    cyc = gc.find_cycles(force, 49.0, RATE)
    assert cyc.count == 5  # 6 contacts -> 5 complete heel-strike-to-heel-strike cycles
    assert np.allclose(cyc.durations_s(RATE), 1.2)
    assert np.allclose(cyc.stance_fraction(), 0.62, atol=0.02)


def test_find_cycles_drops_outlier_stride() -> None:
    force = np.concatenate([_gait_force(1.0, 0.6, 4), _gait_force(2.0, 0.6, 2)])
    cyc = gc.find_cycles(force, 49.0, RATE)
    assert np.allclose(cyc.durations_s(RATE), 1.0)


def test_contact_runs_merges_flicker() -> None:
    force = _gait_force(1.0, 0.6, 3)
    force[40:42] = 0.0  # a 20 ms dropout inside the first contact
    strikes, lifts = gc.contact_runs(force, 49.0, RATE)
    assert strikes.size == 3 and lifts.size == 3


def test_contact_runs_flicker_early_in_a_contact_keeps_its_heel_strike() -> None:
    # A 20 ms dropout 0.05-0.3 s after the heel strike (e.g. a heel-impact bounce) is flicker inside one
    # contact: the strikes and lifts stay those of the clean force, wherever in the contact the dropout falls.
    clean = gc.contact_runs(_gait_force(1.0, 0.6, 3), 49.0, RATE)
    assert clean[0].tolist() == [31, 131, 231]
    for dip in (36, 40, 45, 60):
        force = _gait_force(1.0, 0.6, 3)
        force[dip : dip + 2] = 0.0
        strikes, lifts = gc.contact_runs(force, 49.0, RATE)
        assert strikes.tolist() == clean[0].tolist(), dip
        assert lifts.tolist() == clean[1].tolist(), dip


def test_cycle_set_cadence_and_peak() -> None:
    series = [_series(_gait_force(1.25, 0.6, 5))]
    cs = gc.cycle_set(series, 700.0, 49.0)
    assert cs.count == 4
    assert cs.cadence_spm == pytest.approx(96.0)
    assert cs.peak_force_bw.mean() == pytest.approx(1.05, abs=0.02)


def test_cycle_set_stance_cop_is_stance_samples_only() -> None:
    # The insole writes CoP (0, 0) below ~50 N; the toe-off sample is the first one at or below the threshold
    # (swing), so a stance waveform that ends on it ends on that 0, not on where the load left the foot.
    force = _gait_force(1.25, 0.6, 5)
    series = _series(force)
    series.channels[:, gc.COP_X] = np.where(force > 50.0, 0.3, 0.0)
    cs = gc.cycle_set([series], 700.0, 49.0)
    assert cs.count == 4
    np.testing.assert_allclose(cs.stance_cop_x, 0.3)


def test_correlation_and_rms() -> None:
    x = np.sin(np.linspace(0, 6, 101))
    assert gc.correlation(x, 2 * x + 1) == pytest.approx(1.0)
    assert gc.correlation(x, -x) == pytest.approx(-1.0)
    assert np.isnan(gc.correlation(x, np.ones_like(x)))
    assert gc.rms(x, x + 0.5) == pytest.approx(0.5)


def test_compare_identical_sets_hits_every_target() -> None:
    rng = np.random.default_rng(0)
    series = [_series(_gait_force(1.1, 0.6, 8) + rng.normal(0, 1, 30 + 8 * 110 + 30))]
    series[0].channels[:, 16:22] = rng.normal(0, 1, (series[0].channels.shape[0], 6)).cumsum(0)
    cs = gc.cycle_set(series, 700.0, 49.0)
    fig = compare(cs, cs)
    assert fig["force_bw_corr"] == pytest.approx(1.0) and fig["cells_within"] == 12
    assert all(hits(fig).values())


def test_compare_reads_each_figure_from_its_own_set() -> None:
    """A synthetic set wrong in known ways against the real one: 1.3x the force, 70 % instead of 60 % stance, the
    CoP running backwards, the pressure's cell profile reversed (cell i's share from (1 + i/15) to (2 - i/15):
    of the real top 12 (cells 4-15) 5-11 are within 30 %, cell 15 is 50 % low); the same cadence."""
    real = _series(_gait_force(1.1, 0.6, 8))
    syn = _series(1.3 * _gait_force(1.1, 0.7, 8))
    syn.channels[:, gc.COP_X] *= -1.0
    syn.channels[:, :16] = syn.channels[:, gc.FORCE, None] / 100.0 * np.linspace(2.0, 1.0, 16)
    fig = compare(gc.cycle_set([real], 700.0, 49.0), gc.cycle_set([syn], 700.0, 49.0))
    assert fig["peak_bw_syn"] / fig["peak_bw_real"] == pytest.approx(1.3, rel=0.01)
    assert fig["stance_syn"] - fig["stance_real"] == pytest.approx(0.10, abs=0.005)
    assert fig["cop_x_corr"] == pytest.approx(-1.0) and fig["cop_x_rms"] > 0.05
    assert 0.85 < fig["force_bw_corr"] < 0.99 and fig["force_bw_rms"] > 0.2  # one shape, 30 % stronger
    assert fig["cells_within"] == 7 and fig["cells_worst_rel"] == pytest.approx(0.5)
    assert fig["cadence_syn"] == pytest.approx(fig["cadence_real"]) == pytest.approx(120.0 / 1.1)
    assert hits(fig) == {"force": True, "cop_x": False, "gyro_pitch": False, "acc_x": False, "acc_y": False,
                         "acc_z": False, "stance": False, "peak_force": False, "cells": False}  # fmt: skip


def test_margins_are_the_distance_inside_each_target() -> None:
    """margins() >= 0 exactly where hits() holds, in each figure's own unit."""
    fig = {"force_bw_corr": 0.95, "cop_x_corr": 0.80, "gyro_y_corr": 0.85, "acc_x_corr": 0.70, "acc_y_corr": 0.69,
           "acc_z_corr": 0.0, "stance_syn": 0.65, "stance_real": 0.62, "peak_bw_syn": 1.20, "peak_bw_real": 1.0,
           "cells_within": 11}  # fmt: skip
    m = margins(fig)
    assert m["force"] == pytest.approx(0.05) and m["cop_x"] == pytest.approx(-0.05)
    assert m["stance"] == pytest.approx(1.0) and m["peak_force"] == pytest.approx(-0.05) and m["cells"] == -1.0
    assert hits(fig) == {k: v >= 0.0 for k, v in m.items()}
    assert hits(fig) == {"force": True, "cop_x": False, "gyro_pitch": True, "acc_x": True, "acc_y": False,
                         "acc_z": False, "stance": True, "peak_force": False, "cells": False}  # fmt: skip


def test_reference_points_read_the_best_single_take_and_the_same_subjects_other_walks() -> None:
    """Two real walks of one subject (60 % and 70 % stance, same cadence) and two takes: the take equal to the
    first real walk is its best take on every target; the other real walk misses stance (68 % at the 7 % BW
    threshold against 58 %)."""
    rng = np.random.default_rng(1)

    def walk(name: str, stance: float, force_scale: float = 1.0) -> Walk:
        series = _series(force_scale * _gait_force(1.1, stance, 8))
        series.channels[:, 16:22] = np.sin(np.linspace(0, 8 * 2 * np.pi, series.channels.shape[0]))[:, None]
        series.channels[:, 16:22] += rng.normal(0, 0.01, (series.channels.shape[0], 6))
        return Walk(name, gc.cycle_set([series], 700.0, 49.0), 700.0)

    a, b = walk("a", 0.6), walk("b", 0.7)
    twin, strong = Walk("twin", a.cycles, 700.0), walk("strong", 0.6, 1.4)
    out = reference_points({"a": a, "b": b}, [strong, twin])
    assert set(out) == {"a", "b"} and set(out["a"]["same_subject"]) == {"b"}
    best = out["a"]["best_take"]
    assert all(v["hit"] for v in best.values()) and best["force"]["value"] == pytest.approx(1.0)
    assert best["peak_force"]["take"] == best["acc_x"]["take"] == "twin"  # 1.4x the peak; IMU noise of its own
    same = out["a"]["same_subject"]["b"]
    assert same["values"]["stance"] == pytest.approx(0.68, abs=0.01) and not same["hits"]["stance"]
    assert same["hits"]["cop_x"] and same["hits"]["peak_force"]
    assert out["b"]["best_take"]["stance"]["hit"] is False  # no take has 70 % stance


def test_reference_points_a_nan_take_never_wins_wherever_it_stands() -> None:
    """A take whose waveform is constant reads a NaN correlation; the best take is the one with a number, first
    in the list or last (max() keeps a NaN it started with: it only replaces on >)."""
    series = _series(_gait_force(1.1, 0.6, 8))
    series.channels[:, 16:22] = np.sin(np.linspace(0, 8 * 2 * np.pi, series.channels.shape[0]))[:, None]
    real = Walk("real", gc.cycle_set([series], 700.0, 49.0), 700.0)
    flat = _series(_gait_force(1.1, 0.6, 8))  # its IMU channels stay 0: NaN acc / gyro correlations
    takes = [Walk("flat", gc.cycle_set([flat], 700.0, 49.0), 700.0), Walk("twin", real.cycles, 700.0)]
    for order in (takes, takes[::-1]):
        best = reference_points({"real": real}, order)["real"]["best_take"]
        assert best["acc_x"]["take"] == "twin" and best["acc_x"]["hit"], order
    assert reference_points({"real": real}, takes)["real"]["same_subject"] == {}


def test_contact_runs_merge_only_short_swings_and_drop_only_short_contacts() -> None:
    """The debounce limits: a swing under 0.1 s is flicker inside one contact, one of 0.12 s separates two
    contacts; a contact under 0.15 s is dropped, one of 0.2 s is a contact."""
    force = np.zeros(400)
    force[20:70] = force[82:130] = 500.0  # a 12-sample swing between: two contacts
    force[170:220] = force[228:280] = 500.0  # an 8-sample swing: one contact
    force[320:332] = 500.0  # 12 samples: flicker
    force[360:380] = 500.0  # 20 samples: a contact
    strikes, lifts = gc.contact_runs(force, 49.0, RATE)
    assert strikes.tolist() == [20, 82, 170, 360] and lifts.tolist() == [70, 130, 280, 380]


def test_real_walks_body_weight_and_cadence(shared_dir: Path) -> None:
    walks, standing = real_walks(shared_dir / "data/insole/moticon_opengo")
    assert set(walks) == {"normal", "slow", "fast"}
    for tag, w in walks.items():
        assert 600.0 < w.body_weight_n < 1200.0, (tag, w.body_weight_n)
        assert w.cycles.count >= 5
        assert 0.5 < w.cycles.stance_fraction.mean() < 0.75
        assert np.isfinite(standing[tag])
    assert (
        walks["slow"].cycles.cadence_spm
        < walks["normal"].cycles.cadence_spm
        < walks["fast"].cycles.cadence_spm
    )


def test_real_feet_fill_one_sided_rows(moticon_exports: list[Path]) -> None:
    left, right = real_feet(moticon_exports[0])
    assert left.channels.shape == right.channels.shape
    assert np.all(np.isfinite(left.channels)) and np.all(np.isfinite(right.channels))
    # A row that has only one foot is filled for the other from that foot's neighbouring samples: on the grid
    # it lies between them (the first export has 23 such rows), never a 0 where the foot stood loaded.
    rec = read_moticon_export(moticon_exports[0])
    t0 = max(rec.foot_array(s)[0][0] for s in (Side.LEFT, Side.RIGHT))
    checked = 0
    for side, series in ((Side.LEFT, left), (Side.RIGHT, right)):
        t, ch = rec.foot_array(side)
        grid_t = t0 + np.arange(len(series.channels)) / rec.rate_hz
        missing = [k for k, g in enumerate(grid_t) if np.abs(t - g).min() > 0.25 / rec.rate_hz and t[0] < g < t[-1]]
        for k in missing:
            i = int(np.searchsorted(t, grid_t[k]))  # the foot's samples around the missing row: t[i-1] < g < t[i]
            lo, hi = np.minimum(ch[i - 1, 22], ch[i, 22]), np.maximum(ch[i - 1, 22], ch[i, 22])
            assert lo - 1e-3 <= series.channels[k, 22] <= hi + 1e-3, (side, k)
            checked += 1
    assert checked >= 20


def test_synth_feet_standing_has_no_cycles_but_full_weight(shared_dir: Path) -> None:
    cfg = SynthConfig(layout_path=shared_dir / LAYOUT_RELPATH, seed=1)
    feet = synth_feet(synthesize(standing_clip(), cfg))
    bw = cfg.mass_kg * 9.80665
    assert gc.cycle_set(feet, bw, 0.07 * bw).count == 0
    total = feet[0].channels[50:-50, gc.FORCE] + feet[1].channels[50:-50, gc.FORCE]
    assert total.mean() == pytest.approx(bw, rel=0.02)


def test_evaluate_and_report_on_three_walks(shared_dir: Path, tmp_path: Path) -> None:
    import json

    from s2m import mocap
    from s2m.realism import evaluate
    from s2m.realism_report import write_report

    root = shared_dir / "data/mocap"
    manifest = mocap.read_manifest(root)
    files = ["cmu_bvh_fvc/35_02.bvh", "cmu_asfamc_maxxgx/02_01.bvh", "cmu_asfamc_visdoom/07_04.bvh"]
    clips = [mocap.load_clip(root / f, manifest[f]) for f in files]
    cfg = SynthConfig(layout_path=shared_dir / LAYOUT_RELPATH)
    result = evaluate(clips, shared_dir, cfg)
    assert set(result["walks"]) == {"normal", "slow", "fast"}
    for tag, fig in result["walks"].items():  # measured: force/BW corr 0.83-0.96, CoP x corr 0.975-0.986
        assert fig["force_bw_corr"] > 0.75 and fig["cop_x_corr"] > 0.95, (tag, fig)
        assert set(fig["hits"]) >= {"force", "cop_x", "stance"}
    assert result["walks"]["normal"]["hits"]["force"]  # the acceptance target (0.90) on the normal walk: 0.962
    json.dumps({k: v for k, v in result.items() if not k.startswith("_")})
    out = tmp_path / "realism.md"
    write_report(result, out, shared_dir)
    text = out.read_text(encoding="utf-8")
    assert "## Acceptance figures" in text and "| force/BW waveform corr |" in text
    assert "## Reference points: single takes and the subject's other walks" in text
    assert "misses of the pooled synthesis" in text and "that no single take meets" in text
    assert set(result["reference"]["fast"]["same_subject"]) == {"normal", "slow"}
    fpa = result["synthetic"]["foot_progression_deg"]
    assert fpa["feet"] == 6 and fpa["q1"] <= fpa["median"] <= fpa["q3"]
    assert "**Toe-out is not in the mocap.**" in text
    assert {p.name for p in (tmp_path / "realism").glob("*.png")} == {
        "waveforms.png",
        "cadence_speed.png",
        "cell_share.png",
    }


def test_played_at_keeps_the_recorded_clip_and_renames_the_stretched_ones() -> None:
    clip = accelerating_clip(0.5, seconds=2.0)
    out = played_at([clip], (0.8, 1.0, 1.25))
    assert [c.name for c in out] == [f"{clip.name}@x0.8", clip.name, f"{clip.name}@x1.25"]
    assert out[1] is clip
    # slower playback at the same fps: more frames, the same path
    assert len(out[0].positions_m) == pytest.approx(len(clip.positions_m) / 0.8, abs=2)
    assert len(out[2].positions_m) == pytest.approx(len(clip.positions_m) / 1.25, abs=2)
    np.testing.assert_allclose(out[0].positions_m[-1, 0], clip.positions_m[-1, 0], atol=0.01)  # grid: < 1 frame


@pytest.mark.parametrize("bad", ["0.8,x", "0,1", ""])
def test_playback_speeds_refuses_bad_factors(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--playback-speeds", bad])
    assert "playback-speeds" in capsys.readouterr().err


def test_synthetic_heel_strikes_load_without_a_pulse(shared_dir: Path) -> None:
    """A foot's force rising through 7 % of body weight stays above it for 0.1 s: the load moves to the landing
    foot over the double support. With the ZMP unfiltered (the COM's second derivative rings at the mocap's
    14 Hz) a third of these walks' strikes were a 30-60 ms pulse that fell back below the threshold."""
    import dataclasses

    from s2m import mocap
    from s2m.synth import synthesize

    root = shared_dir / "data/mocap"
    manifest = mocap.read_manifest(root)
    files = ["cmu_asfamc_imusim/16_15.bvh", "cmu_bvh_fvc/35_02.bvh", "cmu_asfamc_visdoom/07_04.bvh"]
    clips = [mocap.load_clip(root / f, manifest[f]) for f in files]
    cfg = SynthConfig(layout_path=shared_dir / LAYOUT_RELPATH, realistic=False)

    def pulses(c: SynthConfig) -> tuple[int, int]:
        n = rises = 0
        for clip in clips:
            rec = synthesize(clip, c)
            for f in rec.ideal_force_n:
                above = f > 0.07 * c.mass_kg * 9.80665
                for s in np.flatnonzero(np.diff(above.astype(np.int8)) == 1) + 1:
                    rises += 1
                    n += int(not above[s : s + 10].all())
        return n, rises

    n, rises = pulses(cfg)
    assert rises >= 12 and n <= 0.1 * rises, (n, rises)
    # What the filter is for (the test would not see a regression otherwise): the raw ZMP of a COM low-passed at
    # 14 Hz, the synthesis before session 27 (the 8 Hz COM alone leaves pulses at 13 % of the shared walks' rises).
    old = dataclasses.replace(cfg, com_cutoff_hz=14.0, contact=dataclasses.replace(cfg.contact, zmp_cutoff_hz=0.0))
    raw, raw_rises = pulses(old)
    assert raw >= 0.2 * raw_rises


def test_synthetic_force_peaks_scatter_like_real_walks(shared_dir: Path) -> None:
    """A walk's mean per-cycle force peak stands 1.01-1.06x above the peak of its mean cycle in the 11 real walks
    (Moticon and PhysioNet). Mocap noise differentiated twice for the COM acceleration put a random spike into
    each synthetic cycle: 1.12x at the former 14 Hz COM low-pass, and the normal walk's peak force / BW +17 %."""
    import dataclasses

    from s2m.realism import real_walks, synthetic_walks, walk_clips

    def scatter(cycles: gc.CycleSet) -> float:
        return float(cycles.peak_force_bw.mean() / cycles.cycle.mean(0)[:, gc.FORCE].max())

    reals, _ = real_walks(shared_dir / "data/insole/moticon_opengo")
    real = max(scatter(w.cycles) for w in reals.values())
    assert real < 1.07
    clips, _ = walk_clips(shared_dir / "data/mocap")
    cfg = SynthConfig(layout_path=shared_dir / LAYOUT_RELPATH)

    def median_scatter(c: SynthConfig) -> float:
        return float(np.median([scatter(w.cycles) for w in synthetic_walks(clips[::2], c) if w.cycles.count >= 3]))

    now, before = median_scatter(cfg), median_scatter(dataclasses.replace(cfg, com_cutoff_hz=14.0))
    assert now <= real, (now, real)
    assert before > real + 0.015, (before, real)  # the old synthesis fails
