"""Fixtures for the training tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny models run fastest (and most predictably on a shared box) on one intra-op thread."""
    try:
        import torch
    except ImportError:  # tests that need torch skip themselves with importorskip
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
