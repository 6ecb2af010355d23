"""The server's NAO as a device: position targets in, sensor frames out, one call per 20 ms cycle.

This is the interface the simulator's bus nodes drive, so that they can serve either our ODE
simulator or rcssserver3d: `start()` once, then `set_targets()` / `step()` every cycle, `close()`.
NaoDevice (a Protocol) is that contract; SimSparkDevice implements it over the TCP agent protocol
(ode_device.OdeDevice implements it over sim/'s World for our simulator).

Start-up (`start`): connect, `(scene rsg/agent/nao/nao_hetero.rsg TYPE)`, `(init (unum N)(teamname
X))`, `(beam X Y DEG)`, then `settle_cycles` cycles holding every joint at 0, then the mode:
- mode="auto" (default) probes it: the device withholds its answer for `probe_s` seconds. A server
  in sync mode sends at most the one message it runs ahead and then blocks; one in real time keeps
  sending every 20 ms. Three or more messages in the window mean real time. (The first 5 cycles of
  a sync server need no (syn), which is why the probe runs after the settling cycles.) Withholding
  also consumes the sync server's one-message lead, so from then on the two sides run in strict
  lock step and a command is always realised in the very next cycle (T + 0.04 latency).
- mode="sync" / "realtime" skips the probe.

Every cycle the device answers the newest perception with all 22 joint velocities and (syn)
(harmless in real-time mode). In sync mode each message is answered in order; in real-time mode
the messages that queued up while the caller was busy are counted as dropped and the newest is used.
"""
from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from .client import DEFAULT_HOST, DEFAULT_PORT, SimSparkClient, SimSparkError
from .joints import JOINT_NAMES
from .perception import Perception
from .pose import PoseEstimate, PoseEstimator
from .servo import CYCLE_S, DEFAULT_KP, VelocityServos
from .sexp import format_expr

__all__ = ["SensorFrame", "NaoDevice", "SimSparkDevice", "MODES"]

MODES = ("auto", "sync", "realtime")
FEET = ("rf", "lf")
CONTACT_N = 1.0   # N: a foot with less normal force than this counts as not in contact


@dataclass
class SensorFrame:
    seq: int                                   # perceptions consumed so far (1 = the first)
    time: float                                # s, simulation time of the perception
    positions: dict[str, float]                # rad, by perceptor name (JOINT_NAMES)
    velocities: dict[str, float]               # rad/s, finite difference of successive frames
    gyro: tuple[float, float, float]           # rad/s, torso frame
    acc: tuple[float, float, float]            # m/s^2, torso frame (reads +9.81 z at rest)
    foot_force: dict[str, tuple[float, float, float]]   # N, foot frame, zero without contact
    foot_point: dict[str, tuple[float, float, float] | None]  # m, foot frame, None without contact
    contact: dict[str, bool]
    pose: PoseEstimate | None = None
    play_mode: str | None = None
    dropped: int = 0                           # stale perceptions skipped (real-time mode)
    truth: dict[str, Any] | None = None        # ground truth, only from our own simulator (OdeDevice)
    cycle: int | None = None                   # server cycles since the first perception (messages + lost)
    game_time: float | None = None             # s, the game clock of the GS perceptor (stands still before kick-off)


class NaoDevice(Protocol):
    """What the bus nodes need from a simulated NAO (ours or the server's)."""

    joint_names: tuple[str, ...]

    def start(self) -> SensorFrame: ...
    def set_targets(self, targets: Mapping[str, float]) -> None: ...
    def step(self) -> SensorFrame: ...
    def close(self) -> None: ...


class SimSparkDevice:
    joint_names = JOINT_NAMES

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, robot_type: int = 0,
                 unum: int = 0, team: str = "cpgwalk", beam: tuple[float, float, float] = (-2.0, 0.0, 0.0),
                 mode: str = "auto", kp: float = DEFAULT_KP, predict: bool = True, timeout: float = 2.0,
                 connect_timeout: float = 2.0, startup_timeout: float = 10.0, settle_cycles: int = 25,
                 probe_s: float = 0.2, strict: bool = False) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
        if robot_type != 0:
            raise ValueError("the bridge drives robot type 0 (22 joints); other types are not supported yet")
        self.client = SimSparkClient(host, port, timeout=timeout, connect_timeout=connect_timeout, strict=strict)
        self.robot_type, self.unum, self.team, self.beam = robot_type, unum, team, beam
        self.requested_mode, self.startup_timeout = mode, startup_timeout
        self.settle_cycles, self.probe_s = settle_cycles, probe_s
        self.servos = VelocityServos(JOINT_NAMES, kp=kp, predict=predict)
        self.pose = PoseEstimator()
        self.mode: str | None = None          # "sync" / "realtime" once started
        self.probe_count: int | None = None   # messages seen during the mode probe
        self._targets: dict[str, float] = {n: 0.0 for n in JOINT_NAMES}
        self._last: Perception | None = None
        self._frame: SensorFrame | None = None
        self._seq = 0
        self.time_anomalies = 0               # perceptions whose time step is implausible (see _lost_between)
        self.time_gaps = 0                    # cycles the server ran without a perception to us (real time)
        self.cycle = 0                        # server cycles since the first perception
        self._bad_seen = 0
        self.assigned: tuple[int, str | None] | None = None   # (unum, team) the server gave us (first GS)
        self._wake = False

    # ------------------------------------------------------------------ public
    def start(self) -> SensorFrame:
        c = self.client
        c.connect()
        try:
            c.scene(self.robot_type)
            self._take(c.recv(self.startup_timeout))
            c.init(self.unum, self.team, syn=True)
            self._take(c.recv(self.startup_timeout))
            self._answer(extra=SimSparkClient.beam_expr(*self.beam))
            self._take(c.recv())
            for _ in range(self.settle_cycles):
                self._answer()
                self._take(c.recv())
            if self.requested_mode == "auto":
                self.mode = self._probe()
            else:
                self.mode = self.requested_mode
            c.sync = self.mode == "sync"
        except BaseException:
            c.close()
            raise
        assert self._frame is not None
        return self._frame

    def set_targets(self, targets: Mapping[str, float]) -> None:
        """Servo targets in rad by perceptor name; joints not named keep their previous target."""
        for name, v in targets.items():
            if name not in self._targets:
                raise KeyError(f"unknown joint {name!r}; joints are {' '.join(JOINT_NAMES)}")
            if not math.isfinite(v):
                raise ValueError(f"target for {name} is not finite: {v!r}")
            self._targets[name] = float(v)

    def step(self) -> SensorFrame:
        if self.mode is None:
            raise SimSparkError("simspark: step() before start()")
        self._answer()
        before = self.client.stats.dropped
        p = self.client.recv() if self.mode == "sync" else self.client.recv_latest()
        frame = self._take(p)
        frame.dropped = self.client.stats.dropped - before
        return frame

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> "SimSparkDevice":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def targets(self) -> dict[str, float]:
        return dict(self._targets)

    # ------------------------------------------------------------------ internals
    def wake(self) -> None:
        """Make the next answer move every joint, however little (1e-4 rad/s): the server enables a
        body disabled by ODE's auto-disable (a robot moved at rest hangs where it was put) only on a
        non-zero hinge command."""
        self._wake = True

    def _answer(self, extra: str = "") -> None:
        assert self._last is not None
        cmds = self.servos.command(self._last.joints, self._targets)
        if self._wake:
            self._wake = False
            cmds = {e: (v if abs(v) >= 1e-4 else math.copysign(1e-4, v)) for e, v in cmds.items()}
        # the effector names are the model's (joints.py) and the values finite (the servo clamps
        # them): format_expr's checks are not needed every cycle, only its number format
        for v in cmds.values():
            if not math.isfinite(v):
                raise SimSparkError(f"simspark: a servo command is not finite: {cmds}")
        self.client.send(extra, "".join([f"({e} {v:.6f})" for e, v in cmds.items()]), "(syn)")

    def _probe(self) -> str:
        """Withhold the answer for probe_s and count the messages that still arrive."""
        deadline = time.monotonic() + self.probe_s
        seen = 0
        while deadline - time.monotonic() > 0:
            try:
                payload = self.client.recv_payload(self.probe_s, deadline=deadline)
            except SimSparkError as e:
                if "no message" not in str(e):
                    raise
                break
            p = self.client._accept(payload)  # noqa: SLF001 - same package
            if p is not None:
                seen += 1
                self._take(p)
        self.probe_count = seen
        return "realtime" if seen >= 3 else "sync"

    def _take(self, p: Perception) -> SensorFrame:
        prev = self._last
        dt = None
        if prev is not None:
            dt = p.time - prev.time
            self.cycle += 1 + self._lost_between(dt)
            if dt <= 1e-9:
                dt = None
        if p.game is not None and p.game.unum is not None:
            self.assigned = (p.game.unum, p.game.team)
        missing = [n for n in JOINT_NAMES if n not in p.joints]
        if missing:
            raise SimSparkError(f"simspark: perception at t={p.time:.2f} lacks joints {' '.join(missing)}"
                                " (not a type-0 NAO?)")
        velocities = {n: 0.0 if (dt is None or prev is None) else (p.joints[n] - prev.joints[n]) / dt
                      for n in JOINT_NAMES}
        force = {f: p.contact_force(f) for f in FEET}
        frame = SensorFrame(
            seq=self._seq + 1, time=p.time, positions={n: p.joints[n] for n in JOINT_NAMES},
            velocities=velocities, gyro=p.gyro or (0.0, 0.0, 0.0), acc=p.acc or (0.0, 0.0, 0.0),
            foot_force=force,
            foot_point={f: (p.feet[f].point if f in p.feet else None) for f in FEET},
            contact={f: force[f][2] > CONTACT_N for f in FEET},
            play_mode=p.game.play_mode if p.game else (self._frame.play_mode if self._frame else None),
            cycle=self.cycle, game_time=p.game.game_time if p.game else None)
        frame.pose = self.pose.update(frame.time, frame.positions, frame.gyro, frame.acc, frame.foot_force)
        self._seq += 1
        self._last, self._frame = p, frame
        return frame

    def _lost_between(self, dt: float) -> int:
        """Server cycles lost between two perceptions dt apart (s, as printed).

        In sync mode the server waits for our answer: every message is the next cycle, so the lost
        ones are the messages that came but could not be used (bad, skipped and answered with a bare
        syn); the printed time is no cycle counter there (it has 2 decimals, and the server's float32
        clock accumulates rounding at large times: it can step by 0.01 or 0.03 s), a step outside
        [0.005, 0.035] s per cycle is counted as a time anomaly. In real time, n cycles print as
        0.02 n +- 0.01 s: lost = ceil((dt - 0.0101) / 0.02) - 1, so a 0.03 s step (one cycle with
        rounding, or two) counts as none."""
        bad = self.client.stats.bad_messages
        skipped, self._bad_seen = bad - self._bad_seen, bad
        if self.mode == "sync" or self.mode is None:
            if not 0.005 * (1 + skipped) <= dt <= 0.035 * (1 + skipped):
                self.time_anomalies += 1
            self.time_gaps += skipped
            return skipped
        if dt <= 1e-9:
            self.time_anomalies += 1
            return 0
        lost = max(0, math.ceil((dt - 0.0101) / CYCLE_S) - 1)
        self.time_gaps += lost
        return lost
