"""The 10 s replay of the example gait (sim/examples/example_walk6.csv) against its torso path
recorded on Debian's libode (tests/sim/data/example_walk6_path.csv, `CPGWALK_ODE=debian python -m
sim.walkpath record`).

What can honestly be held: with ODE's own LCP solver (lcp="dantzig") any build of ODE 0.16.2 that
keeps IEEE arithmetic (no fast-math, no FMA contraction: Debian's -O2 and the project's build) gives
the recorded path bit for bit. The tree solver solves the same LCP with other rounding (1e-9 of the
forces, tests/sim/test_tree_lcp.py), and a walk amplifies any rounding difference about tenfold a
second: measured, a one-ulp change of the beam height (0.4 -> 0.4 + 5.6e-17 m) moves the torso
1e-11 m by 2 s, 1e-6 m by 5 s and 0.15-0.86 m by 10 s (seven such starts). So the tree solver's
path must stay within 1e-6 m for 2 s, and over the 10 s within what a one-ulp change of the start
does (1 m), walking as far (0.5 m) and not falling."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.options import WorldOptions
from sim.walkpath import WalkPathError, deviation, read_path, replay_path

DATA = Path(__file__).resolve().parent / "data" / "example_walk6_path.csv"


@pytest.fixture(scope="module")
def ref() -> np.ndarray:
    return read_path(DATA).rows


def test_odes_own_solver_gives_the_recorded_path_bit_for_bit(ref: np.ndarray) -> None:
    rows = replay_path(options=WorldOptions(lcp="dantzig"))
    assert rows.shape == ref.shape == (500, 8)
    assert np.array_equal(rows, ref), deviation(ref, rows)


def test_tree_solver_follows_the_recorded_path(ref: np.ndarray) -> None:
    from sim._build import load
    if not load()[1].sim_lcp_available():
        pytest.skip("the project's ODE build is not there: lcp='tree' is ODE's solver here")
    rows = replay_path(options=WorldOptions(lcp="tree"))
    d = deviation(ref, rows)
    assert not d["identical"]                     # really the other solver
    assert d["max_xy_2s"] < 1e-6, d
    assert d["max_xy"] < 1.0 and d["max_z"] < 0.05, d
    assert abs(rows[-1, 1] - ref[-1, 1]) < 0.5, (rows[-1, 1], ref[-1, 1])   # forward distance (heading 0: +x)
    assert rows[:, 3].min() > 0.3                 # the torso never dropped (fall height 0.25 m)


def test_a_damaged_path_file_is_one_clear_error(tmp_path: Path) -> None:
    lines = DATA.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines[:10] + ["0.2,1,2"] + lines[11:]) + "\n")
    with pytest.raises(WalkPathError, match=r"bad\.csv:11: 3 values, expected 8"):
        read_path(bad)
    bad.write_text("\n".join(lines[1:]) + "\n")
    with pytest.raises(WalkPathError, match="format"):
        read_path(bad)
