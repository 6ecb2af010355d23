"""The committed example gait (sim/examples/example_walk6.csv) is what its generator makes of the
parameters it records: the file's rows are recomputed from its own `# params:` line with
sim.example_gait.joint_angles, so a hand edit or a stale file fails here."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.example_gait import joint_angles
from sim.trajectory import read_trajectory

CSV = Path(__file__).resolve().parents[2] / "sim" / "examples" / "example_walk6.csv"


def test_example_gait_rows_follow_from_its_recorded_params() -> None:
    params = next(line for line in CSV.read_text().splitlines() if line.startswith("# params:"))
    x = np.array([float(v) for v in params.split(":", 1)[1].split()])
    tr = read_trajectory(CSV)
    q = joint_angles(x, tr.t)
    assert set(q) == set(tr.joints)
    for k, name in enumerate(tr.joints):
        # params and rows are both printed with 6 digits: agree to ~1e-5 rad (a 1e-3 change of one parameter moves rows by 1.5e-4)
        np.testing.assert_allclose(tr.q[:, k], q[name], atol=3e-5, err_msg=name)
