"""The heading reflex's double model (teachers.heading): its arithmetic against closed forms, its
parameter checks, and what it is for: in the simulator it keeps the committed teacher's walk on
its line where the same walk open loop drifts off."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from teachers.heading import PSI_MAX_RAD, HeadingError, HeadingParams, HeadingReflex, from_metadata, quantize_gyro

ROOT = Path(__file__).resolve().parents[2]


def test_constant_yaw_rate_follows_the_closed_form() -> None:
    """psi = w t, its integral w t^2 / 2 (trapezoid-free: the sum of psi_k dt is w dt^2 k(k+1)/2),
    u = gain psi + gain_i ipsi until u_max."""
    p, dt, w = HeadingParams(0.5, 0.25, 0.3), 0.02, 0.1
    r = HeadingReflex(p, dt)
    for k in range(1, 400):
        u = r.tick(w)
        psi = w * dt * k
        ipsi = min(w * dt * dt * k * (k + 1) / 2, p.u_max / p.gain_i)
        assert r.psi == pytest.approx(psi, rel=1e-12)
        assert r.ipsi == pytest.approx(ipsi, rel=1e-12)
        assert u == pytest.approx(min(p.gain * psi + p.gain_i * ipsi, p.u_max), rel=1e-12)
    assert u == p.u_max     # saturated by the end (psi 0.8 rad)
    assert HeadingReflex.offsets(u) == (-p.u_max, 0.0) and HeadingReflex.offsets(-0.2) == (0.0, -0.2)


def test_the_option_and_json_forms_round_trip() -> None:
    """The 3-field form is gain_y = 0 and is what option() / to_json() write for it (the files and
    command lines before the term read and write the same); a 4-field one carries gain_y."""
    p3 = HeadingParams.parse("0.5,0.5,0.1")
    assert p3.gain_y == 0.0 and p3.option() == "0.5,0.5,0.1" and "gain_y" not in p3.to_json()
    p4 = HeadingParams.parse("1.5,0.3,0.1,0.25")
    assert p4.option() == "1.5,0.3,0.1,0.25" and HeadingParams.from_json(p4.to_json()) == p4
    assert HeadingParams.from_json(p3.to_json()) == p3 == HeadingParams.parse("0.5,0.5,0.1,0")


def test_the_line_term_in_closed_form() -> None:
    """A walk that turns left by itself at b rad/s unless a foot turns out (dpsi/dt = b - K u): the
    PI alone settles with the heading at 0 and its integral at b / (K gain_i) (a lateral offset v
    times that); with gain_y the set-point -gain_y lat brings the integral back to 0."""
    b, K, dt = 0.05, 1.0, 0.02
    end = {}
    for gy in (0.0, 0.3):
        r = HeadingReflex(HeadingParams(1.0, 0.5, 0.3, gy), dt)
        u = 0.0
        for _ in range(4000):
            u = r.tick(b - K * u)
        end[gy] = (r.psi, r.lat, u)
    assert abs(end[0.0][0]) < 1e-4 and end[0.0][1] == pytest.approx(b / (K * 0.5), rel=1e-3)
    assert abs(end[0.3][0]) < 1e-4 and abs(end[0.3][1]) < 1e-3
    assert end[0.0][2] == pytest.approx(b / K, rel=1e-3) and end[0.3][2] == pytest.approx(b / K, rel=1e-3)


def test_stale_samples_are_not_integrated_and_psi_is_bounded() -> None:
    r = HeadingReflex(HeadingParams(1.0, 0.0, 0.5), 0.02)
    r.tick(1.0)
    u = r.tick(50.0, fresh=False)
    assert r.psi == pytest.approx(0.02) and u == pytest.approx(0.02) and r.ipsi == 0.0
    for _ in range(1000):
        r.tick(-30.0)
    assert r.psi == -PSI_MAX_RAD and r.u == -0.5


def test_the_model_sees_the_gyro_as_the_bus_carries_it() -> None:
    """quantize_gyro against the IMU node's own encoding (the DBC through cantools) and decoding."""
    from sim.bus.protocol import Protocol
    proto = Protocol()
    rng = np.random.default_rng(3)
    for w in [*rng.normal(0.0, 2.0, 300), 0.0005, -0.0015, 40.0, -1e6]:
        m = proto.encode("IMU_GYRO", {"x": 0.0, "y": 0.0, "z": float(w), "counter": 1}, saturate=True)
        z = proto.decode(m).values["z"]
        assert quantize_gyro(float(w)) == pytest.approx(float(z), abs=1e-12), w


@pytest.mark.parametrize("text,what", [("0.5,0.5", "want"), ("a,b,c", "three or four numbers"), ("-1,0,0.1", "gain must"),
                                       ("0.5,0.5,0.9", "u_max"), ("100,0,0.1", "gains"), ("nan,0,0.1", "finite"),
                                       ("0.5,0.5,0.1,1,1", "want"), ("0.5,0.5,0.1,-0.1", "gain_y must"),
                                       ("0.5,0.5,0.1,65", "gain_y must be <= 64")])
def test_bad_parameters_are_one_line_errors(text: str, what: str) -> None:
    with pytest.raises(HeadingError, match=what) as e:
        HeadingParams.parse(text)
    assert "\n" not in str(e.value)
    with pytest.raises(HeadingError, match="needs numbers"):
        HeadingParams.from_json({"gain": 1.0})


def test_the_reflex_keeps_the_committed_walk_on_its_line() -> None:
    """The committed teacher from 3 held-out starts for 20 s, with and without its reflex: with
    it, the heading stays within 25 deg and the lateral offset within 1 m; open loop the
    same walks end further off their line (the worst start), which is what the reflex is for."""
    from sim.options import WorldOptions
    from sim.world import World
    from teachers.teacher_file import read_teacher
    from teachers.walk_eval import HELD_OUT_SEED, play, start_conditions, teacher_targets
    tch = read_teacher(ROOT / "teachers" / "walk6.csv")
    ol = json.loads(tch.metadata["open_loop"])
    reflex = from_metadata(tch.metadata) or HeadingParams(0.5, 0.5, 0.1)
    from teachers.walk_eval import loop_of
    w = World(WorldOptions(**loop_of(ol)))
    fn = teacher_targets(tch, w.joint_names)
    on, off = [], []
    for c in start_conditions(4, HELD_OUT_SEED)[1:]:
        on.append(play(w, fn, 20.0, c, ol["ramp_s"], reflex))
        off.append(play(w, fn, 20.0, c, ol["ramp_s"], None))
    assert not any(r.fell for r in on), [r.line() for r in on]
    assert max(abs(r.lateral) for r in on) < 1.0, [r.line() for r in on]
    # walk6 (1.03 m/s, tuned in the server's loop) ends these at -19.2, +1.1, +1.1 deg; the 0.97 m/s
    # walk6 before it (in-step loop) within 7 deg
    assert max(abs(r.heading_change_deg) for r in on) < 25.0, [r.line() for r in on]
    worst_on = max(abs(r.lateral) for r in on)
    worst_off = max(abs(r.lateral) for r in off if not r.fell) if not all(r.fell for r in off) else math.inf
    assert worst_off > worst_on, ([r.line() for r in on], [r.line() for r in off])
    assert np.mean([r.distance for r in on]) > 10.0      # and it still walks (>= 0.5 m/s)
