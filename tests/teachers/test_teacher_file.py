"""The teacher CSV reader/writer: round trips, hand-written files, and every bad-input rule.

Fixtures are written here as text (not by the writer), so the reader is checked against an
independent description of the format (teachers/README.md).
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from teachers import atomic
from teachers.teacher_file import (
    Teacher,
    TeacherColumnError,
    TeacherFileError,
    TeacherFormatError,
    TeacherMetadataError,
    TeacherPeriodError,
    TeacherTimeError,
    TeacherValueError,
    format_teacher,
    parse_teacher,
    read_teacher,
    write_teacher,
)

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable

PERIOD = 0.5
DT = 0.02  # 25 samples per period


def angles(t: float) -> list[float]:
    """A hip/knee pair well inside the SimSpark limits: 0.3 + 0.2 sin, -0.8 + 0.3 cos."""
    w = 2 * math.pi / PERIOD
    return [0.3 + 0.2 * math.sin(w * t), -0.8 + 0.3 * math.cos(w * t) + 0.05 * math.cos(2 * w * t)]


def rows(n: int = 100, dt: float = DT) -> list[str]:
    return [",".join([f"{k * dt:.6f}"] + [f"{v:.6f}" for v in angles(k * dt)]) for k in range(n)]


PREAMBLE = ["# period: 0.5", "# source: hand-written test fixture", "# a free comment line without a key"]
HEADER = "t,rlj3,rlj4"
FIRST_ROW_LINE = len(PREAMBLE) + 2  # 1-based line of the first data row


def text(preamble: list[str] | None = None, header: str = HEADER, body: list[str] | None = None) -> str:
    lines = (PREAMBLE if preamble is None else preamble) + [header] + (rows() if body is None else body)
    return "\n".join(lines) + "\n"


def write(tmp_path: Path, content: str, name: str = "teacher.csv") -> Path:
    p = tmp_path / name
    p.write_text(content, encoding="utf-8")
    return p


def expect_error(tmp_path: Path, content: str, exc_type: type[TeacherFileError], line: int | None, fragment: str) -> TeacherFileError:
    p = write(tmp_path, content)
    with pytest.raises(exc_type) as info:
        read_teacher(p)
    err = info.value
    msg = str(err)
    assert "\n" not in msg
    assert err.line == line, msg
    prefix = f"{p}:{line}: " if line is not None else f"{p}: "
    assert msg.startswith(prefix), msg
    assert fragment in msg, msg
    return err


# ----------------------------------------------------------------------------------- good files
def test_hand_written_file_reads_back_exactly(tmp_path: Path) -> None:
    p = write(tmp_path, text())
    tch = read_teacher(p)
    assert tch.joints == ("rlj3", "rlj4")
    assert tch.period == 0.5
    assert tch.metadata == {"source": "hand-written test fixture"}
    assert tch.n_samples == 100
    assert tch.dt == pytest.approx(DT, rel=1e-12)
    assert tch.duration == pytest.approx(2.0)
    np.testing.assert_allclose(tch.t, np.arange(100) * DT, atol=5e-7)
    expected = np.array([angles(k * DT) for k in range(100)])
    np.testing.assert_allclose(tch.q, expected, atol=5e-7)  # 6 decimals in the file
    np.testing.assert_allclose(tch.column("rlj4"), expected[:, 1], atol=5e-7)
    # measured independently of the declared value
    assert tch.period_measured == pytest.approx(PERIOD, rel=1e-3)


def test_tolerated_variations(tmp_path: Path) -> None:
    """CRLF line ends, a BOM, spaces around fields, blank and comment lines between rows, '0.5 s'."""
    body = rows()
    body.insert(10, "")
    body.insert(20, "# a comment between rows")
    body = [r.replace(",", " , ") for r in body]
    content = text(preamble=["# period: 0.5 s", "#source:   spaced out  "], header=" t , rlj3 , rlj4 ", body=body)
    p = tmp_path / "crlf.csv"
    p.write_bytes(b"\xef\xbb\xbf" + content.replace("\n", "\r\n").encode())
    tch = read_teacher(p)
    assert tch.n_samples == 100 and tch.period == 0.5 and tch.source == "spaced out"


def test_period_is_measured_when_not_declared(tmp_path: Path) -> None:
    p = write(tmp_path, text(preamble=["# source: no period line"]))
    tch = read_teacher(p)
    assert tch.period == pytest.approx(PERIOD, rel=2e-3)
    assert "period" not in tch.metadata


def test_writer_round_trip(tmp_path: Path) -> None:
    t = np.arange(400) * 0.005
    w = 2 * np.pi * 1.3
    q = np.stack([0.2 + 0.1 * np.sin(w * t), -0.5 + 0.2 * np.cos(w * t), 0.1 * np.sin(2 * w * t)], axis=1)
    meta = {"source": "round trip", "generator": "test", "seed": "7", "params": '{"a":[1,2]}'}
    tch = Teacher(joints=("llj3", "llj4", "llj5"), t=t, q=q, period=1 / 1.3, metadata=meta)
    p = tmp_path / "sub" / "rt.csv"
    write_teacher(p, tch)
    back = read_teacher(p)
    assert back.joints == tch.joints
    assert back.period == pytest.approx(1 / 1.3, rel=1e-11)
    assert back.metadata == meta
    np.testing.assert_allclose(back.t, t, atol=1e-9)
    np.testing.assert_allclose(back.q, q, atol=1e-9)
    assert [f.name for f in p.parent.iterdir()] == ["rt.csv"]  # no temporary left behind
    # the text the writer produced is what the README describes: '#' lines, then t,<joints>
    lines = p.read_text().splitlines()
    assert lines[0] == "# format: cpgwalk-teacher 1"
    assert lines[1].startswith("# period: 0.769230769")
    assert lines[2] == "# source: round trip"
    assert lines[6] == "t,llj3,llj4,llj5"


def test_writer_refuses_an_invalid_teacher_and_keeps_the_good_file(tmp_path: Path) -> None:
    good = tmp_path / "t.csv"
    good.write_text(text())
    before = good.read_bytes()
    t = np.arange(100) * DT
    q = np.array([angles(x) for x in t])
    q[37, 1] = np.nan
    bad = Teacher(joints=("rlj3", "rlj4"), t=t, q=q, period=PERIOD, metadata={"source": "x"})
    with pytest.raises(TeacherValueError) as info:
        write_teacher(good, bad)
    # the writer puts 3 "#" lines (format, period, source) and the header first: row 37 is line 42
    assert str(info.value).startswith(f"{good}:42: rlj4 is NaN")
    assert good.read_bytes() == before
    assert sorted(f.name for f in tmp_path.iterdir()) == ["t.csv"]


def test_writer_refuses_multi_line_metadata() -> None:
    t = np.arange(100) * DT
    tch = Teacher(("rlj3", "rlj4"), t, np.array([angles(x) for x in t]), PERIOD, {"source": "a\nb"})
    with pytest.raises(ValueError, match="one line"):
        format_teacher(tch)


def test_atomic_write_leaves_target_alone_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "x.txt"
    target.write_text("good")
    with pytest.raises(RuntimeError):
        with atomic.atomic_path(target) as tmp:
            tmp.write_text("half a fil")
            raise RuntimeError("disk full")
    assert target.read_text() == "good"
    assert [f.name for f in tmp_path.iterdir()] == ["x.txt"]
    atomic.write_text(target, "new")
    assert target.read_text() == "new"
    assert (target.stat().st_mode & 0o777) == (0o666 & ~_umask())


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


# ------------------------------------------------------------------------------------ bad input
def test_missing_column(tmp_path: Path) -> None:
    body = rows()
    body[5] = ",".join(body[5].split(",")[:2])
    expect_error(tmp_path, text(body=body), TeacherColumnError, FIRST_ROW_LINE + 5, "missing column: 2 values for 3 columns (no rlj4)")


def test_extra_column(tmp_path: Path) -> None:
    body = rows()
    body[7] += ",0.1"
    expect_error(tmp_path, text(body=body), TeacherColumnError, FIRST_ROW_LINE + 7, "extra column")


def test_not_a_number(tmp_path: Path) -> None:
    body = rows()
    body[3] = body[3].replace(body[3].split(",")[2], "0.1x")
    expect_error(tmp_path, text(body=body), TeacherFormatError, FIRST_ROW_LINE + 3, "rlj4: '0.1x' is not a number")


def test_empty_field(tmp_path: Path) -> None:
    body = rows()
    f = body[9].split(",")
    f[1] = ""
    body[9] = ",".join(f)
    expect_error(tmp_path, text(body=body), TeacherFormatError, FIRST_ROW_LINE + 9, "rlj3 is empty")


@pytest.mark.parametrize("token,kind", [("nan", "NaN"), ("NaN", "NaN"), ("inf", "infinite"), ("-Infinity", "infinite")])
def test_nan_and_inf(tmp_path: Path, token: str, kind: str) -> None:
    body = rows()
    f = body[42].split(",")
    f[1] = token
    body[42] = ",".join(f)
    expect_error(tmp_path, text(body=body), TeacherValueError, FIRST_ROW_LINE + 42, f"rlj3 is {kind}")


def test_nan_time(tmp_path: Path) -> None:
    body = rows()
    body[0] = "nan" + body[0][len("0.000000"):]
    expect_error(tmp_path, text(body=body), TeacherValueError, FIRST_ROW_LINE, "t is NaN")


def test_time_repeats(tmp_path: Path) -> None:
    body = rows()
    body[11] = body[10]
    expect_error(tmp_path, text(body=body), TeacherTimeError, FIRST_ROW_LINE + 11, "time does not increase: t = 0.2 s after t = 0.2 s")


def test_time_goes_back(tmp_path: Path) -> None:
    body = rows()
    body[21] = "0.390000," + body[21].split(",", 1)[1]  # row 20 is at t = 0.40
    expect_error(tmp_path, text(body=body), TeacherTimeError, FIRST_ROW_LINE + 21, "time does not increase: t = 0.39 s after t = 0.4 s")


def test_non_uniform_step(tmp_path: Path) -> None:
    body = rows()
    del body[30]  # one lost sample: a step of 2 dt
    expect_error(tmp_path, text(body=body), TeacherTimeError, FIRST_ROW_LINE + 30, "non-uniform time step: 0.04 s here, 0.02 s at the start")


def test_slow_clock_drift_is_caught(tmp_path: Path) -> None:
    """Steps each within the per-step tolerance can still add up to a lost sample."""
    # first step dt, then every step 0.09 % longer (tolerance 0.1 %): the time is half a step off
    # the grid once 0.0009 * (k - 1) > 0.5, i.e. at row k = 557
    times = [0.0] + [k * DT + 0.0009 * (k - 1) * DT for k in range(1, 800)]
    body = [f"{tk:.9f}," + r.split(",", 1)[1] for tk, r in zip(times, rows(n=800))]
    expect_error(tmp_path, text(body=body), TeacherTimeError, FIRST_ROW_LINE + 557, "time drifts off the uniform grid")


def test_unknown_joint_name(tmp_path: Path) -> None:
    err = expect_error(tmp_path, text(header="t,rlj3,RLJ4"), TeacherColumnError, len(PREAMBLE) + 1, "unknown joint 'RLJ4' in column 3 (did you mean 'rlj4'?)")
    assert "rlj4" in str(err) and "llj6" in str(err)


def test_duplicate_joint(tmp_path: Path) -> None:
    expect_error(tmp_path, text(header="t,rlj3,rlj3"), TeacherColumnError, len(PREAMBLE) + 1, "joint 'rlj3' named twice")


def test_header_without_time_column(tmp_path: Path) -> None:
    expect_error(tmp_path, text(header="sec,rlj3,rlj4"), TeacherColumnError, len(PREAMBLE) + 1,
                 "first column must be the time 't' (or 'time', 'time_s'), not 'sec'")


@pytest.mark.parametrize("name", ["time", "time_s"])
def test_the_time_column_may_be_named_time_or_time_s(tmp_path: Path, name: str) -> None:
    """The names users write (sim replay takes the same ones): the same teacher as with 't'."""
    a = read_teacher(write(tmp_path, text(), "t.csv"))
    b = read_teacher(write(tmp_path, text(header=f"{name},rlj3,rlj4"), f"{name}.csv"))
    assert b.joints == a.joints and np.array_equal(b.t, a.t) and np.array_equal(b.q, a.q)


def test_data_without_header(tmp_path: Path) -> None:
    content = "\n".join(PREAMBLE + rows()) + "\n"
    expect_error(tmp_path, content, TeacherFormatError, len(PREAMBLE) + 1, "data before the header row")


def test_header_only(tmp_path: Path) -> None:
    expect_error(tmp_path, text(body=[]), TeacherPeriodError, len(PREAMBLE) + 1, "too short: 0 data row(s)")


def test_empty_file(tmp_path: Path) -> None:
    expect_error(tmp_path, "", TeacherFormatError, 1, "no header row")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TeacherFormatError) as info:
        read_teacher(tmp_path / "nope.csv")
    assert str(info.value) == f"{tmp_path / 'nope.csv'}: cannot read the file (No such file or directory)"


def test_not_utf8(tmp_path: Path) -> None:
    p = tmp_path / "latin1.csv"
    p.write_bytes(text().encode().replace(b"hand-written", b"hand-wr\xeftten"))
    with pytest.raises(TeacherFormatError) as info:
        read_teacher(p)
    assert str(info.value) == f"{p}:2: not UTF-8 text"


def test_out_of_joint_limits(tmp_path: Path) -> None:
    body = rows()
    f = body[50].split(",")
    f[2] = "0.100000"  # a knee cannot bend backwards by 0.1 rad (limit +1 deg)
    body[50] = ",".join(f)
    expect_error(tmp_path, text(body=body), TeacherValueError, FIRST_ROW_LINE + 50, "rlj4 = 0.1 rad is outside the joint's limits [-2.2689, 0.0175] rad")


def test_too_short(tmp_path: Path) -> None:
    # 49 rows of 0.02 s = 0.98 s < 2 periods of 0.5 s; the error points at the last row
    expect_error(tmp_path, text(body=rows(n=49)), TeacherPeriodError, FIRST_ROW_LINE + 48, "too short: the data end here after 0.98 s = 1.96 periods")


def test_exactly_two_periods_is_enough(tmp_path: Path) -> None:
    assert read_teacher(write(tmp_path, text(body=rows(n=50)))).n_periods == pytest.approx(2.0)


def test_no_detectable_period_undeclared(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    body = [f"{k * DT:.6f},{0.3 + 0.1 * rng.standard_normal():.6f},{-0.8 + 0.1 * rng.standard_normal():.6f}" for k in range(300)]
    expect_error(tmp_path, text(preamble=["# source: noise"], body=body), TeacherPeriodError, 2, "no '# period:' line and no detectable period")


def test_no_detectable_period_declared(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    body = [f"{k * DT:.6f},{0.3 + 0.1 * rng.standard_normal():.6f},{-0.8 + 0.1 * rng.standard_normal():.6f}" for k in range(300)]
    expect_error(tmp_path, text(body=body), TeacherPeriodError, 1, "no detectable period in the data (declared 0.5 s")


def test_constant_signal_has_no_period(tmp_path: Path) -> None:
    body = [f"{k * DT:.6f},0.3,-0.8" for k in range(300)]
    expect_error(tmp_path, text(body=body), TeacherPeriodError, 1, "no detectable period")


def test_declared_period_disagrees_with_data(tmp_path: Path) -> None:
    expect_error(tmp_path, text(preamble=["# source: x", "# period: 0.4"]), TeacherPeriodError, 2, "declared period 0.4 s, but the data repeat every 0.5 s")


@pytest.mark.parametrize("value", ["abc", "-0.5", "0", "nan", ""])
def test_bad_period_value(tmp_path: Path, value: str) -> None:
    expect_error(tmp_path, text(preamble=["# source: x", f"# period: {value}"]), TeacherMetadataError, 2, "period")


def test_period_too_few_samples(tmp_path: Path) -> None:
    expect_error(tmp_path, text(preamble=["# source: x", "# period: 0.1"]), TeacherPeriodError, 2, "only 5 samples of 0.02 s")


def test_duplicate_metadata_key(tmp_path: Path) -> None:
    expect_error(tmp_path, text(preamble=["# period: 0.5", "# source: a", "# Source: b"]), TeacherMetadataError, 3, "'source' given twice (first on line 2)")


def test_source_is_required(tmp_path: Path) -> None:
    expect_error(tmp_path, text(preamble=["# period: 0.5"]), TeacherMetadataError, 1, "no '# source: ...' line")


def test_unknown_format_version(tmp_path: Path) -> None:
    expect_error(tmp_path, text(preamble=["# format: cpgwalk-teacher 9"] + PREAMBLE), TeacherMetadataError, 1, "unknown format")


def test_parse_teacher_names_the_given_path() -> None:
    with pytest.raises(TeacherColumnError, match=r"^walk\.csv:4: unknown joint 'x'"):
        parse_teacher(text(header="t,x"), "walk.csv")


# ----------------------------------------------------------------------------------------- CLI
def test_check_cli(tmp_path: Path) -> None:
    good = write(tmp_path, text(), "good.csv")
    body = rows()
    body[2] = body[2] + ",1"
    bad = write(tmp_path, text(body=body), "bad.csv")
    r = subprocess.run([PY, "-m", "teachers.teacher_file", str(good), str(bad)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert r.stdout.startswith(f"{good}: ok: 2 joints (rlj3,rlj4), 100 rows, dt 0.02 s, period 0.5 s")
    assert r.stderr.splitlines() == [f"{bad}:{FIRST_ROW_LINE + 2}: extra column: 4 values for 3 columns (t, rlj3, rlj4)"]


def test_readme_example_is_what_the_reader_reads() -> None:
    """teachers/README.md's example block, completed with its stated formula, parses to it."""
    readme = (ROOT / "teachers" / "README.md").read_text()
    block = readme.split("Example (two joints", 1)[1].split("```", 2)[1].strip("\n").splitlines()
    assert block[-1] == "..."
    w = 2 * math.pi * 1.6
    rest = [f"{k * 0.005:.9f},{0.4 + 0.25 * math.cos(w * k * 0.005):.9f},{-0.8 - 0.15 * math.cos(w * k * 0.005 - 1.0):.9f}"
            for k in range(3, 250)]
    tch = parse_teacher("\n".join(block[:-1] + rest) + "\n", "README.md")
    assert tch.joints == ("llj3", "llj4") and tch.period == 0.625 and tch.n_samples == 250
    t = tch.t[:3]
    np.testing.assert_allclose(tch.q[:3, 0], 0.4 + 0.25 * np.cos(w * t), atol=1e-9)
    np.testing.assert_allclose(tch.q[:3, 1], -0.8 - 0.15 * np.cos(w * t - 1.0), atol=1e-9)


# ------------------------------------------------------------------------------- size bounds
def test_a_file_past_the_size_bound_is_refused_before_it_is_read(tmp_path: Path) -> None:
    """A 700 MB file (sparse: no disk used) is refused by its size alone, without reading it:
    tracemalloc sees no allocation anywhere near the file's size (numpy reports to it too)."""
    import tracemalloc

    from teachers.teacher_file import MAX_FILE_BYTES
    p = tmp_path / "huge.csv"
    with open(p, "wb") as fh:
        fh.write(text().encode())
        fh.truncate(700 * 2**20)
    tracemalloc.start()
    try:
        with pytest.raises(TeacherFormatError) as info:
            read_teacher(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(info.value)
    assert msg.startswith(f"{p}: {700 * 2**20} bytes (700 MiB): a teacher file may have at most {MAX_FILE_BYTES // 2**20} MiB"), msg
    assert "\n" not in msg
    assert peak < 1 << 20, peak


def test_too_many_rows_is_refused_at_the_row_past_the_bound(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import teachers.teacher_file as tf
    monkeypatch.setattr(tf, "MAX_ROWS", 60)
    expect_error(tmp_path, text(), TeacherFormatError, FIRST_ROW_LINE + 60, "more than 60 data rows")


def test_rows_are_parsed_into_arrays_not_python_lists() -> None:
    """200 000 rows fed to the row parser one line at a time (generated on the fly, so only the
    parser's own allocations are traced): at most 100 bytes a row for t + 2 joints, i.e. float
    arrays (24 bytes a row, twice while they are joined and copied out); one Python list of floats
    per row, as before, is about 150 bytes a row before the array is even made."""
    import tracemalloc

    import teachers.teacher_file as tf
    n, dt = 200_000, PERIOD / 25
    lines = (f"{k * dt:.6f},{0.3 + 0.2 * math.sin(2 * math.pi * k / 25):.6f},-0.8" for k in range(n))
    tracemalloc.start()
    try:
        t, q, where = tf._parse_rows(lines, 0, ("rlj3", "rlj4"), "<generated>")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert t.shape == (n,) and q.shape == (n, 2) and where == [2, n + 1]
    assert t[-1] == pytest.approx((n - 1) * dt) and q[-1, 1] == -0.8
    assert peak < 100 * n, peak / n


@pytest.mark.parametrize("kind", ["dir", "fifo"])
def test_a_directory_or_a_fifo_is_refused_without_opening_it(tmp_path: Path, kind: str) -> None:
    p = tmp_path / "teacher.csv"
    if kind == "dir":
        p.mkdir()
    else:
        os.mkfifo(p)   # opening it for reading would block until a writer came
    with pytest.raises(TeacherFormatError) as info:
        read_teacher(p)
    assert str(info.value) == f"{p}: {'a directory' if kind == 'dir' else 'not a regular file'}; a teacher is a CSV file"


# ------------------------------------------------------------------------ ticks per period
def test_a_teacher_too_fast_for_the_controller_tick_is_refused_with_the_numbers(tmp_path: Path) -> None:
    """20 Hz sampled at 1 ms is a fine file (50 samples a period), but at the HIL's 20 ms tick the
    controller would see 2.5 samples a period."""
    from teachers.teacher_file import check_ticks
    period, dt = 0.05, 0.001
    body = [f"{k * dt:.6f},{0.3 + 0.2 * math.sin(2 * math.pi * k * dt / period):.6f}" for k in range(200)]
    tch = read_teacher(write(tmp_path, text(preamble=["# period: 0.05", "# source: a 20 Hz test"], header="t,rlj3", body=body)))
    with pytest.raises(TeacherPeriodError) as info:
        check_ticks(tch, 0.020)
    assert str(info.value) == (f"{tch.path}:1: period 0.05 s (20 Hz) is only 2.5 controller ticks of 20 ms; the "
                               "controller needs at least 8 ticks per period (a period of at least 0.16 s at this tick)")
    check_ticks(tch, 0.005, max_omega=None)   # 10 ticks a period: fine offline
    with pytest.raises(TeacherPeriodError, match=r"omega = 125.7 rad/s, beyond the 65.535 rad/s"):
        check_ticks(tch, 0.005)                   # but not on the bus: CTRL_STATUS.omega ends at 65.535
    check_ticks(read_teacher(write(tmp_path, text(), "ok.csv")), 0.020)   # 0.5 s: 25 ticks
