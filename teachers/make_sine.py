"""Generate the paper's figure-2 teacher: Q(t) = A sin(omega t) on one joint (A = 1, omega = 5).

    python -m teachers.make_sine --out build/teachers/sin5t.csv [--omega 5] [--amplitude 1]
        [--second 0] [--joint hj1] [--periods 20] [--dt 0.005]

The paper (section III.B) teaches one adaptive Matsuoka oscillator sin 5t, from tau1 = 0.3. The
joint only names the column: hj1 (head yaw, +-2.09 rad) is the default because its range holds a
1 rad sine; `python -m teachers.learn FILE --layout per-joint` runs the paper's experiment on it.
--second A2 adds a second harmonic, A2 sin(2 omega t): a two-harmonic teacher for the two-layer
CPG (`--amplitude 0.8 --second 0.4`: 0.8 sin 5t + 0.4 sin 10t).
The record holds a whole number of periods, so looping it has no seam.
"""
from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

import numpy as np

from teachers.nao_joints import JOINTS
from teachers.teacher_file import Teacher, TeacherFileError, write_teacher


class SineParamError(ValueError):
    pass


def make_sine(omega: float = 5.0, amplitude: float = 1.0, joint: str = "hj1", periods: int = 20, dt: float = 0.005,
              second: float = 0.0) -> Teacher:
    if joint not in JOINTS:
        raise SineParamError(f"--joint {joint!r} is not a SimSpark joint name ({', '.join(JOINTS)})")
    if not (omega > 0 and math.isfinite(omega)):
        raise SineParamError(f"--omega must be positive, not {omega}")
    if not (dt > 0 and math.isfinite(dt)):
        raise SineParamError(f"--dt must be positive, not {dt}")
    period = 2 * math.pi / omega
    if period < 8 * dt:
        raise SineParamError(f"--dt {dt:g} s gives only {period / dt:.3g} samples per period of {period:.4g} s; need at least 8")
    if periods < 2:
        raise SineParamError(f"--periods must be at least 2, not {periods}")
    if not (math.isfinite(second) and second >= 0):
        raise SineParamError(f"--second must be a non-negative amplitude, not {second}")
    spec = JOINTS[joint]
    # the signal's extremes on a fine phase grid (exact for one harmonic, within 1e-6 for two)
    phi = np.linspace(0.0, 2 * np.pi, 1 << 16, endpoint=False)
    shape = amplitude * np.sin(phi) + second * np.sin(2 * phi)
    if not (amplitude > 0 and shape.min() >= spec.lower_rad and shape.max() <= spec.upper_rad):
        what = f"--amplitude {amplitude:g}" + (f" --second {second:g}" if second else "")
        raise SineParamError(f"{what} rad does not fit {joint}'s limits [{spec.lower_rad:.3f}, {spec.upper_rad:.3f}] rad")
    n = int(round(periods * period / dt))
    t = np.arange(n, dtype=np.float64) * dt
    q = (amplitude * np.sin(omega * t) + second * np.sin(2 * omega * t))[:, None]
    formula = f"{amplitude:g} sin({omega:g} t)" + (f" + {second:g} sin({2 * omega:g} t)" if second else "")
    meta = {
        "source": (f"the paper's figure-2 teaching signal, {formula} (section III.B)" if not second
                   else f"two harmonics, {formula}"),
        "generator": "teachers.make_sine",
        "omega_rad_s": f"{omega:.12g}",
        "amplitude_rad": f"{amplitude:.12g}",
    }
    if second:
        meta["second_harmonic_rad"] = f"{second:.12g}"
    return Teacher(joints=(joint,), t=t, q=q, period=period, metadata=meta)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.make_sine", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="teacher CSV to write (atomically)")
    ap.add_argument("--omega", type=float, default=5.0, help="angular frequency, rad/s (default 5)")
    ap.add_argument("--amplitude", type=float, default=1.0, help="amplitude, rad (default 1)")
    ap.add_argument("--second", type=float, default=0.0, help="amplitude of a second harmonic sin(2 omega t), rad (default 0)")
    ap.add_argument("--joint", default="hj1", help="column name (default hj1)")
    ap.add_argument("--periods", type=int, default=20, help="whole periods in the record (default 20)")
    ap.add_argument("--dt", type=float, default=0.005, help="sample step, s (default 0.005)")
    args = ap.parse_args(argv)
    try:
        tch = make_sine(args.omega, args.amplitude, args.joint, args.periods, args.dt, second=args.second)
        write_teacher(args.out, tch)
    except (SineParamError, TeacherFileError) as exc:
        print(f"make_sine: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"make_sine: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"make_sine: wrote {args.out}: {tch.n_samples} rows, period {tch.period:.6g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
