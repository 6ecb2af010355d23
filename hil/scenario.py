"""What the HIL streams and commands each tick, per scenario.

- stand: nothing; the controller stays IDLE and its home posture (every joint 0) holds the robot up.
- play:  CTRL_CMD learn at tick 1 and the teacher streamed every tick (CTRL_TEACH, the joints the
         controller drives). While LEARNING the controller passes the teacher through to the
         servos (cpg.h, "Output continuity"), so the robot plays the teacher open-loop, through
         the firmware and the bus; if the CPG locks before the end it blends to its own output.
- learn: as play until the controller says the teacher is no longer needed (CTRL_STATUS
         teacher_needed = 0), then CTRL_CMD free_run (and store, with --store), the teacher stops,
         and the rest of the run is the CPG walking on its own.
- free:  the controller starts from stored parameters (cpgwalk-fw --load SLOT): no teacher.
Each teacher sample is the teacher at the tick's own simulated instant (cpg_tick's contract).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import can
import numpy as np

from sim.base.robot import TICK_S
from sim.bus.lockstep import TickAnswer
from sim.bus.protocol import CMD_FREE_RUN, CMD_LEARN, CMD_STORE, Protocol

SCENARIOS = ("stand", "play", "learn", "free")
MODE_NAMES = {0: "idle", 1: "learning", 2: "locked", 3: "free"}


class TeacherSource:
    """A looped teacher (teachers.playback.LoopedTeacher) restricted to the joints it names."""

    def __init__(self, looped: object, joints: Sequence[str]) -> None:
        self.looped = looped
        self.joints = tuple(joints)
        self._last: tuple[float, dict[str, float]] = (math.nan, {})

    def at(self, t: float) -> dict[str, float]:
        # a tick asks twice for its instant (the record and the frames): interpolated once
        if t != self._last[0]:
            row = self.looped.at(np.array([t]))[0]  # type: ignore[attr-defined]
            self._last = (t, {j: float(v) for j, v in zip(self.joints, row)})
        return dict(self._last[1])


@dataclass
class Scenario:
    name: str
    proto: Protocol
    teacher: Optional[TeacherSource] = None
    store_slot: Optional[int] = None
    # learn: store at the first tick after the switch whose next instant is at this phase of the
    # teacher (0..1; the CPG is phase-locked to it), so that a controller loaded from the store
    # starts from a chosen posture; None: store at once. store_period: the teacher's period, s
    store_phase: Optional[float] = None
    store_period: float = 0.0
    tick_s: float = TICK_S
    stored_at: Optional[float] = None         # learn: instant the loaded controller starts from
    streaming: bool = False
    switched_at: Optional[float] = None       # learn: simulated time of the switch to free running
    events: list[str] = field(default_factory=list)
    _queue: list[tuple[int, int]] = field(default_factory=list)
    _teach_ticks: int = 0
    _store_pending: bool = False

    def __post_init__(self) -> None:
        if self.name not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.name!r} (one of {', '.join(SCENARIOS)})")
        if self.name in ("play", "learn"):
            if self.teacher is None:
                raise ValueError(f"scenario {self.name} needs a teacher")
            self.streaming = True
            self._queue.append((CMD_LEARN, 0))

    def extra(self, k: int, echo: int, t: float) -> list[can.Message]:
        """Frames before SYNC of tick k: commands queued for it, then the teacher sample of t."""
        out = [self.proto.encode("CTRL_CMD", {"command": c, "arg": a, "counter": echo}) for c, a in self._queue]
        self._queue.clear()
        if self.streaming and self.teacher is not None:
            out += self.proto.teach_frames(echo, self.teacher.at(t))
            self._teach_ticks += 1
        return out

    def on_tick(self, a: TickAnswer) -> None:
        if self._store_pending and self.store_slot is not None:
            nxt = (a.t + self.tick_s) / self.store_period - float(self.store_phase or 0.0)
            if abs(nxt - round(nxt)) * self.store_period <= self.tick_s / 2 + 1e-9:
                self._store_pending = False
                self._queue.append((CMD_STORE, self.store_slot))
                self.stored_at = a.t + self.tick_s
                self.events.append(f"tick {a.k} (t = {a.t:.2f} s): parameters stored in slot {self.store_slot} at "
                                   f"teacher phase {self.store_phase:g} (a loaded controller starts at "
                                   f"{self.stored_at:.2f} s's output)")
        if self.name != "learn" or not self.streaming:
            return
        st = a.status
        if st["teacher_needed"] == 0 and st["mode"] in (2, 3):
            self.streaming = False
            self.switched_at = a.t
            if st["mode"] != 3:
                self._queue.append((CMD_FREE_RUN, 0))
            if self.store_slot is not None and self.store_phase is not None and self.store_period > 0:
                self._store_pending = True
            elif self.store_slot is not None:
                self._queue.append((CMD_STORE, self.store_slot))
                self.stored_at = a.t + self.tick_s
            self.events.append(f"tick {a.k} (t = {a.t:.2f} s): teacher no longer needed -> free running"
                               + (f", parameters stored in slot {self.store_slot}" if self.stored_at is not None else ""))

    @property
    def teacher_ticks(self) -> int:
        return self._teach_ticks
