"""The fuzz harness on a small budget (the 1,000,000-input run is ``python -m tests.fuzz.fuzz_inputs``)."""

from __future__ import annotations

import json
import random
from typing import Any

import pytest

from edge.moticon_export import parse_moticon_lines
from tests.fuzz import fuzz_inputs as fz

N = 20000


def test_fuzz_inputs_small_run_finds_nothing_and_covers_every_path(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert fz.main(["--n", str(N), "--seed", "1"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["uncaught_exceptions"] == 0 and summary["invariant_violations"] == 0, summary["findings"]
    wire, reader = summary["targets"]["wire"], summary["targets"]["reader"]
    assert wire["inputs"] >= N and reader["inputs"] >= N
    # every reject path and both plausibility outcomes were reached, and the intact frames all came out
    for key in (
        "intact",
        "mutated",
        "random",
        "crc_errors",
        "cobs_errors",
        "oversize",
        "malformed",
        "unknown_type",
        "resyncs",
    ):
        assert wire[key] > 0, key
    assert 0 < wire["plausible"] < wire["samples"] and wire["packets"] >= wire["intact"]
    for key in ("rows", "files", "row_warnings", "format_errors", "os_errors"):
        assert reader[key] > 0, key


def test_fuzz_reader_reports_an_exception_the_reader_should_not_raise(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The harness can fail: a reader that raises KeyError on some rows is reported, with the row."""

    def broken(lines: Any, path: str = "<text>") -> Any:
        lines = list(lines)
        if any("\x00" in line for line in lines):
            raise KeyError("planted")
        return parse_moticon_lines(lines, path)

    monkeypatch.setattr(fz, "parse_moticon_lines", broken)
    findings = fz.Findings()
    report = fz.fuzz_reader(3000, random.Random(0), findings)
    assert report.uncaught > 0
    assert any(f.get("error", "").startswith("KeyError") and "\\x00" in f["input"] for f in findings.items)
