"""Generate the synthetic six-joint walking-like teacher (issue 2, item 4's acceptance teacher).

    python -m teachers.make_synthetic --out build/teachers/synthetic_walk6.csv [--freq-hz 1.6]
        [--duration 20] [--dt 0.005] [--seed 0] [--amplitude-scale 1] [--noise-rad 0]

Hip pitch (lj3), knee (lj4) and ankle pitch (lj5) of both legs, SimSpark signs (lj3 > 0 swings the
leg forward, lj4 < 0 bends the knee, lj5 > 0 lifts the toes). Each joint is an offset plus three
harmonics of one phase; the right leg plays the left leg's trajectory half a period later. The
nominal shape is a crouched NAO-like walk: knees always bent, ankle offset close to -(hip + knee)
so the foot stays about level with the torso, knee flexing most shortly before the hip's forward
peak (swing). The seed perturbs every amplitude (x 0.9..1.1), phase (+-0.2 rad) and offset
(+-0.02 rad) of that shape, identically for both legs; the same seed gives the same file, byte for
byte. The script refuses parameters that leave the joint limits or exceed the motor speed limit.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teachers.nao_joints import JOINTS, MAX_SPEED_RAD_S
from teachers.teacher_file import Teacher, TeacherFileError, write_teacher

JOINT_ORDER = ("rlj3", "rlj4", "rlj5", "llj3", "llj4", "llj5")
RIGHT_LAG_PERIODS = 0.5


@dataclass(frozen=True)
class JointShape:
    """q(phi) = offset + sum_k amp[k] * cos((k+1) * phi + phase[k]), rad."""

    offset: float
    amp: tuple[float, float, float]
    phase: tuple[float, float, float]

    def angle(self, phi: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        out = np.full_like(phi, self.offset)
        for k, (a, p) in enumerate(zip(self.amp, self.phase), start=1):
            out += a * np.cos(k * phi + p)
        return out

    def peak_speed(self, omega: float) -> float:
        """max |dq/dt| (rad/s) over a cycle at fundamental angular frequency omega (analytic
        derivative on a fine phase grid: 4096 points, far finer than the shape's 3 harmonics)."""
        phi = np.linspace(0.0, 2 * np.pi, 4096, endpoint=False)
        dq = np.zeros_like(phi)
        for k, (a, p) in enumerate(zip(self.amp, self.phase), start=1):
            dq -= k * a * np.sin(k * phi + p)
        return float(omega * np.max(np.abs(dq)))


# Nominal shapes per joint type (rad), before the seed's perturbation.
NOMINAL: dict[str, JointShape] = {
    "lj3": JointShape(offset=0.40, amp=(0.25, 0.035, 0.012), phase=(0.0, 0.4, -0.8)),  # hip pitch
    "lj4": JointShape(offset=-0.85, amp=(0.27, 0.09, 0.02), phase=(-2.1, 0.6, 1.5)),  # knee
    "lj5": JointShape(offset=0.45, amp=(0.15, 0.05, 0.02), phase=(0.9, -0.5, 2.0)),  # ankle pitch
}


def perturbed_shapes(seed: int, amplitude_scale: float = 1.0) -> dict[str, JointShape]:
    rng = np.random.Generator(np.random.PCG64(seed))
    shapes: dict[str, JointShape] = {}
    for kind, nom in NOMINAL.items():
        amp = tuple(float(a * amplitude_scale * rng.uniform(0.9, 1.1)) for a in nom.amp)
        phase = tuple(float(p + rng.uniform(-0.2, 0.2)) for p in nom.phase)
        offset = float(nom.offset + rng.uniform(-0.02, 0.02))
        shapes[kind] = JointShape(offset, amp, phase)  # type: ignore[arg-type]
    return shapes


class SyntheticParamError(ValueError):
    """Generator parameters that cannot give a valid, physically plausible teacher."""


def make_teacher(freq_hz: float = 1.6, duration: float = 20.0, dt: float = 0.005, seed: int = 0,
                 amplitude_scale: float = 1.0, noise_rad: float = 0.0) -> Teacher:
    if not (freq_hz > 0 and math.isfinite(freq_hz)):
        raise SyntheticParamError(f"--freq-hz must be a positive number, not {freq_hz}")
    if not (dt > 0 and math.isfinite(dt)):
        raise SyntheticParamError(f"--dt must be a positive number of seconds, not {dt}")
    period = 1.0 / freq_hz
    if period < 8 * dt:
        raise SyntheticParamError(f"--dt {dt:g} s gives only {period / dt:.3g} samples per period of {period:g} s; need at least 8")
    if not (duration >= 2 * period and math.isfinite(duration)):
        raise SyntheticParamError(f"--duration {duration:g} s is shorter than 2 periods ({2 * period:g} s)")
    if not (amplitude_scale > 0 and math.isfinite(amplitude_scale)):
        raise SyntheticParamError(f"--amplitude-scale must be positive, not {amplitude_scale}")
    if not (noise_rad >= 0 and math.isfinite(noise_rad)):
        raise SyntheticParamError(f"--noise-rad must be >= 0, not {noise_rad}")
    shapes = perturbed_shapes(seed, amplitude_scale)
    omega = 2 * math.pi * freq_hz
    for kind, sh in shapes.items():
        v = sh.peak_speed(omega)
        if v > MAX_SPEED_RAD_S:
            raise SyntheticParamError(
                f"{kind} would move up to {v:.3g} rad/s at {freq_hz:g} Hz, above the {MAX_SPEED_RAD_S:.4g} rad/s motor limit; "
                f"lower --amplitude-scale (about {amplitude_scale * MAX_SPEED_RAD_S / v:.2g})"
            )

    n = int(round(duration / dt))
    t = np.arange(n, dtype=np.float64) * dt
    phi_left = omega * t
    phi_right = omega * (t - RIGHT_LAG_PERIODS * period)
    cols = []
    for name in JOINT_ORDER:
        phi = phi_right if name[0] == "r" else phi_left
        cols.append(shapes[name[1:]].angle(phi))
    q = np.stack(cols, axis=1)
    if noise_rad > 0:
        rng = np.random.Generator(np.random.PCG64([seed, 1]))  # independent of the shape draws
        q = q + rng.normal(0.0, noise_rad, size=q.shape)
    for j, name in enumerate(JOINT_ORDER):
        spec = JOINTS[name]
        lo, hi = float(q[:, j].min()), float(q[:, j].max())
        if lo < spec.lower_rad or hi > spec.upper_rad:
            raise SyntheticParamError(
                f"{name} would span [{lo:.3f}, {hi:.3f}] rad, outside its limits [{spec.lower_rad:.3f}, {spec.upper_rad:.3f}] rad"
            )
    params = {
        kind: {"offset": round(sh.offset, 9), "amp": [round(a, 9) for a in sh.amp], "phase": [round(p, 9) for p in sh.phase]}
        for kind, sh in shapes.items()
    }
    meta = {
        "source": "synthetic walking-like gait: offset + 3 harmonics per joint, right leg half a period behind the left",
        "generator": "teachers.make_synthetic",
        "seed": str(seed),
        "freq_hz": f"{freq_hz:.12g}",
        "amplitude_scale": f"{amplitude_scale:.12g}",
        "noise_rad": f"{noise_rad:.12g}",
        "right_lag_periods": f"{RIGHT_LAG_PERIODS:g}",
        "shape": "q = offset + sum_k amp[k] cos(k*2*pi*freq_hz*(t - lag) + phase[k]), lag = right_lag_periods*period for r* joints",
        "params": json.dumps(params, separators=(",", ":"), sort_keys=True),
    }
    return Teacher(joints=JOINT_ORDER, t=t, q=q, period=period, metadata=meta)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.make_synthetic", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="teacher CSV to write (atomically; folders are created)")
    ap.add_argument("--freq-hz", type=float, default=1.6, help="gait frequency (default 1.6 Hz)")
    ap.add_argument("--duration", type=float, default=20.0, help="length of the record in s (default 20)")
    ap.add_argument("--dt", type=float, default=0.005, help="sample step in s (default 0.005)")
    ap.add_argument("--seed", type=int, default=0, help="perturbation seed (default 0)")
    ap.add_argument("--amplitude-scale", type=float, default=1.0, help="scale every harmonic (default 1)")
    ap.add_argument("--noise-rad", type=float, default=0.0, help="std of added Gaussian sensor noise, rad (default 0)")
    args = ap.parse_args(argv)
    try:
        teacher = make_teacher(args.freq_hz, args.duration, args.dt, args.seed, args.amplitude_scale, args.noise_rad)
        write_teacher(args.out, teacher)
    except (SyntheticParamError, TeacherFileError) as exc:
        print(f"make_synthetic: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"make_synthetic: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"make_synthetic: wrote {args.out}: {len(teacher.joints)} joints, {teacher.n_samples} rows, "
          f"period {teacher.period:g} s, {teacher.n_periods:.3g} periods")
    return 0


if __name__ == "__main__":
    sys.exit(main())
