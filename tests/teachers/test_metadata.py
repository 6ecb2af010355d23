"""A teacher file's JSON metadata (teachers/metadata.py): every bad value is refused as the file is
read, in one line naming the file, the metadata line and the field; good values come back as
numbers. The files are the committed teachers/walk6.csv with one metadata line edited as text."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from teachers import metadata
from teachers.teacher_file import TeacherMetadataError, parse_teacher, read_teacher

ROOT = Path(__file__).resolve().parents[2]
WALK6 = ROOT / "teachers" / "walk6.csv"
TEXT = WALK6.read_text()
LINES = {m.group(1): i + 1 for i, ln in enumerate(TEXT.splitlines()) if (m := re.match(r"# (\w+):", ln))}


def _with_line(key: str, value: str) -> str:
    """walk6.csv with the `# key: ...` line replaced by `# key: value`."""
    new, n = re.subn(rf"^# {key}: .*$", f"# {key}: {value}", TEXT, count=1, flags=re.M)
    assert n == 1, key
    return new


def _json(key: str) -> dict:
    return json.loads(re.search(rf"^# {key}: (.*)$", TEXT, re.M).group(1))


def _edit(key: str, **fields: object) -> str:
    return _with_line(key, json.dumps({**_json(key), **fields}, allow_nan=True))


CASES = [
    # (what, file text, the message after "FILE:LINE: ")
    ("posture as a list", _with_line("posture", "[-0.2, 0.0, 0.1]"),
     "posture", "posture: must be an object {...}, not a list ([-0.2, 0.0, 0.1])"),
    ("unknown posture joint", _edit("posture", laj9=0.1),
     "posture", "posture: unknown joint 'laj9'; SimSpark joint names are hj1, hj2, raj1, raj2, raj3, raj4, laj1, "
                "laj2, laj3, laj4, rlj1, rlj2, rlj3, rlj4, rlj5, rlj6, llj1, llj2, llj3, llj4, llj5, llj6"),
    ("wrong case", _edit("posture", LAJ1=0.1),
     "posture", "posture: unknown joint 'LAJ1' (did you mean 'laj1'?); SimSpark joint names are hj1, hj2, raj1, raj2, "
                "raj3, raj4, laj1, laj2, laj3, laj4, rlj1, rlj2, rlj3, rlj4, rlj5, rlj6, llj1, llj2, llj3, llj4, llj5, llj6"),
    ("NaN posture", _edit("posture", laj1=float("nan")), "posture", "posture: laj1 = nan is not a finite number of rad"),
    ("posture as text", _edit("posture", laj1="-0.2"), "posture", "posture: laj1 = '-0.2' is not a finite number of rad"),
    ("posture past the limit", _edit("posture", rlj2=1.0),
     "posture", "posture: rlj2 = 1 rad is outside the joint's limits [-0.7854, 0.4363] rad"),
    ("servo_kp 1e9", _edit("open_loop", servo_kp=1e9), "open_loop", "open_loop: servo_kp = 1e+09 1/s is out of range (0, 100) 1/s"),
    ("servo_kp 0", _edit("open_loop", servo_kp=0), "open_loop", "open_loop: servo_kp = 0 1/s is out of range (0, 100) 1/s"),
    ("servo_kp infinite", _edit("open_loop", servo_kp=float("inf")), "open_loop", "open_loop: servo_kp: inf is not a finite number"),
    ("servo_kp true", _edit("open_loop", servo_kp=True), "open_loop", "open_loop: servo_kp: True is not a finite number"),
    ("ramp_s negative", _edit("search", ramp_s=-0.5), "search", "search: ramp_s = -0.5 s is out of range [0, 10] s"),
    ("ramp_s in ms", _edit("open_loop", ramp_s=1000), "open_loop", "open_loop: ramp_s = 1000 s is out of range [0, 10] s"),
    ("open_loop not JSON", _with_line("open_loop", '{"servo_kp": 50,'),
     "open_loop", "open_loop: not JSON (Expecting property name enclosed in double quotes)"),
    ("open_loop a number", _with_line("open_loop", "50"), "open_loop", "open_loop: must be an object {...}, not int (50)"),
    ("reflex gain 1e9", _edit("heading_reflex", gain=1e9), "heading_reflex", "heading_reflex: gains must be <= 64, got 1e+09, 0.5"),
    ("reflex NaN", _edit("heading_reflex", u_max=float("nan")),
     "heading_reflex", "heading_reflex: u_max must be finite and >= 0, got nan"),
    ("reflex missing field", _with_line("heading_reflex", '{"gain": 0.5}'),
     "heading_reflex", "heading_reflex: needs numbers gain, gain_i, u_max (KeyError: 'gain_i')"),
]


@pytest.mark.parametrize("what, text, key, message", CASES, ids=[c[0] for c in CASES])
def test_bad_metadata_is_one_line_naming_file_line_and_field(tmp_path: Path, what: str, text: str, key: str,
                                                             message: str) -> None:
    p = tmp_path / "teacher.csv"
    p.write_text(text)
    with pytest.raises(TeacherMetadataError) as info:
        read_teacher(p)
    assert str(info.value) == f"{p}:{LINES[key]}: {message}"


def test_good_metadata_comes_back_as_numbers() -> None:
    tch = read_teacher(WALK6)
    post = metadata.posture(tch)
    assert post["laj1"] == pytest.approx(_json("posture")["laj1"]) and set(post) == set(_json("posture"))
    assert metadata.servo_kp(tch) == _json("open_loop")["servo_kp"] == 40.0   # the bridge's gain: walk6 is tuned in the server's loop
    assert metadata.ramp_s(tch, 7.0) == _json("open_loop")["ramp_s"] == 1.0
    hr = metadata.heading_reflex(tch)
    assert (hr.gain, hr.gain_i, hr.u_max) == (0.5, 0.5, 0.1)
    assert metadata.open_loop_figures(tch)["falls"] == 0


def test_absent_metadata_gives_the_defaults() -> None:
    bare = "\n".join(ln for ln in TEXT.splitlines() if not re.match(r"# (posture|open_loop|search|heading_reflex):", ln))
    tch = parse_teacher(bare + "\n", "bare.csv")
    assert metadata.posture(tch) == {} and metadata.servo_kp(tch) is None and metadata.heading_reflex(tch) is None
    assert metadata.ramp_s(tch, 0.75) == 0.75


def test_a_gait_parameter_file_gets_the_same_checks(tmp_path: Path) -> None:
    """The .json a teacher CSV is made from (teachers.gait), as walk_eval reads it."""
    d = json.loads((ROOT / "teachers" / "walk6.json").read_text())
    d["meta"]["open_loop"]["servo_kp"] = 1e9
    with pytest.raises(TeacherMetadataError) as info:
        metadata.check_objects(d["meta"], "walk6.json")
    assert str(info.value) == "walk6.json: open_loop: servo_kp = 1e+09 1/s is out of range (0, 100) 1/s"
