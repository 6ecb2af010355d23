"""The HIL against the (fake) official server: the real firmware (cpgwalk-fw --lockstep over the
host-local UDP bus) drives the fake rcssserver3d's NAO through the bus nodes and the bridge.

Independent expectations: the bus log read back with cantools (the firmware's targets, the drives'
states), the fake server's own record (the effector commands it received, read by its regex
reader, and the angles it printed), its joint table (typed separately from sim/simspark/joints.py)
and our simulator's servo gain; the P law with latency prediction written out here.
"""
from __future__ import annotations

import itertools
import math
import os
import threading
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from hil.firmware import FW_BIN
from hil.run import RunConfig, RunResult, run_hil
from sim.base.paths import DBC_PATH, REPO_ROOT
from sim.options import WorldOptions
from sim.record import load_recording
from sim.world import SimulationError
from tests.simspark.fake_server import VMAX, FakeServer

pytestmark = pytest.mark.skipif(not FW_BIN.exists(), reason=f"{FW_BIN} not built (make -C firmware)")

WALK = REPO_ROOT / "sim" / "examples" / "example_walk6.csv"
KP = WorldOptions().servo_kp
DT = 0.02
MARGIN = math.radians(0.5)
_ports = itertools.count(44000 + (os.getpid() % 700) * 4)
# the bus's node order = the server's perceptor order (firmware/proto/README.md, "Nodes")
NODE_JOINTS = ["hj1", "hj2", "raj1", "raj2", "raj3", "raj4", "laj1", "laj2", "laj3", "laj4",
               "rlj1", "rlj2", "rlj3", "rlj4", "rlj5", "rlj6", "llj1", "llj2", "llj3", "llj4", "llj5", "llj6"]


def _run(tmp_path: Path, fs: FakeServer, name: str, limit: float = 90.0, **kw) -> RunResult:
    """run_hil in a thread with a hang guard (not a timing assertion)."""
    kw.setdefault("retry_s", 2.0)
    kw.setdefault("peer_timeout_s", 5.0)
    cfg = RunConfig(bus="udp", port=next(_ports), out=tmp_path / name, progress=False, sim="simspark",
                    server_port=fs.port, **kw)
    box: dict = {}

    def go() -> None:
        try:
            box["r"] = run_hil(cfg)
        except BaseException as e:  # noqa: BLE001 - handed to the test
            box["e"] = e

    th = threading.Thread(target=go, daemon=True)
    th.start()
    th.join(limit)
    assert not th.is_alive(), "the HIL hung against the server"
    if "e" in box:
        raise box["e"]
    res: RunResult = box["r"]
    print("\n".join(res.lines))
    return res


def _expected(joint: str, q: float, target: float, v_prev: float, limits: dict) -> float:
    lo, hi = limits[joint]
    r = min(max(target, lo + MARGIN), hi - MARGIN)
    return min(max(KP * (r - (q + DT * v_prev)), -VMAX), VMAX)


def test_the_firmware_drives_the_servers_nao_through_the_bus(tmp_path: Path) -> None:
    # grace: the fake waits up to 10 s for the answer to its last message before the next cycle, so
    # each answer belongs to exactly one perception even on a loaded machine (a real server's cycle
    # would go on one message ahead; that case is checked in test_trajectory.py)
    fs = FakeServer(mode="sync", grace=10.0).start()
    try:
        res = _run(tmp_path, fs, "play", scenario="play", seconds=3.0, teacher=WALK)
    finally:
        fs.stop()
    s = res.summary
    assert res.ok, res.error
    assert fs.errors == []
    assert s["ticks"] == 150 and s["sim"] == "simspark" and s["server_mode"] == "sync"
    assert (s["lost"], s["duplicate"], s["late"], s["malformed"]) == (0, 0, 0, 0)
    assert s["server_dropped"] == 0 and s["server_time_gaps"] == 0
    fw = s["firmware_summary"]
    assert fw["ticks"] == 150 and fw["lost"] == 0 and fw["watchdog_trips"] == 0

    db = cantools.database.load_file(str(DBC_PATH))
    log = list(can.CanutilsLogReader(str(tmp_path / "play" / "bus.log")))
    targets: dict[int, dict[str, float]] = {}     # SYNC counter -> the firmware's targets by joint
    states: dict[int, dict[str, float]] = {}      # SYNC echo -> the drives' positions by joint
    for m in log:
        if 0x201 <= m.arbitration_id <= 0x216:
            d = db.decode_message(m.arbitration_id, m.data)
            targets.setdefault(d["counter"], {})[NODE_JOINTS[m.arbitration_id - 0x201]] = d["target"]
        elif 0x181 <= m.arbitration_id <= 0x196:
            d = db.decode_message(m.arbitration_id, m.data)
            states.setdefault(d["counter"], {})[NODE_JOINTS[m.arbitration_id - 0x181]] = d["position"]
    assert sorted(targets) == list(range(1, 151)) and all(len(t) == 22 for t in targets.values())

    # the fake server's view: every answer of the run carries all 22 effectors (effector names, never
    # perceptor names), then (syn); the run's 150 ticks are the last 150 answers, one per tick
    effectors = {e for _, e, _, _ in fs.joints}
    answers = [fr for fr in fs.frames if fr.effectors()]
    run = answers[-150:]
    prev = answers[-151]
    for fr in run:
        assert set(fr.effectors()) == effectors and fr.commands[-1][0] == "syn"
    eff_of = {p: e for p, e, _, _ in fs.joints}
    n_clamped, n_moving = 0, 0
    for k, fr in enumerate(run, start=1):
        msg = fs.sent[fr.after_msg]               # sync: the answer belongs to the newest message sent
        cmd, cmd_prev = fr.effectors(), prev.effectors()
        for j in NODE_JOINTS:
            q = math.radians(msg.angles_deg[j])
            r = targets[k][j]
            v = cmd[eff_of[j]]
            exp = _expected(j, q, r, cmd_prev[eff_of[j]], fs.limits)
            # units rad/s: the P law in rad (a 0.1 rad error asks 2.5 rad/s, not 143); printed with 6 decimals
            assert v == pytest.approx(exp, abs=2e-6), (k, j, v, exp)
            assert abs(v) <= VMAX
            n_clamped += abs(v) == VMAX
            e = r - (q + DT * cmd_prev[eff_of[j]])
            if abs(e) > 1e-3 and abs(v) > 0:
                n_moving += 1
                assert math.copysign(1, v) == math.copysign(1, e), (k, j)   # sign: toward the target
        prev = fr
        # the perception that answer produced is what the drives report at this tick (1e-4 rad wire)
        nxt = fs.sent[fr.after_msg + 1]
        for j in NODE_JOINTS:
            assert states[k][j] == pytest.approx(math.radians(nxt.angles_deg[j]), abs=0.6e-4), (k, j)
    assert n_moving > 150          # the gait really moves the six pitch joints
    assert n_clamped >= 1          # its fast strokes hit the server's 6.1395 rad/s clamp

    # the summary and pictures say the pose is estimated; the recording is the renderer's format
    assert s["pose"] == "estimated"
    assert any("robot (estimated" in ln for ln in res.lines)
    rec = load_recording(tmp_path / "play" / "run.npz")
    assert rec.meta["pose"] == "estimated" and rec.field("time").shape == (150,)
    assert np.allclose(rec.field("q")[-1], [math.radians(fs.sent[run[-1].after_msg + 1].angles_deg[j])
                                            for j in NODE_JOINTS], atol=1e-9)
    for png in ("strip.png", "path.png", "status.png"):
        assert (tmp_path / "play" / png).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("how, words", [("stall", "no message from"), ("close", "closed the connection")])
def test_a_server_that_stops_mid_run_is_a_one_line_error(tmp_path: Path, how: str, words: str) -> None:
    # start-up takes ~78 messages (scene, init, beam, 25 settling, probe, 1 s in the start posture)
    fs = FakeServer(mode="sync", misbehave=how, misbehave_at=110).start()
    try:
        res = _run(tmp_path, fs, how, scenario="stand", seconds=6.0, server_timeout_s=1.0, pictures=False)
    finally:
        fs.stop()
    assert not res.ok and res.error and "\n" not in res.error, res.error
    assert res.error.startswith("simulation failed: simspark: ") and words in res.error
    assert 0 < res.summary["ticks"] < 300
    assert (tmp_path / how / "bus.log.failed").exists() and not (tmp_path / how / "bus.log").exists()
    assert res.firmware_pid is not None and not Path(f"/proc/{res.firmware_pid}").exists()  # ended and reaped


def test_no_server_is_a_one_line_error_before_anything_starts(tmp_path: Path) -> None:
    import socket
    with socket.socket() as s:        # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = RunConfig(bus="udp", port=next(_ports), out=tmp_path / "none", progress=False, sim="simspark",
                    server_port=port)
    with pytest.raises(SimulationError) as ei:
        run_hil(cfg)
    msg = str(ei.value)
    assert "\n" not in msg and f"cannot connect to 127.0.0.1:{port}" in msg
    assert not (tmp_path / "none" / "firmware.log").exists()     # the firmware was never started


def test_realtime_flag_is_refused_for_the_server(tmp_path: Path) -> None:
    cfg = RunConfig(bus="udp", port=next(_ports), out=tmp_path / "rt", progress=False, sim="simspark",
                    realtime=True)
    with pytest.raises(ValueError, match="--realtime cannot drive the server"):
        run_hil(cfg)


def test_the_firmware_walks_our_physics_through_the_server_protocol(tmp_path: Path) -> None:
    """The whole chain with real physics: firmware -> bus -> bridge -> server protocol -> our ODE
    robot (tests/simspark/ode_server.py). The HIL's distance comes from the pose estimate; the
    server's ground truth (which a real server does not give an agent) says how good it is."""
    from tests.simspark.ode_server import OdeServer
    fs = OdeServer(mode="sync").start()
    try:
        res = _run(tmp_path, fs, "walk", scenario="play", seconds=4.0, teacher=WALK, pictures=False)
    finally:
        fs.stop()
    s = res.summary
    assert res.ok, res.error
    assert fs.errors == [] and s["server_dropped"] == 0 and s["server_time_gaps"] == 0
    t0 = s["server_time_at_start"]
    p0, h0, _ = fs.truth_at[round(t0, 2)]
    p1, h1, fell = fs.truth_at[round(t0 + 4.0, 2)]
    c, sn = math.cos(math.radians(h0)), math.sin(math.radians(h0))
    d = p1 - p0
    fwd, lat = c * d[0] + sn * d[1], -sn * d[0] + c * d[1]
    dh = (h1 - h0 + 180.0) % 360.0 - 180.0
    print(f"truth: distance {fwd:+.3f} m, lateral {lat:+.3f} m, heading {dh:+.1f} deg; estimated: "
          f"{s['distance_m']:+.3f} m, {s['lateral_m']:+.3f} m, {s['heading_change_deg']:+.1f} deg")
    assert not fell and not s["fell"]
    assert fwd > 1.0                                  # it walks (the example gait: ~0.45 m/s)
    # measured: -1.7 % distance, 3 mm lateral, 0.0 deg heading (4 s); bounds leave room for physics changes
    assert abs(s["distance_m"] / fwd - 1) < 0.08
    assert abs(s["lateral_m"] - lat) < 0.1
    assert abs(s["heading_change_deg"] - dh) < 3.0


def _answered_by_content(fs: FakeServer, out: Path, ticks: int) -> tuple[list[bool], int, list[int]]:
    """Which message each tick's answer was computed from, read from its content: the P law applied
    to the newest message sent when it arrived (fs.sent[after_msg]) or to the one before, with that
    tick's targets from the bus log; one of the two, or the test fails. Returns (per tick: it
    answered the older one, the ticks whose two candidates differ, the run's unanswered messages)."""
    db = cantools.database.load_file(str(DBC_PATH))
    targets: dict[int, dict[str, float]] = {}
    for m in can.CanutilsLogReader(str(out / "bus.log")):
        if 0x201 <= m.arbitration_id <= 0x216:
            d = db.decode_message(m.arbitration_id, m.data)
            targets.setdefault(d["counter"], {})[NODE_JOINTS[m.arbitration_id - 0x201]] = d["target"]
    assert sorted(targets) == list(range(1, ticks + 1))
    eff_of = {p: e for p, e, _, _ in fs.joints}
    answers = [fr for fr in fs.frames if fr.effectors()]
    run, prev = answers[-ticks:], answers[-ticks - 1]
    older_answered, telling = [], 0
    for k, fr in enumerate(run, start=1):
        cmd, cmd_prev = fr.effectors(), prev.effectors()

        def law(msg: int) -> dict[str, float]:
            return {j: _expected(j, math.radians(fs.sent[msg].angles_deg[j]), targets[k][j], cmd_prev[eff_of[j]],
                                 fs.limits) for j in NODE_JOINTS}
        new, old = law(fr.after_msg), law(fr.after_msg - 1)
        fits_new = all(abs(cmd[eff_of[j]] - new[j]) <= 2e-6 for j in NODE_JOINTS)
        fits_old = all(abs(cmd[eff_of[j]] - old[j]) <= 2e-6 for j in NODE_JOINTS)
        assert fits_new or fits_old, (k, fr.after_msg, {j: (cmd[eff_of[j]], new[j], old[j]) for j in NODE_JOINTS})
        telling += any(abs(new[j] - old[j]) > 1e-3 for j in NODE_JOINTS)
        older_answered.append(not fits_new)
        prev = fr
    seen = {fr.after_msg for fr in run}
    unanswered = [i for i in range(answers[-ticks - 1].after_msg + 1, run[-1].after_msg) if i not in seen]
    return older_answered, telling, unanswered


@pytest.mark.parametrize("boot, stall_at", [("full", None), ("enable", None), ("none", None), ("full", 40)])
def test_after_the_boot_and_a_stall_every_answer_is_to_the_newest_message(tmp_path: Path, boot: str,
                                                                          stall_at: int | None) -> None:
    """The sync server runs one message ahead of an agent that stays away longer than it waits
    (grace: the CANopen boot between the settling and SYNC 1, or a stall): the bridge must answer
    the newest perception from then on (the two-cycle loop), not the one before it for ever. An
    answer that was on its way while the server gave up waiting (a stall of about `grace`) is late
    unavoidably; the next one must have caught up."""
    import time as _time

    def stall(k: int, _world: object) -> None:
        if k == stall_at:
            _time.sleep(1.0)       # five times the server's wait: it surely runs its message ahead
    fs = FakeServer(mode="sync", grace=0.2).start()
    try:
        res = _run(tmp_path, fs, boot, scenario="play", seconds=2.0, teacher=WALK, pictures=False,
                   canopen_boot=boot, before_tick=stall if stall_at else None)
    finally:
        fs.stop()
    s = res.summary
    assert res.ok, res.error
    assert fs.errors == [] and s["ticks"] == 100 and s["canopen_boot"] == boot
    assert (s["lost"], s["late"], s["server_dropped"], s["server_time_gaps"]) == (0, 0, 0, 0)
    older, telling, unanswered = _answered_by_content(fs, tmp_path / boot, 100)
    assert telling > 50            # the gait moves the joints: the two candidates differ
    late_runs = [k for k in range(1, 100) if older[k - 1] and older[k]]
    assert late_runs == [], f"ticks answering the older message twice in a row: {late_runs}"
    # a message passed over is one the bridge counted as superseded (nothing lost, nothing dropped)
    assert len(unanswered) <= s["server_superseded"]
    if stall_at:
        assert not older[stall_at - 1] and len(unanswered) >= 1 and s["server_cycles"] > s["ticks"]
