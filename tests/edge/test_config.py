"""Config tree: defaults, TOML overrides, CLI overrides, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from edge.config import EdgeConfig, load_config
from edge.errors import ConfigError


def test_load_config_defaults_run_bundled_recording() -> None:
    cfg = load_config()
    assert cfg == EdgeConfig() and cfg.source.url == "" and cfg.window.rate_hz == 30.0


def test_load_config_toml_and_overrides(tmp_path: Path) -> None:
    p = tmp_path / "edge.toml"
    p.write_text('[window]\nrate_hz = 25\n[osc]\nhost = "10.0.0.2"\n', encoding="utf-8")
    cfg = load_config(p, ["window.window_frames=30", "source.url=replay:/tmp/x.txt", "osc.telemetry=true"])
    assert cfg.window.rate_hz == 25.0 and isinstance(cfg.window.rate_hz, float)
    assert cfg.window.window_frames == 30 and cfg.osc.host == "10.0.0.2" and cfg.osc.telemetry is True
    assert cfg.source.url == "replay:/tmp/x.txt"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[window]\nrate = 30\n", r"edge.toml: unknown key window.rate \(known:"),
        ("[nope]\nx = 1\n", r"unknown section \[nope\]"),
        ("[window]\nrate_hz = \"fast\"\n", r"window.rate_hz = 'fast': expected a float"),
        ("[window]\nrate_hz = -3\n", r"window.rate_hz = -3.0: expected 0 < rate <= 200"),
        ("[window\n", r"edge.toml: .*line 1"),
        ("[osc]\ntelemetry = 1\n", r"osc.telemetry = 1: expected true or false"),
    ],
)
def test_load_config_bad_file_names_key_value_and_expectation(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "edge.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=match):
        load_config(p)


def test_load_config_bad_override_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="expected section.key=value"):
        load_config(None, ["rate_hz=3"])
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path / "missing.toml")
