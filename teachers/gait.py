"""A parametric periodic walking gait: per joint an offset plus a few harmonics of one shared phase,
the left leg parameterised, the right leg its mirror image half a period later.

    from teachers.gait import Gait, GaitSpec
    g = Gait.from_vector(GaitSpec("pitch6", 2), x)     # x: the search's parameter vector
    g.angles(t)                                        # {joint: (n,) rad} for every driven joint
    g.targets(world.joint_names, t)                    # (n, 22) servo targets incl. the posture
    g.check()                                          # [] or the list of limit / speed violations
    g.to_teacher()                                     # a teachers.teacher_file.Teacher

    python -m teachers.gait --params teachers/walk6.json --out teachers/walk6.csv

Joint model (SimSpark signs, sim/README.md): for the left leg joint j

    q_j(phi) = c_j + sum_k a_jk cos(k phi) + b_jk sin(k phi),  phi = 2 pi t / T

and the right leg plays the left leg's trajectory half a period later, mirrored: the pitch joints
(lj3 hip, lj4 knee, lj5 ankle) and the hip yaw-pitch lj1 have the same sign on both sides (their
axes are mirrored through the sagittal plane together with the body), the roll joints (lj2 hip,
lj6 ankle) change sign (right negative = outward, left positive = outward):

    r<j>(t) = s_j * l<j>(t - T/2),   s_j = +1 for lj1, lj3, lj4, lj5;  -1 for lj2, lj6.

Joint sets: `pitch6` (the paper's setup: lj3, lj4, lj5 of both legs, the default), `leg12`
(adds lj1, lj2, lj6) and `pitch6arms` (adds the shoulder pitches aj1: arm swing; the arm pitch
posture parameter is then unused). Every joint not driven holds a fixed posture (`Gait.posture`), which the
teacher file carries as metadata so the controller / HIL can hold it: the arms at a shoulder
pitch `aj1` (a search parameter, the same on both sides; 0 = stretched forward, -pi/2 = hanging
down) with the elbows straight and the arms along the body (aj2 = aj3 = aj4 = 0), the head
straight, and in `pitch6` the hip yaw/roll and ankle roll at 0.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from sim.base import atomic
from teachers.nao_joints import JOINT_NAMES, JOINTS, MAX_SPEED_RAD_S

JOINT_SETS: dict[str, tuple[str, ...]] = {
    "pitch6": ("lj3", "lj4", "lj5"),
    "leg12": ("lj1", "lj2", "lj3", "lj4", "lj5", "lj6"),
    # the paper's six plus the shoulder pitches: arms that swing against the legs' yaw moment
    "pitch6arms": ("lj3", "lj4", "lj5", "aj1"),
}
# right = MIRROR * left, half a period later (see the module docstring); the shoulder pitch axes
# are +x on both sides, like the leg pitch axes
MIRROR: dict[str, float] = {"lj1": 1.0, "lj2": -1.0, "lj3": 1.0, "lj4": 1.0, "lj5": 1.0, "lj6": -1.0, "aj1": 1.0}
PERIOD_RANGE_S = (0.15, 0.8)
ARM_PITCH_RANGE = (-2.0, 0.5)   # rad, shoulder pitch posture (search bound)
# SimSpark's motor speed limit (hingejoint.rsg, 351.77 deg/s): what the joints themselves can do.
SPEED_LIMIT = MAX_SPEED_RAD_S
# A teacher is a stream of servo *targets*, not joint angles: the servo clamps the joint's velocity
# at SPEED_LIMIT, and the fast gaits use that (their targets run ahead of the joint, which then moves
# at the clamp for most of a stride, like the quick open-loop gaits on the RoboCup 3D server; a
# gait whose targets respect SPEED_LIMIT can only sweep 2 vmax / omega instead of vmax T / 2, i.e.
# short steps at short periods). The bound on the targets is 5x the motor limit: beyond that a
# target is a step, not a trajectory, and the CPG's readout would need many harmonics to follow it.
TARGET_SPEED_LIMIT = 5.0 * SPEED_LIMIT
# Samples per period used to check limits / speed: 2 * 3 harmonics need far fewer; 512 keeps the
# sampled maximum within 0.01 % of the true one for these smooth curves.
CHECK_SAMPLES = 512
PARAMS_FORMAT = "cpgwalk-gait 1"


class GaitError(ValueError):
    """A gait or parameter file that cannot be used. str() is one line."""


@dataclass(frozen=True)
class GaitSpec:
    """Which joints are driven and how many harmonics each has."""
    joint_set: str = "pitch6"
    harmonics: int = 2

    def __post_init__(self) -> None:
        if self.joint_set not in JOINT_SETS:
            raise GaitError(f"joint set must be one of {', '.join(JOINT_SETS)}, got {self.joint_set!r}")
        if not 1 <= self.harmonics <= 6:   # the CPG's pattern layer holds up to 6 harmonics
            raise GaitError(f"harmonics must be 1..6, got {self.harmonics}")

    @property
    def leg_joints(self) -> tuple[str, ...]:
        return JOINT_SETS[self.joint_set]

    @property
    def joints(self) -> tuple[str, ...]:
        """The driven joints' names, right leg first (the order of the teacher's columns)."""
        return tuple(f"r{j}" for j in self.leg_joints) + tuple(f"l{j}" for j in self.leg_joints)

    @property
    def size(self) -> int:
        """Length of the parameter vector: period, per joint (offset, a_k, b_k ...), arm pitch."""
        return 1 + len(self.leg_joints) * (1 + 2 * self.harmonics) + 1

    def names(self) -> list[str]:
        """A name for every entry of the parameter vector (for logs and the params file)."""
        out = ["period"]
        for j in self.leg_joints:
            out.append(f"{j}.c")
            for k in range(1, self.harmonics + 1):
                out += [f"{j}.a{k}", f"{j}.b{k}"]
        return out + ["aj1"]


@dataclass(frozen=True)
class Gait:
    """One gait: the period, the left leg's Fourier coefficients and the fixed posture."""
    spec: GaitSpec
    period: float                                  # s
    coef: Mapping[str, tuple[float, ...]]          # left-leg joint -> (c, a1, b1, a2, b2, ...)
    arm_pitch: float = -1.4                        # rad, both shoulders (SimSpark aj1, + = raise)
    extra_posture: Mapping[str, float] = field(default_factory=dict)

    # ------------------------------------------------------------------ conversions
    @staticmethod
    def from_vector(spec: GaitSpec, x: Sequence[float] | npt.NDArray[np.float64]) -> "Gait":
        x = [float(v) for v in x]
        if len(x) != spec.size:
            raise GaitError(f"{spec.joint_set}/{spec.harmonics} harmonics needs {spec.size} parameters, got {len(x)}")
        n = 1 + 2 * spec.harmonics
        coef = {j: tuple(x[1 + i * n:1 + (i + 1) * n]) for i, j in enumerate(spec.leg_joints)}
        return Gait(spec, x[0], coef, x[-1])

    def to_vector(self) -> npt.NDArray[np.float64]:
        v = [self.period]
        for j in self.spec.leg_joints:
            v += list(self.coef[j])
        return np.array(v + [self.arm_pitch])

    def with_harmonics(self, harmonics: int) -> "Gait":
        """The same gait with more (zero) or fewer (dropped) harmonics."""
        spec = GaitSpec(self.spec.joint_set, harmonics)
        n = 1 + 2 * harmonics
        coef = {j: (tuple(c) + (0.0,) * n)[:n] for j, c in self.coef.items()}
        return Gait(spec, self.period, coef, self.arm_pitch, dict(self.extra_posture))

    def with_joint_set(self, joint_set: str) -> "Gait":
        """Widen pitch6 to leg12 or pitch6arms (the new joints start still: at 0, the shoulders at
        the arm pitch posture) or narrow them to pitch6."""
        spec = GaitSpec(joint_set, self.spec.harmonics)
        zero = (0.0,) * (1 + 2 * spec.harmonics)
        still = {"aj1": (self.arm_pitch,) + zero[1:]}
        coef = {j: tuple(self.coef.get(j, still.get(j, zero))) for j in spec.leg_joints}
        return Gait(spec, self.period, coef, self.arm_pitch, dict(self.extra_posture))

    # ------------------------------------------------------------------ the trajectory
    @property
    def posture(self) -> dict[str, float]:
        """Every joint that the gait does not drive, with the angle (rad) it holds."""
        driven = set(self.spec.joints)
        out = {}
        for name in JOINT_NAMES:
            if name in driven:
                continue
            v = 0.0
            if name in ("raj1", "laj1"):
                v = self.arm_pitch
            v = float(self.extra_posture.get(name, v))
            out[name] = v
        return out

    def _left(self, joint: str, phi: npt.NDArray[np.float64], deriv: bool = False) -> npt.NDArray[np.float64]:
        c = self.coef[joint]
        w = 2.0 * math.pi / self.period
        q = np.zeros_like(phi) if deriv else np.full_like(phi, c[0])
        for k in range(1, self.spec.harmonics + 1):
            a, b = c[2 * k - 1], c[2 * k]
            if deriv:
                q += k * w * (-a * np.sin(k * phi) + b * np.cos(k * phi))
            else:
                q += a * np.cos(k * phi) + b * np.sin(k * phi)
        return q

    def angles(self, t: npt.ArrayLike, phase0: float = 0.0, deriv: bool = False) -> dict[str, npt.NDArray[np.float64]]:
        """Driven joint angles (rad; or their rates, rad/s, with deriv) at times t (s).
        phase0 (in periods) shifts the start: angles(t, p) = angles(t + p * period)."""
        t = np.asarray(t, dtype=np.float64)
        phi = 2.0 * math.pi * (t / self.period + phase0)
        out: dict[str, npt.NDArray[np.float64]] = {}
        for j in self.spec.leg_joints:
            out["r" + j] = MIRROR[j] * self._left(j, phi - math.pi, deriv)
        for j in self.spec.leg_joints:
            out["l" + j] = self._left(j, phi, deriv)
        return out

    def targets(self, joint_names: Sequence[str], t: npt.ArrayLike, phase0: float = 0.0) -> npt.NDArray[np.float64]:
        """(len(t), len(joint_names)) servo targets: the gait on its joints, the posture elsewhere."""
        t = np.asarray(t, dtype=np.float64)
        out = np.empty((t.size, len(joint_names)))
        ang = self.angles(t, phase0)
        pos = self.posture
        for i, name in enumerate(joint_names):
            out[:, i] = ang[name] if name in ang else pos[name]
        return out

    # ------------------------------------------------------------------ feasibility
    def excess(self, speed_limit: float = TARGET_SPEED_LIMIT) -> dict[str, tuple[float, float]]:
        """Per driven joint: (how far it leaves its limits, rad; how far its target speed exceeds
        `speed_limit`, rad/s), both 0 when it respects them. Sampled densely over one period."""
        t = np.arange(CHECK_SAMPLES) * (self.period / CHECK_SAMPLES)
        q, dq = self.angles(t), self.angles(t, deriv=True)
        out = {}
        for name in self.spec.joints:
            lim = JOINTS[name]
            over = max(0.0, float(q[name].max()) - lim.upper_rad, lim.lower_rad - float(q[name].min()))
            fast = max(0.0, float(np.abs(dq[name]).max()) - speed_limit)
            out[name] = (over, fast)
        for name, v in self.posture.items():
            lim = JOINTS[name]
            out[name] = (max(0.0, v - lim.upper_rad, lim.lower_rad - v), 0.0)
        return out

    def check(self, speed_limit: float = TARGET_SPEED_LIMIT) -> list[str]:
        """Every violation as a readable string ([] = the gait is feasible): the period range, the
        joint limits, and the targets' speed against `speed_limit` (rad/s; default
        TARGET_SPEED_LIMIT, pass SPEED_LIMIT to ask for targets the joints can follow exactly)."""
        bad = []
        lo, hi = PERIOD_RANGE_S
        if not (math.isfinite(self.period) and lo <= self.period <= hi):
            bad.append(f"period {self.period!r} s outside [{lo}, {hi}]")
            return bad
        for name, (over, fast) in self.excess(speed_limit).items():
            if over > 0:
                bad.append(f"{name} leaves its limits by {over:.4f} rad")
            if fast > 0:
                bad.append(f"{name} target exceeds {speed_limit:.4f} rad/s by {fast:.4f} rad/s")
        return bad

    def peak_speed(self) -> dict[str, float]:
        t = np.arange(CHECK_SAMPLES) * (self.period / CHECK_SAMPLES)
        return {k: float(np.abs(v).max()) for k, v in self.angles(t, deriv=True).items()}

    # ------------------------------------------------------------------ files
    def to_json(self) -> dict[str, object]:
        return {"format": PARAMS_FORMAT, "joint_set": self.spec.joint_set, "harmonics": self.spec.harmonics,
                "period": self.period, "coef": {j: list(c) for j, c in self.coef.items()},
                "arm_pitch": self.arm_pitch, "extra_posture": dict(self.extra_posture)}

    @staticmethod
    def from_json(d: Mapping[str, object], where: str = "<params>") -> "Gait":
        try:
            if d.get("format") != PARAMS_FORMAT:
                raise GaitError(f"format must be {PARAMS_FORMAT!r}, got {d.get('format')!r}")
            spec = GaitSpec(str(d["joint_set"]), int(d["harmonics"]))  # type: ignore[call-overload]
            coef_in = d["coef"]
            assert isinstance(coef_in, Mapping)
            coef = {}
            for j in spec.leg_joints:
                c = [float(v) for v in coef_in[j]]
                if len(c) != 1 + 2 * spec.harmonics:
                    raise GaitError(f"coef.{j}: needs {1 + 2 * spec.harmonics} numbers, got {len(c)}")
                coef[j] = tuple(c)
            extra = {str(k): float(v) for k, v in dict(d.get("extra_posture") or {}).items()}  # type: ignore[call-overload]
            for k in extra:
                if k not in JOINTS:
                    raise GaitError(f"extra_posture: unknown joint {k!r}")
            g = Gait(spec, float(d["period"]), coef, float(d["arm_pitch"]), extra)  # type: ignore[arg-type]
        except GaitError as e:
            raise GaitError(f"{where}: {e}") from None
        except (KeyError, TypeError, ValueError, AssertionError) as e:
            raise GaitError(f"{where}: malformed gait parameters ({type(e).__name__}: {e})") from None
        vals = [g.period, g.arm_pitch] + [v for c in g.coef.values() for v in c]
        if not all(math.isfinite(v) for v in vals):
            raise GaitError(f"{where}: parameters must be finite")
        return g

    def to_teacher(self, *, periods: int = 4, samples_per_period: int = 100,
                   metadata: Mapping[str, str] | None = None):  # -> Teacher (import kept local)
        """The gait as a teacher file: `periods` whole periods of `samples_per_period` samples.
        Refuses a gait that violates a limit or the target speed bound (TARGET_SPEED_LIMIT)."""
        from teachers.teacher_file import Teacher
        bad = self.check()
        if bad:
            raise GaitError("gait is not feasible: " + "; ".join(bad))
        n = periods * samples_per_period
        t = np.arange(n) * (self.period / samples_per_period)
        ang = self.angles(t)
        q = np.stack([ang[j] for j in self.spec.joints], axis=1)
        meta = {"source": f"teachers.gait: {self.spec.joint_set} Fourier gait, {self.spec.harmonics} harmonics",
                "generator": "python -m teachers.gait", "params": json.dumps(self.to_json(), sort_keys=True),
                "posture": json.dumps(self.posture, sort_keys=True)}
        meta.update(metadata or {})
        return Teacher(self.spec.joints, t, q, self.period, meta)


# ---------------------------------------------------------------------------------- params files
def load_params(path: str | Path) -> tuple[Gait, dict[str, object]]:
    """A gait parameter file (JSON: {"gait": {...}, "meta": {...}}) -> (gait, meta)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise GaitError(f"{path}: cannot read: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise GaitError(f"{path}:{e.lineno}: not JSON: {e.msg}") from None
    if not isinstance(d, dict) or not isinstance(d.get("gait"), dict):
        raise GaitError(f"{path}: needs a 'gait' object")
    meta = d.get("meta") or {}
    if not isinstance(meta, dict):
        raise GaitError(f"{path}: 'meta' must be an object")
    return Gait.from_json(d["gait"], str(path)), meta


def save_params(path: str | Path, gait: Gait, meta: Mapping[str, object]) -> None:
    text = json.dumps({"gait": gait.to_json(), "meta": dict(meta)}, indent=1, sort_keys=True) + "\n"
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, text)


# Metadata keys of a params file copied into the teacher CSV (each value one line).
META_KEYS = ("seed", "search", "open_loop", "open_loop_runs", "falls", "heading_reflex")


def teacher_from_params(gait: Gait, meta: Mapping[str, object]):  # -> Teacher
    md = {}
    for k in META_KEYS:
        if k in meta:
            v = meta[k]
            md[k] = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
    return gait.to_teacher(periods=int(meta.get("periods", 4)),  # type: ignore[call-overload]
                           samples_per_period=int(meta.get("samples_per_period", 100)),  # type: ignore[call-overload]
                           metadata=md)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.gait", description=__doc__.split("\n\n")[0],
                                 epilog="Writes the teacher CSV for stored gait parameters (bit-identical for "
                                        "the same file); --check only lists limit/speed violations.")
    ap.add_argument("--params", required=True, help="gait parameter file (JSON, written by teachers.search)")
    ap.add_argument("--out", help="teacher CSV to write")
    ap.add_argument("--check", action="store_true", help="only check limits and speed")
    a = ap.parse_args(argv)
    from teachers.teacher_file import TeacherFileError, write_teacher
    try:
        gait, meta = load_params(a.params)
        bad = gait.check()
        if a.check or not a.out:
            for b in bad:
                print(f"{a.params}: {b}")
            peak = gait.peak_speed()
            print(f"{a.params}: {gait.spec.joint_set}, {gait.spec.harmonics} harmonics, period {gait.period:.4f} s, "
                  f"peak target speed {max(peak.values()):.3f} rad/s (bound {TARGET_SPEED_LIMIT:.4f}; the joints "
                  f"themselves are clamped at {SPEED_LIMIT:.4f}): {'ok' if not bad else 'NOT feasible'}")
            return 0 if not bad else 1
        tch = teacher_from_params(gait, meta)
        write_teacher(a.out, tch)        # validated by the reader's rules, then temp file + rename
    except (GaitError, TeacherFileError) as e:
        print(str(e), file=sys.stderr)
        return 1
    print(f"teachers.gait: wrote {a.out} ({len(tch.joints)} joints, {tch.n_samples} rows, period {tch.period:.6g} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
