"""The session summary picture on degenerate takes: empty, one frame, a runaway root."""

from __future__ import annotations

import time

import numpy as np

from edge.sinks.png_summary import render_summary


def _take(n: int, root_xy: np.ndarray | None = None) -> dict[str, np.ndarray | str]:
    return {"t_s": np.arange(n) / 30.0, "root_xy": np.zeros((n, 2)) if root_xy is None else root_xy,
            "contact": np.ones((n, 2), bool), "heights": np.full((n, 3), 0.1), "ankle_xy": np.zeros((n, 2, 2)),
            "title": "TAKE"}  # fmt: skip


def test_summary_of_an_empty_and_a_one_frame_take_renders() -> None:
    for n in (0, 1):
        img = render_summary(**_take(n))  # type: ignore[arg-type]
        assert img.shape == (760, 1000, 3) and img.dtype == np.uint8


def test_summary_of_a_runaway_root_renders_promptly() -> None:
    """A diverged root (finite but huge) once meant one 1 m grid line per metre of the view: minutes of
    drawing on the take's stop, and a MemoryError (not an OSError, so it escaped) for 1e12 m."""
    for span_m in (3e5, 1e12):
        t0 = time.perf_counter()
        take = _take(10, np.linspace([0.0, 0.0], [span_m, 0.0], 10))
        img = render_summary(**take)  # type: ignore[arg-type]
        assert img.shape == (760, 1000, 3) and time.perf_counter() - t0 < 5.0
