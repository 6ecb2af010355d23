"""The heading reflex in the controller application, through the host program on the UDP loopback
bus in lockstep: IMU_GYRO frames in, the rlj1/llj1 SERVO_CMD targets out, tick by tick against
the double-precision model teachers.heading.HeadingReflex (rounded to the bus's 1e-4 rad).

The firmware's fixed point is within ~1e-8 rad of the model (tests/firmware/test_hdg.py), i.e.
1e-4 of a bus LSB: a target can differ from the rounded model only where the model sits within
that of a rounding boundary. So every target is within 1 LSB, and equal to the rounded model
except at such ties (which a constant rate on a 20 ms tick produces exactly, at x.5 LSB).
"""
from __future__ import annotations

import math
import subprocess
from typing import Any, Callable

import pytest

from teachers.heading import HeadingParams, HeadingReflex
from tests.fwbus.build_util import FW_BIN, build_firmware
from tests.fwbus.fwproc import firmware, fresh_port
from tests.fwbus.loopback import DEFAULT_GROUP, udp_bus
from tests.fwbus.peer import Peer, i16, msg, sine_teacher

ID_GYRO = 0x197
NODE_RLJ1, NODE_LLJ1 = 11, 17
CMD_LEARN, CMD_STOP, CMD_RESUME = 1, 2, 6
DT = 0.02
PITCH = {"rlj3": (3000, 2000), "rlj4": (-6000, 3000), "rlj5": (2000, 1500),
         "llj3": (3000, -2000), "llj4": (-6000, -3000), "llj5": (2000, -1500)}
TEACHER = sine_teacher(PITCH, 13.0)
OPTION = "0.5,0.5,0.1"


@pytest.fixture(scope="module", autouse=True)
def built() -> None:
    build_firmware()


def quantised(text: str) -> HeadingParams:
    """The parameters as the firmware holds them (gains Q7.24, u_max Q4.27)."""
    p = HeadingParams.parse(text)
    return HeadingParams(round(p.gain * 2**24) / 2**24, round(p.gain_i * 2**24) / 2**24,
                         round(p.u_max * 2**27) / 2**27, round(p.gain_y * 2**24) / 2**24)


def gyro_frame(z_e3: int, echo: int) -> Any:
    return msg(ID_GYRO, i16(0) + i16(0) + i16(z_e3) + bytes([echo]))


class GyroScript:
    """Before SYNC k: an IMU_GYRO frame with z = rate(k), echoing the previous SYNC, unless k is in
    `missing` (no frame: the latched one is a tick old) or in `wrong_echo` (a frame that answers
    an older SYNC). fresh(k) is what the controller must conclude."""

    def __init__(self, rate: Callable[[int], int], missing: set[int] = frozenset(),
                 wrong_echo: set[int] = frozenset()) -> None:
        self.rate, self.missing, self.wrong_echo = rate, set(missing), set(wrong_echo)

    def fresh(self, k: int) -> bool:
        return k not in self.missing and k not in self.wrong_echo

    def __call__(self, peer: Peer, k: int) -> None:
        if k in self.missing:
            return
        echo = peer.ticks[-1].counter if peer.ticks else 0
        if k in self.wrong_echo:
            echo = peer.ticks[-2].counter if len(peer.ticks) > 1 else 240
        peer.send(gyro_frame(self.rate(k), echo))


def run(n_ticks: int, *fw_extra: str, **peer_kw: Any) -> tuple[Peer, str]:
    port = fresh_port()
    bus = udp_bus(port=port)
    try:
        with firmware("--bus", "udp", "--channel", DEFAULT_GROUP, "--port", str(port), "--lockstep",
                      "--ticks", str(n_ticks), *fw_extra) as fw:
            peer = Peer(bus, port=port)
            peer.wait_boot(5.0)
            peer.run_lockstep(n_ticks, **peer_kw)
            rc = fw.wait(5.0)
            assert rc == 0, fw.stderr
            return peer, fw.stderr
    finally:
        bus.shutdown()


def bus_round(x_e4: float) -> int:
    """To the nearest bus unit (1e-4 rad), ties up, as the firmware's fix_to_pos_bus."""
    return math.floor(x_e4 + 0.5)


def expected_lj1(n: int, params: HeadingParams, gyro: GyroScript, commands: dict[int, list[tuple[int, int]]],
                 base: Callable[[int], tuple[float, float]],
                 held: frozenset[int] = frozenset()) -> tuple[list[tuple[float, float]], list[bool]]:
    """Per tick: the (rlj1, llj1) targets in 1e-4 rad (unrounded) and whether the reflex integrated.
    The tick's commands come first (learn resets), as in ctrl_app.h; in the `held` ticks (the
    watchdog's hold) it is frozen."""
    model = HeadingReflex(params, DT)
    out, integrated = [], []
    last = (0.0, 0.0)
    for k in range(1, n + 1):
        for cmd, _ in commands.get(k, []):
            if cmd == CMD_LEARN:
                model.reset()
        if k in held:
            out.append(last)
            integrated.append(False)
            continue
        u = model.tick(gyro.rate(k) * 1e-3, gyro.fresh(k))
        r, l = HeadingReflex.offsets(u)
        b = base(k)
        last = (b[0] + r * 1e4, b[1] + l * 1e4)
        out.append(last)
        integrated.append(gyro.fresh(k))
    return out, integrated


def test_constant_yaw_rate_stale_learn_hold() -> None:
    n = 200
    # +0.05 rad/s, then -0.4 rad/s from tick 150 (turned right: the left foot turns out)
    gyro = GyroScript(lambda k: 50 if k < 150 else -400, missing={31, 95}, wrong_echo={30, 96})
    # learn restarts from idle only (firmware/app/README.md): stop at 79 (no ramp: the CPG idles,
    # the posture and the reflex carry on), learn at 80. The servo states stop from 118: the
    # watchdog (3 ticks) holds the posture from 120; they are back at 140 with the resume.
    commands = {79: [(CMD_STOP, 0)], 80: [(CMD_LEARN, 0)], 140: [(CMD_RESUME, 0)]}
    peer, err = run(n, "--learn", "--stop-ramp-ticks", "0", "--heading-reflex", OPTION, teacher=TEACHER,
                    commands=commands, extra=gyro, states=lambda k: not 118 <= k < 140)
    want, integrated = expected_lj1(n, quantised(OPTION), gyro, commands, lambda k: (0.0, 0.0),
                                    held=frozenset(range(120, 140)))
    ties = 0
    for k, (t, (wr, wl)) in enumerate(zip(peer.ticks, want), start=1):
        got = (t.targets[NODE_RLJ1], t.targets[NODE_LLJ1])
        assert abs(got[0] - wr) <= 1.0 and abs(got[1] - wl) <= 1.0, (k, got, (wr, wl))
        for g, w in zip(got, (wr, wl)):
            # off the rounded model only where the model is a rounding tie (0.05 rad/s and 20 ms
            # make many exact ones, x.5 LSB): there the 1e-8 rad of fixed point decide
            if g != bus_round(w):
                assert abs(w - math.floor(w) - 0.5) < 1e-3, (k, g, w)
                ties += 1
        # the sign: toe-out only, one side at a time
        assert got[0] <= 0 and got[1] <= 0 and (got[0] == 0 or got[1] == 0), (k, got)
    print(f"rlj1/llj1 targets equal the rounded model in all {n} ticks but {ties} exact ties (1 LSB there)")
    t = {x.counter: x for x in peer.ticks}
    # turned left (+z): the right toes turn out, the left foot stays home
    assert t[79].targets[NODE_RLJ1] < -500 and t[79].targets[NODE_LLJ1] == 0
    # stale ticks: nothing integrated, so the output holds exactly (the model says so too)
    for k in (30, 31, 95, 96):
        assert t[k].targets[NODE_RLJ1] == t[k - 1].targets[NODE_RLJ1], k
    assert t[29].targets[NODE_RLJ1] != t[28].targets[NODE_RLJ1]
    # learn resets: the first tick after it is one 0.05 rad/s step from zero heading
    assert t[80].targets[NODE_RLJ1] == bus_round(-1e4 * (0.5 * 0.05 * DT + 0.5 * 0.05 * DT * DT)) == -5
    # a hold freezes it (targets as they were, hold bit set), resume continues from the held state
    for k in range(120, 140):
        assert t[k].targets[NODE_RLJ1] == t[119].targets[NODE_RLJ1] and t[k].control[NODE_RLJ1] & 0x02
    assert t[140].targets[NODE_RLJ1] < t[119].targets[NODE_RLJ1]
    # turned right at the end: the left foot turns out to the limit u_max, the right is home
    assert t[200].targets[NODE_LLJ1] == -1000 and t[200].targets[NODE_RLJ1] == 0
    # a gyro sample that missed its tick counts as lost (CTRL_DIAG), like a servo state (22 of
    # them in ticks 118..139)
    assert int.from_bytes(t[200].diag[2:4], "little") == 4 + 22 * 22
    assert [k for k in range(1, n + 1) if not integrated[k - 1] and not 120 <= k < 140] == [30, 31, 95, 96]
    # the joints the reflex does not touch are unaffected: the CPG's pitch joints follow the teacher
    for k in (1, 100, 200):
        assert t[k].targets[13] == TEACHER(k)["rlj3"]
    assert [ln for ln in err.splitlines() if ": error:" in ln and "watchdog:" not in ln] == []
    # and is reported on the 1st, 10th, 100th ... stale tick of a walk (visible, bounded under a
    # flood; learn starts a new walk)
    assert [ln.split(": heading reflex: ")[1] for ln in err.splitlines() if "no fresh IMU_GYRO" in ln] == [
        f"no fresh IMU_GYRO, heading held (a=tick, b=stale ticks): a={k} b=1" for k in (30, 95)]


def test_base_is_the_cpg_output_when_it_drives_lj1() -> None:
    """12 joints (the CPG drives rlj1/llj1 too): the toe-out is added to the CPG's output, which
    in learning is the teacher sample."""
    n = 120
    joints = dict(PITCH, rlj1=(-2000, 600), llj1=(-1500, -600))
    teacher = sine_teacher(joints, 17.0)
    names = ",".join(joints)
    gyro = GyroScript(lambda k: 120)
    peer, _ = run(n, "--learn", "--joints", names, "--heading-reflex", OPTION, teacher=teacher, extra=gyro)
    want, _ = expected_lj1(n, quantised(OPTION), gyro, {},
                           lambda k: (float(teacher(k)["rlj1"]), float(teacher(k)["llj1"])))
    for k, (t, (wr, wl)) in enumerate(zip(peer.ticks, want), start=1):
        assert abs(t.targets[NODE_RLJ1] - wr) <= 1.0 and abs(t.targets[NODE_LLJ1] - wl) <= 1.0, k
        assert t.targets[NODE_LLJ1] == teacher(k)["llj1"]  # turned left: only the right foot
    assert peer.ticks[-1].targets[NODE_RLJ1] < teacher(n)["rlj1"] - 500


def frames(peer: Peer) -> list[tuple[Any, ...]]:
    """What the controller sent per tick (pre-operational heartbeats before SYNC 1 vary in number
    with timing, so the arrival order is left out)."""
    return [(t.counter, t.targets, t.control, t.status, t.diag, t.emcy) for t in peer.ticks]


def test_off_leaves_lj1_at_home_and_everything_bit_identical() -> None:
    n = 80
    gyro = GyroScript(lambda k: 3000 if k % 2 else -2500)
    plain, _ = run(n, "--learn", teacher=TEACHER, extra=gyro)
    assert all(t.targets[NODE_RLJ1] == 0 and t.targets[NODE_LLJ1] == 0 for t in plain.ticks)
    for off in ("0,0,0", "0.5,0.5,0", "0,0,0.3"):
        other, _ = run(n, "--learn", "--heading-reflex", off, teacher=TEACHER, extra=gyro)
        assert frames(other) == frames(plain), off
    on, _ = run(n, "--learn", "--heading-reflex", OPTION, teacher=TEACHER, extra=gyro)
    assert frames(on) != frames(plain)  # the comparison above can see a difference


def test_reflex_waits_for_the_cpg() -> None:
    """No learn command: the CPG stays IDLE, the posture is home, the reflex does not run."""
    gyro = GyroScript(lambda k: 2000)
    peer, _ = run(30, "--heading-reflex", OPTION, extra=gyro)
    assert all(t.targets[NODE_RLJ1] == 0 and t.targets[NODE_LLJ1] == 0 for t in peer.ticks)


@pytest.mark.parametrize("value,names", [
    ("0.5,0.5", "'0.5,0.5' is not GAIN,GAIN_I,U_MAX"), ("0.5,0.5,0.1,1,2", "'0.5,0.5,0.1,1,2' is not"),
    ("0.5,0.5,0.1,65", "GAIN_Y '65' is not a decimal number in 0..64"), ("0.5,0.5,0.1,-1", "GAIN_Y '-1'"),
    ("0.5,0.5,0.1,", "GAIN_Y ''"),
    ("", "'' is not GAIN,GAIN_I,U_MAX"), ("a,0,0", "GAIN 'a'"), ("-0.5,0,0.1", "GAIN '-0.5'"),
    ("0.5,65,0.1", "GAIN_I '65' is not a decimal number in 0..64"), ("0.5,0.5,0.6", "U_MAX '0.6'"),
    ("0.5,,0.1", "GAIN_I ''"), ("1e,0,0", "GAIN '1e'"), ("0x10,0,0", "GAIN '0x10'"),
    ("0.5, 0.5,0.1", "GAIN_I ' 0.5'"), ("nan,0,0", "GAIN 'nan'"), ("0,0,0.5000001", "U_MAX '0.5000001'")])
def test_bad_values_exit_2_with_one_line(value: str, names: str) -> None:
    r = subprocess.run([str(FW_BIN), "--bus", "udp", "--lockstep", "--heading-reflex", value],
                       capture_output=True, text=True, timeout=10)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and ": error: option --heading-reflex: " in lines[0] and names in lines[0], r.stderr
    if " " not in value:  # (Python's float() takes blanks around a number; the firmware does not)
        with pytest.raises(ValueError):  # the reference model refuses it too
            HeadingParams.parse(value)


@pytest.mark.parametrize("value,want", [("0.5,0.5,0.1", (0.5, 0.5, 0.1)), ("64,64,0.5", (64, 64, 0.5)),
                                        ("1e-05,2.5E+1,.05", (1e-5, 25, 0.05)), ("1.5,0.3,0.1,0.25", (1.5, 0.3, 0.1, 0.25)),
                                        ("64,64,0.5,64", (64, 64, 0.5, 64)), ("0.5,0.5,0.1,0", (0.5, 0.5, 0.1))])
def test_good_values_are_accepted(value: str, want: tuple[float, ...]) -> None:
    """Accepted values (also in the exponent form Python's %g writes, HeadingParams.option())."""
    assert HeadingParams.parse(value) == HeadingParams(*want)
    r = subprocess.run([str(FW_BIN), "--bus", "udp", "--lockstep", "--port", str(fresh_port()),
                        "--connect-timeout-ms", "50", "--heading-reflex", value],
                       capture_output=True, text=True, timeout=10)
    assert r.returncode == 3, r.stderr  # got past the options: no peer on the bus
