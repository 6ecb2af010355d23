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


# ------------------------------------------------------------------------------ the real server
def server_unavailable() -> str | None:
    """Why the real-server tests cannot run here (one line), or None when they can."""
    import shutil
    import subprocess

    from sim.simspark.server import ServerNotFound, find_install
    try:
        find_install()
    except ServerNotFound as e:
        return str(e)
    if shutil.which("unshare") is None:
        return "no 'unshare' program (util-linux): the server only runs in a private network namespace"
    r = subprocess.run(["unshare", "--user", "--map-root-user", "--net", "true"], capture_output=True, timeout=30)
    if r.returncode != 0:
        return f"unprivileged network namespaces are not available here: {r.stderr.decode(errors='replace').strip()}"
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked `server` (an installed rcssserver3d) skip with the one-line reason when it is not found."""
    marked = [it for it in items if it.get_closest_marker("server") is not None]
    if not marked:
        return
    why = server_unavailable()
    if why is not None:
        for it in marked:
            it.add_marker(pytest.mark.skip(reason=f"real server: {why}"))
