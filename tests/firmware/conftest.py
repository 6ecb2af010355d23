"""Fixtures of the firmware tests: the core built by sim.base.core (cffi, strict C99)."""
from __future__ import annotations

from typing import Any

import pytest

from sim.base.core import load


@pytest.fixture(scope="session")
def core() -> tuple[Any, Any]:
    return load()
