"""Our simulator's server loop (WorldOptions(agent_loop="server")) against the bridge: the same
walking trajectory through World and through SimSparkDevice into the ODE stand-in server
(ode_server.py: our physics behind the server's protocol and cycle order) sends the same effector
commands, message by message, and leaves the robot in the same place.

Independent of the loop's own bookkeeping: the bridge's commands are read back from the text the
stand-in server received (its regex reader), and they were computed from the text it printed."""
from __future__ import annotations

import numpy as np

from sim.simspark.device import SimSparkDevice
from sim.world import World
from teachers.teacher_file import read_teacher
from teachers.walk_eval import teacher_targets
from tests.simspark.bounded import run_bounded
from tests.simspark.ode_server import OdeServer

SETTLE = 10          # the device's settling cycles (targets 0)
STEPS = 150          # 3 s of walking
BEAM = (-2.0, 0.0, 0.0)


def _trajectory(names: tuple[str, ...]) -> np.ndarray:
    from sim.base.paths import REPO_ROOT
    tch = read_teacher(REPO_ROOT / "teachers" / "walk6.csv")
    t = (np.arange(STEPS) + 1) * 0.02
    blend = np.clip(t / 0.5, 0.0, 1.0)[:, None]       # from standing into the gait
    q = blend * teacher_targets(tch, names)(t, 0.0)
    q[:, names.index("hj1")] = 3.0                     # beyond its stop: the servo's target clamp acts
    return q


def test_server_loop_sends_the_bridges_commands_message_by_message() -> None:
    w = World()
    assert w.options.agent_loop == "server"
    names = w.joint_names
    traj = _trajectory(names)
    w.reset(x=BEAM[0], y=BEAM[1], heading_deg=BEAM[2])
    ours, seen = [], []
    for k in range(SETTLE + STEPS):
        w.set_targets(np.zeros(len(names)) if k < SETTLE else traj[k - SETTLE])
        w.step(1)
        ours.append(w.answer)
        seen.append(w.sensors().q)
    ours_end = w.sensors().torso_pos

    fs = OdeServer(mode="sync", grace=30.0).start()    # a slow machine must not break the lockstep
    try:
        dev = SimSparkDevice(port=fs.port, mode="sync", settle_cycles=SETTLE, beam=BEAM)

        def play() -> None:
            dev.start()
            for row in traj:
                dev.set_targets(dict(zip(names, (float(v) for v in row))))
                dev.step()
            dev.close()
        _, err = run_bounded(play, 300)
        assert err is None, err
        fs.finished.wait(10)
    finally:
        fs.stop()
    assert fs.errors == []
    effectors = [w.model.joints[i].effector for i in range(len(names))]
    sent = [fr.effectors() for fr in fs.frames if fr.effectors()]
    # the first answer is the one sent with the beam, to the perception before it
    sent = sent[1:]
    assert len(sent) == len(ours) == SETTLE + STEPS
    for k, (theirs, mine) in enumerate(zip(sent, ours)):
        assert [theirs[e] for e in effectors] == [float(v) for v in mine], f"message {k}"
    moving = np.array([[m[e] for e in effectors] for m in sent[SETTLE:]])
    assert np.abs(moving).max() == 6.1395 and np.ptp(moving, axis=0).max() > 10   # real walking commands
    # the same perceptions: message k + 3 is ours after step k + 1 (message 2 is the last one
    # before the beam, message 3 the first after it), and the same physics: the torso where ours
    # is, bit for bit, at every one of them
    assert len(fs.sent) >= SETTLE + STEPS + 3
    for k, q in enumerate(seen):
        msg = fs.sent[k + 3]
        assert [msg.angles_deg[n] for n in names] == [round(float(np.degrees(v)), 2) for v in q], f"step {k + 1}"
    end = fs.truth_at[round(fs.sent[SETTLE + STEPS + 2].time, 2)][0]
    assert np.linalg.norm(end[:2] - np.array(BEAM[:2])) > 0.5
    assert list(end) == list(ours_end)
