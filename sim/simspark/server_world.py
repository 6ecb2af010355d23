"""The server's NAO with the part of `sim.world.World`'s API that the HIL uses, so that
`python -m hil run --sim simspark` runs every scenario through the same code as our simulator.

    w = SimSparkWorld(SimSparkDevice(host, port))    # nothing connects yet
    w.reset(heading_deg=0, settle_s=1, targets=posture)   # connect, scene, init, beam, settle
    w.record(recorder)                               # rows from the pose estimate (estimated_record)
    w.set_targets(array); w.step(1); w.sensors()     # the drives' Plant (sim.bus.device_plant)
    sim.rollout.outcome(w)                           # distance etc., from the estimate
    w.close()

What differs from World, by necessity:
- `reset()` works once: the server cannot rebuild an agent. It starts the device (TCP connect, scene,
  init, beam at `field_xy` + (x, y) with the heading, settling at 0), then holds `targets` for
  `settle_s` of server time; the clock restarts at 0 afterwards, as World's does.
- `sensors()` has the bus fields from the perceptions (effort 0: the server reports no torque) and
  torso_pos / torso_quat / fallen from the *pose estimate* (pose.py), placed at the nominal beam;
  `pose_source` is "estimated". The estimate's accuracy, measured against our simulator's ground
  truth, is in README.md ("Pose estimate").
- failures of the connection (`SimSparkError`: the server stops answering, closes the connection,
  sends garbage 3 times in a row) surface as `sim.world.SimulationError`, the error the HIL already
  reports as one line and ends the run on.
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

__all__ = ["SimSparkWorld", "ServerSensors"]


@dataclass
class ServerSensors(DeviceSensors):
    torso_pos: np.ndarray = None        # type: ignore[assignment]  # estimated, world frame, m
    torso_quat: np.ndarray = None       # type: ignore[assignment]  # estimated, (w, x, y, z)
    fallen: bool = False                # estimated (latched)

    @property
    def heading_deg(self) -> float:
        return heading_of(self.torso_quat)


class SimSparkWorld(DevicePlant):
    pose_source = "estimated"

    def __init__(self, device: Any, *, field_xy: tuple[float, float] = (-2.0, 0.0),
                 model: Model | None = None, options: Optional[WorldOptions] = None) -> None:
        self.model = model or load_model(DEFAULT_MODEL)
        super().__init__(device, self.model.joint_names)
        self.options = options or WorldOptions()
        if abs(self.options.dt - 0.02) > 1e-12:
            raise ValueError(f"SimSparkWorld: the server's cycle is 0.02 s; options.dt is {self.options.dt}")
        self.field_xy = field_xy
        self.body_names = tuple(b.name for b in self.model.bodies)
        self._est: Optional[EstimatedRecorder] = None
        self._recorder: Any = None
        self._reset_done = False
        self._start: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._row: Optional[np.ndarray] = None

    # ------------------------------------------------------------------ World-like start
    def reset(self, x: float = 0.0, y: float = 0.0, heading_deg: float = 0.0, z: float = 0.4, settle_s: float = 0.0,
              targets: Mapping[str, float] | Sequence[float] | np.ndarray | None = None) -> ServerSensors:
        for name, v in (("x", x), ("y", y), ("heading_deg", heading_deg), ("settle_s", settle_s)):
            if not math.isfinite(v):
                raise ValueError(f"reset: {name} must be finite, got {v!r}")
        if self._reset_done:
            raise SimulationError("the server's NAO cannot be reset: connect a new SimSparkWorld")
        self._reset_done = True
        beam = (self.field_xy[0] + x, self.field_xy[1] + y, heading_deg)
        if hasattr(self.device, "beam"):
            self.device.beam = beam
        posture: dict[str, float] | None = None
        if targets is not None:
            if isinstance(targets, Mapping):
                posture = {str(k): float(v) for k, v in targets.items()}
            else:
                arr = np.asarray(targets, dtype=float)
                if arr.shape != (self.n_joints,):
                    raise ValueError(f"reset: expected {self.n_joints} targets, got shape {arr.shape}")
                posture = dict(zip(self.joint_names, (float(v) for v in arr)))
        self._est = EstimatedRecorder(beam, model=self.model, options=self.options)
        try:
            self.open(posture, settle_s)
        except SimSparkError as e:
            self.close()
            raise SimulationError(str(e)) from None
        except BaseException:
            self.close()
            raise
        self._row = self._est.add(self.frame, 0.0, targets=self.targets)
        s = self.sensors()
        self._start = (float(s.torso_pos[0]), float(s.torso_pos[1]), s.heading_deg)
        self._est.rows.clear()      # the start row is a reference; the recording holds the steps
        return s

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
            except SimSparkError as e:
                raise SimulationError(str(e)) from None
            cmd = getattr(getattr(self.device, "servos", None), "last", None)
            # the servos' last velocities (rad/s) are kept by perceptor name
            self._row = self._est.add(self.frame, self.time, targets=self.targets, cmd=cmd)
            if self._recorder is not None:
                buf = self._recorder._reserve(1)
                buf[0] = self._row
                self._recorder._commit(1)
            done += 1
            if stop_on_fall and self.fallen:
                break
        return done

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
        """(x, y, heading_deg) of the estimated torso after settling, as World.start."""
        return self._start

    def torso_pos(self) -> np.ndarray:
        return self.sensors().torso_pos

    def record(self, recorder: Any | None) -> None:
        if recorder is not None:
            recorder._attach(self)
        self._recorder = recorder

    def describe(self) -> dict[str, Any]:
        if self._est is None:
            raise SimulationError("describe() before reset()")
        m = self._est.meta()
        m["start"] = list(self._start)
        return m

    def push(self, force: Sequence[float], seconds: float) -> None:
        raise SimulationError("push: the server offers no external force to an agent")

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
        return out

    def close(self) -> None:
        try:
            super().close()
        except SimSparkError:
            pass
