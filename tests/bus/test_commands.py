"""The command policy against the real process: cpgwalk-fw in lockstep on the loopback UDP bus, the
Python peer (tests/bus/peer.py) as the simulator side.

The expected answer of every (command, state) pair is read from the table in
firmware/app/README.md, so the table an operator reads is the table tested; what the answer does
is read off the frames with cantools and the DBC: CTRL_DIAG_CMD's result and counts, the EMCY
answer, the mode and hold bit of CTRL_STATUS, every servo target (a refused command leaves all of
them bit-identical to a run without it), the stop ramp against smoothstep, the parameter file's
bytes.
"""
from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import pytest

from tests.bus import dbc_map
from tests.bus.build_util import ROOT, build_firmware
from tests.bus.fwproc import firmware, fresh_port
from tests.bus.loopback import DEFAULT_GROUP, udp_bus
from tests.bus.peer import ID_CMD, Peer, Tick, msg, sine_teacher

README = ROOT / "firmware" / "app" / "README.md"
DB = dbc_map.load_db()
DIAG_CMD = DB.get_message_by_name("CTRL_DIAG_CMD")
STATUS = DB.get_message_by_name("CTRL_STATUS")
EMCY = DB.get_message_by_name("EMCY_CTRL")
CMD = {str(n): v for v, n in DB.get_message_by_name("CTRL_CMD").get_signal_by_name("command").choices.items()}
RESULT = {str(n): v for v, n in DIAG_CMD.get_signal_by_name("last_result").choices.items()}
COUNT = {RESULT[k]: k for k in ("refused_state", "refused_unlearned", "refused_stale", "refused_arg", "refused_queue")}
COUNT[RESULT["failed"]] = "failed"
# the table's words -> CTRL_DIAG_CMD.last_result
WORD = {"accepted": "accepted", "state": "refused_state", "unlearned": "refused_unlearned", "stale": "refused_stale"}
EMCY_ANSWER = 0xFF00
SPACING = 6        # ticks between test commands: more than the 100 ms (5 tick) EMCY inhibit time
RAMP = 250         # ctrl_default_config's stop_ramp_ticks
TEACHER = sine_teacher({"rlj3": (3000, 2000), "rlj4": (-6000, 3000), "rlj5": (2000, 1500),
                        "llj3": (3000, -2000), "llj4": (-6000, -3000), "llj5": (2000, -1500)}, 13.0)


@pytest.fixture(scope="module", autouse=True)
def built() -> None:
    build_firmware()


def policy() -> tuple[list[str], dict[tuple[str, str], str]]:
    """The README's table: its states (columns) and (command, state) -> expected last_result."""
    lines = README.read_text().splitlines()
    (start,) = [i for i, ln in enumerate(lines) if ln.startswith("| command |")]
    states = [c.strip() for c in lines[start].strip().strip("|").split("|")][1:]
    out: dict[tuple[str, str], str] = {}
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        cells = [c.strip() for c in ln.strip().strip("|").split("|")]
        for st, cell in zip(states, cells[1:]):
            m = re.match(r"[a-z]+", cell)
            assert m and m.group(0) in WORD, f"{README}: cell {cells[0]}/{st} is {cell!r}"
            out[(cells[0], st)] = WORD[m.group(0)]
    assert {c for c, _ in out} == set(CMD), "the table must have a row for every CTRL_CMD command"
    return states, out


STATES, POLICY = policy()


def diag_cmd(t: Tick) -> Optional[dict[str, int]]:
    return None if t.diag_cmd is None else DIAG_CMD.decode(t.diag_cmd, decode_choices=False)


def status(t: Tick) -> dict[str, int]:
    return STATUS.decode(t.status, decode_choices=False, scaling=False)


def emcys(t: Tick) -> list[dict[str, int]]:
    return [EMCY.decode(e, decode_choices=False) for e in t.emcy]


# ---------------------------------------------------------------------------------------- runs
@dataclass
class Run:
    ticks: list[Tick]
    sent: dict[int, list[tuple[int, int]]]   # tick -> commands sent just before its SYNC
    summary: dict[str, int]
    stderr: str

    def at(self, k: int) -> Tick:
        return self.ticks[k - 1]

    def targets(self) -> list[dict[int, int]]:
        return [t.targets for t in self.ticks]


Script = Callable[[Peer, int], list[tuple[int, int]]]


def run(n: int, *args: str, teacher: bool = False, script: Optional[Script] = None,
        servo_states: Optional[Callable[[int], bool]] = None, flood: Optional[Callable[[Peer, int], None]] = None,
        binary: Optional[Path] = None) -> Run:
    """n lockstep ticks of cpgwalk-fw (extra options `args`); script(peer, k) gives the commands to
    send before SYNC k (it sees the answers so far in peer.ticks)."""
    port = fresh_port()
    bus = udp_bus(port=port)
    sent: dict[int, list[tuple[int, int]]] = {}

    def extra(peer: Peer, k: int) -> None:
        echo = peer.ticks[-1].counter if peer.ticks else 0
        for cmd, arg in (script(peer, k) if script else []):
            peer.send(msg(ID_CMD, bytes([cmd, arg, echo])))
            sent.setdefault(k, []).append((cmd, arg))
        if flood is not None:
            flood(peer, k)

    try:
        with firmware("--bus", "udp", "--channel", DEFAULT_GROUP, "--port", str(port), "--lockstep",
                      "--ticks", str(n), *args, binary=binary) as fw:
            peer = Peer(bus, port=port)
            peer.wait_boot(5.0)
            peer.run_lockstep(n, teacher=TEACHER if teacher else None, states=servo_states, extra=extra)
            rc = fw.wait(10.0)
            assert rc == 0, fw.stderr
            return Run(peer.ticks, sent, fw.summary(), fw.stderr)
    finally:
        bus.shutdown()


@dataclass
class State:
    """How to bring the controller into one of the README's states, and to see that it is there."""
    args: tuple[str, ...] = ()
    teacher: bool = False
    enter: dict[int, list[tuple[int, int]]] = field(default_factory=dict)   # tick -> commands
    servo_states: Optional[Callable[[int], bool]] = None
    ready: Callable[[list[Tick]], bool] = lambda ticks: len(ticks) >= 3
    budget: int = 20   # ticks within which it must be ready


def last_diag_cmd(ticks: list[Tick]) -> Optional[dict[str, int]]:
    for t in reversed(ticks):
        d = diag_cmd(t)
        if d is not None:
            return d
    return None


def mode_is(m: int) -> Callable[[list[Tick]], bool]:
    return lambda ticks: len(ticks) >= 3 and status(ticks[-1])["mode"] == m


def held(ticks: list[Tick]) -> bool:
    return len(ticks) >= 3 and status(ticks[-1])["hold"] == 1


def learned_idle(ticks: list[Tick]) -> bool:
    d = last_diag_cmd(ticks)
    return bool(ticks) and status(ticks[-1])["mode"] == 0 and d is not None and d["learned"] == 1


def stopping(ticks: list[Tick]) -> bool:
    d = last_diag_cmd(ticks)
    return d is not None and d["stopping"] == 1


def make_states(nv: Path) -> dict[str, State]:
    load = ("--load", "0", "--nv-dir", str(nv))
    return {
        "idle": State(args=("--nv-dir", str(nv))),
        "idle, learned": State(args=("--nv-dir", str(nv)), enter={2: [(CMD["load"], 0)]}, ready=learned_idle),
        "learning": State(args=("--learn",), teacher=True, ready=mode_is(1)),
        "locked": State(args=("--learn",), teacher=True, ready=mode_is(2), budget=1200),
        "free": State(args=load, ready=mode_is(3)),
        "stopping": State(args=load, enter={4: [(CMD["stop"], 0)]}, ready=stopping),
        "held": State(args=("--nv-dir", str(nv)), enter={2: [(CMD["hold"], 0)]}, ready=held),
        # free, then every servo state stops from tick 8: the watchdog (3 ticks) trips at tick 10
        "watchdog": State(args=load, servo_states=lambda k: k < 8, ready=held),
    }


@dataclass
class Driven:
    run: Run
    ready_at: int                    # the first tick of the state (commands start here)
    cmd_ticks: list[int]             # where each test command went


def drive(state: State, cmds: list[tuple[int, int]], after: int = 4, tail: int = 0) -> Driven:
    """Enters `state`, then sends `cmds` one every SPACING ticks, then runs `after` ticks more (or
    `tail` more than that when an effect needs time)."""
    n = state.budget + SPACING * max(len(cmds), 1) + after + tail
    box: dict[str, Any] = {"ready": None, "i": 0, "ticks": []}

    def script(peer: Peer, k: int) -> list[tuple[int, int]]:
        out = list(state.enter.get(k, []))
        if box["ready"] is None and state.ready(peer.ticks) and k > max(state.enter, default=0):
            box["ready"] = k
        r = box["ready"]
        if r is not None and (k - r) % SPACING == 0 and box["i"] < len(cmds):
            out.append(cmds[box["i"]])
            box["ticks"].append(k)
            box["i"] += 1
        return out

    r = run(n, *state.args, teacher=state.teacher, script=script, servo_states=state.servo_states)
    assert box["ready"] is not None and box["ready"] <= state.budget, f"state not reached within {state.budget} ticks"
    assert box["i"] == len(cmds)
    return Driven(r, box["ready"], box["ticks"])


# ------------------------------------------------------------------------------ a learned slot
@pytest.fixture(scope="module")
def learned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A parameter slot (slot 0) learned to the end: learn the teacher until the controller says
    it is no longer needed (it goes free by itself), then store. The store before that point is
    refused: nothing learned yet."""
    nv = tmp_path_factory.mktemp("nv")
    box: dict[str, Any] = {"stored": None, "early": None}

    def script(peer: Peer, k: int) -> list[tuple[int, int]]:
        if k == 1:
            return [(CMD["learn"], 0)]
        if k == 100:
            box["early"] = k
            return [(CMD["store"], 0)]
        st = status(peer.ticks[-1]) if peer.ticks else None
        if box["stored"] is None and st is not None and st["teacher_needed"] == 0 and st["mode"] == 3:
            box["stored"] = k
            return [(CMD["store"], 0)]
        return []

    r = run(3200, "--nv-dir", str(nv), teacher=True, script=script)
    assert box["stored"] is not None, "learning did not finish within 3200 ticks"
    early = diag_cmd(r.at(100))
    assert early is not None and early["last_command"] == CMD["store"] and early["last_result"] == RESULT["refused_unlearned"]
    done = diag_cmd(r.at(box["stored"]))
    assert done is not None and done["last_result"] == RESULT["accepted"] and done["learned"] == 1
    assert (nv / "cpg_params_0.bin").stat().st_size > 1000
    assert r.summary["refused_unlearned"] == 1 and r.summary["commands_failed"] == 0
    return nv


@pytest.fixture()
def nv(learned: Path, tmp_path: Path) -> Path:
    """A private copy of the learned slot (tests store into it)."""
    d = tmp_path / "nv"
    shutil.copytree(learned, d)
    return d


# ------------------------------------------------------------------------- the table, cell by cell
def check_answer(r: Run, k: int, cmd: int, want: str, prev: Optional[dict[str, int]]) -> dict[str, int]:
    """Tick k handled `cmd`: CTRL_DIAG_CMD says `want`, the count of that reason rose by one, and a
    refusal is answered by EMCY 0xFF00 | reason with the command as info."""
    d = diag_cmd(r.at(k))
    assert d is not None, f"tick {k}: no CTRL_DIAG_CMD after a command"
    assert (d["last_command"], d["last_result"]) == (cmd, RESULT[want]), (k, d)
    for code, name in COUNT.items():
        before = prev[name] if prev else 0
        assert d[name] == before + (1 if code == RESULT[want] else 0), (k, name, d)
    answers = [e for e in emcys(r.at(k)) if e["error_code"] & 0xFF00 == EMCY_ANSWER]
    if want == "accepted":
        assert not answers, (k, answers)
    else:
        assert [(e["error_code"], e["info"], e["counter"]) for e in answers] == [
            (EMCY_ANSWER | RESULT[want], cmd, r.at(k).counter)], (k, answers)
    return d


@pytest.mark.parametrize("state", STATES)
def test_refused_commands_are_answered_and_change_nothing(state: str, nv: Path) -> None:
    """Every command the table refuses in this state, one after another: each is answered (result,
    count, EMCY) and nothing moves: every target, control bit and status equals a run without them."""
    st = make_states(nv)[state]
    cmds = [(CMD[c], 0) for c in CMD if POLICY[(c, state)] != "accepted"]
    if not cmds:
        pytest.skip(f"nothing is refused in state {state}")
    before = (nv / "cpg_params_0.bin").read_bytes()
    with_cmds = drive(st, cmds)
    without = drive(st, [])
    assert with_cmds.ready_at == without.ready_at
    prev = last_diag_cmd(with_cmds.run.ticks[:with_cmds.ready_at - 1])
    for k, (cmd, _) in zip(with_cmds.cmd_ticks, cmds):
        name = next(c for c, v in CMD.items() if v == cmd)
        prev = check_answer(with_cmds.run, k, cmd, POLICY[(name, state)], prev)
    n = len(without.run.ticks)
    assert [t.targets for t in with_cmds.run.ticks[:n]] == [t.targets for t in without.run.ticks]
    assert [t.control for t in with_cmds.run.ticks[:n]] == [t.control for t in without.run.ticks]
    assert [t.status for t in with_cmds.run.ticks[:n]] == [t.status for t in without.run.ticks]
    assert (nv / "cpg_params_0.bin").read_bytes() == before   # a refused store never touches the slot
    for k in ("refused_state", "refused_unlearned", "refused_stale"):
        assert with_cmds.run.summary[k] == sum(1 for c in CMD if POLICY[(c, state)] == k)
    # the first refusal's line names the command and why; the ones within the next second (50
    # ticks) are only counted (rate limit, test_log_lines_are_rate_limited_under_floods)
    first = [ln for ln in with_cmds.run.stderr.splitlines() if ": command refused: " in ln]
    assert len(first) == 1 and f"a={cmds[0][0]} " in first[0], with_cmds.run.stderr


def smoothstep(x: float) -> float:
    return x * x * (3.0 - 2.0 * x)


def check_ramp(r: Run, base: list[dict[int, int]], k0: int, held_from: Optional[int] = None) -> None:
    """From tick k0 (ramp step 1) every target is (1 - smoothstep(i / RAMP)) * base (home is 0),
    base the gait's target of that tick (a run without the stop) or a held posture; at step RAMP
    the posture is home and the CPG idle."""
    for i in range(1, RAMP + 1):
        t = r.at(k0 + i - 1)
        w = 1.0 - smoothstep(i / RAMP) if i < RAMP else 0.0
        b = base[k0 + i - 2]
        for node, v in t.targets.items():
            assert abs(v - w * b[node]) <= 2.0, (k0 + i - 1, node, v, w * b[node])
    end = r.at(k0 + RAMP - 1)
    assert all(v == 0 for v in end.targets.values()) and status(end)["mode"] == 0
    d = diag_cmd(end)
    assert d is not None and d["stopping"] == 0   # the end of the ramp is reported
    for t in r.ticks[k0 + RAMP - 1:]:
        assert all(v == 0 for v in t.targets.values()) and status(t)["mode"] == 0


def accepted_cases() -> list[tuple[str, str]]:
    return [(c, s) for (c, s), want in POLICY.items() if want == "accepted"]


@pytest.mark.parametrize("cmd,state", accepted_cases(), ids=lambda x: x.replace(", ", "-"))
def test_accepted_command_does_what_the_table_says(cmd: str, state: str, nv: Path) -> None:
    st = make_states(nv)[state]
    arg = 1 if cmd in ("store", "load") else 0
    if cmd == "load":
        shutil.copy(nv / "cpg_params_0.bin", nv / "cpg_params_1.bin")
    d = drive(st, [(CMD[cmd], arg)], tail=RAMP + 6 if cmd == "stop" else 0)
    r, (k,) = d.run, d.cmd_ticks
    check_answer(r, k, CMD[cmd], "accepted", last_diag_cmd(r.ticks[:k - 1]))
    s, s_before = status(r.at(k)), status(r.at(k - 1))
    dc = diag_cmd(r.at(k))
    assert dc is not None
    if cmd == "learn":
        assert s["mode"] == 1 and dc["learned"] == 0
    elif cmd == "free_run":
        assert s["mode"] == 3 and all(status(t)["mode"] == 3 for t in r.ticks[k:])
    elif cmd == "load":
        assert s["mode"] == 0 and dc["learned"] == 1
    elif cmd == "store":
        blob = (nv / "cpg_params_1.bin").read_bytes()
        assert len(blob) == len((nv / "cpg_params_0.bin").read_bytes()) and blob[:4] == b"CPG1"
        back = drive(State(args=("--load", "1", "--nv-dir", str(nv)), ready=mode_is(3)), [])
        assert all(status(t)["mode"] == 3 for t in back.run.ticks)   # what was stored plays
    elif cmd == "hold":
        assert s["hold"] == 1 and all(set(t.control.values()) == {0x03} for t in r.ticks[k - 1:])
        assert all(t.targets == r.at(k - 1).targets for t in r.ticks[k - 1:])
    elif cmd == "resume":
        assert s_before["hold"] == 1 and s["hold"] == 0 and set(r.at(k).control.values()) == {0x01}
        assert not emcys(r.at(k))   # a hold by command is no error: no "error reset"
    elif cmd == "stop":
        ref = drive(st, [], tail=RAMP + 6)
        if state in ("learning", "locked", "free"):
            assert dc["stopping"] == 1
            check_ramp(r, ref.run.targets(), k)
        elif state == "stopping":   # the ramp that runs goes on as if nothing came
            assert r.targets() == ref.run.targets()[:len(r.ticks)]
        elif state == "watchdog":   # the CPG stops now; the ramp from the held posture waits for resume
            assert s["mode"] == 0 and s["hold"] == 1
            assert all(t.targets == r.at(k - 1).targets for t in r.ticks[k - 1:])
        else:   # at rest: nothing to ramp
            assert s["mode"] == 0 and dc["stopping"] == 0 and r.targets() == ref.run.targets()[:len(r.ticks)]


# ----------------------------------------------------------------------------- the findings
def test_forged_resume_each_tick_cannot_release_a_stale_servo_hold(nv: Path) -> None:
    """Free walking; every servo state stops from tick 20 to 59; a forged resume before every SYNC
    from tick 15 to 80. The watchdog trips at 22 and the hold stays until the servos answer again
    (tick 60); every resume in between is refused as stale and counted; the stale servos' missing
    states keep being counted as lost (no command resets them)."""
    n = 80
    r = run(n, "--load", "0", "--nv-dir", str(nv), servo_states=lambda k: not 20 <= k < 60,
            script=lambda peer, k: [(CMD["resume"], 0)] if k >= 15 else [])
    st = {k: status(r.at(k)) for k in range(1, n + 1)}
    assert [k for k in st if st[k]["hold"]] == list(range(22, 60))
    held_targets = r.at(21).targets
    assert all(r.at(k).targets == held_targets and set(r.at(k).control.values()) == {0x03} for k in range(22, 60))
    assert r.at(60).targets != held_targets and set(r.at(60).control.values()) == {0x01}
    results = {k: diag_cmd(r.at(k))["last_result"] for k in range(15, n + 1)}  # type: ignore[index]
    assert {k for k, v in results.items() if v == RESULT["refused_stale"]} == set(range(23, 60))
    assert results[60] == RESULT["accepted"]
    assert {k for k, v in results.items() if v == RESULT["refused_state"]} == set(range(15, 23)) | set(range(61, n + 1))
    d59 = diag_cmd(r.at(59))
    assert d59 is not None and d59["refused_stale"] == 37
    assert r.summary["refused_stale"] == 37 and r.summary["watchdog_trips"] == 1
    # the trip's EMCY, the refusals' answers (at most one per 5 ticks), the error reset at 60
    codes = {k: [e["error_code"] for e in emcys(r.at(k))] for k in range(1, n + 1)}
    assert codes[22] == [0x8250] and codes[60] == [0x0000]
    answered = [k for k in range(23, 60) if codes[k] == [EMCY_ANSWER | RESULT["refused_stale"]]]
    assert all(b - a >= 5 for a, b in zip(answered, answered[1:])) and len(answered) >= 37 // 5
    assert all(e["error_register"] == 0x11 for k in answered for e in emcys(r.at(k)))
    lost = [int.from_bytes(r.at(k).diag[2:4], "little") for k in (30, 59)]  # type: ignore[index]
    assert lost == [11 * 22, 40 * 22]


def test_store_never_overwrites_a_slot_without_learned_parameters(nv: Path) -> None:
    """store from idle, from learning, and from free after a free_run forced while still locked
    (a controller that never learned to the end): the slot's bytes do not change."""
    blob = nv / "cpg_params_0.bin"
    before = blob.read_bytes()
    idle = drive(State(args=("--nv-dir", str(nv))), [(CMD["store"], 0)])
    learning = drive(State(args=("--learn", "--nv-dir", str(nv)), teacher=True, ready=mode_is(1)), [(CMD["store"], 0)])
    forced = drive(State(args=("--learn", "--nv-dir", str(nv)), teacher=True, ready=mode_is(2), budget=1200),
                   [(CMD["free_run"], 0), (CMD["store"], 0)])
    assert blob.read_bytes() == before and sorted(p.name for p in nv.iterdir()) == ["cpg_params_0.bin"]
    for d in (idle, learning):
        assert diag_cmd(d.run.at(d.cmd_ticks[0]))["last_result"] == RESULT["refused_unlearned"]  # type: ignore[index]
    free_k, store_k = forced.cmd_ticks
    assert status(forced.run.at(free_k))["mode"] == 3
    assert diag_cmd(forced.run.at(store_k))["last_result"] == RESULT["refused_unlearned"]  # type: ignore[index]
    assert "store with nothing learned, slot untouched" in idle.run.stderr


def test_soft_start_handover_load_with_free_run_in_one_tick(nv: Path) -> None:
    """While learning (the teacher passes through), load alone is refused (it would freeze the
    robot in mid-step); load + free_run in the same tick is the handover and goes free at once."""
    learning = State(args=("--learn", "--nv-dir", str(nv)), teacher=True, ready=mode_is(1))
    alone = drive(learning, [(CMD["load"], 0)])
    k = alone.cmd_ticks[0]
    assert diag_cmd(alone.run.at(k))["last_result"] == RESULT["refused_state"]  # type: ignore[index]
    assert all(status(t)["mode"] == 1 for t in alone.run.ticks[k - 1:])
    box: dict[str, int] = {}

    def pair(peer: Peer, k: int) -> list[tuple[int, int]]:
        if k == 10:
            box["k"] = k
            return [(CMD["load"], 0), (CMD["free_run"], 0)]
        return []

    r = run(20, "--learn", "--nv-dir", str(nv), teacher=True, script=pair)
    assert all(status(t)["mode"] == 1 for t in r.ticks[:9]) and all(status(t)["mode"] == 3 for t in r.ticks[9:])
    d = diag_cmd(r.at(10))
    assert d is not None and (d["last_command"], d["last_result"], d["learned"]) == (CMD["free_run"], 0, 1)
    assert r.summary["commands"] == 3 and sum(r.summary[f"refused_{x}"] for x in ("state", "unlearned", "stale", "arg", "queue")) == 0


def test_arguments_and_the_queue(nv: Path) -> None:
    """Slot 4, a nonzero argument where none is taken, and a tenth command in one tick: refused as
    arg / queue, in every state (here idle)."""
    def script(peer: Peer, k: int) -> list[tuple[int, int]]:
        return {3: [(CMD["store"], 4)], 9: [(CMD["load"], 200)], 15: [(CMD["hold"], 1)],
                21: [(CMD["stop"], 0)] * 10}.get(k, [])

    r = run(30, "--nv-dir", str(nv), script=script)
    for k, cmd in ((3, CMD["store"]), (9, CMD["load"]), (15, CMD["hold"])):
        d = diag_cmd(r.at(k))
        assert d is not None and (d["last_command"], d["last_result"]) == (cmd, RESULT["refused_arg"])
        assert [e["error_code"] for e in emcys(r.at(k))] == [EMCY_ANSWER | RESULT["refused_arg"]]
    assert status(r.at(15))["hold"] == 0
    # 10 stops in one tick: 8 queued (and done), 2 dropped at reception and counted
    d = diag_cmd(r.at(21))
    assert d is not None and d["refused_queue"] == 2 and d["refused_arg"] == 3
    assert r.summary["refused_queue"] == 2 and r.summary["commands"] == 13
    assert sorted(p.name for p in nv.iterdir()) == ["cpg_params_0.bin"]


def test_log_lines_are_rate_limited_under_floods() -> None:
    """20000 EMCY frames from a servo node (100 before every SYNC for 200 ticks = 4 s) and 20
    forged commands before every SYNC (8 refused, 12 dropped, per tick): the firmware counts all of
    them and writes a bounded number of lines - per kind the first at once, then one a second
    (50 ticks) with the count not shown."""
    n, per_tick = 200, 100
    emcy = msg(0x08D, bytes([0x10, 0x82, 0x11, 0x00, 0x00, 0, 0, 0]))   # rlj3: EMCY 0x8210

    def flood(peer: Peer, k: int) -> None:
        for _ in range(per_tick):
            peer.bus.send(emcy)   # not logged by the peer: 20000 frames

    r = run(n, script=lambda peer, k: [(CMD["resume"], 0)] * 20, flood=flood)
    assert r.summary["emcy_rx"] == n * per_tick
    assert r.summary["refused_state"] == n * 8 and r.summary["refused_queue"] == n * 12
    lines = r.stderr.splitlines()
    kinds = {k: sum(1 for ln in lines if k in ln) for k in (
        "rx: EMCY from a node", "EMCY from nodes, lines not shown", ": command refused: ",
        "commands refused, lines not shown", "rx: command queue full", "commands dropped (queue full), lines not shown")}
    seconds = n // 50
    assert kinds["rx: EMCY from a node"] == 1 and kinds[": command refused: "] == 1 and kinds["rx: command queue full"] == 1
    for key in ("EMCY from nodes, lines not shown", "commands refused, lines not shown",
                "commands dropped (queue full), lines not shown"):
        assert 1 <= kinds[key] <= seconds + 1, (key, kinds)
    assert len(lines) <= 5 * (seconds + 1) + 5 and len(r.stderr) < 8000, r.stderr[-2000:]
    # the "not shown" counts add up: every EMCY is either the logged one or counted in a line
    shown = [int(m.group(1)) for m in re.finditer(r"EMCY from nodes, lines not shown \(.*\): a=(\d+)", r.stderr)]
    assert 1 + sum(shown) <= n * per_tick
    print(f"flood: {n * per_tick} EMCY frames and {n * 20} commands in {n} ticks -> {len(lines)} stderr lines, "
          f"{len(r.stderr)} bytes")
