"""One interface, two simulators: the same targets on our ODE simulator (OdeDevice) and through the
bridge into the (fake) server (SimSparkDevice) give the same joint motion; and the pose estimate,
which is all the server offers, measured against our simulator's ground truth."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.options import WorldOptions
from sim.simspark.device import NaoDevice, SimSparkDevice
from sim.simspark.ode_device import OdeDevice
from sim.simspark.pose_check import check, plot
from sim.world import World
from tests.simspark.bounded import run_bounded

QUANTUM = math.radians(0.01)     # the server prints angles with 2 decimals (deg)
# joints about all three axis directions, both sides, head, arm and leg
MOVES = {"rlj3": (0.3, 0.4, 1.0), "llj2": (0.2, 0.2, 0.7), "hj1": (0.0, 0.8, 0.5), "raj1": (-0.5, 0.6, 1.3),
         "llj4": (-0.6, 0.4, 0.9)}


def _targets(t: float) -> dict[str, float]:
    return {j: off + amp * math.sin(2 * math.pi * f * t) for j, (off, amp, f) in MOVES.items()}


def _play(dev: NaoDevice, n: int) -> np.ndarray:
    dev.start()
    out = []
    for k in range(n):
        dev.set_targets(_targets(k * 0.02))
        f = dev.step()
        out.append([f.positions[j] for j in MOVES])
    dev.close()
    return np.array(out)


@pytest.mark.parametrize("loop, lag", [("server", 0), ("in-step", 1)])
def test_same_targets_same_motion_on_both_simulators(fake_server, loop: str, lag: int) -> None:  # noqa: ANN001
    # our robot on a stand 1 m up, so that no foot touches the ground (the fake server has no ground)
    ours = _play(OdeDevice(World(WorldOptions(agent_loop=loop, fixed_torso=True)), settle_s=0.0, z=1.0), 150)
    fs = fake_server(mode="sync")
    server, err = run_bounded(lambda: _play(SimSparkDevice(port=fs.port, mode="sync", settle_cycles=5), 150), 60)
    assert err is None, err
    # our server loop has the server's command latency; the in-step servo is one cycle quicker.
    # Otherwise the motion is the same to within 0.1 deg (measured: 0.01-0.05 deg, i.e. 1-5 print
    # quanta; our hinges are real ODE motors carrying the limbs, the fake's are ideal)
    diff = np.abs(ours[:len(ours) - lag] - server[lag:])
    assert diff.max() < math.radians(0.1), dict(zip(MOVES, diff.max(axis=0)))
    assert np.median(diff) <= QUANTUM
    # and it is real motion in the commanded direction, not two idle robots agreeing
    for i, j in enumerate(MOVES):
        off, amp, _ = MOVES[j]
        assert ours[:, i].max() - ours[:, i].min() > amp
    fs.stop()
    assert fs.errors == []


@pytest.mark.slow
def test_pose_estimate_against_ground_truth_on_a_walk(tmp_path) -> None:  # noqa: ANN001
    """The example gait (sim/examples/example_walk6.csv: fast short steps with flight phases) for 6 s
    on our simulator; the estimator sees only what the server would send, rounded as it prints.
    In-step: the figures of the README's table. With the server loop's timing (its accelerometer
    value one cycle older than the angles) the same walk estimates -6.1 %, which these bounds do
    not hold (sim/simspark/README.md, "Pose estimate")."""
    res = check(seconds=6.0, heading_deg=30.0, agent_loop="in-step")
    print(f"pose vs truth: {res.summary()}")
    assert not res.fallen and res.walked > 2.0               # it walked (about 0.43 m/s)
    # measured: -2.6 %, 0.07 m, 32 mm, 0.01 deg, 0.05 deg (README); the bounds leave room for physics changes
    assert abs(res.est_walked / res.walked - 1) < 0.06       # distance within 6 %
    assert np.linalg.norm(res.est[-1, :2] - res.truth[-1, :2]) < 0.06 * res.walked
    assert np.abs(res.est[:, 2] - res.truth[:, 2]).max() < 0.05   # height within 5 cm (worst at touch-down)
    assert math.degrees(np.abs(res.heading_err).max()) < 0.5      # heading (gyro only) within 0.5 deg in 6 s
    assert math.degrees(np.abs(res.tilt_err).max()) < 0.5         # tilt within 0.5 deg while walking
    png = tmp_path / "pose.png"
    plot(res, png)
    assert png.read_bytes()[:4] == b"\x89PNG"
