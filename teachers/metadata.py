"""The JSON values of a teacher file's metadata lines, read and checked in one place.

    # posture: {"laj1": -0.246, ...}     joints outside the file's columns, rad (held while walking)
    # open_loop: {"servo_kp": 50.0, "ramp_s": 1.0, ...}   how its open-loop figures were measured
    # search: {"ramp_s": 1.0, ...}                        how teachers.search made it
    # heading_reflex: {"gain": 0.5, "gain_i": 0.5, "u_max": 0.1}   teachers.heading

The reader (teachers.teacher_file.parse_teacher) checks them all, so a file with a bad value is
refused when it is read, and hil.demo, teachers.walk_eval and the tests take the values through
the accessors below, which check again (a Teacher can also be built in memory). Every problem is
a TeacherMetadataError, one line: `FILE:LINE: <key>: <field>: <what is wrong>`. Only the fields
that something reads are checked; the rest (figures such as speed_m_s) are carried as they are.
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from typing import Any

from teachers.nao_joints import JOINT_NAMES, JOINTS

# The server's physics step (sim/reference/physics.json, WorldOptions.dt): the simulator's P servo
# q += kp dt (target - q) overshoots for kp dt > 1 and diverges for kp dt >= 2.
SERVO_DT_S = 0.02
SERVO_KP_MAX = 2.0 / SERVO_DT_S      # 1/s, exclusive
RAMP_S_MAX = 10.0                    # s: a blend-in longer than this is a unit mistake (ms?)
LIMIT_SLACK_RAD = 1e-6
JSON_KEYS = ("posture", "open_loop", "search", "heading_reflex")


def _error(path: str | os.PathLike[str], line: int | None, message: str) -> Exception:
    from teachers.teacher_file import TeacherMetadataError   # (teacher_file imports this module)
    return TeacherMetadataError(path, line, message)


def _load(meta: Mapping[str, str], lines: Mapping[str, int], path: str | os.PathLike[str], key: str,
          kind: type = dict) -> Any:
    """The JSON value of `key` (None when absent), which must be of `kind`."""
    if key not in meta:
        return None
    text = meta[key]
    try:
        v = json.loads(text)
    except ValueError as e:
        raise _error(path, lines.get(key), f"{key}: not JSON ({getattr(e, 'msg', e)})") from None
    if not isinstance(v, kind):
        want = "an object {...}" if kind is dict else kind.__name__
        got = {list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(type(v), type(v).__name__)
        raise _error(path, lines.get(key), f"{key}: must be {want}, not {got} ({_short(text)})")
    return v


def _short(text: str, n: int = 40) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def _number(v: Any) -> float | None:
    """v as a finite float, or None if it is not one (booleans are not numbers here)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _field(obj: Mapping[str, Any], key: str, name: str, lo: float, hi: float, open_ends: str,
           path: str | os.PathLike[str], line: int | None, unit: str) -> float | None:
    """obj[name] as a number in the range lo..hi (open_ends: "" closed, "(" / ")" / "()" open there)."""
    if name not in obj or obj[name] is None:
        return None
    f = _number(obj[name])
    if f is None:
        raise _error(path, line, f"{key}: {name}: {obj[name]!r} is not a finite number")
    ok_lo = f > lo if "(" in open_ends else f >= lo
    ok_hi = f < hi if ")" in open_ends else f <= hi
    if not (ok_lo and ok_hi):
        rng = f"{'(' if '(' in open_ends else '['}{lo:g}, {hi:g}{')' if ')' in open_ends else ']'}"
        raise _error(path, line, f"{key}: {name} = {f:g} {unit} is out of range {rng} {unit}")
    return f


def posture_of(meta: Mapping[str, str], lines: Mapping[str, int], path: str | os.PathLike[str]) -> dict[str, float]:
    obj = _load(meta, lines, path, "posture")
    if obj is None:
        return {}
    line = lines.get("posture")
    out: dict[str, float] = {}
    for j, v in obj.items():
        if j not in JOINTS:
            hint = f" (did you mean {j.lower()!r}?)" if j.lower() in JOINTS else ""
            raise _error(path, line, f"posture: unknown joint {j!r}{hint}; SimSpark joint names are {', '.join(JOINT_NAMES)}")
        f = _number(v)
        if f is None:
            raise _error(path, line, f"posture: {j} = {v!r} is not a finite number of rad")
        spec = JOINTS[j]
        if not spec.lower_rad - LIMIT_SLACK_RAD <= f <= spec.upper_rad + LIMIT_SLACK_RAD:
            raise _error(path, line, f"posture: {j} = {f:.6g} rad is outside the joint's limits "
                                     f"[{spec.lower_rad:.4f}, {spec.upper_rad:.4f}] rad")
        out[j] = f
    return out


def _run_params(meta: Mapping[str, str], lines: Mapping[str, int], path: str | os.PathLike[str],
                key: str) -> dict[str, float | None]:
    obj = _load(meta, lines, path, key)
    if obj is None:
        return {"servo_kp": None, "ramp_s": None}
    line = lines.get(key)
    return {"servo_kp": _field(obj, key, "servo_kp", 0.0, SERVO_KP_MAX, "()", path, line, "1/s"),
            "ramp_s": _field(obj, key, "ramp_s", 0.0, RAMP_S_MAX, "", path, line, "s")}


def check_metadata(meta: Mapping[str, str], lines: Mapping[str, int], path: str | os.PathLike[str]) -> None:
    """Every JSON metadata value a tool reads (raises TeacherMetadataError, one line)."""
    posture_of(meta, lines, path)
    for key in ("open_loop", "search"):
        _run_params(meta, lines, path, key)
    heading_reflex_of(meta, lines, path)


def heading_reflex_of(meta: Mapping[str, str], lines: Mapping[str, int], path: str | os.PathLike[str]) -> Any:
    from teachers.heading import HeadingError, HeadingParams
    obj = _load(meta, lines, path, "heading_reflex")
    if obj is None:
        return None
    try:
        return HeadingParams.from_json(obj, "heading_reflex")
    except HeadingError as e:
        msg = str(e).removeprefix("heading_reflex: ").removeprefix("heading reflex: ")
        raise _error(path, lines.get("heading_reflex"), f"heading_reflex: {msg}") from None


def check_objects(meta: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """The same checks on the `meta` object of a gait parameter file (teachers.gait: the .json
    a teacher CSV is made from), whose values are JSON already."""
    as_text = {k: json.dumps(v) for k, v in meta.items() if k in JSON_KEYS and v is not None}
    check_metadata(as_text, {}, path)


# ------------------------------------------------------------------------- accessors on a Teacher
def _parts(tch: Any) -> tuple[Mapping[str, str], Mapping[str, int], str]:
    return tch.metadata, getattr(tch, "metadata_lines", {}), str(tch.path or "<teacher>")


def posture(tch: Any) -> dict[str, float]:
    """The `posture` joints and angles (rad), {} when the file has none."""
    return posture_of(*_parts(tch))


def servo_kp(tch: Any) -> float | None:
    """The servo gain (1/s) the teacher's open-loop figures were measured with, if it says."""
    return _run_params(*_parts(tch), "open_loop")["servo_kp"]


def ramp_s(tch: Any, default: float) -> float:
    """The blend-in time (s) it was evaluated with: open_loop's, else search's; 0 / none: default."""
    for key in ("open_loop", "search"):
        v = _run_params(*_parts(tch), key)["ramp_s"]
        if v:
            return v
    return default


def heading_reflex(tch: Any) -> Any:
    """teachers.heading.HeadingParams of the `heading_reflex` line, or None."""
    return heading_reflex_of(*_parts(tch))


def open_loop_figures(tch: Any) -> dict[str, Any]:
    """The whole `open_loop` object ({} when absent), its servo_kp and ramp_s checked."""
    meta, lines, path = _parts(tch)
    _run_params(meta, lines, path, "open_loop")
    return dict(_load(meta, lines, path, "open_loop") or {})
