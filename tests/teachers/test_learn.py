"""`python -m teachers.learn`: bad input writes nothing; end to end on the synthetic teacher."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from teachers.make_synthetic import make_teacher
from teachers.nao_joints import JOINTS

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def learn(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, "-m", "teachers.learn", *args, "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def good_rows(n: int = 400, dt: float = 0.005) -> list[str]:
    out = []
    for k in range(n):
        t = k * dt
        w = 2 * math.pi * 1.6
        out.append(f"{t:.6f},{0.4 + 0.25 * math.cos(w * t):.6f},{-0.8 + 0.3 * math.cos(w * t - 2):.6f}")
    return out


def teacher_text(rows: list[str], period: str | None = "0.625") -> str:
    head = ["# source: test"] + ([f"# period: {period}"] if period else []) + ["t,llj3,llj4"]
    return "\n".join(head + rows) + "\n"


def _noise_rows() -> list[str]:
    rng = np.random.default_rng(1)
    return [f"{k * 0.005:.6f},{0.4 + 0.05 * rng.standard_normal():.6f},{-0.8 + 0.05 * rng.standard_normal():.6f}" for k in range(400)]


def _edit(rows: list[str], i: int, new: str) -> list[str]:
    rows = list(rows)
    rows[i] = new
    return rows


BAD = {
    # name: (rows, period, expected line, fragment); data rows start on line 4
    "missing column": (_edit(good_rows(), 10, "0.050000,0.3"), "0.625", 14, "missing column"),
    "nan": (_edit(good_rows(), 20, "0.100000,nan,-0.8"), "0.625", 24, "llj3 is NaN"),
    "time not increasing": (_edit(good_rows(), 30, "0.140000,0.3,-0.8"), "0.625", 34, "time does not increase"),
    "no detectable period": (_noise_rows(), None, 2, "no detectable period"),  # the header row
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_teacher_one_line_error_and_nothing_written(tmp_path: Path, case: str) -> None:
    rows, period, line, fragment = BAD[case]
    f = tmp_path / "bad.csv"
    f.write_text(teacher_text(rows, period))
    out = tmp_path / "out"
    r = learn(str(f), "--out", str(out))
    assert r.returncode == 1
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"{f}:{line}: ") and fragment in lines[0], lines[0]
    assert not out.exists()


def test_failed_run_keeps_previous_results(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    for name in ("fig2_rhythm.png", "fig3_joints.png", "summary.json"):
        (out / name).write_text("previous")
    f = tmp_path / "bad.csv"
    f.write_text(teacher_text(BAD["nan"][0]))
    assert learn(str(f), "--out", str(out)).returncode == 1
    assert sorted((p.name, p.read_text()) for p in out.iterdir()) == [
        ("fig2_rhythm.png", "previous"), ("fig3_joints.png", "previous"), ("summary.json", "previous")]


@pytest.mark.parametrize("args,fragment", [
    (["--tick-ms", "0"], "--tick-ms must be positive"),
    (["--tick-ms", "abc"], "--tick-ms must be a number"),
    (["--rhythm-joint", "rlj3"], "--rhythm-joint 'rlj3' is not a column"),
    (["--free-s", "2"], "too short to measure a phase drift"),
    (["--max-learn-s", "1e9"], "more than this command records"),
    (["--tick-ms", "20", "--substeps", "7"], "CPG_E_TIMING"),  # 20000 us do not divide into 7
    (["--harmonics", "9"], "CPG_E_HARMONICS"),
])
def test_bad_options(tmp_path: Path, args: list[str], fragment: str) -> None:
    f = tmp_path / "ok.csv"
    f.write_text(teacher_text(good_rows()))
    out = tmp_path / "out"
    r = learn(str(f), "--out", str(out), *args)
    assert r.returncode == 2, r.stderr
    assert fragment in r.stderr.strip().splitlines()[-1], r.stderr
    assert not out.exists()


def test_time_limit_is_a_clear_failure(tmp_path: Path) -> None:
    f = tmp_path / "ok.csv"
    f.write_text(teacher_text(good_rows()))
    out = tmp_path / "out"
    r = learn(str(f), "--out", str(out), "--max-learn-s", "3")
    assert r.returncode == 3
    last = r.stderr.strip().splitlines()
    assert len(last) == 1 and "did not reach free running within --max-learn-s 3 s" in last[0] and "nothing written" in last[0]
    assert not out.exists()


@pytest.mark.slow
def test_end_to_end_on_the_synthetic_teacher(tmp_path: Path) -> None:
    """The demo's two commands; then the figures are checked against the issue's acceptance and
    recomputed independently: the core run again through the firmware helper's batch driver
    (teachers.firmware.run), fed the file's rows by index arithmetic (20 ms ticks fall on every 4th
    5 ms row; 20 s hold 32 whole periods, so the loop is the row index modulo 4000), the metrics by
    plain numpy. The core is deterministic, so the figures must agree exactly."""
    csv = tmp_path / "teachers" / "synthetic_walk6.csv"
    out = tmp_path / "demo"
    r = subprocess.run([PY, "-m", "teachers.make_synthetic", "--out", str(csv)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    r = learn(str(csv), "--out", str(out), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "teacher off at" in r.stdout and "RMS error" in r.stdout
    for name in ("fig2_rhythm.png", "fig3_joints.png"):
        with Image.open(out / name) as im:
            im.verify()
        with Image.open(out / name) as im:
            assert im.format == "PNG" and im.size[0] > 800 and im.size[1] > 800
    fig = json.loads((out / "summary.json").read_text())

    from teachers.firmware import default_config, load, run, to_q27
    from teachers.teacher_file import read_teacher

    ffi, lib = load()
    tch = read_teacher(csv)
    joints = fig["teacher"]["joints"]
    assert list(tch.joints) == joints
    ctl = fig["controller"]
    assert ctl["tick_ms"] == 20 and tch.dt == pytest.approx(0.005) and tch.n_samples == 4000
    cfg = default_config(ffi, lib, len(joints))
    cfg.tick_us = 20000
    cfg.substeps = ctl["substeps"]
    cfg.n_harmonics = ctl["harmonics"]
    cfg.rhythm_joint = joints.index(ctl["rhythm_joint"])
    for j, name in enumerate(joints):
        cfg.lim_lo_q27[j] = int(to_q27(JOINTS[name].lower_rad))
        cfg.lim_hi_q27[j] = int(to_q27(JOINTS[name].upper_rad))
    cpg = ffi.new("cpg_t *")
    assert lib.cpg_init(cpg, cfg) == 0 and lib.cpg_learn(cpg) == 0
    n = int(round(fig["convergence"]["teacher_off_s"] / 0.02)) + 3000
    teach = tch.q[(4 * np.arange(n)) % 4000]
    outs, mode = run(ffi, lib, cpg, teach)
    first_free = int(np.argmax(mode == 3))
    assert mode[first_free] == 3
    assert (first_free + 1) * 0.02 == pytest.approx(fig["convergence"]["teacher_off_s"], abs=1e-9)
    free = slice(first_free + 1, first_free + 1 + 3000)  # 60 s
    amp = (tch.q.max(axis=0) - tch.q.min(axis=0)) / 2
    rms = 100 * np.sqrt(np.mean((outs[free] - teach[free]) ** 2, axis=0)) / amp
    got = np.array([fig["free_run"]["rms_pct"][j] for j in joints])
    np.testing.assert_allclose(got, rms, rtol=1e-9)

    # the acceptance (issue 2, item 4)
    assert fig["convergence"]["teacher_off_s"] <= 120
    assert fig["free_run"]["duration_s"] == pytest.approx(60, abs=0.05)
    assert fig["free_run"]["phase_drift_between_joints_rad"] <= 0.01
    for j in joints:
        assert fig["free_run"]["rms_pct"][j] <= 3.0, (j, fig["free_run"])


def test_rhythm_joint_is_the_largest_fundamental() -> None:
    from teachers.learn import pick_rhythm_joint
    from teachers.teacher_file import Teacher

    t = np.arange(1000) * 0.005
    w = 2 * np.pi * 1.6
    # joint 0 has the widest range, but mostly from its 2nd harmonic; joint 1 the largest fundamental
    q = np.stack([0.1 * np.cos(w * t) + 0.5 * np.cos(2 * w * t), -0.8 + 0.3 * np.sin(w * t), 0.2 * np.cos(w * t)], axis=1)
    tch = Teacher(("rlj3", "rlj4", "rlj5"), t, q, 0.625, {"source": "x"})
    assert pick_rhythm_joint(tch) == 1


def test_make_sine_is_the_papers_signal(tmp_path: Path) -> None:
    from teachers.teacher_file import read_teacher

    f = tmp_path / "s.csv"
    r = subprocess.run([PY, "-m", "teachers.make_sine", "--out", str(f)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    tch = read_teacher(f)
    assert tch.joints == ("hj1",) and tch.period == pytest.approx(2 * np.pi / 5)
    np.testing.assert_allclose(tch.q[:, 0], np.sin(5 * tch.t), atol=1e-9)
    assert tch.n_periods == pytest.approx(20, abs=0.01)
    bad = subprocess.run([PY, "-m", "teachers.make_sine", "--out", str(tmp_path / "x.csv"), "--amplitude", "3"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "does not fit hj1's limits" in bad.stderr and not (tmp_path / "x.csv").exists()
    f2 = tmp_path / "h2.csv"
    r = subprocess.run([PY, "-m", "teachers.make_sine", "--amplitude", "0.8", "--second", "0.4", "--out", str(f2)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    tch = read_teacher(f2)
    np.testing.assert_allclose(tch.q[:, 0], 0.8 * np.sin(5 * tch.t) + 0.4 * np.sin(10 * tch.t), atol=1e-9)
    assert tch.period == pytest.approx(2 * np.pi / 5) and tch.metadata["second_harmonic_rad"] == "0.4"
    # the peak of 2 sin x + 0.5 sin 2x is 2.20 rad, past hj1's 2.09 although each term fits
    bad = subprocess.run([PY, "-m", "teachers.make_sine", "--out", str(tmp_path / "y.csv"), "--amplitude", "2", "--second", "0.5"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "does not fit hj1's limits" in bad.stderr and not (tmp_path / "y.csv").exists()


@pytest.mark.slow
def test_per_joint_layout_reproduces_the_papers_figure_2(tmp_path: Path) -> None:
    """Issue 11, item 6 through the command with its defaults (no options but the layout): sin 5t
    learned from tau1 = 0.3 to within 0.1 % and kept within 0.1 % for 60 s after F = 0. The
    frequency is re-measured here from the zero crossings of an independent run of the core
    through the firmware helper's batch driver."""
    f = tmp_path / "sin5t.csv"
    subprocess.run([PY, "-m", "teachers.make_sine", "--out", str(f)], cwd=ROOT, check=True, capture_output=True, timeout=60)
    out = tmp_path / "pj"
    r = learn(str(f), "--layout", "per-joint", "--out", str(out), timeout=120)
    assert r.returncode == 0, r.stderr
    fig = json.loads((out / "summary.json").read_text())
    assert fig["controller"]["layout"] == "per-joint"
    assert fig["acceptance"]["omega_within_pct"] == 0.1
    assert fig["acceptance"]["omega_learned_ok"] and fig["acceptance"]["omega_kept_ok"], fig["free_run"]
    assert "readout" not in r.stdout and "RMS error" not in r.stdout  # two-layer fields
    for name in ("fig2_rhythm.png", "fig3_joints.png"):
        with Image.open(out / name) as im:
            im.verify()

    from teachers.firmware import default_config, load, run

    ffi, lib = load()
    cfg = default_config(ffi, lib, 1, "per_joint")
    cfg.lim_lo_q27[0], cfg.lim_hi_q27[0] = -(15 << 27), 15 << 27
    cpg = ffi.new("cpg_t *")
    assert lib.cpg_init(cpg, cfg) == 0 and lib.cpg_learn(cpg) == 0
    tick = 0.02
    t = np.arange(int(round(fig["convergence"]["teacher_off_s"] / tick)) + int(round(60 / tick))) * tick
    from teachers.playback import LoopedTeacher
    from teachers.teacher_file import read_teacher

    # the same samples the command fed (the file looped), so the deterministic core must agree
    y, mode = run(ffi, lib, cpg, LoopedTeacher(read_teacher(f)).at(t))
    first_free = int(np.argmax(mode == 3))
    assert (first_free + 1) * tick == pytest.approx(fig["convergence"]["teacher_off_s"], abs=1e-9)
    x = y[first_free + 1 :, 0]
    tt = t[first_free + 1 :]
    x = x - x.mean()
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    tc = tt[i] + (-x[i]) / (x[i + 1] - x[i]) * tick
    omega = 2 * np.pi * (tc.size - 1) / (tc[-1] - tc[0])
    assert omega == pytest.approx(5.0, rel=1e-3)
    assert omega == pytest.approx(fig["free_run"]["omega_learned_rad_s"]["hj1"], rel=1e-3)  # first 4 periods vs all 60 s


def test_per_joint_failure_names_only_per_joint_figures(tmp_path: Path) -> None:
    """The paper's layout has no readouts: its time-out line gives each oscillator's stage, omega
    and K, not the two-layer readout error."""
    f = tmp_path / "sin5t.csv"
    subprocess.run([PY, "-m", "teachers.make_sine", "--out", str(f)], cwd=ROOT, check=True, capture_output=True, timeout=60)
    r = learn(str(f), "--layout", "per-joint", "--max-learn-s", "5", "--out", str(tmp_path / "o"))
    assert r.returncode == 3
    last = r.stderr.strip().splitlines()
    assert len(last) == 1 and "did not reach free running within --max-learn-s 5 s" in last[0], r.stderr
    assert "hj1 adapt, omega" in last[0] and ", K 0.9" in last[0] and "readout" not in last[0], last[0]


@pytest.mark.slow
def test_two_layer_learns_two_harmonics_within_its_defaults(tmp_path: Path) -> None:
    """0.8 sin 5t + 0.4 sin 10t (made by the command) through the two-layer CPG with every default:
    exit 0 and the command's own acceptance line passes (teacher off <= 120 s, free-run RMS <= 3 %).
    The RMS is recomputed here from the teacher's formula against the core run again through the
    batch driver."""
    f = tmp_path / "h2.csv"
    subprocess.run([PY, "-m", "teachers.make_sine", "--amplitude", "0.8", "--second", "0.4", "--out", str(f)],
                   cwd=ROOT, check=True, capture_output=True, timeout=60)
    out = tmp_path / "h2"
    r = learn(str(f), "--out", str(out), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "[acceptance <= 120 s: ok]" in r.stdout and "FAIL" not in r.stdout, r.stdout
    fig = json.loads((out / "summary.json").read_text())
    assert all(v for k, v in fig["acceptance"].items() if k.endswith("_ok")), fig["acceptance"]

    from teachers.firmware import default_config, load, run

    ffi, lib = load()
    cfg = default_config(ffi, lib, 1)
    lo, hi = JOINTS["hj1"].lower_rad, JOINTS["hj1"].upper_rad
    cfg.lim_lo_q27[0], cfg.lim_hi_q27[0] = int(round(lo * 2**27)), int(round(hi * 2**27))
    cpg = ffi.new("cpg_t *")
    assert lib.cpg_init(cpg, cfg) == 0 and lib.cpg_learn(cpg) == 0
    tick = 0.02
    t = np.arange(int(180 / tick)) * tick
    q = 0.8 * np.sin(5 * t) + 0.4 * np.sin(10 * t)
    y, mode = run(ffi, lib, cpg, q[:, None])
    i_free = int(np.argmax(mode == 3))
    assert mode[i_free] == 3 and (i_free + 1) * tick == pytest.approx(fig["convergence"]["teacher_off_s"], abs=1e-9)
    w = slice(i_free + 1, i_free + 1 + int(round(60 / tick)))
    rms_pct = 100 * np.sqrt(np.mean((y[w, 0] - q[w]) ** 2)) / ((q.max() - q.min()) / 2)
    assert rms_pct <= 3.0
    assert rms_pct == pytest.approx(fig["free_run"]["rms_pct"]["hj1"], rel=0.05, abs=0.01)


def test_outputs_are_replaced_together_or_not_at_all(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure while making the last plot leaves the previous set of files as it was."""
    import teachers.plots
    from teachers.learn import write_outputs
    from tests.teachers.test_metrics_plots import fake_trace

    out = tmp_path / "out"
    out.mkdir()
    for name in ("fig2_rhythm.png", "fig3_joints.png", "summary.json"):
        (out / name).write_text("previous")

    def broken(*_a: object, **_k: object) -> None:
        raise RuntimeError("plotting failed")

    monkeypatch.setattr(teachers.plots, "plot_fig3", broken)
    fig = {"teacher": {"file": "x.csv"}, "free_run": {"rms_pct": {}}}
    with pytest.raises(RuntimeError):
        write_outputs(out, fake_trace(), fig)
    assert sorted((p.name, p.read_text()) for p in out.iterdir()) == [
        ("fig2_rhythm.png", "previous"), ("fig3_joints.png", "previous"), ("summary.json", "previous")]


def test_a_held_joint_is_reported_in_rad_not_percent(tmp_path: Path) -> None:
    """A joint the teacher holds still (rlj2 at 0.05 rad) has no amplitude to divide by and no
    phase: it is reported by its RMS in rad, and the moving joints' figures are unaffected."""
    from teachers.teacher_file import Teacher, write_teacher

    tch = make_teacher(duration=20)
    q = np.concatenate([tch.q, np.full((tch.n_samples, 1), 0.05)], axis=1)
    f = tmp_path / "held.csv"
    write_teacher(f, Teacher(tch.joints + ("rlj2",), tch.t, q, tch.period, tch.metadata))
    r = learn(str(f), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    fig = json.loads((tmp_path / "o" / "summary.json").read_text())
    fr = fig["free_run"]
    assert fr["held_joints"] == ["rlj2"] and fr["rms_pct"]["rlj2"] is None
    assert fr["rms_rad"]["rlj2"] < 1e-4  # the readout holds the offset
    assert all(v is not None and v <= 3.0 for k, v in fr["rms_pct"].items() if k != "rlj2")
    assert fr["phase_drift_between_joints_rad"] <= 0.01
    assert "rlj2  held" in r.stdout


def test_core_build_failure_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import teachers.firmware
    from teachers.learn import main

    def broken(*_a: object, **_k: object) -> None:
        raise teachers.firmware.BuildError("cc -std=c99 -c cpg.c failed:\ncpg.c:12:5: error: expected ';' before '}'\n1 error")

    monkeypatch.setattr(teachers.firmware, "load", broken)
    f = tmp_path / "ok.csv"
    f.write_text(teacher_text(good_rows()))
    assert main([str(f), "--out", str(tmp_path / "o"), "--no-progress"]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["learn: cannot build/load the controller core: cpg.c:12:5: error: expected ';' before '}'"]
    assert not (tmp_path / "o").exists()
