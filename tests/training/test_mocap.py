"""Mocap → canonical skeleton: mapping, units, rest frames, floor, resampling; all shared takes."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from s2m.bvh import BvhSkeleton, read_bvh
from s2m.mocap import (
    MAX_REST_BLEND_FRAMES,
    SKATE_RATIO_MAX,
    TOES,
    ManifestEntry,
    bone_lengths,
    canonical_spec,
    fit_floor,
    foot_progression_deg,
    foot_skate_ratio,
    level_floor,
    load_all,
    load_clip,
    read_manifest,
    resample_positions,
    restore_thorax,
    stance_contact_heights,
    stance_mask,
    units_to_metres,
)
from s2m.motion import MotionClip

from edge.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS


def _entry(subject: str = "CMU 35", notes: str = "", category: str = "walk") -> ManifestEntry:
    return ManifestEntry("x/35_01.bvh", subject, category, 120.0, "cm", notes)


@pytest.mark.parametrize(
    "subject,expected",
    [
        ("CMU 35", "cmu35"),
        ("CMU 7 (inferred)", "cmu07_08"),
        ("CMU 8", "cmu07_08"),
        ("CMU 60 or 61 (salsa couple; files NN and NN+15 are the two partners of the same take)", "cmu60_61"),
        ("CMU 94 (Indian dance; trial id = file number, inferred)", "cmu94"),
        ("CMU, subject not recorded (Li et al. split: train)", "li2018"),
        ("HDM05 actor dg", "hdm05_dg"),
    ],
)
def test_manifest_entry_subject_id_split_safe(subject: str, expected: str) -> None:
    assert _entry(subject).subject_id == expected


def test_manifest_entry_rest_frames_and_flatness_from_notes() -> None:
    assert (
        _entry(
            notes="... fps 120 inferred from gait cadence; frame 0 is a rest pose; ..."
        ).leading_rest_frames
        == 1
    )
    assert _entry(notes="Frame Time header changed ...; frame 0 is a T-pose").leading_rest_frames == 1
    assert _entry(notes="T-pose frame dropped").leading_rest_frames == 0
    assert _entry(category="stairs (climb 3 steps, NON-FLAT)").non_flat_reason is not None
    assert _entry().non_flat_reason is None


def test_units_to_metres_known_and_unknown() -> None:
    assert units_to_metres("cm (ASF units x 5.6444)") == 0.01 and units_to_metres("m") == 1.0
    with pytest.raises(ValueError, match="unknown units 'furlong'"):
        units_to_metres("furlong")


def test_canonical_spec_unknown_naming_raises() -> None:
    skel = BvhSkeleton(("a", "b"), (-1, 0), np.zeros((2, 3)), (("Xrotation",), ("Xrotation",)))
    with pytest.raises(ValueError, match="unknown BVH naming"):
        canonical_spec(skel, "odd.bvh")


def test_restore_thorax_gives_a_collapsed_cmu_skeleton_its_thorax_bone(shared_dir: Path) -> None:
    """Subject 35 in both conversions: cgspeed dropped the thorax bone (neck and clavicles at offset 0)."""
    root = shared_dir / "data" / "mocap"
    asf = read_bvh(root / "cmu_asfamc_ethanngam/35_01.bvh").skeleton
    assert restore_thorax(asf) is asf  # nothing to restore
    cg = read_bvh(root / "cmu_bvh_fvc/35_02.bvh").skeleton
    with pytest.raises(ValueError, match="35_02.bvh: no thorax bone.*restore_thorax first"):
        canonical_spec(cg, "35_02.bvh")
    fixed = restore_thorax(cg)
    thorax = cg.index("Spine1")
    for kid in ("Neck", "LeftShoulder", "RightShoulder"):
        assert np.linalg.norm(cg.offsets[cg.index(kid)]) == 0.0
        np.testing.assert_array_equal(fixed.offsets[cg.index(kid)], cg.offsets[thorax])
    same = [j for j in range(cg.num_joints) if cg.names[j] not in ("Neck", "LeftShoulder", "RightShoulder")]
    np.testing.assert_array_equal(fixed.offsets[same], cg.offsets[same])
    # the ASF thorax bone it stands in for: 11.6 cm, 0.15 cm longer than the upperback bone and 3 deg off it
    lowerneck = asf.offsets[asf.index("lowerneck")]
    assert abs(np.linalg.norm(fixed.offsets[cg.index("Neck")]) - np.linalg.norm(lowerneck)) < 0.2


def _tilted_walk(slope_x: float, slope_z: float, offset: float) -> np.ndarray:
    """(T, 22, 3) toy walk: toes step on a tilted plane, other joints 1 m above."""
    t = np.arange(1200) / 120.0
    pos = np.zeros((len(t), 22, 3))
    pos[:, :, 2] = (t * 1.2)[:, None]
    for f, toe in enumerate((JOINT_INDEX["LeftToeBase"], JOINT_INDEX["RightToeBase"])):
        phase = np.floor(t * 1.8 + 0.5 * f)  # a planted toe keeps its place until the next step
        z = (phase / 1.8) * 1.2 + 0.4
        lift = 0.08 * np.clip(np.sin(np.pi * (t * 1.8 + 0.5 * f - phase) * 2), 0, None) ** 2
        pos[:, toe] = np.column_stack([np.full_like(t, 0.1 - 0.2 * f), lift, z])
    pos[..., 1] += slope_x * pos[..., 0] + slope_z * pos[..., 2] + offset
    return pos


@pytest.mark.parametrize("toe_out_deg", [-5.0, 0.0, 7.0])
def test_foot_progression_angle_of_a_toy_walk(toe_out_deg: float) -> None:
    """Feet placed at a known toe-out along a straight walk read that angle, + out on both sides."""
    pos = _tilted_walk(0.0, 0.0, 0.0)  # the root travels +Z at 1.2 m/s
    a = np.radians(toe_out_deg)
    for toe, ankle, left in ((JOINT_INDEX["LeftToeBase"], JOINT_INDEX["LeftFoot"], 1.0),
                             (JOINT_INDEX["RightToeBase"], JOINT_INDEX["RightFoot"], -1.0)):  # fmt: skip
        pos[:, ankle] = pos[:, toe] - 0.15 * np.array([left * np.sin(a), 0.0, np.cos(a)])
    got = foot_progression_deg(pos, 120.0)
    assert np.allclose(got, toe_out_deg, atol=0.1), got


def test_fit_floor_recovers_tilt_and_level_floor_removes_it() -> None:
    pos = _tilted_walk(0.0, 0.02, 0.3)  # 2 cm per metre along the walk, like early CMU sessions
    plane = fit_floor(pos, 120.0)
    assert plane[1] == pytest.approx(0.02, abs=2e-3) and plane[2] == pytest.approx(0.3, abs=0.01)
    level = level_floor(pos, plane)
    heights = stance_contact_heights(level, 120.0)
    assert heights.size > 20 and np.abs(heights).max() < 0.005
    np.testing.assert_allclose(np.linalg.norm(np.diff(level, axis=1), axis=-1),
                               np.linalg.norm(np.diff(pos, axis=1), axis=-1), atol=1e-9)  # fmt: skip


def test_foot_skate_ratio_flags_a_stance_foot_that_slides_under_the_body() -> None:
    planted = _tilted_walk(0.0, 0.0, 0.0)  # root at 1.2 m/s, each toe still between steps
    sliding = planted.copy()
    sliding[:, list(TOES), 2] += 0.6 * 1.2 * (np.arange(len(planted)) / 120.0)[:, None]  # feet follow 60 %
    assert foot_skate_ratio(planted, 120.0) < 0.05 < SKATE_RATIO_MAX
    assert foot_skate_ratio(sliding, 120.0) == pytest.approx(0.6, abs=0.03)


def test_resample_positions_keeps_bone_lengths_and_span() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(240) / 120.0
    dirs = np.stack([np.sin(3 * t + k) for k in range(66)], 1).reshape(-1, 22, 3) + rng.normal(
        0, 0.01, (1, 22, 3)
    )
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    pos = np.zeros_like(dirs)
    from edge.skeleton import PARENTS

    for j in range(1, 22):
        pos[:, j] = pos[:, PARENTS[j]] + 0.3 * dirs[:, j]
    out = resample_positions(pos, 120.0, 100.0)
    assert out.shape[0] == 200 and np.ptp(bone_lengths(out), axis=0).max() < 1e-9
    np.testing.assert_allclose(out[[0, -1], 0], pos[[0, -1], 0], atol=1e-9)


# ---- every shared take -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mocap(shared_dir: Path) -> tuple[Path, dict[str, ManifestEntry], list[MotionClip], float]:
    root = shared_dir / "data" / "mocap"
    t0 = time.perf_counter()
    clips = load_all(root)
    return root, read_manifest(root), clips, time.perf_counter() - t0


def test_load_all_every_take_loads_fast(mocap: tuple) -> None:
    _, manifest, clips, seconds = mocap
    assert len(clips) == len(manifest) == 288 and seconds < 90.0
    by_name = {Path(k).stem: v for k, v in manifest.items()}
    for c in clips:
        e = by_name[c.name]
        assert c.positions_m.dtype == np.float32 and np.isfinite(c.positions_m).all(), c.name
        assert c.fps == e.fps and c.subject == e.subject_id and c.category == e.category
        head_above = c.positions_m[:, JOINT_INDEX["Head"], 1].mean() > c.positions_m[:, 0, 1].mean()
        assert head_above, f"{c.name}: Y is not up"


def test_load_all_rest_pose_frame_dropped(mocap: tuple) -> None:
    root, manifest, clips, _ = mocap
    by_name = {c.name: c for c in clips}
    dropped = [rel for rel, e in manifest.items() if e.leading_rest_frames]
    assert len(dropped) == 41 + 35  # Li et al. 2018 and acRNN dance
    for rel in dropped[::9]:
        extra = read_bvh(root / rel).num_frames - 1 - by_name[Path(rel).stem].num_frames
        if rel.startswith("cmu_expmap_li2018/"):  # their first frames move like the rest of the take
            assert extra == 0, rel
        else:  # the dance conversions blend out of the T-pose over 3-4 frames: those go too
            assert 0 <= extra <= MAX_REST_BLEND_FRAMES, rel


def test_the_frames_blending_out_of_a_dropped_t_pose_are_dropped_too(mocap: tuple) -> None:
    """salsa_10 moves from its T-pose into the dance over 4 frames (the fastest root-relative joint at 14.5,
    14.0, 9.4, 3.5 m/s, then 0.4 m/s); they are dropped with it. No rest-pose take starts faster than 6 m/s now
    (a walking foot swings at up to ~4 m/s about the root)."""
    root, manifest, clips, _ = mocap
    by_name = {c.name: c for c in clips}
    assert by_name["salsa_10"].num_frames == read_bvh(root / "cmu_acrnn_dance/salsa_10.bvh").num_frames - 1 - 4
    for rel in (rel for rel, e in manifest.items() if e.leading_rest_frames):
        c = by_name[Path(rel).stem]
        joints = c.positions_m[:6] - c.positions_m[:6, :1]
        assert np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() * c.fps < 6.0, rel


def test_load_all_bone_lengths_constant_per_take(mocap: tuple) -> None:
    spreads = {
        c.name: float(np.ptp(bone_lengths(c.positions_m.astype(np.float64)), axis=0).max()) for c in mocap[2]
    }
    worst = max(spreads, key=spreads.get)
    assert spreads[worst] < 1e-3, f"{worst}: bone length spread {spreads[worst] * 1e3:.3f} mm"


def _bone_m(clip: MotionClip, joint: str) -> float:
    """Mean length (m) of the bone ending at ``joint``."""
    j = JOINT_INDEX[joint]
    pos = clip.positions_m.astype(np.float64)
    return float(np.linalg.norm(pos[:, j] - pos[:, PARENTS[j]], axis=-1).mean())


def test_load_all_every_cmu_convention_has_the_same_trunk(mocap: tuple) -> None:
    """Hips-to-Head length over thigh + shank: 0.63-0.70 in every CMU take, whichever conversion (ASF, cgspeed,
    Li et al., Daz). Before restore_thorax and the Daz neck mapping, cgspeed and Li et al. takes read 0.50-0.55 and
    the Daz dance ~0.72. Subject 35's cgspeed takes now match its ASF ones bone for bone (< 1 cm)."""
    ratios = {}
    for c in mocap[2]:
        if c.subject.startswith("hdm05"):
            continue  # another lab's marker set (0.80)
        trunk = sum(_bone_m(c, n) for n in ("Spine", "Spine1", "Spine3", "Neck", "Head"))
        ratios[c.name] = trunk / (_bone_m(c, "LeftLeg") + _bone_m(c, "LeftFoot"))
    low, high = min(ratios, key=ratios.get), max(ratios, key=ratios.get)
    assert ratios[low] > 0.60 and ratios[high] < 0.71, (low, ratios[low], high, ratios[high])
    s35 = {c.source.split("/")[-2]: c for c in mocap[2] if c.subject == "cmu35"}
    for joint in ("Spine3", "Neck", "Head", "LeftArm"):
        a, b = _bone_m(s35["cmu_asfamc_ethanngam"], joint), _bone_m(s35["cmu_bvh_fvc"], joint)
        assert abs(a - b) < 0.01, (joint, a, b)


def test_load_all_stance_feet_on_floor_flat_takes(mocap: tuple) -> None:
    """Flat-ground takes: each foot's median stance toe-base height is within 2 cm of y = 0 in >= 97 % of
    takes and within 3 cm in all (measured: 3 of 275 between 2 and 3 cm: left/right toe-height asymmetries
    of 4-5 cm in salsa_26, 127_27 and basketball_signal_3, which no common floor can split below 2 cm each);
    >= 88 % of all stance phases lie within 2 cm.

    Excluded (manifest/README, not flat): uneven terrain 03_*, stairs 14_21-23, obstacles 127_33-36,
    dive-rolls 127_23/24 (body on the floor). 27_01 (manifest: "stance-foot heights vary by +/-9 cm") is
    included: levelled, its stance feet are on the floor.
    """
    _, manifest, clips, _ = mocap
    reasons = {Path(k).stem: v.non_flat_reason for k, v in manifest.items()}
    assert len([r for r in reasons.values() if r]) == 13 and reasons["27_01"] is None
    worst: dict[str, float] = {}
    pooled = []
    for c in clips:
        if reasons[c.name]:
            continue
        mask = stance_mask(c.positions_m, c.fps)
        feet = [c.positions_m[mask[:, f], toe, 1] for f, toe in enumerate(TOES)]
        medians = [abs(float(np.median(h))) for h in feet if h.size >= 0.1 * c.fps]
        if medians:  # some fast runs have no toe phase slower than the stance speed
            worst[c.name] = max(medians)
        pooled.append(np.abs(stance_contact_heights(c.positions_m, c.fps)))
    over_2cm = {n: round(v * 100, 1) for n, v in worst.items() if v >= 0.02}
    assert len(worst) > 230 and len(over_2cm) <= 0.03 * len(worst), over_2cm
    assert max(worst.values()) < 0.03, over_2cm
    phases = np.concatenate(pooled)
    assert phases.size > 3000 and np.mean(phases < 0.02) > 0.88


def test_only_three_li2018_walks_slide_their_planted_feet(mocap: tuple) -> None:
    """The realism comparison leaves these out (s2m.realism.walk_clips); every other walk is far below."""
    walks = {c.name: foot_skate_ratio(c.positions_m, c.fps) for c in mocap[2] if c.category == "walk"}
    sliding = {n for n, r in walks.items() if r > SKATE_RATIO_MAX}
    assert sliding == {f"train__walking_extra__walking_{k}" for k in (48, 49, 50)}
    assert len(walks) > 60 and max(r for n, r in walks.items() if n not in sliding) < 0.2


def test_load_clip_tilted_sessions_levelled(mocap: tuple) -> None:
    """Early CMU sessions (floor tilted 1-2 deg per the manifest): the loader removes the tilt."""
    root, manifest, clips, _ = mocap
    by_name = {c.name: c for c in clips}
    tilted = {rel: e for rel, e in manifest.items() if "floor plane tilted" in e.notes}
    assert len(tilted) >= 20
    raw, left = [], []
    for rel, e in tilted.items():
        plane = fit_floor(load_clip(root / rel, e, level=False).positions_m.astype(np.float64), e.fps)
        raw.append(np.hypot(plane[0], plane[1]))
        c = by_name[Path(rel).stem]
        plane = fit_floor(c.positions_m.astype(np.float64), c.fps)
        left.append(np.hypot(plane[0], plane[1]))
        assert abs(plane[2]) < 0.005, f"{c.name}: floor at {plane[2] * 100:.1f} cm"
    assert np.median(raw) > 0.01 and max(left) < 0.005, (np.round(raw, 4), np.round(left, 4))


def test_load_clip_target_fps_resamples(shared_dir: Path) -> None:
    root = shared_dir / "data" / "mocap"
    rel = "cmu_asfamc_ethanngam/35_01.bvh"
    native = load_clip(root / rel, read_manifest(root)[rel])
    clip = load_clip(root / rel, read_manifest(root)[rel], target_fps=100.0)
    assert clip.fps == 100.0 and clip.duration_s == pytest.approx(native.duration_s, abs=0.02)
    assert np.ptp(bone_lengths(clip.positions_m.astype(np.float64)), axis=0).max() < 1e-3
    assert clip.positions_m.shape[1:] == (len(JOINT_NAMES), 3)

