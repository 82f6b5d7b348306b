"""The documented example config loads and names every key of the config tree."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from edge.config import EdgeConfig, load_config

EXAMPLE = Path(__file__).resolve().parents[2] / "deploy" / "edge.example.toml"


def test_example_config_loads() -> None:
    assert isinstance(load_config(EXAMPLE), EdgeConfig)


def test_example_config_documents_every_section() -> None:
    data = tomllib.loads(EXAMPLE.read_text(encoding="utf-8"))
    assert set(data) == {f.name for f in dataclasses.fields(EdgeConfig)}
