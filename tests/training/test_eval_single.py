"""s2m-eval --clip (s2m.eval_single.reconstruct_clip): the clip it evaluates is the one s2m-dataset builds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from s2m import eval_single
from s2m.bvh import clip_to_bvh, write_bvh

from tests.training.synth_clips import standing_clip


class _Stop(Exception):
    """Raised by the patched synthesizer once it has seen the clip."""


def test_reconstruct_clip_uses_the_manifest_row_of_a_shared_take(tmp_path: Path, monkeypatch) -> None:
    """A take under a mocap folder with manifest.csv is loaded with its row, as s2m-dataset/s2m-synth do: the
    rest pose in frame 0 is dropped, fps and category come from the manifest."""
    import s2m.synth

    motion = clip_to_bvh(standing_clip(2.0, fps=120.0))
    rest = motion.values[:1].copy()
    rest[:, 3:] = 0.0  # every joint at its offset: a rest pose, 1 m from the first real frame's pose
    motion = type(motion)(motion.skeleton, motion.frame_time_s, np.vstack([rest, motion.values]), "rest")
    (tmp_path / "li").mkdir()
    write_bvh(motion, tmp_path / "li" / "stand.bvh")
    (tmp_path / "manifest.csv").write_text(
        "file,subject,trial,description,category,fps,frames,duration_s,units,source,licence,notes\n"
        f"li/stand.bvh,CMU 35,,stand,stand,120.0,{motion.num_frames},2.0,m,test,test,"
        "frame 0 is a rest pose\n",
        encoding="utf-8",
    )
    seen = []

    def capture(clip, cfg):  # noqa: ANN001, ANN202
        seen.append(clip)
        raise _Stop

    monkeypatch.setattr(s2m.synth, "synthesize", capture)
    with pytest.raises(_Stop):
        eval_single.reconstruct_clip(tmp_path / "li" / "stand.bvh", recon=None)  # type: ignore[arg-type]
    clip = seen[0]
    assert clip.num_frames == motion.num_frames - 1, "the rest pose in frame 0 was evaluated as motion"
    assert clip.fps == 120.0 and clip.category == "stand" and clip.subject == "cmu35"
