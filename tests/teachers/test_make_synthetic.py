"""The synthetic six-joint teacher, checked by measurements independent of its formula (FFT)."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from teachers.make_synthetic import JOINT_ORDER, make_teacher
from teachers.nao_joints import JOINTS, MAX_SPEED_RAD_S
from teachers.teacher_file import read_teacher

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


@pytest.fixture(scope="module")
def default_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("syn") / "deep" / "walk6.csv"
    r = subprocess.run([PY, "-m", "teachers.make_synthetic", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout
    return out


def test_file_reads_back_with_the_declared_and_measured_period(default_file: Path) -> None:
    tch = read_teacher(default_file)
    assert tch.joints == ("rlj3", "rlj4", "rlj5", "llj3", "llj4", "llj5")
    assert tch.period == pytest.approx(0.625, rel=1e-12)
    assert tch.dt == pytest.approx(0.005, rel=1e-9)
    assert tch.duration == pytest.approx(20.0)
    assert tch.metadata["generator"] == "teachers.make_synthetic"
    assert tch.metadata["seed"] == "0"
    assert tch.period_measured == pytest.approx(0.625, rel=1e-4)


def test_spectrum_is_offset_plus_three_harmonics_of_1_6_hz(default_file: Path) -> None:
    """20 s hold exactly 32 periods, so the FFT has no leakage: the energy must sit in bins 32, 64
    and 96 (1.6, 3.2, 4.8 Hz) and nowhere else."""
    tch = read_teacher(default_file)
    n = tch.n_samples
    freqs = np.fft.rfftfreq(n, tch.dt)
    for j, name in enumerate(tch.joints):
        x = tch.q[:, j]
        spec = np.abs(np.fft.rfft(x - x.mean())) * 2 / n
        peak = int(np.argmax(spec))
        assert freqs[peak] == pytest.approx(1.6), name  # the fundamental dominates
        harmonic_bins = [32, 64, 96]
        assert all(spec[b] > 1e-3 for b in harmonic_bins), (name, spec[harmonic_bins])
        rest = np.delete(spec, [0] + harmonic_bins)
        assert rest.max() < 1e-7, (name, freqs[np.argmax(rest)])  # 9-decimal text rounding only


def test_right_leg_is_half_a_period_behind_the_left(default_file: Path) -> None:
    """A delay of P/2 multiplies harmonic k by exp(-i k pi): the fundamental flips sign, the second
    harmonic does not, the third flips again - and the magnitudes are equal."""
    tch = read_teacher(default_file)
    spec = {name: np.fft.rfft(tch.column(name)) for name in tch.joints}
    for kind in ("lj3", "lj4", "lj5"):
        left, right = spec["l" + kind], spec["r" + kind]
        for k, b in enumerate((32, 64, 96), start=1):
            ratio = right[b] / left[b]
            assert ratio == pytest.approx((-1) ** k, abs=1e-5), (kind, k, ratio)
        # and the same offsets
        assert right[0] == pytest.approx(left[0], rel=1e-9)


def test_walking_like_and_physically_plausible(default_file: Path) -> None:
    tch = read_teacher(default_file)
    for j, name in enumerate(tch.joints):
        x = tch.q[:, j]
        spec = JOINTS[name]
        assert spec.lower_rad < x.min() and x.max() < spec.upper_rad, name
        speed = np.abs(np.diff(x)) / tch.dt
        assert speed.max() < MAX_SPEED_RAD_S, name  # the motors can follow it
        amp = (x.max() - x.min()) / 2
        assert 0.05 < amp < 0.6, (name, amp)  # a gait, not a twitch or a kick
    for side in "rl":
        knee = tch.column(f"{side}lj4")
        assert knee.max() < -0.1  # knees stay bent, as in a NAO walk
        # the foot stays roughly level with the torso: hip + knee + ankle pitch near 0 on average
        level = tch.column(f"{side}lj3") + knee + tch.column(f"{side}lj5")
        assert abs(level.mean()) < 0.1


def test_other_frequency_measured_by_zero_padded_fft(tmp_path: Path) -> None:
    """1.37 Hz over 15 s (20.55 periods: not a whole number) - the peak of a 16x zero-padded,
    Hann-windowed spectrum gives the frequency to well under 0.5 %."""
    out = tmp_path / "f.csv"
    r = subprocess.run([PY, "-m", "teachers.make_synthetic", "--out", str(out), "--freq-hz", "1.37", "--duration", "15", "--dt", "0.004", "--seed", "5"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    tch = read_teacher(out)
    x = tch.column("llj3")
    n = x.size
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(n), n=16 * n))
    f = np.fft.rfftfreq(16 * n, tch.dt)[int(np.argmax(spec))]
    assert f == pytest.approx(1.37, rel=5e-3)
    assert tch.period == pytest.approx(1 / 1.37, rel=1e-12)
    assert tch.n_samples == 3750


def test_deterministic_per_seed(tmp_path: Path) -> None:
    paths = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        p = tmp_path / f"{name}.csv"
        subprocess.run([PY, "-m", "teachers.make_synthetic", "--out", str(p), "--seed", str(seed), "--duration", "5"],
                       cwd=ROOT, check=True, capture_output=True, timeout=60)
        paths.append(p.read_bytes())
    assert paths[0] == paths[1]
    assert paths[0] != paths[2]


def test_noise_option_adds_the_requested_noise() -> None:
    clean = make_teacher(duration=10, seed=2)
    noisy = make_teacher(duration=10, seed=2, noise_rad=0.01)
    resid = noisy.q - clean.q
    assert resid.std() == pytest.approx(0.01, rel=0.05)
    assert abs(resid.mean()) < 1e-3


@pytest.mark.parametrize(
    "args,fragment",
    [
        (["--freq-hz", "5"], "motor limit"),  # full-size steps at 5 Hz would need > 6.14 rad/s
        (["--freq-hz", "0"], "--freq-hz must be a positive number"),
        (["--dt", "0.1"], "samples per period"),
        (["--duration", "1"], "shorter than 2 periods"),
        (["--freq-hz", "0.4", "--amplitude-scale", "4", "--duration", "10"], "outside its limits"),  # hip swings back past -25 deg
        (["--noise-rad", "-1"], "--noise-rad must be >= 0"),
    ],
)
def test_bad_parameters_write_nothing(tmp_path: Path, args: list[str], fragment: str) -> None:
    out = tmp_path / "keep.csv"
    out.write_text("previous good file\n")
    r = subprocess.run([PY, "-m", "teachers.make_synthetic", "--out", str(out), *args], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr
    assert out.read_text() == "previous good file\n"
    assert [f.name for f in tmp_path.iterdir()] == ["keep.csv"]


def test_smaller_amplitude_allows_fast_gaits() -> None:
    """Fast SimSpark gaits (tuned on the real server) run at 3.8-4.8 Hz with short steps; scaled down they fit."""
    tch = make_teacher(freq_hz=4.5, duration=5, dt=0.002, amplitude_scale=0.3)
    assert tch.period == pytest.approx(1 / 4.5)
    speed = np.abs(np.diff(tch.q, axis=0)).max() / tch.dt
    assert speed < MAX_SPEED_RAD_S
    assert math.isclose(tch.n_samples, 2500)
    assert set(tch.joints) == set(JOINT_ORDER)
