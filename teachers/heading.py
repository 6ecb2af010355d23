"""The heading reflex, double precision: the one piece of sensory feedback in the walk, and the
reference the firmware's fixed-point version (firmware/core/hdg.h) is checked against.

Why: an open-loop walk (teacher or CPG) keeps no heading. All of its lateral drift is heading
history (the part walked sideways relative to the torso is < 0.1 m over 20 s), and the heading of
a fast open-loop gait wanders 10-25 degrees in a chaotic, start-dependent way; 25 m within 1.5 m of
the line needs the mean heading within 3.4 degrees. So the controller integrates the IMU's yaw
rate into a heading estimate and turns one foot out a little (hip yaw-pitch, lj1: a posture joint
in the paper's 6-joint setup, not part of the learned pattern):

    psi  <- clip(psi + gyro_z dt, +-PSI_MAX)             heading since the walk started, rad (CCW +)
    lat  <- clip(lat + psi dt, +-LAT_MAX)                its integral, rad s (lateral offset ~ v lat)
    e     = clip(psi + gain_y lat, +-PSI_MAX)            heading error against the set-point -gain_y lat
    ipsi <- clip(ipsi + e dt, +-u_max / gain_i)          its integral, rad s (anti-windup bound)
    u     = clip(gain e + gain_i ipsi, +-u_max)          rad
    rlj1  = base - max(u, 0),   llj1 = base - max(-u, 0)

Turned left (psi > 0): the right toes turn out (rlj1 < 0 turns the right foot's toes to the
right), which turns the robot back. With gain_y = 0 (e = psi exactly) this is a PI on the
heading: it holds the heading's mean at 0, but a walk that needs a steady toe-out u_b to go
straight settles with ipsi = lat = u_b / gain_i, a lateral offset of v u_b / gain_i (lateral
drift is about v times the integral of the heading). gain_y (1/s) moves the heading's set-point
to -gain_y lat, so the integrator settles at e = 0 and the line is held: dy/dt = v psi =
-gain_y y once the heading loop has settled (time constant 1 / gain_y). lj1 only goes negative (its upper limit is +1 degree),
so each foot only ever turns out, and the two sides share one signal.

Timing, as on the bus (sim/bus/lockstep.py): in tick k the controller sees the IMU state after
physics step k-1 and its targets act in step k; per tick it first integrates the latest fresh
gyro sample, then computes u. A stale sample (lost frame) is not integrated. The gyro travels as
int16 in 1e-3 rad/s (firmware/proto/cpgwalk.dbc), so `quantize_gyro` gives what the firmware sees.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

PSI_MAX_RAD = 8.0          # beyond that the robot has spun more than a turn; u is saturated anyway
LAT_MAX_RAD_S = 8.0        # the integrated heading's bound (8 m off the line at 1 m/s)
GYRO_LSB = 1e-3            # rad/s per bit of IMU_GYRO
GYRO_MAX = 32767 * GYRO_LSB
JOINTS = ("rlj1", "llj1")  # the actuated joints: right, left hip yaw-pitch
U_MAX_LIMIT = 0.5          # rad: the largest toe-out the configuration accepts (lj1's range is -90..+1 deg)
GAIN_LIMIT = 64.0          # the largest gain / gain_i accepted (the fixed-point format's range)


class HeadingError(ValueError):
    """Bad reflex parameters (one line)."""


@dataclass(frozen=True)
class HeadingParams:
    gain: float      # rad of toe-out per rad of heading error
    gain_i: float    # rad of toe-out per rad s of integrated heading error
    u_max: float     # rad, the largest toe-out
    gain_y: float = 0.0  # 1/s: the heading set-point is -gain_y * (the heading's integral); 0 = PI only

    def __post_init__(self) -> None:
        for name in ("gain", "gain_i", "u_max", "gain_y"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise HeadingError(f"heading reflex: {name} must be finite and >= 0, got {v!r}")
        if self.gain > GAIN_LIMIT or self.gain_i > GAIN_LIMIT:
            raise HeadingError(f"heading reflex: gains must be <= {GAIN_LIMIT:g}, got {self.gain:g}, {self.gain_i:g}")
        if self.gain_y > GAIN_LIMIT:
            raise HeadingError(f"heading reflex: gain_y must be <= {GAIN_LIMIT:g}, got {self.gain_y:g}")
        if self.u_max > U_MAX_LIMIT:
            raise HeadingError(f"heading reflex: u_max must be <= {U_MAX_LIMIT:g} rad, got {self.u_max:g}")

    @staticmethod
    def parse(text: str) -> "HeadingParams":
        """'gain,gain_i,u_max[,gain_y]' (the --heading-reflex option of the tools and of cpgwalk-fw)."""
        parts = text.split(",")
        if len(parts) not in (3, 4):
            raise HeadingError(f"heading reflex: want 'gain,gain_i,u_max[,gain_y]', got {text!r}")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise HeadingError(f"heading reflex: want three or four numbers 'gain,gain_i,u_max[,gain_y]', got {text!r}") from None
        return HeadingParams(*vals)

    def option(self) -> str:
        """The option text; the 3-field form when gain_y is 0 (what cpgwalk-fw always took)."""
        s = f"{self.gain:.6g},{self.gain_i:.6g},{self.u_max:.6g}"
        return s + f",{self.gain_y:.6g}" if self.gain_y else s

    def to_json(self) -> dict[str, float]:
        d = {"gain": self.gain, "gain_i": self.gain_i, "u_max": self.u_max}
        if self.gain_y:   # absent = 0: the files written before the term read the same
            d["gain_y"] = self.gain_y
        return d

    @staticmethod
    def from_json(d: object, where: str = "heading_reflex") -> "HeadingParams":
        if not isinstance(d, dict):
            raise HeadingError(f"{where}: must be an object with gain, gain_i, u_max (and optional gain_y)")
        try:
            return HeadingParams(float(d["gain"]), float(d["gain_i"]), float(d["u_max"]), float(d.get("gain_y", 0.0)))
        except HeadingError:
            raise   # already one line that names the value
        except (KeyError, TypeError, ValueError) as e:
            raise HeadingError(f"{where}: needs numbers gain, gain_i, u_max ({type(e).__name__}: {e})") from None


def from_metadata(metadata: Mapping[str, str], where: str = "teacher") -> HeadingParams | None:
    """The reflex a teacher file names in its `heading_reflex` metadata line (JSON), or None."""
    if "heading_reflex" not in metadata:
        return None
    try:
        d = json.loads(metadata["heading_reflex"])
    except json.JSONDecodeError as e:
        raise HeadingError(f"{where}: heading_reflex: not JSON: {e.msg}") from None
    return HeadingParams.from_json(d, f"{where}: heading_reflex")


def quantize_gyro(w: float) -> float:
    """The yaw rate as the controller receives it: int16 in 1e-3 rad/s, rounded, saturated."""
    return float(np.clip(round(w / GYRO_LSB), -32767, 32767)) * GYRO_LSB


class HeadingReflex:
    """One reflex instance; dt is the controller tick (s)."""

    def __init__(self, params: HeadingParams, dt: float) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise HeadingError(f"heading reflex: dt must be > 0, got {dt!r}")
        self.p, self.dt = params, dt
        self.i_max = params.u_max / params.gain_i if params.gain_i > 0 else 0.0
        self.reset()

    def reset(self) -> None:
        self.psi = 0.0
        self.lat = 0.0
        self.e = 0.0
        self.ipsi = 0.0
        self.u = 0.0

    def tick(self, gyro_z: float, fresh: bool = True) -> float:
        """Integrate one gyro sample (rad/s, as received), return u (rad)."""
        p = self.p
        if fresh:
            self.psi = min(max(self.psi + gyro_z * self.dt, -PSI_MAX_RAD), PSI_MAX_RAD)
            self.lat = min(max(self.lat + self.psi * self.dt, -LAT_MAX_RAD_S), LAT_MAX_RAD_S)
            # e is psi exactly when gain_y = 0 (psi + 0.0 is psi, already within the clip)
            self.e = min(max(self.psi + p.gain_y * self.lat, -PSI_MAX_RAD), PSI_MAX_RAD)
            self.ipsi = min(max(self.ipsi + self.e * self.dt, -self.i_max), self.i_max)
        self.u = min(max(p.gain * self.e + p.gain_i * self.ipsi, -p.u_max), p.u_max)
        return self.u

    @staticmethod
    def offsets(u: float) -> tuple[float, float]:
        """(rlj1, llj1) added to their base targets, rad."""
        return -max(u, 0.0), -max(-u, 0.0)
