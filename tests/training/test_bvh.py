"""BVH reader/writer and forward kinematics (oracle: SciPy rotations), plus every shared BVH file."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from s2m.bvh import BvhError, clip_to_bvh, format_bvh, forward_kinematics, parse_bvh, read_bvh, write_bvh
from s2m.mocap import load_clip, read_manifest
from scipy.spatial.transform import Rotation

TWO_JOINTS = """HIERARCHY
ROOT hip
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {root}
  JOINT knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 {knee}
    End Site
    {
      OFFSET 0 -45 10
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0083333
1 90 2 10 20 30 -5 15 40
-1 91 3 -30 5 60 70 -10 20
"""


def _two_joint_text(
    root: str = "Zrotation Yrotation Xrotation", knee: str = "Zrotation Xrotation Yrotation"
) -> str:
    return TWO_JOINTS.replace("{root}", root).replace("{knee}", knee)


@pytest.mark.parametrize("root_order,knee_order", [("ZYX", "ZXY"), ("XYZ", "YZX"), ("YXZ", "XZY")])
def test_forward_kinematics_any_euler_order_matches_scipy(root_order: str, knee_order: str) -> None:
    text = _two_joint_text(
        " ".join(f"{a}rotation" for a in root_order), " ".join(f"{a}rotation" for a in knee_order)
    )
    motion = parse_bvh(text, "two.bvh")
    pos = forward_kinematics(motion)
    assert pos.shape == (2, 3, 3) and motion.skeleton.names == ("hip", "knee", "knee/End")
    for t, row in enumerate(motion.values):
        r_root = Rotation.from_euler(root_order, row[3:6], degrees=True)  # upper case = intrinsic = R1·R2·R3
        r_knee = Rotation.from_euler(knee_order, row[6:9], degrees=True)
        knee = row[:3] + r_root.apply([0, -40, 0])
        end = knee + (r_root * r_knee).apply([0, -45, 10])
        np.testing.assert_allclose(pos[t], [row[:3], knee, end], atol=1e-9)


def test_parse_bvh_tabs_and_blank_lines_accepted() -> None:
    text = (
        _two_joint_text().replace("Frames: 2", "Frames:\t2").replace("Frame Time: ", "Frame Time:\t") + "\n\n"
    )
    assert parse_bvh(text).num_frames == 2
    odd = "\ufeff" + _two_joint_text().replace("MOTION\n", "MOTION\n\n").replace("Frame Time:", "Frame\tTime:")
    np.testing.assert_array_equal(parse_bvh(odd).values, parse_bvh(_two_joint_text()).values)  # BOM, tab, blank


@pytest.mark.parametrize(
    "bad,line,what",
    [
        (("OFFSET 0 -40 0", "OFFSET 0 -40"), 9, "expected a number"),
        (
            ("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Qrotation Yrotation"),
            9,
            "unknown channel",
        ),
        (("-1 91 3 -30 5 60 70 -10 20", "-1 91 3 -30 5 60 70 -10"), 20, "expected 9 channel values, got 8"),
        (("-1 91 3 -30 5 60 70 -10 20", "-1 91 3 -30 5 60 70 -10 abc"), 20, "expected 9 numbers"),
        (("Frames: 2", "Frames: 3"), 17, "header says 3 frames, file has 2"),
        # one value short here and one too many on the next row: the same total, every channel shifted
        (("1 90 2 10 20 30 -5 15 40\n-1 91 3 -30 5 60 70 -10 20", "1 90 2 10 20 30 -5 15\n-1 91 3 -30 5 60 70 -10 20 40"),
         19, "expected 9 channel values, got 8"),
        (("-1 91 3 -30 5 60 70 -10 20", "-1 91 3 -30 5 nan 70 -10 20"), 20, "expected 9 numbers, all finite"),
        (("Frame Time: 0.0083333", "Frame Time: nan"), 18, "expected Frames >= 0 and Frame Time > 0"),
        (("End Site", "End Sight"), 10, "expected 'Site'"),
    ],
)
def test_parse_bvh_malformed_raises_with_line(bad: tuple[str, str], line: int, what: str) -> None:
    with pytest.raises(BvhError, match=what) as info:
        parse_bvh(_two_joint_text().replace(*bad), "bad.bvh")
    assert info.value.line == line and str(info.value).startswith(f"bad.bvh:{line}:")


def test_parse_bvh_truncated_hierarchy_raises() -> None:
    with pytest.raises(BvhError, match="MOTION"):
        parse_bvh("HIERARCHY\nROOT hip\n{\n  OFFSET 0 0 0\n", "cut.bvh")


def test_write_bvh_roundtrip_same_values(tmp_path: Path) -> None:
    motion = parse_bvh(_two_joint_text(), "two.bvh")
    write_bvh(motion, tmp_path / "out.bvh")
    again = read_bvh(tmp_path / "out.bvh")
    assert (
        again.skeleton.names == motion.skeleton.names and again.skeleton.channels == motion.skeleton.channels
    )
    np.testing.assert_allclose(again.values, motion.values, atol=1e-6)
    np.testing.assert_allclose(forward_kinematics(again), forward_kinematics(motion), atol=1e-5)
    assert format_bvh(again) == format_bvh(motion)


def test_every_shared_bvh_parses_and_fk_is_finite(shared_dir: Path) -> None:
    mocap = shared_dir / "data" / "mocap"
    files = sorted(mocap.glob("*/*.bvh"))
    assert len(files) == len(read_manifest(mocap)) == 288
    t0 = time.perf_counter()
    for f in files:
        motion = read_bvh(f)
        pos = forward_kinematics(motion)
        assert pos.shape == (motion.num_frames, motion.skeleton.num_joints, 3) and np.isfinite(pos).all(), f
    assert time.perf_counter() - t0 < 60.0


def test_clip_to_bvh_reloads_same_positions_every_variant(shared_dir: Path, tmp_path: Path) -> None:
    """One take per folder (every variant): canonical BVH → read → FK within 1 mm (measured ~3 µm)."""
    mocap = shared_dir / "data" / "mocap"
    manifest = read_manifest(mocap)
    firsts = {rel.split("/")[0]: rel for rel in sorted(manifest, reverse=True)}
    worst = 0.0
    for rel in sorted(firsts.values()):
        clip = load_clip(mocap / rel, manifest[rel])
        write_bvh(clip_to_bvh(clip), tmp_path / "canon.bvh")
        back = load_clip(tmp_path / "canon.bvh", level=False)
        assert back.num_frames == clip.num_frames and back.fps == pytest.approx(clip.fps, rel=1e-6)
        worst = max(worst, float(np.linalg.norm(back.positions_m - clip.positions_m, axis=-1).max()))
    assert worst < 1e-3, f"roundtrip error {worst * 1e3:.3f} mm"


@pytest.mark.parametrize(
    "frame_time,fps",
    [("0.008333", 120.0), ("0.0083333", 120.0), ("0.00833330", 120.0), ("0.01666667", 60.0), ("0.0333", 30.0),
     ("8.333e-3", 120.0), ("0.0101010", 99.0), ("0.04", 25.0), ("0.03", 100 / 3)],
)  # fmt: skip
def test_frame_time_rounded_in_the_file_reads_as_the_integer_rate(frame_time: str, fps: float) -> None:
    """'Frame Time: 0.008333' is 1/120 s printed to 6 decimals: 120 Hz, not 120.0048 (which, floored, lost the
    last frame of a resampled clip). A time that no integer rate rounds to is kept (29.97 Hz)."""
    assert parse_bvh(_two_joint_text().replace("0.0083333", frame_time)).fps == fps
    ntsc = parse_bvh(_two_joint_text().replace("0.0083333", "0.03336670"))
    assert ntsc.fps == pytest.approx(29.97, abs=1e-3)


def test_canonical_bvh_reloads_at_the_clip_rate_and_resamples_to_its_last_frame(tmp_path: Path) -> None:
    """A BVH written back from the canonical skeleton reloads at exactly the clip's fps; resampled to 30 Hz, a
    1 s take at 120 Hz (121 frames) keeps its last frame (it read 120.00005 Hz and gave 30 frames)."""
    from tests.training.synth_clips import accelerating_clip

    clip = accelerating_clip(0.5, seconds=121 / 120.0)
    assert clip.num_frames == 121
    write_bvh(clip_to_bvh(clip), tmp_path / "canon.bvh")
    assert load_clip(tmp_path / "canon.bvh", level=False).fps == 120.0
    back = load_clip(tmp_path / "canon.bvh", level=False, target_fps=30.0)
    assert back.num_frames == 31
    np.testing.assert_allclose(back.positions_m[-1], clip.positions_m[-1], atol=1e-5)
