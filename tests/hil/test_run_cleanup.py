"""hil run's set-up failing after the world (and a launched server) are up: they still end, the bus
is shut down, and the error reaches the caller. The pieces are hil/run.py's own (_run with its
_start_world, _open_bus_and_log); the world, the server and the bus are stand-ins that record what
was done to them."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from hil import run as hil_run


class _World:
    def __init__(self) -> None:
        self.closed = False
        self.recorders: list[Any] = []

    def record(self, rec: Any) -> None:
        self.recorders.append(rec)

    def close(self) -> None:
        self.closed = True


class _Server:
    def __init__(self) -> None:
        self.closed = False

    def close(self) -> None:
        self.closed = True


class _Bus:
    def __init__(self) -> None:
        self.shut = False

    def shutdown(self) -> None:
        self.shut = True


def test_a_log_that_cannot_be_opened_ends_the_world_the_server_and_the_bus(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    world, server, bus = _World(), _Server(), _Bus()
    monkeypatch.setattr(hil_run, "_start_world", lambda cfg, plan: (world, server))
    monkeypatch.setattr(hil_run, "open_bus", lambda *a, **kw: bus)

    def no_log(*a: Any, **kw: Any) -> None:
        raise OSError("bus.log: read-only file system")
    monkeypatch.setattr(hil_run, "BusLog", no_log)
    cfg = hil_run.RunConfig(scenario="stand", seconds=0.1, bus="udp", out=tmp_path / "run", sim="simspark",
                            progress=False, pictures=False)
    with pytest.raises(OSError, match="read-only"):
        hil_run.run_hil(cfg)
    assert bus.shut, "the bus opened for the run is shut down"
    assert world.closed and world.recorders[-1] is None, "the server world is closed, its recording detached"
    assert server.closed, "a launched server is stopped"
