"""Teacher gaits for cpgwalk: the teacher CSV format, generators, and the offline learning command."""
from __future__ import annotations

from pathlib import Path

from sim.base.paths import REPO_ROOT

DEFAULT_TEACHER = REPO_ROOT / "teachers" / "walk6.csv"
"""The committed teacher (teachers.search's CMA-ES walk, python -m teachers.gait writes it)."""


def default_teacher() -> Path:
    """The teacher every command uses when none is given (`hil run`, `hil demo`): the committed one."""
    return DEFAULT_TEACHER
