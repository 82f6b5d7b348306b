"""Non-learned displacement baseline of Table 2: double integration of the insoles' world acceleration."""

from __future__ import annotations

import numpy as np

from edge.window import MODEL_CHANNELS_PER_FOOT, SL_ACC_WORLD

GRAVITY_M_S2 = 9.80665


def double_integration(insole: np.ndarray, fps: float) -> np.ndarray:
    """Per-frame root displacement from the world acceleration of both feet, averaged over the feet.

    Args:
        insole: (..., W, 50) raw (not normalised) insole window; acc channels in g, gravity removed, world frame.
        fps: frame rate, Hz.
    Returns:
        (..., W, 3) float32 displacement per frame, m (velocity taken as 0 at the window start).
    """
    dt = 1.0 / fps
    feet = [insole[..., f * MODEL_CHANNELS_PER_FOOT + SL_ACC_WORLD.start :][..., :3] for f in (0, 1)]
    acc = 0.5 * (feet[0] + feet[1]).astype(np.float64) * GRAVITY_M_S2  # (..., W, 3) m/s^2
    vel = np.cumsum(acc * dt, axis=-2)  # (..., W, 3) m/s
    return (vel * dt).astype(np.float32)
