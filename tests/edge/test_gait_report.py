"""edge.gait_report: heel strikes and toe-offs, strides, double support, stride length and symmetry, on force
square waves worked out by hand and on the real OpenGo walks against the Moticon gait report's own events."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from edge.config import EdgeConfig, GaitConfig
from edge.foot_odometry import FootOdometry, FootTrack
from edge.gait_report import GaitEventKind, GaitReportBuilder, symmetry_index_pct
from edge.moticon_export import read_moticon_export
from edge.orientation import FootState, OrientationFilter, OrientationFlag
from edge.samples import Side

RATE_HZ = 100.0
CFG = GaitConfig()


def _state(side: int, t_s: float, force_n: float) -> FootState:
    from edge.samples import InsoleSample

    z3 = np.zeros(3, np.float32)
    sample = InsoleSample(Side.LEFT if side == 0 else Side.RIGHT, t_s, round(t_s * RATE_HZ),
                          np.zeros(16, np.float32), z3, z3, force_n, np.zeros(2, np.float32))  # fmt: skip
    return FootState(sample.side, t_s, sample.seq, np.array([1, 0, 0, 0], np.float32), z3, z3,
                     force_n > 30.0, False, OrientationFlag.NONE, sample)  # fmt: skip


def _force(t_s: np.ndarray, stride_s: float, stance_share: float, offset_s: float, peak_n: float = 700.0) -> np.ndarray:
    """A foot's force: ``peak_n`` from each heel strike at offset + k stride for stance_share of the stride."""
    phase = ((t_s - offset_s) % stride_s) / stride_s
    return np.where(phase < stance_share, peak_n, 0.0)


def _feed(builder: GaitReportBuilder, forces: list[np.ndarray], t_s: np.ndarray,
          tracks: list[list[FootTrack]] | None = None) -> list:  # fmt: skip
    events = []
    for k, t in enumerate(t_s):
        for side in (0, 1):
            track = tracks[side][k] if tracks is not None else None
            e = builder.update(_state(side, float(t), float(forces[side][k])), track)
            if e is not None:
                events.append(e)
    return events


def test_a_square_wave_walk_reads_its_stride_stance_and_double_support_by_hand() -> None:
    """Stride 1.0 s, stance 60 %, the right foot half a stride later: double support 2 x 10 % of the stride
    (0.5-0.6 s and 1.0-1.1 s of the left stride), cadence 120 steps/min, symmetric."""
    t = np.arange(0, 6.0, 1 / RATE_HZ)
    builder = GaitReportBuilder(CFG)
    left, right = _force(t, 1.0, 0.6, 0.205), _force(t, 1.0, 0.6, 0.705)
    events = _feed(builder, [left, right], t)
    hs = [e.t_s for e in events if e.side == 0 and e.kind is GaitEventKind.HEEL_STRIKE]
    assert hs == pytest.approx([0.21, 1.21, 2.21, 3.21, 4.21, 5.21])  # the first sample above 50 N, not later
    to = [e.t_s for e in events if e.side == 0 and e.kind is GaitEventKind.TOE_OFF]
    assert to == pytest.approx([0.81, 1.81, 2.81, 3.81, 4.81, 5.81])
    report = builder.report().as_dict()
    for foot in ("left", "right"):
        f = report[foot]
        assert f["strides"] == 5  # 6 strikes in view: 5 strides (the open last one too, from report())
        assert f["stride_time_s"]["mean"] == pytest.approx(1.0) and f["stride_time_s"]["sd"] == pytest.approx(0.0, abs=1e-9)
        assert f["stance_time_s"]["mean"] == pytest.approx(0.6) and f["swing_time_s"]["mean"] == pytest.approx(0.4)
        assert f["stance_pct"]["mean"] == pytest.approx(60.0)
        assert f["stride_length_m"]["n"] == 0 and f["speed_m_s"]["mean"] is None  # no odometry given
    assert report["left"]["double_support_pct"]["mean"] == pytest.approx(20.0)
    assert report["right"]["double_support_pct"]["n"] == 5
    assert report["cadence_spm"] == pytest.approx(120.0)
    assert report["symmetry_index_pct"]["stance_time_s"] == pytest.approx(0.0, abs=1e-9)
    assert report["left"]["step_time_s"]["mean"] == pytest.approx(0.5) == report["right"]["step_time_s"]["mean"]
    json.dumps(report, allow_nan=False)  # JSON-ready: no NaN


def test_an_uneven_step_shows_in_the_step_times_not_the_strides() -> None:
    """The right foot strikes 0.6 s after the left, the left 0.4 s after the right: strides alike (1 s), steps
    0.6 / 0.4 s, step-time symmetry index 100 * 0.2 / 0.5 = 40 %."""
    t = np.arange(0, 6.0, 1 / RATE_HZ)
    builder = GaitReportBuilder(CFG)
    _feed(builder, [_force(t, 1.0, 0.6, 0.205), _force(t, 1.0, 0.6, 0.805)], t)
    d = builder.report().as_dict()
    assert d["left"]["step_time_s"]["mean"] == pytest.approx(0.6) and d["right"]["step_time_s"]["mean"] == pytest.approx(0.4)
    assert d["symmetry_index_pct"]["step_time_s"] == pytest.approx(40.0)
    assert d["symmetry_index_pct"]["stride_time_s"] == pytest.approx(0.0, abs=1e-9)


def test_flickers_shorter_than_the_debounce_are_no_events_and_a_limp_shows_in_the_symmetry() -> None:
    t = np.arange(0, 5.0, 1 / RATE_HZ)
    left, right = _force(t, 1.0, 0.7, 0.0), _force(t, 1.0, 0.5, 0.5)  # the left foot stands longer
    flick = (t % 1.0 > 0.3) & (t % 1.0 < 0.33)  # a 30 ms dip to 0 N mid-stance of the left foot
    left = np.where(flick, 0.0, left)
    right = np.where((t % 1.0 > 0.1) & (t % 1.0 < 0.14), 80.0, right)  # 40 ms at 80 N in the right swing
    builder = GaitReportBuilder(CFG)
    _feed(builder, [left, right], t)
    report = builder.report()
    assert report.heel_strikes == (4, 5)  # the left's first contact began before the data: no strike
    d = report.as_dict()
    assert d["left"]["stance_time_s"]["mean"] == pytest.approx(0.7) and d["right"]["stance_time_s"]["mean"] == pytest.approx(0.5)
    assert d["symmetry_index_pct"]["stance_time_s"] == pytest.approx(100.0 * 0.2 / 0.6)
    assert d["symmetry_index_pct"]["stride_time_s"] == pytest.approx(0.0, abs=1e-9)


def test_a_contact_that_never_loads_past_the_toe_off_force_ends_below_the_heel_strike_force() -> None:
    """A light step (peak 90 N, under contact_off_n = 120 N) is a whole contact, not a heel strike followed by
    an immediate toe-off at 119 N; a loaded one ends only once it falls below 120 N."""
    t = np.arange(0, 1.0, 1 / RATE_HZ)
    light = np.where((t >= 0.2) & (t < 0.6), 90.0, 0.0)
    loaded = np.interp(t, [0.0, 0.2, 0.3, 0.5, 0.7, 1.0], [0.0, 0.0, 700.0, 700.0, 0.0, 0.0])
    builder = GaitReportBuilder(CFG)
    events = _feed(builder, [light, loaded], t)
    light_ev = [(e.kind, round(e.t_s, 2)) for e in events if e.side == 0]
    assert light_ev == [(GaitEventKind.HEEL_STRIKE, 0.2), (GaitEventKind.TOE_OFF, 0.6)]
    loaded_ev = [(e.kind, round(e.t_s, 2)) for e in events if e.side == 1]
    # 700 N falling to 0 over 0.5-0.7 s crosses 120 N at 0.666 s: the first sample below it is 0.67 s
    assert loaded_ev == [(GaitEventKind.HEEL_STRIKE, 0.21), (GaitEventKind.TOE_OFF, 0.67)]


def test_a_gap_or_a_clock_reset_breaks_no_stride_across_it_and_standing_is_no_stride() -> None:
    t = np.arange(0, 8.0, 1 / RATE_HZ)
    left, right = _force(t, 1.0, 0.6, 0.2), _force(t, 1.0, 0.6, 0.7)
    keep = (t < 2.5) | (t >= 3.0)  # 0.5 s of both feet missing
    builder = GaitReportBuilder(CFG)
    _feed(builder, [left[keep], right[keep]], t[keep])
    strides = builder.report().strides
    assert all(not (s.heel_strike_s < 2.75 < s.next_heel_strike_s) for s in strides)
    # left strikes 0.2, 1.2, 2.2 | gap | 3.2 ... 7.2: 2 strides before the gap, 4 after
    assert [round(s.heel_strike_s, 2) for s in strides if s.side == 0] == [0.2, 1.2, 3.2, 4.2, 5.2, 6.2]
    # A restarted device clock (bridge reboot: time back to 0) is a new start too.
    builder = GaitReportBuilder(CFG)
    _feed(builder, [left[:300], right[:300]], t[:300])
    _feed(builder, [left[:300], right[:300]], t[:300])
    assert all(s.time_s == pytest.approx(1.0) for s in builder.report().strides)
    # Standing 3 s between two steps: longer than 2 x max_step_s is no stride.
    builder = GaitReportBuilder(GaitConfig(max_step_s=1.0))
    step = np.where(((t > 0.5) & (t < 1.1)) | ((t > 4.5) & (t < 5.1)), 700.0, 0.0)
    _feed(builder, [step, np.full_like(t, 700.0)], t)
    assert builder.report().strides == ()


def test_the_stride_length_is_the_odometry_between_the_landings_of_the_strides_two_stances() -> None:
    """Landings (the track turning fixed) 0.1 s after each heel strike at x = 0, 1.3, 2.6 m: 1.3 m strides;
    a landing that is not trusted measures nothing."""
    t = np.arange(0, 4.0, 1 / RATE_HZ)
    left, right = _force(t, 1.0, 0.6, 0.2), _force(t, 1.0, 0.6, 0.7)
    tracks: list[list[FootTrack]] = [[], []]
    for side, offset in ((0, 0.2), (1, 0.7)):
        for k, tk in enumerate(t):
            phase = (tk - offset) % 1.0
            stance = int((tk - offset) // 1.0)
            fixed = tk >= offset and 0.1 <= phase < 0.5
            trusted = not (side == 1 and stance == 2)  # the right foot's third landing is not trusted
            tracks[side].append(FootTrack(np.array([1.3 * stance, 0.0, 0.0]), fixed, trusted, 0, fixed))
    builder = GaitReportBuilder(CFG)
    _feed(builder, [left, right], t, tracks)
    d = builder.report().as_dict()
    assert d["left"]["stride_length_m"]["mean"] == pytest.approx(1.3) and d["left"]["stride_length_m"]["n"] == 3
    assert d["left"]["speed_m_s"]["mean"] == pytest.approx(1.3)
    # right strides 0.71-1.71 (landings 0.81, 1.81), 1.71-2.71 (its second landing, 2.81, untrusted: none),
    # 2.71-3.71 (3.81 trusted: the track from 2.81 whole)
    assert d["right"]["strides"] == 3 and d["right"]["stride_length_m"]["n"] == 2


def test_symmetry_index_by_hand() -> None:
    assert symmetry_index_pct(1.1, 0.9) == pytest.approx(20.0)
    assert symmetry_index_pct(None, 1.0) is None and symmetry_index_pct(0.0, 0.0) is None


def _real_walk(path: Path) -> tuple[list, GaitReportBuilder]:
    """The runtime's chain (orientation -> odometry -> gait report) over a real export's samples."""
    cfg = EdgeConfig()
    orientation, odometry, builder = OrientationFilter(cfg.orientation), FootOdometry(cfg.odometry), GaitReportBuilder(cfg.gait)
    events = []
    for frame in read_moticon_export(path).frames:
        for sample in frame.samples():
            if sample.is_plausible():
                state = orientation.update(sample)
                event = builder.update(state, odometry.update(state))
                if event is not None:
                    events.append(event)
    return events, builder


def test_real_walks_heel_strikes_and_toe_offs_match_the_moticon_gait_reports(moticon_exports: list[Path]) -> None:
    """Each of the OpenGo software's own step events (its Gait Report: 11/15 left, 21/25 right heel strike /
    toe-off) has ours within 20 ms (measured: heel strikes 0-10 ms, toe-offs -10..+20 ms, median 0), and the
    strides between its events read their stride and stance times within 20 ms (measured in the README)."""
    n_events = n_strides = 0
    for path in moticon_exports:
        export = read_moticon_export(path)
        events, builder = _real_walk(path)
        strides = builder.report().strides
        for side, hs_code, to_code in ((0, 11, 15), (1, 21, 25)):
            for kind, code in ((GaitEventKind.HEEL_STRIKE, hs_code), (GaitEventKind.TOE_OFF, to_code)):
                ours = np.array([e.t_s for e in events if e.side == side and e.kind is kind])
                for ref in (e.t_s for e in export.step_events if e.code == code):
                    assert np.min(np.abs(ours - ref)) <= 0.0201, f"{path.name}: {kind.value} at {ref} s"
                    n_events += 1
            hs = sorted(e.t_s for e in export.step_events if e.code == hs_code)
            to = sorted(e.t_s for e in export.step_events if e.code == to_code)
            for a, b in itertools.pairwise(hs):
                offs = [x for x in to if a < x < b]
                if b - a > 2 * CFG.max_step_s or len(offs) != 1:
                    continue
                mine = [s for s in strides if s.side == side and abs(s.heel_strike_s - a) <= 0.02]
                assert len(mine) == 1, f"{path.name}: the stride from {a} s"
                assert mine[0].time_s == pytest.approx(b - a, abs=0.02)
                assert mine[0].stance_s == pytest.approx(offs[0] - a, abs=0.03)
                n_strides += 1
        d = builder.report().as_dict()
        for foot in ("left", "right"):
            assert 55.0 < d[foot]["stance_pct"]["mean"] < 70.0  # walking: ~60 % stance (Perry 1992)
            assert 10.0 < d[foot]["double_support_pct"]["mean"] < 35.0
            assert 0.8 < d[foot]["stride_length_m"]["mean"] < 2.0 and d[foot]["stride_length_m"]["n"] >= 4
    assert n_events == 84 and n_strides >= 30  # every event of the three files was checked


def test_physionet_two_minute_control_walks_read_healthy_gait(shared_dir: Path) -> None:
    """PhysioNet gaitpdb's 8 healthy-control walks (2 min of overground walking with turns, 8 force sensors per
    foot summed, 100 Hz) through the report: healthy-gait values (stance ~60 %, double support ~20 %, Perry
    1992; measured 60-65 % and 19-30 %), both feet's strikes counted alike, and the turns' long strides out of
    the steady summary (all strides' CV 4-22 %, steady 2.8-5.0 %)."""
    paths = sorted((shared_dir / "data" / "insole" / "physionet_gaitpdb").glob("GaCo*.txt"))
    if not paths:
        pytest.skip(f"no PhysioNet gaitpdb walks under {shared_dir}")
    for path in paths:
        data = np.loadtxt(path)  # time s, 8 + 8 sensors N, left total N, right total N
        builder = GaitReportBuilder(CFG)
        for row in data:
            for side in (0, 1):
                builder.update(_state(side, float(row[0]), float(row[17 + side])))
        report = builder.report()
        d = report.as_dict()
        assert abs(report.heel_strikes[0] - report.heel_strikes[1]) <= 4, path.name
        assert 90.0 < d["cadence_spm"] < 120.0, path.name
        for foot in ("left", "right"):
            f = d[foot]
            assert f["strides"] >= 85 and f["steady_strides"] >= 0.9 * f["strides"], path.name
            assert 58.0 < f["stance_pct"]["mean"] < 67.0 and 17.0 < f["double_support_pct"]["mean"] < 32.0, path.name
            assert f["stride_time_cv_pct"] < 6.0, path.name
        every = np.array([s.time_s for s in report.strides])
        assert every.std() / every.mean() * 100.0 > d["left"]["stride_time_cv_pct"]  # the turns are left out


def test_edge_run_summary_carries_the_gait_report() -> None:
    """The bundled synthetic walk through edge-run (no pose): its summary's "gait" is plain JSON and a walk."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "edge.run", "--no-pose", "--speed", "0", "--quiet"],
                          capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    gait = json.loads(proc.stdout.strip().splitlines()[-1], parse_constant=lambda c: pytest.fail(c))["gait"]
    assert gait["strides"] >= 10 and 70.0 < gait["cadence_spm"] < 130.0
    assert not math.isnan(gait["left"]["stance_pct"]["mean"])


_BLOCKS = st.lists(st.tuples(st.integers(1, 80), st.floats(-100.0, 2000.0) | st.just(math.nan),
                             st.sampled_from([0.01] * 8 + [0.0, -0.02, 0.3, -2.0])), min_size=1, max_size=30)  # fmt: skip


_WALK = [(40, 0.0, 0.01), (60, 700.0, 0.01)] * 5  # 5 heel strikes ~1 s apart: 4 strides per foot


@settings(max_examples=80, deadline=None)
@given(_BLOCKS, _BLOCKS)
@example(_WALK, _WALK)
def test_any_sample_sequence_gives_consistent_strides_and_never_raises(left: list, right: list) -> None:
    """Per foot, blocks of n samples at one force (NaN too), each block starting after a time step that may go
    back, repeat, skip or reset the clock: no exception, JSON-ready, and every stride ordered: heel strike <
    toe-off < next heel strike, within the stride bounds, double support within the stance."""
    builder = GaitReportBuilder(CFG)
    feet: list[list[tuple[float, float]]] = [[], []]
    for side, blocks in ((0, left), (1, right)):
        t = 0.0
        for n, force, jump in blocks:
            t += jump
            for _ in range(n):
                t += 0.01
                feet[side].append((t, force))
    for k in range(max(len(feet[0]), len(feet[1]))):  # interleaved as a source reads, each foot in its order
        for side in (0, 1):
            if k < len(feet[side]):
                builder.update(_state(side, *feet[side][k]))
    report = builder.report()
    if left == right == _WALK:
        assert len(report.strides) == 2 * 4
    json.dumps(report.as_dict(), allow_nan=False)
    for s in report.strides:
        assert s.heel_strike_s < s.toe_off_s < s.next_heel_strike_s
        assert CFG.min_stride_s <= s.time_s <= 2 * CFG.max_step_s
        assert math.isnan(s.double_support_s) or 0.0 <= s.double_support_s <= s.stance_s + 1e-9


def test_a_clock_reset_forgets_the_old_time_base_so_no_old_contact_or_toe_off_counts_in_the_new_one() -> None:
    """Walking 0-3 s, then the device clock restarts at 0 (a bridge reboot) on both feet: the new base's strides
    read as the first base's did (double support 20 %, every stride kept), not with the old base's contacts
    and toe-offs at the same device times counted again (40 % double support) or splitting strides."""
    t = np.arange(0, 3.0, 1 / RATE_HZ)
    left, right = _force(t, 1.0, 0.6, 0.205), _force(t, 1.0, 0.6, 0.705)
    builder = GaitReportBuilder(CFG)
    _feed(builder, [left, right], t)
    shifted = np.arange(0, 3.0, 1 / RATE_HZ)  # the new base: heel strikes 0.5 s later than the old ones' times
    _feed(builder, [_force(shifted, 1.0, 0.6, 0.705), _force(shifted, 1.0, 0.6, 0.205)], shifted)
    strides = builder.report().strides
    assert len(strides) == 2 * 2 + 2 * 2  # per base and foot: strikes 3 (and 2 / 3 in view), strides 2
    for s in strides:
        assert s.time_s == pytest.approx(1.0) and s.stance_s == pytest.approx(0.6)
        assert math.isnan(s.double_support_s) or s.double_support_s == pytest.approx(0.2)
