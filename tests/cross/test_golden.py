"""Golden vectors: the controller on Cortex-M4F and Cortex-M0 under QEMU gives bit-identical outputs
to the host build of the same sources on the same recorded inputs (issue 6, item 2).

The images embed the recorded teacher sequence (build/firmware/golden-vectors/vectors_<N>j.c) and
write their full trace - every output and status word of every tick - through semihosting; the
host build writes the same trace to a file. The whole traces are compared byte for byte, and the
logs' digests and spot values must agree. Independently of the host, the trace is checked against
the inputs themselves: while learning, the controller's output is the teacher sample, so the
target must have received (and converted) exactly the recorded integers.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.cross import cross, golden


@pytest.fixture(scope="module")
def host_runs(built: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[Path, dict[str, str]]]:
    runs = {}
    for n in cross.JOINTS:
        r, trace = golden.run_host(n, tmp_path_factory.mktemp(f"host{n}"))
        assert r.returncode == 0, f"host golden_{n}j failed ({r.returncode}):\n{r.stdout}{r.stderr}"
        runs[n] = (trace, cross.log_values(r.stdout))
    return runs


@pytest.mark.parametrize("n_joints", cross.JOINTS)
@pytest.mark.parametrize("target", cross.TARGETS)
def test_target_trace_is_bit_identical_to_host(built: dict[str, Path], host_runs: dict[int, tuple[Path, dict[str, str]]],
                                               target: str, n_joints: int, tmp_path: Path) -> None:
    r = cross.run_qemu(target, built[target] / f"golden_{n_joints}j.elf", tmp_path)
    assert r.returncode == 0, f"{target} golden_{n_joints}j exited {r.returncode}:\n{r.stdout}\n{r.stderr}"
    assert "golden: done" in r.stdout
    host_trace, host_log = host_runs[n_joints]
    target_trace = tmp_path / "golden_trace.bin"
    a, b = host_trace.read_bytes(), target_trace.read_bytes()
    assert len(a) == len(b), f"trace lengths differ: host {len(a)}, {target} {len(b)}"
    if a != b:
        first = next(i for i in range(len(a)) if a[i] != b[i])
        per_tick = 4 * (n_joints + golden.STATUS_WORDS)
        pytest.fail(f"{target}: trace differs from the host's from byte {first} (tick {(first - 20) // per_tick})")
    log = cross.log_values(r.stdout)
    for key, value in host_log.items():
        assert log.get(key) == value, f"{target}: log value {key} = {log.get(key)}, host {value}"
    assert log["digest"] == host_log["digest"]


@pytest.mark.parametrize("n_joints", cross.JOINTS)
def test_trace_follows_the_recorded_inputs(host_runs: dict[int, tuple[Path, dict[str, str]]], n_joints: int) -> None:
    """While LEARNING the output is the teacher sample (clamped to the joint limits): compare with
    the recorded integers converted here, exactly; afterwards the controller runs free."""
    vec = golden.read_vectors(golden.vectors_file(n_joints))
    tr = golden.read_trace(host_runs[n_joints][0])
    assert (tr.n_joints, tr.learn_ticks, tr.free_ticks) == (len(vec.names), vec.learn_ticks, vec.free_ticks)
    assert len(vec.teach_pos) == vec.learn_ticks * n_joints
    learning_ticks = 0
    for t in range(tr.learn_ticks):
        if tr.status[t]["mode"] != golden.MODE_LEARNING:
            continue
        learning_ticks += 1
        for j in range(n_joints):
            q = golden.pos_bus_to_q27(vec.teach_pos[t * n_joints + j])
            q = min(max(q, vec.lim_lo_q27[j]), vec.lim_hi_q27[j])
            assert tr.out[t][j] == q, f"tick {t}, joint {vec.names[j]}: output {tr.out[t][j]}, teacher {q}"
    assert learning_ticks >= 100  # the check above really ran
    for t in range(tr.learn_ticks + tr.free_ticks):
        assert tr.status[t]["ticks"] == t + 1
        assert tr.status[t]["rc"] == tr.status[t]["mode"]
    for t in range(tr.learn_ticks, tr.learn_ticks + tr.free_ticks):
        assert tr.status[t]["mode"] == golden.MODE_FREE
        for j in range(n_joints):
            assert vec.lim_lo_q27[j] <= tr.out[t][j] <= vec.lim_hi_q27[j]
    # free running is not standing still: every joint moves
    for j in range(n_joints):
        free = [tr.out[t][j] for t in range(tr.learn_ticks, tr.learn_ticks + tr.free_ticks)]
        assert max(free) - min(free) > (1 << 27) // 1000, f"joint {vec.names[j]} does not move when free running"


@pytest.mark.parametrize("target", cross.TARGETS)
def test_target_checks_itself_and_fails_on_a_changed_input(built: dict[str, Path], target: str, tmp_path: Path) -> None:
    """The image carries the host run's digest and final outputs and its exit status is the verdict:
    the normal run says it matches; a run whose input differs by one LSB (1e-4 rad) in one teacher
    sample exits GOLDEN_E_MISMATCH (6)."""
    elf = built[target] / "golden_6j.elf"
    ok = cross.run_qemu(target, elf, tmp_path / "ok")
    assert ok.returncode == 0 and "golden: matches the host run" in ok.stdout
    bad = cross.run_qemu(target, elf, tmp_path / "bad", "perturb")
    assert "golden: perturbed run" in bad.stdout
    assert bad.returncode == 6, bad.stdout
    assert "FAIL results differ from the host run's" in bad.stdout
    assert cross.log_values(bad.stdout)["digest"] != cross.log_values(ok.stdout)["digest"]


def test_host_perturbed_run_differs(built: dict[str, Path], tmp_path: Path) -> None:
    exe = cross.HOST_GOLDEN / "golden_6j"
    import subprocess

    a = subprocess.run([str(exe), str(tmp_path / "a.bin")], capture_output=True, text=True, timeout=120)
    b = subprocess.run([str(exe), str(tmp_path / "b.bin"), "--perturb"], capture_output=True, text=True, timeout=120)
    assert a.returncode == 0 and b.returncode == 0
    assert (tmp_path / "a.bin").read_bytes() != (tmp_path / "b.bin").read_bytes()
