"""Shared fixtures. Tests that need ../shared skip with a reason when it is absent (CI always has it)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


def shared_root() -> Path:
    """The shared data folder: $S2M_SHARED if set (tests only), else ../shared beside the repo."""
    return Path(os.environ.get("S2M_SHARED", REPO_ROOT.parent / "shared"))


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    root = shared_root()
    if not (root / "data").is_dir():
        pytest.skip(f"shared data not found at {root} (set S2M_SHARED or place it at ../shared)")
    return root


@pytest.fixture(scope="session")
def moticon_exports(shared_dir: Path) -> list[Path]:
    files = sorted((shared_dir / "data" / "insole" / "moticon_opengo").glob("*.txt"))
    if not files:
        pytest.skip(f"no Moticon exports under {shared_dir}/data/insole/moticon_opengo")
    return files
