"""The fake server is checked against the recordings of the real one before it serves as an oracle."""
from __future__ import annotations

import re

import pytest

from sim.simspark.client import ServerTimeout, SimSparkClient
from sim.simspark.perception import decode_message
from tests.simspark.recordings import RECORDINGS, he1_trace, recorded_messages, sync_transcript


def _hj1_deg(p) -> float:  # noqa: ANN001
    return round(p.joints["hj1"] * 180 / 3.141592653589793, 2)


def _handshake(c: SimSparkClient, cycles: int = 8):  # noqa: ANN202
    c.scene(0)
    p = c.recv()
    c.init(1, "Probe")
    p = c.recv()
    c.send(c.beam_expr(-1, 0, 0), "(syn)")
    for _ in range(cycles):
        p = c.recv()
        c.send("(syn)")
    return c.recv()


def test_first_message_is_the_recorded_one(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync")
    with SimSparkClient(port=fs.port) as c:
        c.scene(0)
        assert c.recv_payload() == recorded_messages()["realtime:scene"]


def test_joint_model_reproduces_the_recorded_velocity_command(fake_server) -> None:  # noqa: ANN001
    """(he1 1.0) for 30 cycles, then (he1 0): the same printed angles as the live server.
    (Sync mode, so that a loaded test machine cannot drop cycles; the joint model is the same in both.)"""
    recorded = [q for _, q in he1_trace()]
    moving = [q for q in recorded if q > 0]
    fs = fake_server(mode="sync")
    with SimSparkClient(port=fs.port) as c:
        _handshake(c)
        seen = []
        for k in range(36):
            c.send("(he1 1.0)(syn)" if k < 30 else "(he1 0)(syn)")
            seen.append(_hj1_deg(c.recv()))
    start = seen.index(moving[0])
    # 1.15, 2.29, 3.44, ... 34.38: equal to within one print quantum (0.01 deg); the live ODE motor ran
    # a few 1e-5 rad/s slower than commanded, so e.g. 11 cycles printed 12.60 where 11 x 1.1459 = 12.605
    assert seen[start:start + len(moving)] == pytest.approx(moving, abs=0.0101)
    assert sum(a == b for a, b in zip(seen[start:], moving)) >= len(moving) - 3
    assert seen[start + len(moving):] == [seen[start + len(moving) - 1]] * len(seen[start + len(moving):])
    assert fs.errors == []


def test_velocity_clamp_matches_the_recording(fake_server) -> None:  # noqa: ANN001
    text = (recorded_messages() and RECORDINGS / "messages_realtime.txt").read_text()
    rec = [float(v) for v in re.search(r"\(he1 -100\) for 12 cycles, hj1: \[([^\]]*)\]", text).group(1).split(",")]
    rec_step = (rec[-1] - rec[0]) / (len(rec) - 1)               # -7.027 deg per cycle on the live server
    fs = fake_server(mode="sync")
    with SimSparkClient(port=fs.port) as c:
        _handshake(c)
        seen = []
        for _ in range(14):
            c.send("(he1 -100)(syn)")
            seen.append(_hj1_deg(c.recv()))
    steps = [b - a for a, b in zip(seen, seen[1:]) if abs(b - a) > 1]
    fake_step = sum(steps) / len(steps)
    # the fake is an ideal motor at exactly 6.1395 rad/s (7.035 deg/cycle); the live one reached 0.12 % less
    assert fake_step == pytest.approx(-6.1395 * 0.02 * 180 / 3.141592653589793, abs=0.011)
    assert fake_step == pytest.approx(rec_step, rel=2e-3)


def test_sync_mode_runs_one_message_ahead_then_blocks_as_recorded(fake_server) -> None:  # noqa: ANN001
    """messages_sync.txt: withholding (syn) after message T still gives T+0.02, then nothing; a command
    sent with the next (syn) shows in the second message after it (T + 0.04 after the answered one)."""
    tr = sync_transcript()
    rec_ahead = re.search(r"next recv results: \[([0-9.]+), 'timeout 1.0 s', 'timeout 1.0 s'\]", tr)
    withheld_after = float(re.search(r"after msg now=([0-9.]+), withholding", tr).group(1))
    assert float(rec_ahead.group(1)) == pytest.approx(withheld_after + 0.02)
    rec_angles = [float(a) for a in re.findall(r"\('recv', [0-9.]+, ([-0-9.]+)\)", tr)]   # 0.0, 1.15, 2.29 ...

    fs = fake_server(mode="sync", grace=0.05)
    with SimSparkClient(port=fs.port, timeout=1.0) as c:
        p = _handshake(c)
        t_withheld = p.time                 # do not answer this one
        ahead = c.recv()
        assert ahead.time == pytest.approx(t_withheld + 0.02)
        for _ in range(2):
            with pytest.raises(ServerTimeout, match="no message from 127.0.0.1:.* within 1 s"):
                c.recv_payload()
        c.send("(he1 1.0)(syn)")            # the answer to `ahead`
        got = []
        for _ in range(len(rec_angles)):
            p = c.recv()
            got.append(_hj1_deg(p))
            c.send("(syn)")
    assert got == rec_angles
    assert fs.errors == []


@pytest.mark.parametrize("mode", ["sync", "realtime"])
def test_a_command_shows_two_cycles_later(fake_server, mode: str) -> None:  # noqa: ANN001
    fs = fake_server(mode=mode, period=0.1)   # 100 ms of wall time per cycle: room for a loaded machine
    with SimSparkClient(port=fs.port) as c:
        p0 = _handshake(c)
        c.send("(he1 1.0)(syn)")            # in reply to the message stamped T = p0.time
        p1 = c.recv()
        c.send("(syn)")
        p2 = c.recv()
    assert p1.time == pytest.approx(p0.time + 0.02) and _hj1_deg(p1) == 0.0
    assert p2.time == pytest.approx(p0.time + 0.04) and _hj1_deg(p2) == 1.15


def test_fake_checks_what_the_agent_sends(fake_server) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync")
    with SimSparkClient(port=fs.port) as c:
        c.send("(beam 1 2 3)")              # before scene
        c.scene(0)
        c.recv()
        c.send("(rle3 fast)(xyz 1)(syn)")
        c.recv()
    fs.stop()
    assert "(beam ...) before scene" in fs.errors
    assert "(rle3 ...) needs one plain decimal, got ('fast',)" in fs.errors
    assert "unknown effector 'xyz'" in fs.errors


def test_recorded_messages_over_tcp_decode_like_the_files(fake_server) -> None:  # noqa: ANN001
    rec = recorded_messages()
    script = [rec[k] for k in sorted(rec) if k.startswith("realtime")]
    fs = fake_server(mode="sync", script=script)
    with SimSparkClient(port=fs.port) as c:
        c.scene(0)
        for payload in script:
            p = c.recv()
            assert p == decode_message(payload)
            c.send("(syn)")
