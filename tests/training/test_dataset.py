"""s2m-dataset: synthetic exports through the runtime pipeline; subject splits; npz format."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from s2m.dataset import TEST_SUBJECTS, VAL_SUBJECTS, build_dataset, plan_takes, split_of
from s2m.odometry_eval import evaluate_split

from edge.config import OdometryConfig


def test_split_of_names_each_subject_once() -> None:
    assert not TEST_SUBJECTS & VAL_SUBJECTS
    assert all(split_of(s) == "test" for s in TEST_SUBJECTS)
    assert all(split_of(s) == "val" for s in VAL_SUBJECTS)
    assert split_of("cmu60_61") == "train"


def test_plan_takes_randomises_mass_size_and_seed_and_skips_non_flat(shared_dir: Path) -> None:
    specs = plan_takes(shared_dir / "data" / "mocap", seed=0, mirror_takes=True)
    assert all(s.entry.non_flat_reason is None for s in specs)
    masses = np.array([s.mass_kg for s in specs])
    assert 50 <= masses.min() and masses.max() <= 100 and masses.std() > 5
    assert {s.insole_size_offset for s in specs} == {-1, 0, 1}
    assert len({s.seed for s in specs}) == len(specs)
    assert sum(s.mirrored for s in specs) * 2 == len(specs)


def test_build_dataset_small_no_subject_leak_and_format(shared_dir: Path, tmp_path: Path) -> None:
    mocap = shared_dir / "data" / "mocap"
    specs = plan_takes(mocap, 0, False)
    # A few takes from train, val and test subjects (the slowest part of the suite is synthesis, keep it small).
    sliding = [s for s in specs if s.path.endswith("walking_50.bvh")]  # its planted feet slide (mocap defect)
    summary = build_dataset(mocap, tmp_path, seed=0, workers=1, mirror_takes=False, limit=None,
                            only=_pick(specs) + sliding)  # fmt: skip
    assert len(sliding) == 1 and summary["left_out"] == [
        "train__walking_extra__walking_50: planted foot slides: skate ratio 0.74 > 0.3"
    ]
    subjects = summary["subjects"]
    stored = {split: set(np.load(tmp_path / f"{split}.npz")["take_subject"].tolist()) for split in subjects}
    assert set(stored) == {"train", "val", "test"} and all(stored.values())
    for split, subs in stored.items():  # what the files hold, not what the summary says
        assert {split_of(s) for s in subs} == {split}, f"{split}.npz holds takes of {sorted(subs)}"
        assert subs == set(subjects[split])
    assert not (stored["train"] | stored["val"]) & TEST_SUBJECTS and stored["test"] <= TEST_SUBJECTS
    for split in subjects:
        d = np.load(tmp_path / f"{split}.npz")
        f = d["insole"].shape[0]
        assert d["insole"].shape == (f, 50) and d["joints"].shape == (f, 22, 3) and d["root_disp"].shape == (f, 3)
        assert np.allclose(d["joints"][:, 0], 0.0)  # root-relative
        assert d["take_start"][0] == 0 and np.all(np.diff(d["take_start"]) > 0)
        assert np.isfinite(d["insole"]).all() and not any("walking_50" in n for n in d["take_name"])
        # Z is up in the runtime world: the head is above the hips, the toes below.
        assert np.median(d["joints"][:, 13, 2]) > 0.4 and np.median(d["joints"][:, 4, 2]) < -0.7
        # Forces in N: in stance a foot carries a good part of the body weight.
        assert d["insole"][:, 22].max() > 300
        # The stored foot odometry measures the walk's strides against the mocap (s2m-odometry-eval).
        walk = evaluate_split(tmp_path / f"{split}.npz", OdometryConfig().imu_ankle_to_toe)["walk"]
        assert walk["strides"] >= 2 and walk["median_abs_err_pct"] < 5.0 and walk["covered_pct"] > 30.0


def _pick(specs: list) -> list:
    chosen, per_split = [], {"train": 0, "val": 0, "test": 0}
    for s in specs:
        split = split_of(s.entry.subject_id)
        if "walk" in s.entry.category and per_split[split] < 1:
            chosen.append(s)
            per_split[split] += 1
    if len(chosen) < 3:
        pytest.skip("shared mocap lacks walk takes for every split")
    return chosen


def test_runtime_frames_start_from_the_true_orientation_of_a_mid_stride_clip(shared_dir: Path, tmp_path: Path) -> None:
    """A 3.5 s CMU walk cut mid-stride: started from its first sample's gravity, the AHRS fused the stride's
    acceleration as gravity and stayed 12 deg off for the whole clip (synth_v5); started from the truth it
    tracks the tilt as the Pi's filter does after standing up."""
    from s2m.dataset import _MOCAP_TO_WORLD, runtime_frames
    from s2m.mocap import load_clip, read_manifest
    from s2m.synth import SynthConfig, synthesize, write_recording

    from edge.config import EdgeConfig
    from edge.rotations import matrix_from_quat
    from edge.window import SL_QUAT

    mocap = shared_dir / "data" / "mocap"
    rel = next((r for r in read_manifest(mocap) if r.endswith("walking_extra__walking_36.bvh")), None)
    if rel is None:
        pytest.skip("shared mocap lacks train__walking_extra__walking_36")
    rec = synthesize(load_clip(mocap / rel, read_manifest(mocap)[rel]), SynthConfig(seed=3))
    export = tmp_path / "walk.txt"
    write_recording(rec, export, seed=3)
    to_world = np.eye(3)[_MOCAP_TO_WORLD]

    def median_tilt_error_deg(start: bool) -> float:
        args = (rec.imu_quat_wxyz, rec.rate_hz) if start else ()
        t_s, feet, stale = runtime_frames(export, EdgeConfig(), *args)
        idx = np.clip(np.round(t_s * rec.rate_hz).astype(int), 0, rec.t_s.shape[0] - 1)
        errs = []
        for k in (0, 1):
            up_est = matrix_from_quat(feet[:, k, SL_QUAT])[:, 2, :]  # world Z in the IMU frame
            up_true = (to_world @ matrix_from_quat(rec.imu_quat_wxyz[k, idx]))[:, 2, :]
            cos = np.clip(np.sum(up_est * up_true, axis=1), -1.0, 1.0)
            errs.append(np.degrees(np.arccos(cos))[~stale[:, k]])
        return float(np.median(np.concatenate(errs)))

    # 2.86 deg with session 25's synthesis, 3.21 with session 26's load sharing (its forces, and with them the
    # heel-strike impacts and stances, moved; 7 other walks read the same to 0.01 deg), 3.45 before and 3.14 after
    # session 33's derivative window 7 -> 3. The first-sample start read 14.0 deg before that change and 7.9 after
    # it (the AHRS gets back more of the way on the sharper accelerations; why was not looked into): the gap stays
    assert median_tilt_error_deg(start=True) < 3.5
    assert median_tilt_error_deg(start=False) > 6.0


def test_heading_offset_counts_the_loaded_frames_only() -> None:
    """A swinging foot's IMU heading parts from its ankle-to-toe heading; only the loaded frames set the turn."""
    from s2m.dataset import heading_offset_rad

    from edge.skeleton import JOINT_INDEX
    from edge.window import FOOT_VECTOR_SIZE, IX_FORCE, SL_QUAT

    frames = 40
    pos = np.zeros((frames, 22, 3))
    for side in ("Left", "Right"):
        pos[:, JOINT_INDEX[f"{side}ToeBase"], 0] = 0.15  # both feet point along +X
    feet = np.zeros((frames, 2, FOOT_VECTOR_SIZE))
    loaded = np.arange(frames) < 25
    yaw = np.where(loaded, np.radians(4.0), np.radians(70.0))[:, None].repeat(2, axis=1)
    feet[:, :, SL_QUAT.start], feet[:, :, SL_QUAT.stop - 1] = np.cos(yaw / 2), np.sin(yaw / 2)
    feet[:, :, IX_FORCE] = np.where(loaded, 600.0, 0.0)[:, None]
    assert math.degrees(heading_offset_rad(pos, feet)) == pytest.approx(4.0, abs=1e-6)
    feet[:, :, IX_FORCE] = 0.0  # never loaded: every frame counts
    assert math.degrees(heading_offset_rad(pos, feet)) == pytest.approx(math.degrees(math.atan2(
        25 * math.sin(math.radians(4)) + 15 * math.sin(math.radians(70)),
        25 * math.cos(math.radians(4)) + 15 * math.cos(math.radians(70)))), abs=1e-6)


def _synthetic_walk_36(shared_dir: Path, tmp_path: Path) -> tuple:
    """(clip, SynthRecording, export path) of the shared CMU walk walking_36, synthesised with seed 3."""
    from s2m.mocap import load_clip, read_manifest
    from s2m.synth import SynthConfig, synthesize, write_recording

    mocap = shared_dir / "data" / "mocap"
    rel = next((r for r in read_manifest(mocap) if r.endswith("walking_extra__walking_36.bvh")), None)
    if rel is None:
        pytest.skip("shared mocap lacks train__walking_extra__walking_36")
    clip = load_clip(mocap / rel, read_manifest(mocap)[rel])
    rec = synthesize(clip, SynthConfig(seed=3))
    export = tmp_path / "walk.txt"
    write_recording(rec, export, seed=3)
    return clip, rec, export


def test_align_take_keeps_the_mocap_frame_when_the_ahrs_started_from_the_truth(shared_dir: Path, tmp_path: Path) -> None:
    """The AHRS starts from the true orientation, so its world is the mocap's: the joints are the mocap's, not
    turned, and the loaded feet's runtime headings agree with the mocap's (a turn by the old all-frames offset
    was up to several degrees off it)."""
    from s2m.dataset import _MOCAP_TO_WORLD, align_take, heading_offset_rad, runtime_frames

    from edge.config import EdgeConfig

    clip, rec, export = _synthetic_walk_36(shared_dir, tmp_path)
    t_s, feet, stale = runtime_frames(export, EdgeConfig(), rec.imu_quat_wxyz, rec.rate_hz)
    take = align_take(clip, t_s, feet, stale, ahrs_from_truth=True)
    assert take is not None
    both = ~stale.any(axis=1)
    first, last = int(np.argmax(both)), len(both) - int(np.argmax(both[::-1]))
    src_t = np.arange(clip.num_frames) / clip.fps
    t_clip = np.clip(t_s[first:last], 0.0, src_t[-1])
    flat = clip.positions_m.reshape(clip.num_frames, -1)
    pos = np.stack([np.interp(t_clip, src_t, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    pos = pos.reshape(-1, 22, 3)[:, :, _MOCAP_TO_WORLD]
    np.testing.assert_allclose(take.joints, pos - pos[:, :1], atol=1e-5)
    assert abs(math.degrees(heading_offset_rad(pos, feet[first:last]))) < 2.0
    turned = align_take(clip, t_s, feet, stale)  # the gravity-start path turns by the loaded-frames offset
    assert turned is not None and not np.allclose(turned.joints, take.joints, atol=1e-5)


def test_runtime_frames_start_with_the_learned_gyro_bias(shared_dir: Path, tmp_path: Path) -> None:
    """Started with the bias a standing filter would hold, a mid-walk clip's loaded feet keep their heading;
    started without it (synth_v9), each swing integrated the synthetic 1.5 deg/s per-axis bias."""
    from s2m.dataset import _MOCAP_TO_WORLD, runtime_frames

    from edge.config import EdgeConfig
    from edge.model_frame import foot_heading_rad
    from edge.skeleton import JOINT_INDEX
    from edge.window import IX_FORCE, SL_QUAT

    clip, rec, export = _synthetic_walk_36(shared_dir, tmp_path)
    assert rec.gyro_bias_dps.shape == rec.gyro_dps.shape and np.abs(rec.gyro_bias_dps).max() > 0.1
    src_t = np.arange(clip.num_frames) / clip.fps

    def heading_drift_deg(bias: bool) -> float:
        """Summed over the feet: |change of a loaded foot's median heading error (runtime - mocap) from the
        clip's first third to its last| (medians: at heel strike and push-off the two headings part)."""
        args = (rec.imu_quat_wxyz, rec.rate_hz) + ((rec.gyro_bias_dps,) if bias else ())
        t_s, feet, stale = runtime_frames(export, EdgeConfig(), *args)
        pos = np.stack([np.interp(np.clip(t_s, 0, src_t[-1]), src_t, clip.positions_m[:, j, k])
                        for j in range(22) for k in range(3)], axis=1).reshape(-1, 22, 3)[:, :, _MOCAP_TO_WORLD]  # fmt: skip
        drift, third = 0.0, len(t_s) // 3
        for f, side in enumerate(("Left", "Right")):
            v = pos[:, JOINT_INDEX[f"{side}ToeBase"], :2] - pos[:, JOINT_INDEX[f"{side}Foot"], :2]
            err = np.degrees(np.angle(np.exp(1j * (foot_heading_rad(feet[:, f, SL_QUAT]) - np.arctan2(v[:, 1], v[:, 0])))))
            loaded = (feet[:, f, IX_FORCE] > 30.0) & ~stale[:, f]
            early, late = err[:third][loaded[:third]], err[-third:][loaded[-third:]]
            drift += abs(float(np.median(late) - np.median(early)))
        return drift

    with_bias, without = heading_drift_deg(True), heading_drift_deg(False)
    assert with_bias < 0.6 * without, (with_bias, without)


def test_align_take_first_frame_gets_the_step_the_mocap_has_before_it() -> None:
    """A take starts where both insoles are on (one starts up to 0.6 s late, and the export's first ticks are
    trimmed), so the mocap holds the frame before its first tick: root_disp[0] is that real step, not 0 (a 0
    there is a target the displacement loss scores: 90 % of the short run windows start at a take's frame 0).
    """
    from s2m.dataset import align_take
    from s2m.motion import MotionClip

    from edge.window import FOOT_VECTOR_SIZE, SL_QUAT

    fps, speed = 30.0, 1.5  # m/s along mocap +Z (runtime +X)
    pos = np.zeros((60, 22, 3), np.float32)
    pos[:, :, 1] = 0.9
    pos[:, :, 2] = (speed * np.arange(60) / fps)[:, None]
    clip = MotionClip("c", "s", "run", fps, pos)
    t_s = np.arange(50) / fps
    feet = np.zeros((50, 2, FOOT_VECTOR_SIZE), np.float32)
    feet[:, :, SL_QUAT.start] = 1.0
    stale = np.zeros((50, 2), bool)
    stale[:6, 0] = True  # the left insole starts late: the take begins at tick 6
    for truth in (True, False):
        take = align_take(clip, t_s, feet, stale, ahrs_from_truth=truth)
        assert take is not None and len(take.root_disp) == 44
        np.testing.assert_allclose(take.root_disp[:, 0], speed / fps, atol=1e-6)  # row 0 too
    stale[:6, 0] = False  # from the clip's very first frame: no step before it
    take = align_take(clip, t_s, feet, stale, ahrs_from_truth=True)
    assert take is not None and take.root_disp[0].tolist() == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(take.root_disp[1:, 0], speed / fps, atol=1e-6)
