"""Pose estimate of the server's NAO from its own perceptions (the server gives no ground truth).

What is estimated, and how:
- Attitude (torso orientation, hence tilt and heading): the gyro (rad/s, torso frame) is integrated
  on SO(3) every cycle; roll and pitch are pulled toward the accelerometer's "up" direction with a
  complementary gain (time constant `tau_tilt`, 5 s) whenever |acc| is within 5 % of g (the ACC
  predicate is a - g in the torso frame, so at rest it points up). The gyro is noise-free (server and
  our simulator), so the accelerometer only sets the initial attitude and bounds long-term drift; a
  stronger pull (1 s, 15 %) biased the tilt by up to 1.4 deg while walking. Heading has no absolute
  reference in the perceptions and is gyro-only, relative to the first frame.
- Position (torso centre, in a frame with the robot's starting heading: x right, y forward, z up,
  origin under the torso at the start): leg odometry with a rolling-contact model. Forward
  kinematics (the hinge anchors and axes of joints.py, product of exponentials) give the sole's
  four corners in the torso frame; the foot with the larger FRP normal force is the stance foot and
  its lowest corners (within 2 mm in world z: all four when flat, an edge when rolling on toe or
  heel, a corner) are the pivot, which is assumed not to move on the ground. Each cycle the torso
  moves by what last cycle's pivot, seen through this cycle's angles, says; a new pivot (other foot,
  other edge) is anchored where the estimate puts it, at z = 0. With no foot on the ground (the fast
  gaits of this robot have flight phases) the torso is dead-reckoned: the velocity from the last
  stance cycles (smoothed 0.5), integrated with the accelerometer's world acceleration R acc - g.

Accuracy and limits (see README.md): measured against our simulator's ground truth on the example
gait (0.43 m/s, flight phases; python -m sim.simspark.pose_check): 6 s / 10 s: distance -2.6 % /
-2.8 %, final position error 0.07 / 0.12 m, height within 32 / 39 mm, heading within 0.01 / 0.03
deg, tilt within 0.05 deg. The contacts' force-dependent slip (5e-3 m/s
per N in the server), soft-contact sinking and long flight phases are what it cannot see; it is
meaningless after a fall. The server's exact ground truth comes from its monitor port (monitor.py);
a run reports the estimate beside it with its error.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .joints import BY_PERCEPTOR

__all__ = ["LEGS", "FOOT_REST", "SOLE_BELOW_FOOT", "rotation", "leg_fk", "PoseEstimate", "PoseEstimator"]

G = 9.81
LEGS: dict[str, tuple[str, ...]] = {
    "rf": ("rlj1", "rlj2", "rlj3", "rlj4", "rlj5", "rlj6"),
    "lf": ("llj1", "llj2", "llj3", "llj4", "llj5", "llj6"),
}
# Foot body centres at rest (torso frame, reference README body table); the sole is 1 cm below.
FOOT_REST: dict[str, np.ndarray] = {"rf": np.array([0.055, 0.025, -0.375]), "lf": np.array([-0.055, 0.025, -0.375])}
SOLE_BELOW_FOOT = 0.01
# The sole's corners in the foot frame (foot box 0.08 x 0.16 x 0.02 m, reference README body table).
SOLE_CORNERS = np.array([[sx * 0.04, sy * 0.08, -SOLE_BELOW_FOOT] for sx in (-1, 1) for sy in (-1, 1)])


def rotation(axis: Sequence[float], angle: float) -> np.ndarray:
    """Rotation matrix about a (not necessarily unit) axis, right-handed (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _exp_so3(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    return rotation(w / th, th)


def leg_fk(foot: str, angles: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """(position of the foot centre, rotation of the foot) in the torso frame for the given angles.

    Product of exponentials: every joint's anchor and axis are given at the rest pose in the torso
    frame, so the foot's pose is g1(q1) g2(q2) ... g6(q6) applied to its rest pose, where gi rotates
    about the line through anchor i along axis i.
    """
    p = FOOT_REST[foot].copy()
    r = np.eye(3)
    for name in reversed(LEGS[foot]):
        j = BY_PERCEPTOR[name]
        rj = rotation(j.axis, angles[name])
        a = np.asarray(j.anchor)
        p = a + rj @ (p - a)
        r = rj @ r
    return p, r


@dataclass
class PoseEstimate:
    time: float
    position: tuple[float, float, float]       # m, start frame (x right, y forward, z up)
    rotation: np.ndarray                       # torso -> start frame
    tilt: float                                # rad, torso z axis vs vertical
    heading: float                             # rad, yaw of the torso y axis about +z, from the start
    stance: str | None                         # "rf" / "lf" / None (no foot in contact)
    tilt_corrected: bool                       # the accelerometer was used this cycle
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)   # m/s, start frame

    @property
    def height(self) -> float:
        return self.position[2]


# ---- 3-vectors and 3x3 matrices as tuples (row-major): the estimator runs every server cycle, and
# for 3x3 arithmetic plain floats are several times faster than numpy's per-call overhead
def _rot_unit(a: tuple[float, float, float], angle: float) -> tuple[float, ...]:
    """Rodrigues for a unit axis, row-major 3x3."""
    x, y, z = a
    c, s = math.cos(angle), math.sin(angle)
    v = 1.0 - c
    return (c + x * x * v, x * y * v - z * s, x * z * v + y * s,
            y * x * v + z * s, c + y * y * v, y * z * v - x * s,
            z * x * v - y * s, z * y * v + x * s, c + z * z * v)


def _mm(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    return (a[0] * b[0] + a[1] * b[3] + a[2] * b[6], a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
            a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
            a[3] * b[0] + a[4] * b[3] + a[5] * b[6], a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
            a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
            a[6] * b[0] + a[7] * b[3] + a[8] * b[6], a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
            a[6] * b[2] + a[7] * b[5] + a[8] * b[8])


def _mv(a: tuple[float, ...], v: Sequence[float]) -> tuple[float, float, float]:
    return (a[0] * v[0] + a[1] * v[1] + a[2] * v[2], a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
            a[6] * v[0] + a[7] * v[1] + a[8] * v[2])


def _mtv(a: tuple[float, ...], v: Sequence[float]) -> tuple[float, float, float]:
    """a^T v"""
    return (a[0] * v[0] + a[3] * v[1] + a[6] * v[2], a[1] * v[0] + a[4] * v[1] + a[7] * v[2],
            a[2] * v[0] + a[5] * v[1] + a[8] * v[2])


def _exp3(w: Sequence[float]) -> tuple[float, ...]:
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if th < 1e-12:
        return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    return _rot_unit((w[0] / th, w[1] / th, w[2] / th), th)


def _orthonormal(r: tuple[float, ...]) -> tuple[float, ...]:
    """The nearest rotation (polar factor) of a nearly orthogonal r: one Newton step
    r <- 1.5 r - 0.5 r r^T r, quadratic in the error (1e-15 per cycle here), as the SVD's u v^T."""
    rt = (r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8])
    rrr = _mm(_mm(r, rt), r)
    return tuple(1.5 * a - 0.5 * b for a, b in zip(r, rrr))


def _unit(v: Sequence[float]) -> tuple[float, float, float]:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n)


# per leg, from the foot up: (anchor, unit axis) of each joint, for leg_fk's product of exponentials
_LEG_CHAIN: dict[str, tuple[tuple[str, tuple[float, float, float], tuple[float, float, float]], ...]] = {
    f: tuple((n, tuple(float(v) for v in BY_PERCEPTOR[n].anchor), _unit(BY_PERCEPTOR[n].axis))  # type: ignore[misc]
             for n in reversed(names)) for f, names in LEGS.items()}
_SOLE = tuple(tuple(float(v) for v in c) for c in SOLE_CORNERS)


def _leg_fk3(foot: str, angles: Mapping[str, float]) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """leg_fk with tuples."""
    p = tuple(float(v) for v in FOOT_REST[foot])
    r: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    for name, a, ax in _LEG_CHAIN[foot]:
        rj = _rot_unit(ax, angles[name])
        d = _mv(rj, (p[0] - a[0], p[1] - a[1], p[2] - a[2]))
        p = (a[0] + d[0], a[1] + d[1], a[2] + d[2])
        r = _mm(rj, r)
    return p, r


class PoseEstimator:
    def __init__(self, *, tau_tilt: float = 5.0, acc_tolerance: float = 0.05, contact_n: float = 1.0,
                 pivot_tol: float = 0.002, vel_smoothing: float = 0.5) -> None:
        if not tau_tilt > 0:
            raise ValueError("tau_tilt must be > 0")
        self.tau_tilt, self.acc_tolerance, self.contact_n = tau_tilt, acc_tolerance, contact_n
        self.pivot_tol, self.vel_smoothing = pivot_tol, vel_smoothing
        self.reset()

    def reset(self) -> None:
        self._r: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)   # torso -> start frame
        self._pos = (0.0, 0.0, 0.0)
        self._t: float | None = None
        self._vel = (0.0, 0.0, 0.0)       # m/s, start frame, from the odometry / the accelerometer
        self._key: tuple[str, tuple[int, ...]] | None = None   # (stance foot, pivot corners)
        self._anchor = (0.0, 0.0, 0.0)   # world position of the stance pivot
        self._anchored = False
        self._started = False

    # numpy views of the state (for callers and tests)
    @property
    def r(self) -> np.ndarray:
        return np.array(self._r).reshape(3, 3)

    @r.setter
    def r(self, m: np.ndarray) -> None:
        """Set the attitude (torso -> start frame), e.g. a start heading."""
        self._r = tuple(float(v) for v in np.asarray(m, dtype=float).reshape(9))

    @property
    def pos(self) -> np.ndarray:
        return np.array(self._pos)

    @property
    def vel(self) -> np.ndarray:
        return np.array(self._vel)

    @staticmethod
    def _corners(foot: str, angles: Mapping[str, float]) -> list[tuple[float, float, float]]:
        """The four sole corners of a foot in the torso frame."""
        p, r = _leg_fk3(foot, angles)
        out = []
        for c in _SOLE:
            d = _mv(r, c)
            out.append((p[0] + d[0], p[1] + d[1], p[2] + d[2]))
        return out

    def _pivot_corners(self, corners: Sequence[Sequence[float]]) -> tuple[int, ...]:
        """The sole corners that stay put: the lowest ones (within pivot_tol in world z). Flat foot:
        all four (the pivot is the sole centre); rolling on the toe or heel edge: that edge; on a
        corner: the corner."""
        r = self._r
        z = [r[6] * c[0] + r[7] * c[1] + r[8] * c[2] for c in corners]
        lim = min(z) + self.pivot_tol
        return tuple(i for i, v in enumerate(z) if v <= lim)

    @staticmethod
    def _mean(corners: Sequence[Sequence[float]], use: tuple[int, ...]) -> tuple[float, float, float]:
        n = float(len(use))
        return (sum(corners[i][0] for i in use) / n, sum(corners[i][1] for i in use) / n,
                sum(corners[i][2] for i in use) / n)

    @staticmethod
    def _level(up_body: Sequence[float]) -> tuple[float, ...]:
        """The attitude with zero heading whose torso-frame 'up' is up_body."""
        z = _unit(up_body)                              # world z in torso coordinates
        y = (-z[1] * z[0], 1.0 - z[1] * z[1], -z[1] * z[2])   # torso forward projected on the horizontal
        if math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) < 1e-6:
            y = (-z[2] * z[0], -z[2] * z[1], 1.0 - z[2] * z[2])
        y = _unit(y)
        x = (y[1] * z[2] - y[2] * z[1], y[2] * z[0] - y[0] * z[2], y[0] * z[1] - y[1] * z[0])
        return (*x, *y, *z)                             # rows: world axes in torso coords -> torso->world

    def update(self, t: float, angles: Mapping[str, float], gyro: Sequence[float], acc: Sequence[float],
               foot_force: Mapping[str, Sequence[float]]) -> PoseEstimate:
        w = (float(gyro[0]), float(gyro[1]), float(gyro[2]))
        a = (float(acc[0]), float(acc[1]), float(acc[2]))
        prev_t = self._t
        na = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        acc_ok = abs(na - G) < self.acc_tolerance * G
        if not self._started:
            if acc_ok:
                self._r = self._level(a)
            self._started = True
        elif self._t is not None and t > self._t:
            dt = t - self._t
            r = _mm(self._r, _exp3((w[0] * dt, w[1] * dt, w[2] * dt)))
            if acc_ok:
                # rotate the estimate so that its predicted 'up' (torso frame) moves toward the measured one
                up = (r[6], r[7], r[8])                 # r^T (0, 0, 1)
                m = (a[0] / na, a[1] / na, a[2] / na)
                err = (up[1] * m[2] - up[2] * m[1], up[2] * m[0] - up[0] * m[2], up[0] * m[1] - up[1] * m[0])
                k = -min(1.0, dt / self.tau_tilt)      # torso frame, small-angle axis * sin(angle)
                r = _mm(r, _exp3((err[0] * k, err[1] * k, err[2] * k)))
            self._r = _orthonormal(r)                  # keep it a rotation
        self._t = t
        r = self._r

        # leg odometry
        feet = {}
        for f in LEGS:
            fz = float(foot_force[f][2]) if f in foot_force else 0.0
            if fz > self.contact_n:
                feet[f] = fz
        stance = max(feet, key=feet.get) if feet else None
        dt = 0.0 if prev_t is None else max(0.0, t - prev_t)
        # 1. move the torso over the last cycle: with last cycle's pivot (held fixed on the ground)
        #    seen through this cycle's angles, or, in flight, by integrating the accelerometer (exact
        #    and noise-free in the server): world acceleration = R acc - g
        if self._key is not None:
            foot, use = self._key
            d = _mv(r, self._mean(self._corners(foot, angles), use))
            new = (self._anchor[0] - d[0], self._anchor[1] - d[1], self._anchor[2] - d[2])
            if dt > 0:
                s, p, v = self.vel_smoothing, self._pos, self._vel
                self._vel = tuple((1 - s) * (new[i] - p[i]) / dt + s * v[i] for i in range(3))  # type: ignore[assignment]
            self._pos = new
        elif self._anchored and dt > 0:
            g = _mv(r, a)
            v = self._vel
            self._vel = (v[0] + g[0] * dt, v[1] + g[1] * dt, v[2] + (g[2] - G) * dt)
            p, v = self._pos, self._vel
            self._pos = (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)
        # 2. choose this cycle's pivot; a new stance foot, or the foot rolling onto another edge, is
        #    anchored where the estimate puts it, on the ground (z = 0)
        if stance is not None:
            corners = self._corners(stance, angles)
            use = self._pivot_corners(corners)
            off = _mv(r, self._mean(corners, use))     # torso -> pivot, world axes
            if not self._anchored:
                self._pos = (0.0, 0.0, -off[2])         # first contact: start frame origin
                self._anchored = True
            if (stance, use) != self._key:
                p = self._pos
                self._anchor = (p[0] + off[0], p[1] + off[1], 0.0)
                self._pos = (self._anchor[0] - off[0], self._anchor[1] - off[1], -off[2])
            self._key = (stance, use)
        else:
            self._key = None
        tilt = math.acos(max(-1.0, min(1.0, r[8])))
        heading = math.atan2(-r[1], r[4])               # torso y axis (column 1): 0 = the start direction, + = left
        return PoseEstimate(t, self._pos, np.array(r).reshape(3, 3), tilt, heading, stance, acc_ok, self._vel)
