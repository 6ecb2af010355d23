"""Fixtures of the firmware tests: the core built by teachers.firmware (cffi, strict C99)."""
from __future__ import annotations

from typing import Any

import pytest

from teachers.firmware import load


@pytest.fixture(scope="session")
def core() -> tuple[Any, Any]:
    return load()
