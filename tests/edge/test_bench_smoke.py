"""edge-run --bench on a few seconds of the bundled recording: the JSON on its last line and what it must hold."""

from __future__ import annotations

import json

import pytest

from edge.bench import run_bench
from edge.config import EdgeConfig


def test_bench_prints_its_figures_as_json_on_the_last_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_bench(EdgeConfig(), min_data_s=3.0, realtime_s=4.0) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    compute, realtime = result["compute"], result["realtime"]
    assert compute["data_s"] >= 3.0 and compute["frames"] > 60 and compute["poses"] > 0
    inference = compute["stages"]["inference"]
    assert inference["p99_ms"] >= inference["p50_ms"] > 0.0
    assert realtime["data_s"] == pytest.approx(4.0, abs=0.2) and 25.0 < realtime["output_rate_hz"] < 35.0
    assert realtime["worker_errors"] == 0 and realtime["end_to_end"]["p99_ms"] >= realtime["end_to_end"]["p50_ms"]
    # the data delay is (hop - 1 + lookahead) frames, the budget (hop + lookahead) frames plus 15 ms of processing
    assert realtime["data_delay_ms"] == pytest.approx(300.0, abs=0.5)
    assert realtime["end_to_end_budget_ms"] == pytest.approx(348.3, abs=0.5)
    assert result["peak_rss_mb"] > 0 and result["model"]["precision"] == "int8"
