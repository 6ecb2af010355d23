"""One joint trajectory through the device into the fake server: the effector commands it sends.

Independent expectation: the P law written out here from the server-side record (the angle the fake
printed in the message being answered, the previous command the fake received), not the client's
own bookkeeping; and the closed-loop response of our simulator's servo (q' = q + kp dt (r - q)),
which the bridge must reproduce one cycle later.
"""
from __future__ import annotations

import math

import pytest

from sim.options import WorldOptions
from sim.simspark.device import SimSparkDevice
from tests.simspark.bounded import run_bounded

KP = WorldOptions().servo_kp     # our simulator's servo gain (1/s)
DT = 0.02
VMAX = 6.1395                    # rad/s, the server's clamp (reference README)
LO, HI = math.radians(-25), math.radians(100)   # rlj3 limits
MARGIN = math.radians(0.5)
EFFECTORS = {"he1", "he2", *(f"{s}ae{i}" for s in "rl" for i in range(1, 5)),
             *(f"{s}le{i}" for s in "rl" for i in range(1, 7))}


def _play(dev: SimSparkDevice, target, seconds: float):  # noqa: ANN001, ANN202
    f = dev.start()
    first_msg_time = f.time
    while f.time < first_msg_time + seconds:
        dev.set_targets({"rlj3": target(f.time)})
        f = dev.step()
    return first_msg_time


def _expected(q: float, target: float, v_prev: float) -> float:
    r = min(max(target, LO + MARGIN), HI - MARGIN)
    v = KP * (r - (q + DT * v_prev))
    return min(max(v, -VMAX), VMAX)


@pytest.mark.parametrize("amp, freq", [(0.4, 1.0), (0.6, 2.5)])
def test_sinusoid_on_rlj3_in_sync_mode(fake_server, amp: float, freq: float) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync")
    dev = SimSparkDevice(port=fs.port, timeout=2.0, settle_cycles=10)
    t_start: list[float] = []

    def target(t: float) -> float:
        if not t_start:
            t_start.append(t)
        return 0.3 + amp * math.sin(2 * math.pi * freq * (t - t_start[0]))

    _, err = run_bounded(lambda: _play(dev, target, 3.0), 60)
    dev.close()
    fs.stop()
    assert err is None, err
    assert dev.mode == "sync" and fs.errors == []
    t0 = t_start[0]
    cmds = [fr for fr in fs.frames if fr.effectors() and fs.sent[fr.after_msg].time >= t0 - 1e-9]
    assert len(cmds) >= 140
    # every answer: all 22 effector names (he1.., rle1..; never perceptor names), then (syn)
    for fr in cmds:
        assert set(fr.effectors()) == EFFECTORS and fr.has_syn and fr.commands[-1][0] == "syn"
    # the P law on the server-side record; units rad/s (an error of 0.1 rad asks 2.5, not 143)
    prev = next(fr for fr in reversed(fs.frames) if fr.effectors() and fr is not cmds[0] and fs.frames.index(fr) < fs.frames.index(cmds[0]))
    v_prev = prev.effectors()["rle3"]
    n_clamped = 0
    for fr in cmds:
        msg = fs.sent[fr.after_msg]
        q = math.radians(msg.angles_deg["rlj3"])
        v = fr.effectors()["rle3"]
        assert v == pytest.approx(_expected(q, target(msg.time), v_prev), abs=2e-6), f"t={msg.time}"
        assert abs(v) <= VMAX
        n_clamped += abs(v) == VMAX
        # sign: the command points from the predicted angle toward the target
        r = target(msg.time)
        if abs(r - (q + DT * v_prev)) > 1e-3:
            assert math.copysign(1, v) == math.copysign(1, r - (q + DT * v_prev))
        v_prev = v
        # the other joints are held at their target 0: velocities are ~0
        assert all(abs(x) < 0.01 for k, x in fr.effectors().items() if k != "rle3")
    assert n_clamped >= 1          # the initial 0.3 rad step saturates the motor in both cases
    if amp * 2 * math.pi * freq > VMAX:
        assert n_clamped >= 20     # the fast sinusoid saturates on every stroke

    # closed loop: the fake's angles follow our simulator's servo response, one cycle later:
    # y[k+2] = y[k+1] + kp dt (r[k] - y[k+1]) while not saturated; y[k+2] - y[k+1] = +-vmax dt when saturated
    sent = [s for s in fs.sent if s.time >= t0 - 1e-9]
    y = [math.radians(s.angles_deg["rlj3"]) for s in sent]
    worst = 0.0
    for k in range(len(sent) - 2):
        r = target(sent[k].time)
        v = KP * (r - y[k + 1])
        pred = y[k + 1] + DT * min(max(v, -VMAX), VMAX)
        worst = max(worst, abs(y[k + 2] - pred))
    assert worst < 4 * math.radians(0.01)   # a few print quanta (0.01 deg) of the perceived angle


def test_sinusoid_on_rlj3_in_real_time_mode(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="realtime", period=DT)
    dev = SimSparkDevice(port=fs.port, timeout=2.0, settle_cycles=10)
    t_start: list[float] = []

    def target(t: float) -> float:
        if not t_start:
            t_start.append(t)
        return 0.3 + 0.4 * math.sin(2 * math.pi * (t - t_start[0]))

    _, err = run_bounded(lambda: _play(dev, target, 2.0), 60)
    dev.close()
    fs.stop()
    assert err is None, err
    assert dev.mode == "realtime" and fs.errors == []
    t0 = t_start[0]
    cmds = [fr for fr in fs.frames if fr.effectors() and fs.sent[fr.after_msg].time >= t0 + 0.1]
    assert len(cmds) >= 40          # ~95 at 50 Hz; fewer when this machine is loaded (real time drops)
    frames = [fr for fr in fs.frames if fr.effectors()]
    matched = 0
    for fr in cmds:
        i = frames.index(fr)
        v_prev = frames[i - 1].effectors()["rle3"]
        v = fr.effectors()["rle3"]
        assert set(fr.effectors()) == EFFECTORS
        # the server does not know which message an answer belongs to: the newest sent, or an older one
        # when this (loaded) machine made the device late; never one older than the message the
        # previous answer could have belonged to (the device answers the newest message it has read)
        oldest = max(0, frames[i - 1].after_msg - 2)
        ok = []
        for m in range(fr.after_msg, oldest - 1, -1):
            msg = fs.sent[m]
            ok.append(abs(v - _expected(math.radians(msg.angles_deg["rlj3"]), target(msg.time), v_prev)) < 2e-6)
        assert any(ok), f"command {v} matches no message from {oldest} to {fr.after_msg}"
        matched += ok[0]
    assert matched >= 0.2 * len(cmds)    # the device answers promptly: often the newest message (load-tolerant)
