"""Fixtures for the SimSpark bridge tests: fake servers that are always stopped, bounded calls."""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from tests.simspark.fake_server import FakeServer


@pytest.fixture
def fake_server() -> Iterator[Callable[..., FakeServer]]:
    """Factory: fake_server(**options) starts a FakeServer; all are stopped at teardown, even on failure."""
    started: list[FakeServer] = []

    def make(**kw: Any) -> FakeServer:
        fs = FakeServer(**kw).start()
        started.append(fs)
        return fs

    yield make
    for fs in started:
        fs.stop()
