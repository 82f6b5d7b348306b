"""s2m-underpressure: layout discovery, sync csv, MVNX and BVH mocap, sync offset, subject split, errors.

Every take is built in tmp_path in the documented formats: a Moticon export written by s2m.synth from a short
shared walk, a sync csv, a canonical BVH written by s2m.bvh and a tiny Xsens MVNX written here.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from s2m.bvh import BvhSkeleton, clip_to_bvh, write_bvh
from s2m.mocap import canonical_spec, load_clip, read_manifest
from s2m.motion import MotionClip
from s2m.mvnx import MvnxError, read_mvnx
from s2m.synth import SynthConfig, synthesize, write_recording
from s2m.underpressure import (
    TakeFiles,
    UnderPressureError,
    UnderPressureLayout,
    build_take,
    build_underpressure,
    discover_takes,
    main,
    read_sync,
)

from edge.config import EdgeConfig
from edge.skeleton import JOINT_INDEX

FPS = 60.0  # mocap rate of the test takes; 100 Hz insole rows and 60 Hz frames coincide every 50 ms
PAD = 30  # mocap frames (0.5 s) recorded before the insoles' first synced row in the shifted takes
_XSENS = (
    "Pelvis",
    "L5",
    "L3",
    "T12",
    "T8",
    "Neck",
    "Head",
    "RightShoulder",
    "RightUpperArm",
    "RightForeArm",
    "RightHand",
    "LeftShoulder",
    "LeftUpperArm",
    "LeftForeArm",
    "LeftHand",
    "RightUpperLeg",
    "RightLowerLeg",
    "RightFoot",
    "RightToe",
    "LeftUpperLeg",
    "LeftLowerLeg",
    "LeftFoot",
    "LeftToe",
)
_FROM_CANONICAL = {
    "Pelvis": "Hips",
    "L5": "Spine",
    "L3": "Spine1",
    "T8": "Spine3",
    "Neck": "Neck",
    "Head": "Head",
}
for _side in ("Left", "Right"):
    for _x, _c in (
        ("Shoulder", "Shoulder"),
        ("UpperArm", "Arm"),
        ("ForeArm", "ForeArm"),
        ("Hand", "Hand"),
        ("UpperLeg", "UpLeg"),
        ("LowerLeg", "Leg"),
        ("Foot", "Foot"),
        ("Toe", "ToeBase"),
    ):
        _FROM_CANONICAL[_side + _x] = _side + _c


@pytest.fixture(scope="module")
def walk(shared_dir: Path) -> MotionClip:
    mocap = shared_dir / "data" / "mocap"
    rel = "cmu_bvh_fvc/12_02.bvh"
    entry = read_manifest(mocap).get(rel)
    if entry is None:
        pytest.skip(f"{rel} not in the shared mocap manifest")
    return load_clip(mocap / rel, entry, target_fps=FPS)


def _padded(clip: MotionClip, pad: int) -> MotionClip:
    """``pad`` frames of different motion (the take's end, reversed) before the clip."""
    lead = clip.positions_m[::-1][:pad]
    return replace(clip, positions_m=np.concatenate([lead, clip.positions_m]) if pad else clip.positions_m)


def write_mvnx(clip: MotionClip, path: Path) -> None:
    """An MVNX file in Xsens' layout: 23 segments, identity/tpose/tpose-isb frames, then normal frames."""
    pos = clip.positions_m.astype(np.float64)
    seg = np.zeros((clip.num_frames, len(_XSENS), 3))
    for k, label in enumerate(_XSENS):
        if label == "T12":
            seg[:, k] = 0.5 * (pos[:, JOINT_INDEX["Spine1"]] + pos[:, JOINT_INDEX["Spine3"]])
        else:
            seg[:, k] = pos[:, JOINT_INDEX[_FROM_CANONICAL[label]]]
    seg = seg[:, :, [2, 0, 1]]  # Xsens world (x, y, z) = mocap (z, x, y)
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<mvnx version="4" xmlns="http://www.xsens.com/mvn/mvnx">',
        f'<subject label="t" frameRate="{clip.fps:g}" segmentCount="23">',
        "<segments>",
    ]
    lines += [
        f'<segment label="{s}" id="{i + 1}">\n<points>\n</points>\n</segment>' for i, s in enumerate(_XSENS)
    ]
    lines += ["</segments>", '<frames segmentCount="23">']
    zeros = " ".join(["0"] * 69)
    lines += [
        f'<frame time="0" type="{t}">\n<position>{zeros}</position>\n</frame>'
        for t in ("identity", "tpose", "tpose-isb")
    ]
    for i in range(clip.num_frames):
        quats = " ".join(["1 0 0 0"] * 23)
        xyz = " ".join(f"{v:.6f}" for v in seg[i].ravel())
        lines += [
            f'<frame time="{round(i / clip.fps * 1000)}" index="{i}" type="normal">',
            f"<orientation>{quats}</orientation>",
            f"<position>{xyz}</position>",
            "</frame>",
        ]
    lines += ["</frames>", "</subject>", "</mvnx>"]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_take(
    root: Path,
    subject: str,
    seq: str,
    clip: MotionClip,
    kind: str = "bvh",
    pad: int = 0,
    sync_pad: int | None = None,
) -> TakeFiles:
    """Export + sync csv + mocap (``pad`` extra leading mocap frames; the csv says ``sync_pad``)."""
    base = root / subject
    rec = synthesize(clip, SynthConfig(seed=1, realistic=False))
    insole = base / "moticon.txt" / f"{seq}.txt"
    write_recording(rec, insole)
    mocap_clip = _padded(clip, pad)
    if kind == "bvh":
        mocap = base / "bvh" / f"{seq}.bvh"
        mocap.parent.mkdir(parents=True, exist_ok=True)
        write_bvh(clip_to_bvh(mocap_clip), mocap)
    else:
        mocap = base / "xsens.mvnx" / f"{seq}.mvnx"
        write_mvnx(mocap_clip, mocap)
    span = 3 * ((clip.num_frames - 1) // 3)  # last mocap frame on a 50 ms boundary
    row_stop = round(span / FPS * rec.rate_hz)
    m0 = pad if sync_pad is None else sync_pad
    sync = base / "sync.csv" / f"{seq}.csv"
    sync.parent.mkdir(parents=True, exist_ok=True)
    rows = [f"mocap,{m0},{m0 + span}", f"left_insole,0,{row_stop}", f"right_insole,0,{row_stop}"]
    sync.write_text("obj,start,stop\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return TakeFiles(subject, seq, insole, sync, mocap)


def test_build_underpressure_end_to_end_shapes_and_subject_split(walk: MotionClip, tmp_path: Path) -> None:
    root = tmp_path / "up"
    write_take(root, "S1", "walk_1", walk, "bvh")
    write_take(root, "S4", "walk_1", walk, "mvnx", pad=PAD)
    (root / "S2" / "moticon.txt").mkdir(parents=True)
    (root / "S2" / "moticon.txt" / "lonely.txt").write_text("# time\n", encoding="utf-8")
    out = tmp_path / "out"
    assert main([str(root), "--out", str(out)]) == 0
    train, test = np.load(out / "train.npz"), np.load(out / "test.npz")
    assert not (out / "val.npz").exists()
    assert list(train["take_subject"]) == ["S1"] and list(test["take_subject"]) == ["S4"]
    assert list(train["take_name"]) == ["S1_walk_1"] and list(train["take_category"]) == ["walk"]
    assert train["take_mass_kg"][0] == 91.0 and test["take_mass_kg"][0] == 65.0
    for d in (train, test):
        f = d["insole"].shape[0]
        assert f > 100 and d["insole"].shape == (f, 50) and d["joints"].shape == (f, 22, 3)
        assert d["root_disp"].shape == (f, 3) and np.isfinite(d["insole"]).all()
        assert np.allclose(d["joints"][:, 0], 0.0)
        assert np.median(d["joints"][:, JOINT_INDEX["Head"], 2]) > 0.3  # Z up in the runtime world
        assert np.median(d["joints"][:, JOINT_INDEX["LeftToeBase"], 2]) < -0.6
        assert d["insole"][:, 22].max() > 300  # stance force, N
    summary = build_underpressure(root, tmp_path / "out2", test_subjects=(), val_subjects=("S4",))
    assert summary["subjects"] == {"train": ["S1"], "val": ["S4"]}
    assert any("lonely.txt" in m for m in summary["incomplete"])  # type: ignore[union-attr]


def test_every_subject_of_the_layout_gets_its_body_mass(walk: MotionClip, tmp_path: Path) -> None:
    """UnderPressure has S1 ... S10 (its dataset/subjects.csv: S10 weighs 68 kg); none is stored as 0 kg."""
    root = tmp_path / "up"
    write_take(root, "S10", "walk_1", walk, "bvh")
    build_underpressure(root, tmp_path / "out", test_subjects=())
    assert np.load(tmp_path / "out" / "train.npz")["take_mass_kg"].tolist() == [68.0]


def test_sync_offset_shifts_mocap_and_mvnx_matches_bvh(walk: MotionClip, tmp_path: Path) -> None:
    cfg = EdgeConfig()
    plain = build_take(write_take(tmp_path / "a", "S1", "w", walk, "bvh"), cfg)
    shifted = build_take(write_take(tmp_path / "b", "S1", "w", walk, "mvnx", pad=PAD), cfg)
    unsynced = build_take(write_take(tmp_path / "c", "S1", "w", walk, "mvnx", pad=PAD, sync_pad=0), cfg)
    assert plain is not None and shifted is not None and unsynced is not None
    np.testing.assert_array_equal(plain.insole, shifted.insole)  # same export, same ticks: inputs untouched
    # The 0.5 s lead-in is skipped by the sync offset: MVNX joints match the unpadded BVH's.
    assert np.abs(shifted.joints - plain.joints).max() < 0.002  # m
    # Ignoring the offset puts every pose 0.5 s (about half a stride) early: clearly different poses.
    diff = np.abs(unsynced.joints - plain.joints)
    assert diff.mean() > 0.02 and diff.max() > 0.2


def test_right_insole_sync_points_resync_the_right_foot(walk: MotionClip, tmp_path: Path) -> None:
    files = write_take(tmp_path, "S1", "w", walk, "bvh")
    lines = files.sync.read_text(encoding="utf-8").splitlines()
    start, stop = (int(v) for v in lines[3].split(",")[1:])
    before = build_take(files, EdgeConfig())
    files.sync.write_text("\n".join([*lines[:3], f"right_insole,{start + 5},{stop}"]) + "\n", "utf-8")
    take = build_take(files, EdgeConfig())
    assert before is not None and take is not None and take.insole.shape[1] == 50
    n = min(len(take.insole), len(before.insole)) - 8
    old, new = before.insole[:n + 8], take.insole[:n + 8]

    def lag(force: int) -> int:  # the shift (frames) that best matches the new force to the old
        return min(range(-4, 5), key=lambda k: float(np.abs(new[4:n, force] - old[4 + k : n + k, force]).mean()))

    # the right insole's instants now sit 5 rows (50 ms, 1.5 frames) later on its clock, so at each mocap frame
    # the take reads the right foot's data from 50 ms further on; the left foot keeps its own sync
    assert lag(22) == 0 and lag(25 + 22) in (1, 2), (lag(22), lag(25 + 22))


@pytest.mark.parametrize(
    ("text", "where", "what"),
    [
        ("object,begin,end\nmocap,0,10\n", ":1:", "expected 'obj,start,stop'"),
        ("obj,start,stop\nmocap,0,10\nleft_insole,0,ten\n", ":3:", "not integers"),
        ("obj,start,stop\nmocap,5,2\n", ":2:", "start < stop"),
        ("obj,start,stop\nmocap,0,10\nleft_insole,0,10\n", "sync.csv: ", "right_insole"),
    ],
)
def test_read_sync_malformed_names_file_and_line(tmp_path: Path, text: str, where: str, what: str) -> None:
    path = tmp_path / "sync.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(UnderPressureError, match=what) as err:
        read_sync(path)
    assert f"{path}{where}" in str(err.value) or where in str(err.value)


def test_sync_beyond_the_export_names_the_sync_line(walk: MotionClip, tmp_path: Path) -> None:
    files = write_take(tmp_path, "S1", "w", walk, "bvh")
    lines = files.sync.read_text(encoding="utf-8").splitlines()
    files.sync.write_text("\n".join([*lines[:2], "left_insole,0,99999", lines[3]]) + "\n", "utf-8")
    with pytest.raises(UnderPressureError, match=r"w\.csv:3: left_insole stop 99999 beyond"):
        build_take(files, EdgeConfig())


def test_read_mvnx_malformed_names_file_and_line(walk: MotionClip, tmp_path: Path) -> None:
    good = tmp_path / "good.mvnx"
    write_mvnx(replace(walk, positions_m=walk.positions_m[:4]), good)
    take = read_mvnx(good)
    assert take.fps == FPS and take.positions_m.shape == (4, 23, 3) and take.segments[0] == "Pelvis"
    lines = good.read_text(encoding="utf-8").splitlines()
    at = (
        next(i for i, ln in enumerate(lines) if 'index="2"' in ln) + 2
    )  # that frame's <position> line, 0-based
    short = lines.copy()
    short[at] = "<position>1 2 3</position>"
    broken = [*lines[:at], "<position>1 2", *lines[at + 1 :]]  # unclosed: </frame> on the next line
    norate = [ln.replace('frameRate="60"', "") for ln in lines]
    cases = {
        "short.mvnx": (short, rf"short\.mvnx:{at + 1}: <position> has 3 values; expected 69"),
        "broken.mvnx": (broken, rf"broken\.mvnx:{at + 2}: not well-formed"),
        "norate.mvnx": (norate, r"norate\.mvnx:3: <subject> frameRate"),
    }
    for name, (text, pattern) in cases.items():
        (tmp_path / name).write_text("\n".join(text) + "\n", encoding="utf-8")
        with pytest.raises(MvnxError, match=pattern):
            read_mvnx(tmp_path / name)


def test_discover_takes_configurable_layout(walk: MotionClip, tmp_path: Path) -> None:
    files = write_take(tmp_path, "P07", "run", walk, "bvh")
    assert discover_takes(tmp_path, UnderPressureLayout())[0] == []  # "S*" does not match P07
    layout = UnderPressureLayout(subject_glob="P*", mocap_dirs=("bvh",))
    takes, incomplete = discover_takes(tmp_path, layout)
    assert takes == [files] and incomplete == []
    files.sync.unlink()
    takes, incomplete = discover_takes(tmp_path, layout)
    assert takes == [] and "no sync csv" in incomplete[0]


def test_canonical_spec_accepts_classic_xsens_bvh_names() -> None:
    names = (
        "Hips",
        "Chest",
        "Chest2",
        "Chest3",
        "Chest4",
        "Neck",
        "Head",
        *(
            f"{s}{j}"
            for s in ("Left", "Right")
            for j in ("Collar", "Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle", "Toe")
        ),
    )
    skel = BvhSkeleton(names, (-1,) * len(names), np.zeros((len(names), 3)), ((),) * len(names))
    spec = canonical_spec(skel)
    assert spec["LeftArm"] == (("LeftShoulder", 1.0),) and spec["LeftShoulder"] == (("LeftCollar", 1.0),)
    assert spec["Spine3"] == (("Chest4", 1.0),) and spec["RightToeBase"] == (("RightToe", 1.0),)
