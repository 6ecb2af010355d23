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
meaningless after a fall. The monitor port (3200) would give exact ground truth; it is not parsed.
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


class PoseEstimator:
    def __init__(self, *, tau_tilt: float = 5.0, acc_tolerance: float = 0.05, contact_n: float = 1.0,
                 pivot_tol: float = 0.002, vel_smoothing: float = 0.5) -> None:
        if not tau_tilt > 0:
            raise ValueError("tau_tilt must be > 0")
        self.tau_tilt, self.acc_tolerance, self.contact_n = tau_tilt, acc_tolerance, contact_n
        self.pivot_tol, self.vel_smoothing = pivot_tol, vel_smoothing
        self.reset()

    def reset(self) -> None:
        self.r = np.eye(3)
        self.pos = np.zeros(3)
        self._t: float | None = None
        self.vel = np.zeros(3)           # m/s, start frame, from the odometry / the accelerometer
        self._key: tuple[str, tuple[int, ...]] | None = None   # (stance foot, pivot corners)
        self._anchor = np.zeros(3)       # world position of the stance pivot
        self._anchored = False
        self._started = False

    @staticmethod
    def _corners(foot: str, angles: Mapping[str, float]) -> np.ndarray:
        """The four sole corners of a foot in the torso frame, (4, 3)."""
        p_foot, r_foot = leg_fk(foot, angles)
        return p_foot + (r_foot @ SOLE_CORNERS.T).T

    def _pivot_corners(self, corners: np.ndarray) -> tuple[int, ...]:
        """The sole corners that stay put: the lowest ones (within pivot_tol in world z). Flat foot:
        all four (the pivot is the sole centre); rolling on the toe or heel edge: that edge; on a
        corner: the corner."""
        z = (self.r @ corners.T)[2]
        return tuple(int(i) for i in np.nonzero(z <= z.min() + self.pivot_tol)[0])

    @staticmethod
    def _up_valid(acc: np.ndarray, tol: float) -> bool:
        n = float(np.linalg.norm(acc))
        return abs(n - G) < tol * G

    def _level(self, up_body: np.ndarray) -> np.ndarray:
        """The attitude with zero heading whose torso-frame 'up' is up_body."""
        z = up_body / np.linalg.norm(up_body)      # world z in torso coordinates
        y = np.array([0.0, 1.0, 0.0]) - z[1] * z   # torso forward projected on the horizontal
        if np.linalg.norm(y) < 1e-6:
            y = np.array([0.0, 0.0, 1.0]) - z[2] * z
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        return np.vstack([x, y, z])                # rows: world axes in torso coords -> torso->world

    def update(self, t: float, angles: Mapping[str, float], gyro: Sequence[float], acc: Sequence[float],
               foot_force: Mapping[str, Sequence[float]]) -> PoseEstimate:
        w = np.asarray(gyro, dtype=float)
        a = np.asarray(acc, dtype=float)
        prev_t = self._t
        acc_ok = self._up_valid(a, self.acc_tolerance)
        if not self._started:
            if acc_ok:
                self.r = self._level(a)
            self._started = True
        elif self._t is not None and t > self._t:
            dt = t - self._t
            self.r = self.r @ _exp_so3(w * dt)
            if acc_ok:
                # rotate the estimate so that its predicted 'up' (torso frame) moves toward the measured one
                up_pred = self.r.T @ np.array([0.0, 0.0, 1.0])
                up_meas = a / np.linalg.norm(a)
                err = np.cross(up_pred, up_meas)       # torso frame, small-angle axis * sin(angle)
                self.r = self.r @ _exp_so3(-err * min(1.0, dt / self.tau_tilt))
            u, _, vt = np.linalg.svd(self.r)           # keep it a rotation
            self.r = u @ vt
        self._t = t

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
            new = self._anchor - self.r @ self._corners(foot, angles)[list(use)].mean(axis=0)
            if dt > 0:
                self.vel = (1 - self.vel_smoothing) * (new - self.pos) / dt + self.vel_smoothing * self.vel
            self.pos = new
        elif self._anchored and dt > 0:
            self.vel = self.vel + (self.r @ a - np.array([0.0, 0.0, G])) * dt
            self.pos = self.pos + self.vel * dt
        # 2. choose this cycle's pivot; a new stance foot, or the foot rolling onto another edge, is
        #    anchored where the estimate puts it, on the ground (z = 0)
        if stance is not None:
            corners = self._corners(stance, angles)
            use = self._pivot_corners(corners)
            offset = self.r @ corners[list(use)].mean(axis=0)     # torso -> pivot, world axes
            if not self._anchored:
                self.pos = np.array([0.0, 0.0, -offset[2]])       # first contact: start frame origin
                self._anchored = True
            if (stance, use) != self._key:
                self._anchor = self.pos + offset
                self._anchor[2] = 0.0
                self.pos = self._anchor - offset
            self._key = (stance, use)
        else:
            self._key = None
        zt = self.r[:, 2]
        tilt = math.acos(max(-1.0, min(1.0, float(zt[2]))))
        yt = self.r[:, 1]
        heading = math.atan2(-yt[0], yt[1])            # 0 = facing the start direction (+y), + = left
        return PoseEstimate(t, tuple(float(v) for v in self.pos), self.r.copy(), tilt, heading, stance, acc_ok,
                            tuple(float(v) for v in self.vel))
