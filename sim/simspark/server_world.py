"""The server's NAO with the part of `sim.world.World`'s API that the HIL uses, so that
`python -m hil run --sim simspark` runs every scenario through the same code as our simulator.

    w = SimSparkWorld(SimSparkDevice(host, port), monitor=MonitorClient(host))   # nothing connects yet
    w.reset(heading_deg=0, settle_s=1, targets=posture)   # connect, place, PlayOn, settle
    w.record(recorder)                               # rows: torso from the truth (or the estimate)
    w.set_targets(array); w.step(1); w.sensors()     # the drives' Plant (sim.bus.device_plant)
    sim.rollout.outcome(w)                           # distance etc. from the server's ground truth
    w.summary()                                      # truth, estimate, the estimate's error, server figures
    w.close()

With the monitor (`monitor=`, the server's port 3200; monitor.py), the run is measured by the
server itself: `reset()` connects the monitor, starts the agent (device.start), then places the
robot with the trainer's move at `field_xy` + (x, y), facing `heading_deg`, upright at the height it
settled to after its beam (no beam noise, no play-mode restriction), moves the ball out of the way
(BALL_AWAY), sets the game time to 0 and the play mode to PlayOn (before kick-off the referee moves
players out of the other half), wakes the robot's bodies (ODE auto-disable: a robot moved at rest
hangs where it was put until a joint command is non-zero) and settles it holding `targets` for
`settle_s`. `sensors()` has torso_pos / torso_quat / fallen from the monitor's torso pose (the sample
of the same game time as the perception; the monitor sends every 0.04 s by default, in between the
last sample is held), `pose_source` is "truth". A referee move (truth.py: a jump of the torso
between two monitor frames) ends the run as a SimulationError naming it; it is never counted.
The pose estimate (pose.py) runs all the same: `summary()` reports it beside the truth, with its
error. `close()` reads the last frames (drain), sets the play mode back to BeforeKickOff and the
game time to 0 (a sync server with no agent runs unpaced, and its game clock would run out), and
closes both connections.

Without the monitor: `reset()` beams the robot (only possible before kick-off, with the server's
noise of up to 0.05 m / 10 deg; the referee may then move it) and everything comes from the pose
estimate, placed at the nominal beam, `pose_source` "estimated".

What differs from World, by necessity:
- `reset()` works once: the server cannot rebuild an agent. The clock restarts at 0 after the settling
  and counts cycles (the server's own float32 clock drifts at large times).
- failures of the connections (`SimSparkError`, `MonitorError`: a server that stops answering, closes
  the connection, sends garbage 3 times in a row) surface as `sim.world.SimulationError`, the error
  the HIL already reports as one line and ends the run on.
- `push()` (an external force) is not available on the server.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from sim.bus.device_plant import DevicePlant, DeviceSensors
from sim.model import DEFAULT_MODEL, Model, load_model
from sim.options import WorldOptions
from sim.world import SimulationError, heading_of

from .client import SimSparkError
from .estimated_record import EstimatedRecorder
from .monitor import MonitorClient, MonitorError, TorsoTruth
from .truth import TruthPath

__all__ = ["SimSparkWorld", "ServerSensors", "lane_start", "BALL_AWAY", "LANE_M"]

LANE_M = 25.0                  # the walk the lane is for
BALL_AWAY = (0.0, -9.0)        # m: where the ball goes, out of every lane (|heading| <= 15 deg spans |y| <= 3.3 m)
MOVE_CYCLES = 30               # cycles to wait for the trainer commands to show (they act every monitor step)


def lane_start(heading_deg: float = 0.0, length: float = LANE_M) -> tuple[float, float]:
    """Field xy to start a straight walk of `length` m at heading_deg so that it is centred on the
    field (30 m x 20 m: 25 m fit along it, with 2.5 m to spare at each end at heading 0)."""
    h = math.radians(heading_deg)
    return -0.5 * length * math.cos(h), -0.5 * length * math.sin(h)


@dataclass
class ServerSensors(DeviceSensors):
    torso_pos: np.ndarray = None        # type: ignore[assignment]  # world (field) frame, m: truth, else estimated
    torso_quat: np.ndarray = None       # type: ignore[assignment]  # (w, x, y, z)
    fallen: bool = False                # latched

    @property
    def heading_deg(self) -> float:
        return heading_of(self.torso_quat)


def _rot3(t: TorsoTruth) -> np.ndarray:
    return np.array(t.rot, dtype=float).reshape(3, 3)


class SimSparkWorld(DevicePlant):
    def __init__(self, device: Any, *, field_xy: tuple[float, float] | None = None,
                 monitor: Optional[MonitorClient] = None, play_mode: str = "PlayOn", model: Model | None = None,
                 options: Optional[WorldOptions] = None) -> None:
        self.model = model or load_model(DEFAULT_MODEL)
        super().__init__(device, self.model.joint_names)
        self.options = options or WorldOptions()
        if abs(self.options.dt - 0.02) > 1e-12:
            raise ValueError(f"SimSparkWorld: the server's cycle is 0.02 s; options.dt is {self.options.dt}")
        self.monitor = monitor
        self.play_mode = play_mode        # set over the monitor at the start (BeforeKickOff: the referee acts)
        self.field_xy = field_xy          # None: the lane start for the heading (monitor), else (-2, 0) (beam)
        self.body_names = tuple(b.name for b in self.model.bodies)
        self._est: Optional[EstimatedRecorder] = None
        self._recorder: Any = None
        self._reset_done = False
        self._start: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._row: Optional[np.ndarray] = None
        self.truth: Optional[TruthPath] = None
        self._gt0: Optional[float] = None           # game time at run time 0
        self._seen = 0                              # monitor history entries fed to `truth`
        self._truth_now: Optional[TorsoTruth] = None
        self._est0: Any = None                      # the pose estimate at run time 0
        self._est_fall: Optional[float] = None
        self.placement: tuple[float, float, float] | None = None   # field x, y, heading asked for
        self.settle_tilt: dict[str, float] = {}

    @property
    def pose_source(self) -> str:
        return "truth" if self.monitor is not None else "estimated"

    # ------------------------------------------------------------------ World-like start
    def reset(self, x: float = 0.0, y: float = 0.0, heading_deg: float = 0.0, z: float = 0.4, settle_s: float = 0.0,
              targets: Mapping[str, float] | Sequence[float] | np.ndarray | None = None) -> ServerSensors:
        for name, v in (("x", x), ("y", y), ("heading_deg", heading_deg), ("settle_s", settle_s)):
            if not math.isfinite(v):
                raise ValueError(f"reset: {name} must be finite, got {v!r}")
        if not settle_s >= 0:
            raise ValueError(f"reset: settle_s must be >= 0, got {settle_s!r}")
        if self._reset_done:
            raise SimulationError("the server's NAO cannot be reset: connect a new SimSparkWorld")
        self._reset_done = True
        fxy = self.field_xy
        if fxy is None:
            fxy = lane_start(heading_deg) if self.monitor is not None else (-2.0, 0.0)
        place = (fxy[0] + x, fxy[1] + y, heading_deg)
        self.placement = place
        if hasattr(self.device, "beam"):
            self.device.beam = place
        posture: dict[str, float] | None = None
        if targets is not None:
            if isinstance(targets, Mapping):
                posture = {str(k): float(v) for k, v in targets.items()}
            else:
                arr = np.asarray(targets, dtype=float)
                if arr.shape != (self.n_joints,):
                    raise ValueError(f"reset: expected {self.n_joints} targets, got shape {arr.shape}")
                posture = dict(zip(self.joint_names, (float(v) for v in arr)))
        self._est = EstimatedRecorder(place, model=self.model, options=self.options)
        try:
            if self.monitor is not None:
                client = getattr(self.device, "client", None)
                if client is not None:
                    client.connect()       # the agent port first: no server at all is reported as such
                try:
                    self.monitor.connect()
                except MonitorError as e:
                    raise MonitorError(f"{e} (the server's monitor port gives the ground truth; without it: "
                                       "--no-monitor, the pose estimate alone)") from None
            self._frame = self.device.start()
            if self.monitor is not None:
                self._place(place)
            if posture:
                DevicePlant.set_targets(self, self._array(posture))
            self._settle(settle_s)
        except (SimSparkError, MonitorError) as e:
            self.close()
            raise SimulationError(str(e)) from None
        except BaseException:
            self.close()
            raise
        self._t0 = self._frame.time
        self._c0 = getattr(self._frame, "cycle", None) or 0
        self.steps = 0
        self._gt0 = getattr(self._frame, "game_time", None)
        self._est0 = self._frame.pose
        truth0 = self._truth_for(self._frame)
        if self.monitor is not None:
            if truth0 is None:
                self.close()
                raise SimulationError("monitor: no torso pose from the server's monitor at the start")
            self.truth = TruthPath(truth0, 0.0, fall_height=self.options.fall_height,
                                   fall_tilt_deg=self.options.fall_tilt_deg)
            self._seen = len(self.monitor.history)
            self._truth_now = truth0
        self._row = self._est.add(self.frame, 0.0, targets=self.targets, torso=self._torso())
        s = self.sensors()
        self._start = (float(s.torso_pos[0]), float(s.torso_pos[1]), s.heading_deg)
        self._est.rows.clear()      # the start row is a reference; the recording holds the steps
        return s

    def _place(self, place: tuple[float, float, float]) -> None:
        """Trainer commands over the monitor: move the robot to `place`, the ball away, PlayOn, game time 0."""
        mon = self.monitor
        assert mon is not None
        mon.wait(lambda: mon.latest is not None, 2.0, "the robot's torso in the scene")
        assigned = getattr(self.device, "assigned", None)
        if assigned is None or assigned[1] not in ("left", "right"):
            raise MonitorError(f"monitor: the server did not say which player we are (first GS: {assigned})")
        unum, team = assigned[0], str(assigned[1]).capitalize()
        mon.drain(quiet=0.02, timeout=0.5)
        z = mon.latest.pos[2]         # the height it settled to after its beam: the feet stay on the ground
        mon.send(mon.move_agent_expr(unum, team, place[0], place[1], z, place[2]), mon.ball_expr(*BALL_AWAY),
                 mon.time_expr(0.0), mon.play_mode_expr(self.play_mode))
        for _ in range(MOVE_CYCLES):
            self.device.wake()
            self._frame = self.device.step()
            mon.poll()
            t = mon.latest
            if (t is not None and self._frame.play_mode == self.play_mode
                    and math.hypot(t.pos[0] - place[0], t.pos[1] - place[1]) < 0.02
                    and abs((t.heading_deg - place[2] + 180) % 360 - 180) < 0.5):
                break
        else:
            t = mon.latest
            raise MonitorError(f"monitor: the trainer's move to ({place[0]:+.2f}, {place[1]:+.2f}, {place[2]:+.1f} deg) "
                               f"and {self.play_mode} did not show within {MOVE_CYCLES} cycles (torso at "
                               f"{'none' if t is None else f'({t.pos[0]:+.2f}, {t.pos[1]:+.2f})'}, play mode "
                               f"{self._frame.play_mode})")
        self.device.wake()            # the bodies were moved at rest: make sure they are enabled
        mon.request_full_state()      # exact values (a delta holds a transform until it moved 0.005)

    def _settle(self, settle_s: float) -> None:
        """Hold the posture for settle_s; with the monitor, how the torso tilted and slid meanwhile."""
        t_end = self._frame.time + settle_s - 1e-9
        first: Optional[TorsoTruth] = self.monitor.latest if self.monitor is not None else None
        tmax = first.tilt_deg if first is not None else 0.0
        while self._frame.time < t_end:
            self._frame = self.device.step()
            if self.monitor is not None:
                self.monitor.poll()
                t = self.monitor.latest
                if t is not None:
                    first = first or t
                    tmax = max(tmax, t.tilt_deg)
        if self.monitor is not None:
            self.monitor.poll()
            t = self.monitor.latest
            if t is not None and first is not None:
                self.settle_tilt = {"start_deg": first.tilt_deg, "max_deg": tmax, "end_deg": t.tilt_deg,
                                    "slide_m": math.hypot(t.pos[0] - first.pos[0], t.pos[1] - first.pos[1]),
                                    "seconds": settle_s}

    def _truth_for(self, frame: Any) -> Optional[TorsoTruth]:
        """The monitor sample of the frame's game time (the monitor runs up to a cycle ahead of the
        perceptions), else the newest one not after it, else the newest."""
        mon = self.monitor
        if mon is None or not mon.history:
            return None
        gt = getattr(frame, "game_time", None)
        if gt is None:
            return mon.latest
        best = None
        for t in reversed(mon.history[-4:]):
            if t.game_time is None:
                continue
            if abs(t.game_time - gt) < 0.005:
                return t
            if t.game_time < gt and best is None:
                best = t
        return best if best is not None else mon.latest

    def _torso(self) -> Optional[tuple[np.ndarray, np.ndarray]]:
        t = self._truth_now
        return None if t is None else (np.array(t.pos, dtype=float), _rot3(t))

    def _run_time(self, t: TorsoTruth) -> float:
        """Run time of a monitor sample: from its game time where the game clock runs (PlayOn), else
        the current perception's (before kick-off the clock stands still; the sample is then up to a
        cycle off)."""
        if t.game_time is not None and self._gt0 is not None and self.play_mode == "PlayOn":
            return round((t.game_time - self._gt0) / 0.02) * 0.02
        return self.time

    # ------------------------------------------------------------------ Plant / World API
    def step(self, n: int = 1, targets: Optional[np.ndarray] = None, stop_on_fall: bool = False) -> int:
        if self._est is None:
            raise SimulationError("step() before reset()")
        if targets is not None:
            raise SimulationError("SimSparkWorld.step: per-step target arrays are not supported; use set_targets")
        done = 0
        for _ in range(n):
            try:
                super().step(1)
                if self.monitor is not None:
                    self._follow_truth()
            except (SimSparkError, MonitorError) as e:
                raise SimulationError(str(e)) from None
            cmd = getattr(getattr(self.device, "servos", None), "last", None)
            # the servos' last velocities (rad/s) are kept by perceptor name
            self._row = self._est.add(self.frame, self.time, targets=self.targets, cmd=cmd, torso=self._torso())
            self._watch_estimate()
            if self._recorder is not None:
                buf = self._recorder._reserve(1)
                buf[0] = self._row
                self._recorder._commit(1)
            done += 1
            if stop_on_fall and self.fallen:
                break
        return done

    def _follow_truth(self) -> None:
        mon, tp = self.monitor, self.truth
        assert mon is not None and tp is not None
        mon.poll()
        self._feed_truth(raise_on_move=True)
        now = self._truth_for(self.frame)
        if now is not None:
            self._truth_now = now

    def _watch_estimate(self) -> None:
        """The estimate's own fall, with the recorder's rule (the recorder's fall uses the truth when
        there is one): from the first foot contact on, torso below fall_height or tilted over fall_tilt_deg."""
        p = self.frame.pose
        if p is None or self._est_fall is not None:
            return
        self._est_grounded = getattr(self, "_est_grounded", False) or p.stance is not None
        if self._est_grounded and (p.position[2] < self.options.fall_height
                                   or math.degrees(p.tilt) > self.options.fall_tilt_deg):
            self._est_fall = self.time

    def sensors(self) -> ServerSensors:
        base = super().sensors()
        lay = self._est.layout if self._est is not None else None
        if self._row is None or lay is None:
            raise SimulationError("sensors() before reset()")

        def get(name: str) -> np.ndarray:
            off, shape = lay[name]
            return self._row[off:off + math.prod(shape)].reshape(shape).copy()
        return ServerSensors(**{k: getattr(base, k) for k in DeviceSensors.__dataclass_fields__},
                             torso_pos=get("torso_pos"), torso_quat=get("torso_quat"), fallen=self.fallen)

    @property
    def fallen(self) -> bool:
        return self._est is not None and self._est.fall_time is not None

    @property
    def fall_time(self) -> Optional[float]:
        return None if self._est is None else self._est.fall_time

    @property
    def start(self) -> tuple[float, float, float]:
        """(x, y, heading_deg) of the torso after settling (truth, else estimated), as World.start."""
        return self._start

    def torso_pos(self) -> np.ndarray:
        return self.sensors().torso_pos

    def record(self, recorder: Any | None) -> None:
        """Attach a sim.record.Recorder; detaching (None) completes its rows: the bodies' poses are
        computed for all rows at once (EstimatedRecorder.fill_bodies)."""
        old = self._recorder
        if old is not None and old is not recorder and self._est is not None:
            blocks = list(getattr(old, "_blocks", []))
            for i, b in enumerate(blocks):
                used = old._used if i == len(blocks) - 1 else b.shape[0]
                self._est.fill_bodies(b[:used])
        if recorder is not None:
            recorder._attach(self)
        self._recorder = recorder

    def describe(self) -> dict[str, Any]:
        if self._est is None:
            raise SimulationError("describe() before reset()")
        m = self._est.meta()
        m["start"] = list(self._start)
        m["pose"] = self.pose_source
        return m

    def push(self, force: Sequence[float], seconds: float) -> None:
        raise SimulationError("push: the server offers no external force to an agent")

    # ------------------------------------------------------------------ figures
    def estimate_outcome(self) -> Optional[dict[str, Any]]:
        """The pose estimate's own figures over the run (its start frame at run time 0)."""
        p0, p = self._est0, (self.frame.pose if self.frame is not None else None)
        if p0 is None or p is None:
            return None
        h0 = p0.heading
        fx, fy = -math.sin(h0), math.cos(h0)            # forward at the start, in the estimate's x-right/y-fwd frame
        dx, dy = p.position[0] - p0.position[0], p.position[1] - p0.position[1]
        dh = (math.degrees(p.heading - h0) + 180.0) % 360.0 - 180.0
        return {"distance_m": fx * dx + fy * dy, "lateral_m": -fy * dx + fx * dy, "heading_change_deg": dh,
                "fell": self._est_fall is not None, "fall_time_s": self._est_fall}

    def summary(self) -> dict[str, Any]:
        """What the HIL adds to its summary for a run on the server."""
        d = self.device
        c = getattr(d, "client", None)
        st = getattr(c, "stats", None)
        out: dict[str, Any] = {"sim": "simspark", "pose": self.pose_source,
                               "server_time_at_start": round(self._t0, 6)}   # server time of run time 0
        if c is not None:
            out["server"] = c.where
        for k in ("mode", "probe_count", "time_gaps", "time_anomalies"):
            if hasattr(d, k):
                out[f"server_{k}"] = getattr(d, k)
        if st is not None:
            out.update({"server_messages": st.messages, "server_dropped": st.dropped,
                        "server_bad_messages": st.bad_messages, "server_unknown_predicates": st.unknown,
                        "server_last_error": st.last_error})
        out["server_cycles"] = int(getattr(self.frame, "cycle", 0) or 0) if self.frame is not None else 0
        out["placement"] = list(self.placement) if self.placement is not None else None
        est = self.estimate_outcome()
        out["estimate"] = est
        if self.monitor is not None:
            m = self.monitor
            out["monitor"] = {"server": m.where, "frames": m.frames, "full_frames": m.full_frames,
                              "bad_frames": m.bad_frames, "last_error": m.last_error}
            out["settle_tilt"] = self.settle_tilt
            if self.truth is not None:
                tr = self.truth.outcome()
                out["truth"] = tr
                if est is not None:
                    dd = est["distance_m"] - tr["distance_m"]
                    out["estimate_error"] = {
                        "distance_m": dd,
                        "distance_pct": 100.0 * dd / tr["distance_m"] if abs(tr["distance_m"]) > 0.05 else None,
                        "lateral_m": est["lateral_m"] - tr["lateral_m"],
                        "heading_deg": (est["heading_change_deg"] - tr["heading_change_deg"] + 180) % 360 - 180}
        return out

    def close(self) -> None:
        mon = self.monitor
        if mon is not None:
            try:
                if self.truth is not None and self._frame is not None:
                    self._follow_truth_quietly()
                mon.send(mon.play_mode_expr("BeforeKickOff"), mon.time_expr(0.0))
            except (MonitorError, SimulationError, OSError):
                pass
            finally:
                mon.close()
        try:
            super().close()
        except SimSparkError:
            pass

    def _feed_truth(self, raise_on_move: bool) -> None:
        """Monitor samples up to the current perception's game time into the truth path (the monitor
        runs up to a cycle ahead: those wait for the next step)."""
        mon, tp = self.monitor, self.truth
        assert mon is not None and tp is not None
        hist = mon.history
        gt = getattr(self.frame, "game_time", None)
        while self._seen < len(hist):
            s = hist[self._seen]
            if gt is not None and s.game_time is not None and s.game_time > gt + 1e-3:
                break
            self._seen += 1
            move = tp.add(s, self._run_time(s))
            if move is not None:
                if raise_on_move:
                    raise SimulationError(f"server: {move.describe()}; not counted as distance")
                break

    def _follow_truth_quietly(self) -> None:
        """The last frames before closing (the server waits for us: the stream is complete after a drain)."""
        assert self.monitor is not None
        self.monitor.drain(quiet=0.03, timeout=0.3)
        self._feed_truth(raise_on_move=False)
