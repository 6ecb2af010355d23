"""The same bus nodes and lockstep driver over either device (sim.bus.device_plant.DevicePlant):
our ODE simulator (OdeDevice) and the bridge into the fake server (SimSparkDevice). A scripted
controller (tests/simbus/fakectrl.py, hand-written raw frames) sends targets; the expectations are the
device's own readings (our simulator's angles, or the angles the fake server printed) and the
controller's raw targets, not the plant's bookkeeping."""
from __future__ import annotations

import itertools
import math

import can
import numpy as np
import pytest

from sim.bus.buslog import BusLog
from sim.bus.device_plant import DevicePlant
from sim.bus.lockstep import LockstepDriver
from sim.bus.nodes import BusNodes
from sim.bus.protocol import Protocol
from sim.options import WorldOptions
from sim.simspark.device import SimSparkDevice
from sim.simspark.ode_device import OdeDevice
from sim.world import World
from tests.simbus.fakectrl import FakeController, target_of
from tests.simspark.bounded import run_bounded

_chan = itertools.count()
N_TICKS = 40


def _lockstep(device, tmp_path):  # noqa: ANN001, ANN202
    proto = Protocol()
    seen: list = []                # (device frame, run time) after each step, as the device reported it
    plant = DevicePlant(device, proto.joint_names, on_frame=lambda f, t: seen.append((f, t)))
    plant.open(settle_s=0.2)
    chan = f"cpgwalk-devplant-{next(_chan)}"
    bus = can.Bus(interface="virtual", channel=chan, receive_own_messages=False)
    fake = FakeController(chan)
    drv = LockstepDriver(bus, proto, plant, BusNodes(proto), log=BusLog(tmp_path / "bus.log"), retry_s=0.5,
                         peer_timeout_s=2.0, connect_timeout_s=3.0)
    fake.start()
    try:
        drv.connect()
        drv.run(N_TICKS)
        drv.flush()
    finally:
        fake.stop()
        bus.shutdown()
        plant.close()
    assert fake.error is None
    return drv, plant, fake, seen


def _ode() -> OdeDevice:
    return OdeDevice(World(WorldOptions(fixed_torso=True)), settle_s=0.0, z=1.0)   # on a stand


@pytest.mark.parametrize("which", ["ode", "simspark"])
def test_the_same_nodes_drive_either_device(which: str, tmp_path, fake_server) -> None:  # noqa: ANN001
    if which == "ode":
        dev = _ode()
    else:
        fs = fake_server(mode="sync")
        dev = SimSparkDevice(port=fs.port, mode="sync", settle_cycles=5)
    (drv, plant, fake, seen), err = run_bounded(lambda: _lockstep(dev, tmp_path), 60)
    assert err is None, err
    assert drv.stats.ticks == N_TICKS and len(seen) == N_TICKS
    assert (drv.stats.lost, drv.stats.duplicate, drv.stats.late) == (0, 0, 0)
    # run time restarts after the settling and advances one device cycle (20 ms) per tick
    assert [round(t, 6) for _, t in seen] == [round(0.02 * k, 6) for k in range(1, N_TICKS + 1)]
    # the controller's target for tick k is what the device was given for step k ...
    if which == "ode":
        assert all(f.truth is not None for f, _ in seen)     # our simulator's frames
        tgt = dev.world.sensors().target[12]
        assert tgt == pytest.approx(target_of(N_TICKS, 13) * 1e-4, abs=1e-12)
    else:
        assert dev.targets["rlj3"] == pytest.approx(target_of(N_TICKS, 13) * 1e-4, abs=1e-12)
        assert fs.errors == []
    # ... and the state the drive reports echoing k is the device's reading after step k (1e-4 rad wire)
    echoes = fake.states[13]
    assert [e for e, _ in echoes] == list(range(1, N_TICKS + 1))
    want = [round(f.positions["rlj3"] / 1e-4) for f, _ in seen]
    assert [p for _, p in echoes] == want
    # and it is motion, following the controller's sine (0.3 rad, 0.3 rad/tick), not a joint at rest
    q = np.array([f.positions["rlj3"] for f, _ in seen])
    assert q.max() > 0.15 and q.min() < -0.15


def test_device_plant_refuses_a_device_with_other_joints() -> None:
    class Other:
        joint_names = ("a", "b")
    with pytest.raises(ValueError, match="joints differ"):
        DevicePlant(Other(), Protocol().joint_names)


def test_device_plant_checks_targets() -> None:
    plant = DevicePlant(_ode(), Protocol().joint_names)
    plant.open()
    with pytest.raises(ValueError, match="expected 22 values"):
        plant.set_targets(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        plant.set_targets(np.full(22, math.nan))
