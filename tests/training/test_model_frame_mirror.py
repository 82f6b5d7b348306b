"""edge.model_frame's mirror image against the synthesis: a mocap walk and its mirrored mocap (s2m.augment.mirror),
each synthesised and read through the runtime, give model channels that mirror_model_channels maps onto each
other. This is what the runtime's mirror average (edge.pose_stream) relies on."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edge.model_frame import mirror_model_channels
from edge.window import IX_FORCE, MODEL_CHANNELS_PER_FOOT, SL_ACC_WORLD, SL_GYRO

C = MODEL_CHANNELS_PER_FOOT


def _pair(shared_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(F, 50) channels of a walk and of its mirror image, the same seed and set-up, aligned in time."""
    from s2m import mocap
    from s2m.dataset import TakeSpec, build_take

    root, rel = shared_dir / "data/mocap", "cmu_bvh_fvc/35_02.bvh"
    entry = mocap.read_manifest(root)[rel]
    a, b = (build_take(TakeSpec(str(root / rel), entry, mirrored, 70.0, 0, 0)).insole for mirrored in (False, True))
    # the two exports trim their one-sided rows differently: align on the left force vs the mirror's right
    def overlap(lag: int) -> tuple[np.ndarray, np.ndarray]:
        x, y = a[max(0, lag):], b[max(0, -lag):]
        n = min(len(x), len(y))
        return x[:n], y[:n]

    def force_corr(lag: int) -> float:
        x, y = overlap(lag)
        return float(np.corrcoef(x[:, IX_FORCE], y[:, C + IX_FORCE])[0, 1])

    lag = max(range(-15, 16), key=force_corr)
    return overlap(lag)


def test_mirror_channels_map_a_walk_onto_its_mirrored_synthesis(shared_dir: Path) -> None:
    walk, mirrored = _pair(shared_dir)
    mapped = mirror_model_channels(walk)
    flipped = (SL_ACC_WORLD.start + 1, SL_GYRO.start, SL_GYRO.start + 2)  # acc Y, gyro X, gyro Z
    for foot in (0, 1):
        for c in range(C):
            i = foot * C + c
            r = np.corrcoef(mapped[:, i], mirrored[:, i])[0, 1]
            # cell 7 (the thin medial strip) carries almost no load: its few quantisation steps correlate less
            assert r > (0.5 if c == 6 else 0.95), (foot, c, r)
            if c in flipped:  # and the sign is needed: unflipped, the same channel anticorrelates
                swapped = walk.reshape(-1, 2, C)[:, 1 - foot, c]
                assert np.corrcoef(swapped, mirrored[:, i])[0, 1] < -0.9, (foot, c)
