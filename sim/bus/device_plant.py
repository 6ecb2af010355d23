"""A NaoDevice as the drives' plant: the same bus nodes and drivers for our ODE simulator and for
the official server (rcssserver3d) behind `sim.simspark.device.SimSparkDevice`.

The drivers (`lockstep.LockstepDriver`, `slaved.SlavedDriver`) talk to a `Plant`: targets as an
array in the bus's joint order in, one tick per `step(1)`, `sensors()` with arrays out. `World`
is such a plant directly; a `NaoDevice` (`start()`, `set_targets({name: rad})`, `step()` -> a
`SensorFrame` with dicts by joint name, `close()`) becomes one through `DevicePlant`. Each step is
one device cycle (20 ms of the device's simulated time): for the server that is one answer (the
joint velocity commands of the P servos) and one perception.

What the server cannot provide:
- **effort**: the server reports no joint torque; the TPDO's effort is 0 (documented in the
  TPDO table of sim/simspark/README.md).
- **ground truth**: `SensorFrame.pose` (the estimate) is what the run records instead.
- **the number of contact points**: the foot sensor reports a force; `foot_contacts` is 1 while the
  device says the foot has contact (FRP normal force above its threshold), else 0.

Time: `time` is the device's simulated time since the run started (`open()` ends with the
settling, as `World.reset(settle_s=...)` restarts its clock), so the bus log and the teacher see
0, 0.02, ... as with our simulator. A server that skipped cycles (real-time mode, a slow tick)
shows it as a jump of `time`; the device counts those (`time_gaps`, `dropped`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional, Protocol as TypingProtocol, Sequence

import numpy as np

from sim.base.robot import SIMSPARK_CYCLE_S

FEET = ("rf", "lf")        # the bus's foot order: row 0 right (node 24), row 1 left (node 25)


class DeviceFrame(TypingProtocol):
    """The fields of sim.simspark.device.SensorFrame that the plant reads."""
    time: float
    positions: dict[str, float]
    velocities: dict[str, float]
    gyro: tuple[float, float, float]
    acc: tuple[float, float, float]
    foot_force: dict[str, tuple[float, float, float]]
    foot_point: dict[str, Optional[tuple[float, float, float]]]
    contact: dict[str, bool]


class Device(TypingProtocol):
    """sim.simspark.device.NaoDevice (SimSparkDevice, OdeDevice)."""
    joint_names: tuple[str, ...]

    def start(self) -> DeviceFrame: ...
    def set_targets(self, targets: Mapping[str, float]) -> None: ...
    def step(self) -> DeviceFrame: ...
    def close(self) -> None: ...


@dataclass
class DeviceSensors:
    """sim.bus.nodes.SensorFrame filled from one device frame (arrays in the bus's joint order)."""
    time: float
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    gyro: np.ndarray
    acc: np.ndarray
    foot_force: np.ndarray      # (2, 3) right, left; N, foot frame; zero without contact
    foot_cop: np.ndarray        # (2, 3) right, left; m, foot frame, relative to the foot centre
    foot_contacts: np.ndarray   # (2,) 1 with contact, 0 without
    frame: Any = None           # the device's own frame (pose estimate, truth, ...)


class DevicePlant:
    def __init__(self, device: Device, joint_names: Sequence[str], *,
                 on_frame: Optional[Callable[[Any, float], None]] = None) -> None:
        names = tuple(joint_names)
        if tuple(device.joint_names) != names:
            raise ValueError("DevicePlant: the device's joints differ from the bus's joint order: "
                             f"{' '.join(device.joint_names)} vs {' '.join(names)}")
        self.device = device
        self.joint_names = names
        self.n_joints = len(names)
        self.on_frame = on_frame       # called with (device frame, run time) after every step
        self._frame: Optional[DeviceFrame] = None
        self._t0 = 0.0
        self._c0 = 0
        self.cycle_s = SIMSPARK_CYCLE_S  # s per device cycle (frames that carry a cycle count)
        self._targets = np.zeros(self.n_joints)
        self.steps = 0

    # ------------------------------------------------------------------ start / stop
    def open(self, posture: Optional[Mapping[str, float]] = None, settle_s: float = 0.0) -> DeviceSensors:
        """Starts the device, then holds `posture` (default: all 0) for `settle_s` seconds of device
        time; the run's clock starts after that."""
        if not (math.isfinite(settle_s) and settle_s >= 0):
            raise ValueError(f"DevicePlant.open: settle_s must be finite and >= 0, got {settle_s!r}")
        self._frame = self.device.start()
        if posture:
            self.set_targets(self._array(posture))
        t_end = self._frame.time + settle_s - 1e-9
        while self._frame.time < t_end:
            self._frame = self.device.step()
        self._t0 = self._frame.time
        self._c0 = getattr(self._frame, "cycle", None) or 0
        self.steps = 0
        return DevicePlant.sensors(self)

    def close(self) -> None:
        self.device.close()

    # ------------------------------------------------------------------ Plant
    def _array(self, targets: Mapping[str, float]) -> np.ndarray:
        arr = self._targets.copy()
        for name, v in targets.items():
            arr[self.joint_names.index(name)] = float(v)
        return arr

    def set_targets(self, targets: np.ndarray | Sequence[float]) -> None:
        arr = np.asarray(targets, dtype=np.float64)
        if arr.shape != (self.n_joints,):
            raise ValueError(f"DevicePlant.set_targets: expected {self.n_joints} values, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("DevicePlant.set_targets: targets must be finite")
        self._targets[:] = arr
        self.device.set_targets(dict(zip(self.joint_names, (float(v) for v in arr))))

    def step(self, n: int = 1) -> int:
        if self._frame is None:
            raise RuntimeError("DevicePlant: step() before open()")
        for _ in range(n):
            self._frame = self.device.step()
            self.steps += 1
            if self.on_frame is not None:
                self.on_frame(self._frame, self.time)
        return n

    @property
    def time(self) -> float:
        f = self._frame
        if f is None:
            return 0.0
        if getattr(f, "cycle", None) is not None:   # a cycle count (the server's clock drifts: float32)
            return round((f.cycle - self._c0) * self.cycle_s, 9)
        return round(float(f.time) - self._t0, 9)

    @property
    def frame(self) -> Any:
        """The device's latest frame (with its pose estimate, or truth from our simulator)."""
        return self._frame

    @property
    def targets(self) -> np.ndarray:
        return self._targets.copy()

    def sensors(self) -> DeviceSensors:
        f = self._frame
        if f is None:
            raise RuntimeError("DevicePlant: sensors() before open()")
        names = self.joint_names
        force = np.zeros((2, 3))
        cop = np.zeros((2, 3))
        contacts = np.zeros(2, dtype=int)
        for i, foot in enumerate(FEET):
            if f.contact.get(foot):
                force[i] = f.foot_force[foot]
                p = f.foot_point.get(foot)
                if p is not None:
                    cop[i] = p
                contacts[i] = 1
        return DeviceSensors(time=self.time, q=np.array([f.positions[n] for n in names]),
                             dq=np.array([f.velocities[n] for n in names]), effort=np.zeros(len(names)),
                             gyro=np.asarray(f.gyro, dtype=float), acc=np.asarray(f.acc, dtype=float),
                             foot_force=force, foot_cop=cop, foot_contacts=contacts, frame=f)
