"""The perception decoder on the recorded messages: names, units (SI), physics sanity, errors."""
from __future__ import annotations

import math

import pytest

from sim.simspark.joints import JOINT_NAMES
from sim.simspark.perception import PerceptionError, decode_message
from sim.simspark.sexp import ParseError
from tests.simspark.recordings import recorded_messages

RECORDED = recorded_messages()
MASS = 4.6071  # kg, the type-0..4 NAO (reference README); the same in every type
G = 9.81


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_every_recorded_message_decodes(name: str) -> None:
    p = decode_message(RECORDED[name])
    expected = set(JOINT_NAMES) | ({"rlj7", "llj7"} if name.startswith("type4") else set())
    assert set(p.joints) == expected
    assert p.gyro is not None and p.acc is not None and p.game is not None
    assert p.game.play_mode == "BeforeKickOff" and p.game.score_left == 0 and p.game.game_time == 0.0
    assert all(abs(q) < 1e-3 for q in p.joints.values())  # every recording is at the rest pose
    assert p.unknown == 0
    has_see = b"(See " in RECORDED[name]
    assert p.skipped == ({"See": 1} if has_see else {})


def test_times_are_those_printed() -> None:
    assert decode_message(RECORDED["realtime:scene"]).time == pytest.approx(3.10)
    assert decode_message(RECORDED["realtime:init"]).time == pytest.approx(3.16)
    assert decode_message(RECORDED["realtime:standing"]).time == pytest.approx(5.16)
    assert decode_message(RECORDED["type4:standing"]).time == pytest.approx(5.18)


@pytest.mark.parametrize("name", ["realtime:standing", "type4:standing"])
def test_standing_robot_feels_gravity_and_carries_its_weight(name: str) -> None:
    p = decode_message(RECORDED[name])
    assert p.acc == pytest.approx((0.0, 0.0, G))                     # m/s^2: ACC is a - g in the torso frame
    assert p.gyro == pytest.approx((0.0, 0.0, 0.0))
    # the feet carry the robot's weight: sum of the normal forces = m g (prints have 0.01 N resolution)
    fz = sum(c.force[2] for c in p.feet.values())
    assert fz == pytest.approx(MASS * G, abs=0.05)
    # contact points are in metres in the foot frame, on the sole 1 cm below the foot centre
    for c in p.feet.values():
        assert c.point[2] == pytest.approx(-0.01)
        assert all(abs(v) < 0.09 for v in c.point)
    assert set(p.feet) == ({"rf", "lf", "rf1", "lf1"} if name.startswith("type4") else {"rf", "lf"})


def test_feet_in_the_air_report_no_contact() -> None:
    p = decode_message(RECORDED["realtime:scene"])   # before beam: the robot hangs at z = 1.5 m, falling
    assert p.feet == {} and p.contact_force("rf") == (0.0, 0.0, 0.0)
    assert p.acc == pytest.approx((0.0, 0.0, 0.0))   # free fall: a - g = 0


def test_units_degrees_become_radians() -> None:
    # recorded: (he1 1.0) moved hj1 by 1.146 deg per 20 ms cycle, i.e. 57.30 deg/s = 1.0001 rad/s
    p = decode_message(b"(time (now 1.00))(GYR (n torso) (rt 57.30 -114.59 0.00))(HJ (n hj1) (ax 1.15))"
                       b"(HJ (n rlj3) (ax -90.00))")
    assert p.gyro == pytest.approx((1.0001, -2.0000, 0.0), abs=1e-4)
    assert p.joints["hj1"] == pytest.approx(1.15 * math.pi / 180)
    assert p.joints["rlj3"] == pytest.approx(-math.pi / 2)


def test_skipped_and_unknown_predicates_are_counted() -> None:
    msg = (b"(time (now 1.00))(hear 1.00 self hi)(XYZ (n foo) (v 1 2 3))(See (B (pol 1 2 3)))"
           b"(AgentState (temp 48) (battery 75))(XYZ)(HJ (n hj1) (ax 0.00))")
    p = decode_message(msg)
    assert p.skipped == {"hear": 1, "XYZ": 2, "See": 1, "AgentState": 1}
    assert p.unknown == 2 and p.joints == {"hj1": 0.0}


def test_first_gs_after_init_carries_unum_and_team() -> None:
    p = decode_message(b"(time (now 3.20))(GS (unum 7) (team right) (t 12.50) (pm PlayOn))")
    assert (p.game.unum, p.game.team, p.game.game_time, p.game.play_mode) == (7, "right", 12.5, "PlayOn")


@pytest.mark.parametrize("msg, what", [
    (b"(GS (pm PlayOn))", "message has no (time (now T))"),
    (b"(time (now 1.0))(time (now 1.0))", "duplicate time"),
    (b"(time (now x))", "time: now is not a number (x)"),
    (b"(time (now nan))", "now is not a number"),
    (b"(time (now 1_0))", "now is not a number"),
    (b"(time (now 1e999))", "out of range"),
    (b"(time (now 1))(HJ (n hj1))", "HJ: missing (ax ...)"),
    (b"(time (now 1))(HJ (n hj1) (ax 1 2))", "HJ: (ax ...) needs 1 value(s), has 2"),
    (b"(time (now 1))(HJ (n hj1) (ax 1))(HJ (n hj1) (ax 2))", "HJ: duplicate joint 'hj1'"),
    (b"(time (now 1))(HJ (n (x)) (ax 1))", "HJ: (n ...) is not a name"),
    (b"(time (now 1))(HJ hj1 (ax 1))", "HJ: expected (key value ...), got hj1"),
    (b"(time (now 1))(GYR (n torso) (rt 1 2))", "GYR: (rt ...) needs 3 value(s), has 2"),
    (b"(time (now 1))(FRP (n rf) (c 0 0 0))", "FRP: missing (f ...)"),
    (b"(time (now 1))((HJ))", "top-level list without a predicate name"),
    (b"(time (now 1))(GS (sl 1.5))", "GS: sl is not an integer (1.5)"),
])
def test_malformed_perceptions_give_one_line_errors(msg: bytes, what: str) -> None:
    with pytest.raises(PerceptionError) as ei:
        decode_message(msg)
    assert what in str(ei.value) and "\n" not in str(ei.value) and "at offset" in str(ei.value)
    assert isinstance(ei.value, ParseError)
