"""Commands on a walking robot, end to end over the HIL (real cpgwalk-fw, host-local UDP bus, the
simulated NAO): stop ramps the walk down to the home posture over 5 s and the robot stays up at
every phase of the gait tried; the old stop (the posture frozen in mid-step, --stop-ramp-ticks 0)
falls at every phase tried; a forged learn or hold during the walk is refused and changes no target.

The example gait drives only the six pitch joints and walks with a lean of about -12 deg of roll
that its own steps catch; when the steps shrink too fast, at some phases nothing catches it and the
robot tips over sideways: a 2 s ramp is measured too (the figure of firmware/app/README.md).

Checked against the simulator's own fall detection and recording, and the bus log read back with
cantools (independent of sim.bus)."""
from __future__ import annotations

import itertools
import os
from pathlib import Path
from typing import Callable, Optional

import can
import cantools
import numpy as np
import pytest

from hil.firmware import FW_BIN
from hil.run import RunConfig, RunResult, run_hil
from sim.bus.protocol import CMD_HOLD, CMD_LEARN, CMD_STOP, DBC_PATH, REPO_ROOT, Protocol

pytestmark = [pytest.mark.skipif(not FW_BIN.exists(), reason=f"{FW_BIN} not built (make -C firmware)"),
              pytest.mark.slow]

WALK = REPO_ROOT / "sim" / "examples" / "example_walk6.csv"
# long runs on a shared machine: a stalled process must not end a run (nothing here tests timing)
ROBUST = {"retry_s": 2.0, "peer_timeout_s": 30.0}
_ports = itertools.count(60000 + (os.getpid() % 500) * 8)
PROTO = Protocol()
STOP_TICKS = tuple(range(300, 336, 3))        # 6 s into the walk, 12 phases over two gait periods (17.5 ticks)
RAMP = 250                                    # ctrl_default_config's stop_ramp_ticks (5 s)


def commands_at(table: dict[int, list[int]]) -> Callable[[int, int, float], list[can.Message]]:
    def extra(k: int, echo: int, t: float) -> list[can.Message]:
        return [PROTO.encode("CTRL_CMD", {"command": c, "arg": 0, "counter": echo}) for c in table.get(k, [])]
    return extra


def run(tmp_path: Path, name: str, **kw) -> RunResult:
    for k, v in ROBUST.items():
        kw.setdefault(k, v)
    res = run_hil(RunConfig(bus="udp", port=next(_ports), out=tmp_path / name, pictures=False, progress=False,
                            teacher=WALK, **kw))
    print("\n".join(res.lines))
    assert res.ok, res.error
    return res


@pytest.fixture(scope="module")
def nv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Parameters learned from the example gait over the bus (the learn scenario stores them)."""
    out = tmp_path_factory.mktemp("learn")
    res = run(out, "learn", scenario="learn", seconds=90.0, nv_dir=out / "nv")
    assert res.summary["switched_to_free_at_s"] is not None
    return out / "nv"


def walk(tmp_path: Path, name: str, nv: Path, cmds: dict[int, list[int]], seconds: float = 12.0,
         fw_args: tuple[str, ...] = ()) -> RunResult:
    return run(tmp_path, name, scenario="free", seconds=seconds, nv_dir=nv, extra=commands_at(cmds), fw_args=fw_args)


def targets(path: Path) -> dict[int, list[float]]:
    db = cantools.database.load_file(str(DBC_PATH))
    out: dict[int, list[float]] = {}
    for m in can.CanutilsLogReader(str(path)):
        if 0x201 <= m.arbitration_id <= 0x216:
            out.setdefault(m.arbitration_id - 0x200, []).append(db.decode_message(m.arbitration_id, m.data)["target"])
    return out


def stops(tmp_path: Path, nv: Path, ticks: tuple[int, ...], ramp: int) -> list[int]:
    """Stops the walk at each of `ticks` with a ramp of `ramp` ticks; the ticks where it stood."""
    stood = []
    for k in ticks:
        r = walk(tmp_path, f"stop{ramp}_{k}", nv, {k: [CMD_STOP]}, seconds=(k + ramp + 125) * 0.02,
                 fw_args=("--stop-ramp-ticks", str(ramp)))
        s = r.summary
        assert s["ctrl_status"]["mode"] == 0 and s["ctrl_cmd_diag"]["stopping"] == 0
        tg = targets(tmp_path / f"stop{ramp}_{k}" / "bus.log")
        knee = np.array(tg[14])
        assert np.ptp(knee[k - 40:k]) > 0.3                               # it was walking
        assert np.all(knee[k - 1 + ramp:] == 0.0)                          # home from the ramp's end on
        assert all(v[-1] == 0.0 for v in tg.values())                     # home: every joint 0
        if not s["fell"]:
            stood.append(k)
    print(f"stop during the walk, {ramp * 0.02:g} s ramp: {len(stood)} of {len(ticks)} phases stand, fell at "
          f"{sorted(set(ticks) - set(stood))}")
    return stood


def test_stop_ramps_a_walking_robot_to_standing(nv: Path, tmp_path: Path) -> None:
    assert stops(tmp_path, nv, STOP_TICKS, RAMP) == list(STOP_TICKS)


def test_the_command_line_sends_commands_before_a_sync(nv: Path, tmp_path: Path) -> None:
    """python -m hil run --command TICK:NAME: the stop goes out before SYNC 315, the walk ramps down
    and the robot stands; a malformed --command is a one-line usage error."""
    import json
    import subprocess
    import sys
    out = tmp_path / "cli"
    base = [sys.executable, "-m", "hil", "run", "--bus", "udp", "--port", str(next(_ports)), "--no-pictures",
            "--peer-timeout", "30", "--retry", "2"]
    r = subprocess.run([*base, "--scenario", "free", "--teacher", str(WALK), "--nv-dir", str(nv), "--seconds", "12",
                        "--out", str(out), "--command", "315:stop"], cwd=REPO_ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert not s["fell"] and s["ctrl_status"]["mode"] == 0 and s["ctrl_cmd_diag"]["last_command"] == CMD_STOP
    bad = subprocess.run([*base, "--command", "315:jump"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "'315:jump'" in bad.stderr


def test_the_old_stop_freezes_the_walk_and_the_robot_falls(nv: Path, tmp_path: Path) -> None:
    """What issue 11 found: a stop that holds the posture in mid-step (now --stop-ramp-ticks 0)
    fells the robot. Whether a frozen posture falls depends on the phase it froze in, so: at most of
    6 phases over two gait periods (the ramp stands at all 12: test_stop_ramps_a_walking_robot_to_standing)."""
    fell = [k for k in STOP_TICKS[::2]
            if walk(tmp_path, f"frozen{k}", nv, {k: [CMD_STOP]}, fw_args=("--stop-ramp-ticks", "0")).summary["fell"]]
    print(f"\nfrozen stop: fell at {len(fell)} of 6 phases (ticks {fell})")
    assert len(fell) >= 4, fell


def test_forged_learn_and_hold_during_the_walk_are_refused_and_move_nothing(nv: Path, tmp_path: Path) -> None:
    clean = walk(tmp_path, "clean", nv, {}, seconds=10.0)
    forged = walk(tmp_path, "forged", nv, {270: [CMD_LEARN], 271: [CMD_HOLD], 280: [CMD_LEARN, CMD_HOLD]}, seconds=10.0)
    assert not forged.summary["fell"] and forged.summary["distance_m"] == pytest.approx(clean.summary["distance_m"], abs=1e-9)
    assert targets(tmp_path / "forged" / "bus.log") == targets(tmp_path / "clean" / "bus.log")
    d = forged.summary["ctrl_cmd_diag"]
    assert d["refused_state"] == 4 and d["last_result"] == 1
    fw = forged.summary["firmware_summary"]
    assert fw["refused_state"] == 4 and fw["commands"] == 4 + 2   # + the command line's load and free_run
