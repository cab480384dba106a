"""Fixtures of the hardware tests (loopback only)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hardware.testing import new_key_file


@pytest.fixture
def key_file(tmp_path: Path) -> Path:
    return new_key_file(tmp_path / "hand.key")
