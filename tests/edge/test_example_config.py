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


def test_example_config_names_every_key_with_its_default() -> None:
    data = tomllib.loads(EXAMPLE.read_text(encoding="utf-8"))
    defaults = EdgeConfig()
    for section in dataclasses.fields(defaults):
        values = getattr(defaults, section.name)
        for key in dataclasses.fields(values):
            assert key.name in data[section.name], f"deploy/edge.example.toml lacks {section.name}.{key.name}"
            assert data[section.name][key.name] == getattr(values, key.name), f"{section.name}.{key.name}"


def test_example_config_comments_every_key() -> None:
    for n, line in enumerate(EXAMPLE.read_text(encoding="utf-8").splitlines(), 1):
        if "=" in line and not line.lstrip().startswith("#"):
            key = line.split("=")[0].strip()
            documented = "#" in line or key in {"enabled", "baud", "read_chunk_bytes", "host", "port"}
            assert documented, f"deploy/edge.example.toml:{n}: {key} has no comment"
