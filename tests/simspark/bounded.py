"""A liveness guard for calls that must end by themselves (the client's deadlines)."""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import pytest


def run_bounded(fn: Callable[[], Any], limit: float = 20.0) -> tuple[Any, BaseException | None]:
    """Run fn in a thread; fail the test (instead of hanging) if it has not returned within `limit`.

    This is a liveness guard, not a timing assertion: the client's own deadlines are a few seconds,
    so a healthy call always ends well inside `limit`.
    """
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed to the test
            box["error"] = e

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(limit)
    if th.is_alive():
        pytest.fail(f"call did not return within {limit} s: the client hangs")
    return box.get("value"), box.get("error")
