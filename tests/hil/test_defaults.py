"""The hil commands take their defaults from the one place each lives: the teacher from
teachers.default_teacher() (the committed one), the tick from sim.base.robot."""
from __future__ import annotations

from pathlib import Path

from hil import exits
from hil.demo import DemoOptions, default_teacher as demo_default
from hil.run import RunConfig, _teacher
from sim.base.robot import TICK_S
from teachers import default_teacher
from teachers.teacher_file import read_teacher


def test_run_and_demo_default_to_the_committed_teacher() -> None:
    committed = default_teacher()
    assert committed == Path(__file__).resolve().parents[2] / "teachers" / "walk6.csv" and committed.exists()
    src, name = _teacher(RunConfig())
    assert name == str(committed) and src.joints == read_teacher(committed).joints
    assert demo_default() == committed and DemoOptions().teacher == committed


def test_a_new_default_teacher_follows(monkeypatch, tmp_path: Path) -> None:
    import teachers
    other = Path(__file__).resolve().parents[2] / "sim" / "examples" / "example_walk6.csv"
    monkeypatch.setattr(teachers, "DEFAULT_TEACHER", other)
    assert _teacher(RunConfig())[1] == str(other) and demo_default() == other


def test_tick_and_exit_rule() -> None:
    assert RunConfig().tick_s == TICK_S
    assert (exits.OK, exits.FAILED, exits.USAGE) == (0, 1, 2)
