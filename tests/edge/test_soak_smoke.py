"""The soak benchmark (``python -m edge.soak``) on one minute of data at high speed: JSON shape, zero errors."""

from __future__ import annotations

import json

import pytest

from edge import soak

pytestmark = pytest.mark.slow


def test_soak_one_minute_prints_the_summary_json_and_counts_no_errors(
    capsys: pytest.CaptureFixture[str],
) -> None:
    soak.main(
        ["--minutes", "1", "--speed", "15", "--rss-period-s", "1", "--json-only"]
    )  # exit 1 = a criterion
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(summary) >= {
        "minutes_of_data",
        "wall_s",
        "rss_mb",
        "latency_end_to_end",
        "windows",
        "osc_datagrams",
        "recording",
        "health",
        "errors",
        "pass",
    }
    assert summary["minutes_of_data"] == pytest.approx(1.0, abs=0.02) and summary["wall_s"] < 20.0
    rss = summary["rss_mb"]
    assert 0 < rss["start"] <= rss["peak"] and rss["end"] <= rss["peak"] and rss["samples"] >= 3
    assert "warm-up" in rss["basis"] and isinstance(rss["growth_max"], float)
    lat = summary["latency_end_to_end"]
    assert (
        lat["window_min"] == 0.5
        and lat["last"]["n"] > 0
        and lat["last"]["p99_ms"] >= lat["last"]["p50_ms"] > 0
    )
    assert summary["windows"]["in"] > 0 and 0 <= summary["windows"]["dropped"] <= summary["windows"]["in"]
    osc = summary["osc_datagrams"]
    # telemetry for every frame, plus the live pose bundles (at 15x most windows are dropped and restart the
    # pose history: their start-up backlog is recorded only, edge/pose_worker.py)
    assert osc["sent"] > summary["frames"] > 500 and osc["received"] >= 0.9 * osc["sent"] and osc["send_errors"] == 0
    assert summary["recording"]["frames"] > 0 and summary["recording"]["write_errors"] == 0
    assert summary["errors"]["total"] == 0, summary["errors"]
    assert summary["pass"]["zero_crashes"] and summary["pass"]["all_data"] and set(summary["pass"]) == {
        "rss_growth",
        "p99_ratio",
        "zero_crashes",
        "all_data",
        "all",
    }


def test_bucketed_seconds_is_the_list_and_files_values_by_stream_time() -> None:
    clock = iter([10.0, 50.0, 95.0, 99.0]).__next__
    values = soak.BucketedSeconds(clock, total_s=100.0, window_s=20.0)
    for v in (0.1, 0.2, 0.3, 0.4):
        values.append(v)
    del values[:2]  # the worker trims old values: the buckets keep theirs
    assert list(values) == [0.3, 0.4] and list(values.first) == [0.1] and list(values.last) == [0.3, 0.4]


def test_soak_ends_and_fails_when_the_simulator_dies_mid_stream(monkeypatch: pytest.MonkeyPatch) -> None:
    """A simulator that stops streaming (its error is a soak criterion) must end the run, not hang the soak."""
    import threading

    real = soak.soak_samples

    def dying(kind: str, total_s: float):  # type: ignore[no-untyped-def]
        for i, s in enumerate(real(kind, total_s)):
            if i == 2000:  # ~10 s of data per foot
                raise RuntimeError("simulated bridge failure")
            yield s

    monkeypatch.setattr(soak, "soak_samples", dying)
    monkeypatch.setattr(soak, "IDLE_EXIT_S", 1.0, raising=False)
    result: dict = {}
    worker = threading.Thread(
        target=lambda: result.update(soak.soak(1.0, 15.0, rss_period_s=0.5)), daemon=True
    )
    worker.start()
    worker.join(timeout=45.0)
    assert not worker.is_alive(), "the soak hung after the simulator died"
    assert result["errors"]["sim_error"] and not result["pass"]["zero_crashes"] and not result["pass"]["all"]
    assert not result["pass"]["all_data"] and result["minutes_of_data"] < 0.5  # it died at ~10 s of 60
