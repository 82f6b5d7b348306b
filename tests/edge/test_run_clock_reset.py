"""edge-run across a device clock reset (a bridge reboot): the old time base ends as a stream's end does."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from edge.config import EdgeConfig, load_config
from edge.pose import PoseFrame
from edge.run import build_outputs, run
from edge.samples import IngestHealth, InsoleSample
from edge.sources import open_source


class RebootingReplay:
    """The bundled walk with a bridge reboot ``at_s`` into it: from then on the device clock reads ``back_s``
    less (more than edge.samples.CLOCK_RESET_S: the aligner starts a new time base)."""

    def __init__(self, cfg: EdgeConfig, at_s: float, back_s: float) -> None:
        self.inner, self.at_s, self.back_s = open_source("", cfg), at_s, back_s
        self._t0: float | None = None

    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        self.inner.close()

    def read(self, timeout_s: float) -> list[InsoleSample]:
        out = []
        for s in self.inner.read(timeout_s):
            self._t0 = s.t_s if self._t0 is None else self._t0
            out.append(dataclasses.replace(s, t_s=s.t_s - self.back_s) if s.t_s - self._t0 >= self.at_s else s)
        return out

    @property
    def exhausted(self) -> bool:
        return self.inner.exhausted

    @property
    def health(self) -> IngestHealth:
        return self.inner.health


# 1 s: the old base ends before its first full window (2 s); 4 s: the read (512 samples, 2.56 s at --speed 0)
# that crosses the reset holds the old base's last 43 frames, whose hops' windows go with the emptied buffer: the
# old base's last window (W = 60 frames) still reaches back to its last emitted pose
@pytest.mark.parametrize("at_s", [1.0, 4.0])
def test_a_device_clock_reset_gives_the_old_time_base_s_last_frames_their_poses(tmp_path: Path, at_s: float) -> None:
    """Every aligned frame gets its pose, the old base's last lookahead frames too (they had none), all of the
    old base's before the new base's, pose indices counting on."""
    cfg = load_config(None, ["source.speed=0", f'record.dir="{tmp_path}"', "record.summary_png=false",
                             "run.duration_s=8"])  # fmt: skip
    outputs = build_outputs(cfg)
    got: list[PoseFrame] = []
    assert outputs.worker is not None
    outputs.worker.record_sinks.append(lambda pose, now: got.append(pose))  # every pose, the backlog too
    try:
        stats = run(cfg, RebootingReplay(cfg, at_s=at_s, back_s=2.5), outputs)
    finally:
        outputs.close()
    t = np.array([p.t_s for p in got])
    drops = np.flatnonzero(np.diff(t) < 0)
    assert len(drops) == 1 and t[drops[0]] - t[drops[0] + 1] > 2.0  # one reset; each base's poses in order
    assert np.all(np.diff(t[: drops[0] + 1]) > 0) and np.all(np.diff(t[drops[0] + 1 :]) > 0)
    assert len(got) == stats.frames_out and [p.index for p in got] == list(range(len(got)))
    assert t[drops[0]] - t[0] > at_s - 2 / 30  # the old base's newest frame has its pose
    assert outputs.worker.estimator.clock_restarts == 1 and outputs.worker.stats.errors == 0
