"""The tests' fixtures (their helpers are :mod:`tests.helpers`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers import PAPER


@pytest.fixture
def paper() -> Path:
    return PAPER
