"""The committed example gait (sim/examples/example_walk6.csv) is what its parametrisation makes of
the parameters it records: the file's rows are recomputed from its own `# params:` line with
sim.example_gait.joint_angles, so a hand edit or a stale file fails here."""
from __future__ import annotations

from pathlib import Path

from sim import example_gait as eg


def test_example_gait_rows_follow_from_its_recorded_params() -> None:
    assert eg.row_error() <= eg.ROW_TOL_RAD
    assert eg.main(["--check"]) == 0


def test_a_hand_edit_is_seen(tmp_path: Path) -> None:
    lines = eg.EXAMPLE.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("0.09"))    # a row about 0.1 s in
    cells = lines[k].split(",")
    cells[2] = f"{float(cells[2]) + 1e-3:.6f}"                           # rlj4 moved by 1 mrad
    lines[k] = ",".join(cells)
    edited = tmp_path / "edited.csv"
    edited.write_text("\n".join(lines) + "\n")
    assert 0.9e-3 < eg.row_error(edited) < 1.1e-3
    assert eg.main(["--check", str(edited)]) == 1
