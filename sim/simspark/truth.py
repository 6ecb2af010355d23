"""The robot's true path on the server, from the monitor's torso poses (monitor.TorsoTruth), in the
start frame: distance along the start heading, lateral drift (left +), heading change, falls, and
referee moves.

A referee move (the server teleports players: out of the other half before kick-off, away from the
ball at a free kick, off the field when incapable) is a jump of the torso between two monitor frames
beyond what a walk can do: more than `jump_m` (0.2 m) and more than `jump_speed` (4 m/s, four times
this robot's fastest walk) times the time between the frames. A jump is recorded and never counted:
the distance is the sum of the steps between the jumps. A fall: the torso centre below
`fall_height` or its z axis tilted more than `fall_tilt_deg` from vertical (our simulator's
thresholds, sim.options.WorldOptions).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional

from .monitor import TorsoTruth

__all__ = ["JUMP_M", "JUMP_SPEED", "RefereeMove", "TruthPath"]

JUMP_M = 0.2
JUMP_SPEED = 4.0


@dataclass(frozen=True)
class RefereeMove:
    t: float                                  # run time of the frame after the jump, s
    frm: tuple[float, float]                  # field xy before, m
    to: tuple[float, float]                   # field xy after, m
    play_mode: Optional[str]

    @property
    def jump_m(self) -> float:
        return math.hypot(self.to[0] - self.frm[0], self.to[1] - self.frm[1])

    def describe(self) -> str:
        return (f"the referee moved the robot {self.jump_m:.2f} m at t = {self.t:.2f} s (from ({self.frm[0]:+.2f}, "
                f"{self.frm[1]:+.2f}) to ({self.to[0]:+.2f}, {self.to[1]:+.2f}), play mode {self.play_mode})")


@dataclass
class TruthPath:
    start: TorsoTruth
    t_start: float = 0.0                      # run time of the start sample
    fall_height: float = 0.25
    fall_tilt_deg: float = 50.0
    monitor_step: float = 0.04                # s between frames when the game time does not tell
    jump_m: float = JUMP_M
    jump_speed: float = JUMP_SPEED
    moves: list[RefereeMove] = field(default_factory=list)
    fall_time: Optional[float] = None
    last: Optional[TorsoTruth] = None
    t_last: float = 0.0
    samples: int = 0
    walked: list[float] = field(default_factory=lambda: [0.0, 0.0])   # field xy, sum of the steps (no jumps)
    track: list[tuple[float, float, float, float, float]] = field(default_factory=list)  # t, x, y, z, heading

    def __post_init__(self) -> None:
        self.last, self.t_last = self.start, self.t_start
        self._cos_tilt = math.cos(math.radians(self.fall_tilt_deg))
        self.track.append((self.t_start, *self.start.pos, self.start.heading_deg))

    def add(self, s: TorsoTruth, t: float) -> Optional[RefereeMove]:
        """Add the next monitor sample at run time t; returns the referee move it shows, if any."""
        prev = self.last
        assert prev is not None
        if s.frame <= prev.frame:
            return None
        self.samples += 1
        dx, dy = s.pos[0] - prev.pos[0], s.pos[1] - prev.pos[1]
        if s.game_time is not None and prev.game_time is not None and s.game_time > prev.game_time:
            dt = s.game_time - prev.game_time
        else:
            dt = max(self.monitor_step, t - self.t_last)
        d = math.hypot(dx, dy)
        move = None
        if d > self.jump_m and d > self.jump_speed * dt:
            move = RefereeMove(t, (prev.pos[0], prev.pos[1]), (s.pos[0], s.pos[1]), s.play_mode)
            self.moves.append(move)
        else:
            self.walked[0] += dx
            self.walked[1] += dy
        if self.fall_time is None and (s.pos[2] < self.fall_height or s.rot[8] < self._cos_tilt):
            self.fall_time = t
        self.last, self.t_last = s, t
        self.track.append((t, *s.pos, s.heading_deg))
        return move

    # ------------------------------------------------------------------ figures
    def outcome(self) -> dict[str, Any]:
        """Distance (forward along the start heading), lateral (left +), heading change, fall, in the
        start frame, from the steps between referee moves."""
        h = math.radians(self.start.heading_deg)
        c, sn = math.cos(h), math.sin(h)
        wx, wy = self.walked
        assert self.last is not None
        dh = (self.last.heading_deg - self.start.heading_deg + 180.0) % 360.0 - 180.0
        return {"distance_m": c * wx + sn * wy, "lateral_m": -sn * wx + c * wy, "heading_change_deg": dh,
                "fell": self.fall_time is not None, "fall_time_s": self.fall_time,
                "start": [self.start.pos[0], self.start.pos[1], self.start.heading_deg],
                "start_z_m": self.start.pos[2], "start_tilt_deg": self.start.tilt_deg,
                "end": [self.last.pos[0], self.last.pos[1], self.last.heading_deg],
                "end_z_m": self.last.pos[2], "end_tilt_deg": self.last.tilt_deg,
                "duration_s": self.t_last - self.t_start, "samples": self.samples,
                "referee_moves": [{"t_s": m.t, "from": list(m.frm), "to": list(m.to), "jump_m": m.jump_m,
                                   "play_mode": m.play_mode} for m in self.moves]}

    def end_world(self) -> tuple[float, float]:
        """Where the robot would be without the referee's moves (field xy)."""
        return self.start.pos[0] + self.walked[0], self.start.pos[1] + self.walked[1]
