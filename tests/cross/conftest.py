"""Fixtures of the cross tests: each target's images are built once per session, through make."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.cross import cross


def _need_tools() -> None:
    missing = cross.tools_missing()
    if missing:
        pytest.fail(f"cross tools missing: {', '.join(missing)} (bash .ci/bootstrap.sh installs them)")


@pytest.fixture(scope="session")
def built_infra() -> dict[str, Path]:
    """The self-test image and the plugin only (no controller needed)."""
    _need_tools()
    return {t: cross.build(t, "cm-selftest") for t in cross.TARGETS}


@pytest.fixture(scope="session")
def built() -> dict[str, Path]:
    """Every image of both targets, the host golden runners and the plugin."""
    _need_tools()
    return {t: cross.build(t) for t in cross.TARGETS}
