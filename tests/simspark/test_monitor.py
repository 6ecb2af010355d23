"""The monitor client (sim/simspark/monitor.py) and the truth path (truth.py) without a server.

Scenes are generated here from known poses in the layout of rcssserver3d 0.7.3's monitor stream
(sparkmonitor: `(nd TRF (SLT <16 column-major>) ...)` in a full scene, bare `(nd ...)` with an SLT only
for changed transforms in a delta), so the expectation is the pose the scene was built from. The
real server's stream is checked against the strict reader in test_server_real.py.
"""
from __future__ import annotations

import math
import socket
import struct
import threading
from collections.abc import Iterator

import numpy as np
import pytest

from sim.simspark.monitor import (MonitorClient, MonitorError, TorsoTruth, compose, index_full_scene, read_delta,
                                  read_delta_strict)
from sim.simspark.sexp import ParseError
from sim.simspark.truth import TruthPath
from tests.simspark.bounded import run_bounded

PLAY_MODES = "BeforeKickOff KickOff_Left KickOff_Right PlayOn KickIn_Left"


def rot(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    cz, sz, cy, sy, cx, sx = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def slt(r: np.ndarray, p: tuple[float, float, float]) -> str:
    m = [r[0, 0], r[1, 0], r[2, 0], 0, r[0, 1], r[1, 1], r[2, 1], 0, r[0, 2], r[1, 2], r[2, 2], 0, *p, 1]
    return "(SLT " + " ".join(f"{v:.6g}" for v in m) + ")"


class Scene:
    """A small scene: two lights, the field mesh, the ball, and NAOs (agent TRF -> torso TRF -> mesh
    TRF -> naobody mesh, and a head TRF), each NAO's torso pose settable."""

    def __init__(self, n_nao: int = 1) -> None:
        self.torso = [(np.eye(3), (0.0, 0.0, 0.385)) for _ in range(n_nao)]
        self.agent = [(np.eye(3), (0.0, 0.0, 0.0)) for _ in range(n_nao)]
        self.sent: dict[str, str] = {}

    def _trf(self, key: str, r: np.ndarray, p: tuple[float, float, float], inner: str, full: bool) -> str:
        s = slt(r, p)
        if full:
            self.sent[key] = s
            return f"(nd TRF {s}{inner})"
        changed = self.sent.get(key) != s
        if changed:
            self.sent[key] = s
        return f"(nd{' ' + s if changed else ''}{inner})"

    def message(self, full: bool, time: float = 0.0, play_mode: int | None = None) -> bytes:
        mesh = (lambda name: f"(nd StaticMesh (setVisible 1) (load {name}) (sSc 0.1 0.1 0.1))") if full else \
            (lambda name: "(nd StaticMesh)")
        light = "(nd Light (setDiffuse 1 1 1 1))" if full else "(nd)"
        parts = [self._trf("l1", np.eye(3), (-10, 10, 10), light, full), self._trf("l2", np.eye(3), (10, -10, 10), light, full),
                 self._trf("field", rot(math.pi), (0, 0, 0), mesh("models/naosoccerfield.obj"), full),
                 self._trf("ball", np.eye(3), (0, 0, 0.042), mesh("models/soccerball.obj"), full)]
        for i, ((tr, tp), (ar, ap)) in enumerate(zip(self.torso, self.agent)):
            body = self._trf(f"t{i}", tr, tp, self._trf(f"m{i}", rot(-math.pi / 2), (0, 0, 0), mesh("models/naobody0.obj"),
                                                        full), full)
            head = self._trf(f"h{i}", tr, (tp[0], tp[1], tp[2] + 0.2), mesh("models/naohead.obj"), full)
            parts.append(self._trf(f"a{i}", ar, ap, body + head, full))
        if full:
            env = (f"((FieldLength 30)(FieldWidth 20)(play_modes {PLAY_MODES})(time {time:g})(half 1)"
                   f"(play_mode {play_mode or 0}))(RSG 0 1)")
        else:
            env = f"((time {time:g})" + (f"(play_mode {play_mode})" if play_mode is not None else "") + ")(RDS 0 1)"
        return (env + "(" + "".join(parts) + ")").encode()


def truth_of(idx, local) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    p, r = compose(idx.chain, local)
    return np.array(p), np.array(r).reshape(3, 3)


def test_the_full_scene_locates_the_torso_and_gives_its_pose() -> None:
    sc = Scene()
    r0 = rot(0.3, 0.05, -0.02)
    sc.torso[0] = (r0, (-12.5, 3.25, 0.3829))
    idx, env = index_full_scene(sc.message(True, 12.34, 3))
    assert idx.torsos == 1 and idx.play_modes[3] == "PlayOn" and env["time"] == "12.34"
    p, r = truth_of(idx, idx.local)
    assert np.allclose(p, (-12.5, 3.25, 0.3829), atol=1e-4) and np.allclose(r, r0, atol=2e-6)
    t = TorsoTruth(0, 12.34, "PlayOn", tuple(p), tuple(r.ravel()))
    # the torso's +y axis is forward: yaw 0.3 rad turns it from +y to 0.3 rad left of it, i.e. 90 + 17.2 deg
    assert t.heading_deg == pytest.approx(90 + math.degrees(0.3), abs=0.2)
    assert t.tilt_deg == pytest.approx(math.degrees(math.acos(r0[2, 2])), abs=1e-3)


def test_deltas_update_the_pose_and_agree_with_the_strict_reader() -> None:
    sc = Scene()
    idx, _ = index_full_scene(sc.message(True))
    rng = np.random.default_rng(1)
    for k in range(20):
        if k % 3:   # some deltas move the torso, others leave it (no SLT for it then)
            sc.torso[0] = (rot(*rng.uniform(-0.3, 0.3, 3)), tuple(rng.uniform(-10, 10, 2)) + (0.38,))
        msg = sc.message(False, 0.04 * k, 3 if k == 5 else None)
        fast, env = read_delta(msg, idx)
        ref, env_ref = read_delta_strict(msg, idx)
        assert fast == ref and env == env_ref
        idx.local.update(fast)
        p, r = truth_of(idx, idx.local)
        assert np.allclose(p, sc.torso[0][1], atol=1e-4) and np.allclose(r, sc.torso[0][0], atol=2e-6)
        assert ("play_mode" in env) == (k == 5)


def test_the_agent_transform_is_composed() -> None:
    sc = Scene()
    sc.agent[0] = (rot(math.pi / 2), (1.0, 2.0, 0.0))
    sc.torso[0] = (np.eye(3), (0.5, 0.0, 0.4))
    idx, _ = index_full_scene(sc.message(True))
    p, r = truth_of(idx, idx.local)
    assert np.allclose(p, (1.0, 2.5, 0.4), atol=1e-5) and np.allclose(r, rot(math.pi / 2), atol=2e-6)


def test_with_two_naos_the_newest_is_ours() -> None:
    sc = Scene(2)
    sc.torso[1] = (np.eye(3), (4.0, -3.0, 0.38))
    idx, _ = index_full_scene(sc.message(True))
    assert idx.torsos == 2
    assert np.allclose(truth_of(idx, idx.local)[0], (4.0, -3.0, 0.38))


def test_no_nao_yet_is_no_chain() -> None:
    sc = Scene(0)
    idx, _ = index_full_scene(sc.message(True))
    assert idx.torsos == 0 and idx.chain == ()


def test_a_delta_of_another_shape_is_refused() -> None:
    idx, _ = index_full_scene(Scene(1).message(True))
    with pytest.raises(ParseError, match="delta has .* nodes, the full scene"):
        read_delta(Scene(2).message(False), idx)
    with pytest.raises(ParseError, match="not a scene delta"):
        read_delta(b"((time 1))(XYZ 0 1)()", idx)
    msg = Scene(1).message(False)
    at = -1
    for _ in range(idx.chain[-1] + 1):      # the torso's node
        at = msg.find(b"(nd", at + 1)
    bad = msg[:at + 3] + b" (SLT 1 2 3)" + msg[at + 3:]
    for reader in (read_delta, read_delta_strict):
        with pytest.raises(ParseError, match="SLT"):
            reader(bad, idx)


# ------------------------------------------------------------------------------ the connection
class FakeMonitor:
    """A monitor port on 127.0.0.1 sending the given frames (bytes, or None to close)."""

    def __init__(self, frames: list[bytes | None], *, raw: bytes = b"") -> None:
        self.srv = socket.create_server(("127.0.0.1", 0))
        self.port = self.srv.getsockname()[1]
        self.frames, self.raw = frames, raw
        self.received = b""
        self.go = threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def _run(self) -> None:
        self.srv.settimeout(10)
        try:
            c, _ = self.srv.accept()
        except OSError:
            return
        with c:
            if self.raw:
                c.sendall(self.raw)
            for f in self.frames:
                if f is None:
                    return
                c.sendall(struct.pack(">I", len(f)) + f)
            c.settimeout(0.5)
            self.go.wait(10)
            try:
                self.received = c.recv(65536)
            except OSError:
                pass

    def close(self) -> None:
        self.go.set()
        self.th.join(10)
        self.srv.close()


@pytest.fixture
def fake_monitor() -> Iterator:
    made: list[FakeMonitor] = []

    def make(*a, **kw) -> FakeMonitor:  # noqa: ANN002, ANN003
        m = FakeMonitor(*a, **kw)
        made.append(m)
        return m
    yield make
    for m in made:
        m.close()


def test_the_client_follows_the_stream_and_sends_trainer_commands(fake_monitor) -> None:  # noqa: ANN001
    sc = Scene()
    frames = [sc.message(True)]
    for k in range(1, 6):
        sc.torso[0] = (rot(0.1 * k), (-12.5 + 0.04 * k, 0.0, 0.383))
        frames.append(sc.message(False, 0.04 * k, 3 if k == 1 else None))
    fm = fake_monitor(frames)
    m = MonitorClient(port=fm.port, timeout=2)
    m.connect()
    run_bounded(lambda: m.wait(lambda: m.frames == 6, 5, "6 frames"))
    assert m.full_frames == 1 and m.bad_frames == 0 and m.play_mode == "PlayOn" and m.game_time == pytest.approx(0.2)
    assert np.allclose(m.latest.pos, (-12.5 + 0.2, 0.0, 0.383), atol=1e-5)
    assert [round(t.game_time, 2) for t in m.history] == [0.0, 0.04, 0.08, 0.12, 0.16, 0.2]
    m.send(m.move_agent_expr(1, "Left", -13, 0, 0.38, 0.0), m.play_mode_expr("PlayOn"))
    fm.go.set()
    fm.th.join(10)
    m.close()
    (n,) = struct.unpack(">I", fm.received[:4])
    assert fm.received[4:4 + n] == b"(agent (unum 1) (team Left) (move -13.000000 0.000000 0.380000 -90.000000))(playMode PlayOn)"


def test_a_closed_connection_is_one_line(fake_monitor) -> None:  # noqa: ANN001
    fm = fake_monitor([Scene().message(True), None])
    m = MonitorClient(port=fm.port, timeout=2)
    m.connect()
    _, err = run_bounded(lambda: m.wait(lambda: False, 5, "something"))
    m.close()
    assert isinstance(err, MonitorError) and "closed the connection after 1 message(s)" in str(err)
    assert "\n" not in str(err)


def test_silence_is_a_timeout_not_a_hang(fake_monitor) -> None:  # noqa: ANN001
    fm = fake_monitor([Scene().message(True)])
    m = MonitorClient(port=fm.port, timeout=2)
    m.connect()
    _, err = run_bounded(lambda: m.wait(lambda: m.frames >= 2, 0.5, "a second frame"))
    n = m.drain(quiet=0.05, timeout=0.5)
    m.close()
    assert isinstance(err, MonitorError) and "a second frame not seen within 0.5 s" in str(err)
    assert n == 0 and m.frames == 1


def test_an_oversize_length_prefix_is_fatal(fake_monitor) -> None:  # noqa: ANN001
    fm = fake_monitor([], raw=struct.pack(">I", 2**31 - 1) + b"(((")
    m = MonitorClient(port=fm.port, timeout=2)
    m.connect()
    _, err = run_bounded(lambda: m.wait(lambda: False, 5, "x"))
    m.close()
    assert isinstance(err, MonitorError) and "length prefix 2147483647 exceeds" in str(err)


def test_bad_frames_are_counted_then_fatal(fake_monitor) -> None:  # noqa: ANN001
    sc = Scene()
    good = [sc.message(True), sc.message(False)]
    fm = fake_monitor([*good, b"((time 1))(RDS 0 1)((nd", b"garbage \x01", b"((time 2))(RDS 0 1)()"])
    m = MonitorClient(port=fm.port, timeout=2)
    m.connect()
    _, err = run_bounded(lambda: m.wait(lambda: False, 5, "x"))
    m.close()
    assert m.bad_frames == 3 and isinstance(err, MonitorError) and "3 bad messages in a row" in str(err)


def test_nothing_listening_is_one_line() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(MonitorError, match=f"cannot connect to 127.0.0.1:{port}"):
        MonitorClient(port=port, connect_timeout=1).connect()


# ------------------------------------------------------------------------------ the truth path
def sample(k: int, x: float, y: float, z: float = 0.38, yaw_deg: float = 0.0, gt: float | None = None,
           tilt_deg: float = 0.0) -> TorsoTruth:
    r = rot(math.radians(yaw_deg - 90), math.radians(tilt_deg))   # heading yaw_deg: torso +y along it
    return TorsoTruth(k, 0.04 * k if gt is None else gt, "PlayOn", (x, y, z), tuple(r.ravel()))


def test_a_straight_walk_is_distance_and_a_teleport_is_not() -> None:
    tp = TruthPath(sample(0, -12.5, 0.0))
    for k in range(1, 51):       # 1 m/s along +x, then the referee puts it back 2 m, then on
        x = -12.5 + 0.04 * k - (2.0 if k > 30 else 0.0)
        mv = tp.add(sample(k, x, 0.001 * k), 0.04 * k)
        assert (mv is not None) == (k == 31)
    o = tp.outcome()
    # 50 steps of 0.04 m, less the one frame interval that holds the jump (it is dropped whole)
    assert o["distance_m"] == pytest.approx(49 * 0.04, abs=1e-9) and o["lateral_m"] == pytest.approx(0.049, abs=1e-9)
    assert len(o["referee_moves"]) == 1 and o["referee_moves"][0]["jump_m"] == pytest.approx(1.96, abs=0.01)
    assert not o["fell"]


def test_distance_is_along_the_start_heading() -> None:
    h = 30.0
    tp = TruthPath(sample(0, 0.0, 0.0, yaw_deg=h))
    for k in range(1, 26):
        tp.add(sample(k, 0.04 * k * math.cos(math.radians(h)), 0.04 * k * math.sin(math.radians(h)), yaw_deg=h + 0.4 * k), 0.04 * k)
    o = tp.outcome()
    assert o["distance_m"] == pytest.approx(1.0) and o["lateral_m"] == pytest.approx(0.0, abs=1e-12)
    assert o["heading_change_deg"] == pytest.approx(10.0, abs=1e-6)


def test_a_fall_is_height_or_tilt() -> None:
    tp = TruthPath(sample(0, 0, 0))
    tp.add(sample(1, 0.0, 0.0, z=0.3), 0.04)
    tp.add(sample(2, 0.0, 0.0, z=0.3, tilt_deg=55), 0.08)
    assert tp.fall_time == pytest.approx(0.08)
    tp2 = TruthPath(sample(0, 0, 0))
    tp2.add(sample(1, 0.01, 0.0, z=0.2), 0.04)
    assert tp2.fall_time == pytest.approx(0.04)


def test_a_fast_step_is_not_a_jump_but_a_fast_move_over_a_long_gap_is() -> None:
    tp = TruthPath(sample(0, 0, 0))
    assert tp.add(sample(1, 0.15, 0.0), 0.04) is None                      # 3.75 m/s, under 0.2 m
    assert tp.add(sample(11, 0.45, 0.0, gt=0.44), 0.44) is None            # 0.3 m in 0.4 s: a walk
    assert tp.add(sample(12, 0.75, 0.0, gt=0.48), 0.48) is not None        # 0.3 m in 0.04 s: no walk
