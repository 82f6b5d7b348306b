"""Tests of edge.gait (GaitTracker) beyond the sink-level ones in test_osc_pose_sink.py."""

from __future__ import annotations

import numpy as np
import pytest

from edge.config import GaitConfig
from edge.gait import GaitTracker


def test_cadence_after_a_standing_pause_counts_only_the_steps_since() -> None:
    """Walk at 120 steps/min, stand 8 s, walk on: the resumed walk's cadence is 120, not diluted by the pause."""
    gait = GaitTracker(GaitConfig(window_steps=4, max_step_s=2.0))
    v = np.zeros(3)
    onsets = [0.0, 0.5, 1.0, 1.5, 2.0, 10.0, 10.5, 11.0]  # left and right alternate
    states = {}
    for t in np.round(np.arange(0.0, 11.2, 0.01), 2):
        hit = [k for k, o in enumerate(onsets) if o <= t < o + 0.3]
        contact = np.array([bool(hit) and hit[0] % 2 == 0, bool(hit) and hit[0] % 2 == 1])
        states[float(t)] = gait.update(float(t), contact, v)
    assert states[2.1].cadence_spm == pytest.approx(120.0)
    assert states[9.9].cadence_spm == 0.0  # standing
    assert states[10.6].cadence_spm == pytest.approx(120.0)  # two steps since: 0.5 s apart
    assert states[11.1].cadence_spm == pytest.approx(120.0)
