"""Two runs with the same inputs are bitwise identical: after a reset in the same world, in two
worlds, and in a fresh process."""
from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np

from sim.record import Recorder
from sim.world import World

REPO = Path(__file__).resolve().parents[2]


def scenario(w: World) -> np.ndarray:
    """4 s of every leg joint moving sinusoidally, a push at 1 s, recorded."""
    w.reset(x=0.1, y=0.2, heading_deg=45.0)
    rec = Recorder()
    w.record(rec)
    n = 200
    t = (np.arange(n) + 1) * w.options.dt
    targets = np.zeros((n, w.n_joints))
    for i, name in enumerate(w.joint_names):
        if name[1:3] == "lj":
            phase = 0.0 if name[0] == "r" else np.pi
            targets[:, i] = 0.15 * np.sin(2 * np.pi * 1.5 * t + phase + i)
    w.step(50, targets=targets[:50])
    w.push([3.0, -2.0, 0.0], 0.1)
    w.step(150, targets=targets[50:])
    w.record(None)
    return rec.frames()


def digest(frames: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(frames).tobytes()).hexdigest()


def test_reset_then_same_inputs_is_bitwise_identical() -> None:
    w = World()
    a = scenario(w)
    b = scenario(w)
    assert a.shape == b.shape and a.shape[0] == 200
    assert a.tobytes() == b.tobytes()
    assert np.ptp(a[:, w.layout["q"][0] + 12]) > 0.1   # the run really moved (rlj3)


def test_two_worlds_are_bitwise_identical() -> None:
    assert scenario(World()).tobytes() == scenario(World()).tobytes()


def test_a_fresh_process_gives_the_same_bits() -> None:
    code = ("from tests.sim.test_determinism import scenario, digest; from sim.world import World; "
            "print(digest(scenario(World())))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == digest(scenario(World()))
