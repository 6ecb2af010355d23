"""One HIL run: bus, firmware process, simulated robot in lockstep, a scenario, the record.

`run_hil(RunConfig(...))` returns a `RunResult`; `python -m hil run` is its command line. Every exit
path ends the firmware process by its PID and closes the bus; the bus log is renamed into place
only after a complete run (a failed run leaves `bus.log.failed`, never a partial `bus.log`). The
earlier run's outputs in the same folder are first moved into `<out>/previous/` (hil/outputs.py),
so a folder never mixes two runs. SIGINT, SIGTERM and SIGHUP (under hil.signals.handled(), as the
command line runs it) end the tick loop at the next tick boundary: the firmware is stopped (its
summary kept), the log kept as `bus.log.failed`, summary.json written, `RunResult.interrupted`
says which signal.
"""
from __future__ import annotations

import dataclasses
import json
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from hil import outputs, signals
from hil.busselect import BusChoice, pick_bus
from hil.firmware import FW_BIN, Firmware
from hil.report import pictures, summary_lines
from hil.scenario import Scenario, TeacherSource
from sim.bus.buslog import BusLog
from sim.bus.lockstep import LockstepDriver, LockstepError, TickAnswer
from sim.bus.nodes import BusNodes
from sim.base import atomic
from sim.base.robot import SIMSPARK_CYCLE_S, TICK_S
from sim.bus.protocol import Protocol
from sim.bus.slaved import SlavedDriver
from sim.bus.transport import open_bus
from sim.record import Recorder
from sim.rollout import outcome
from sim.world import SimulationError, World

DEFAULT_JOINTS = ("rlj3", "rlj4", "rlj5", "llj3", "llj4", "llj5")   # the firmware's default CPG joints
# what a run writes into its folder (the firmware's store, <out>/nv, is not a run output: it keeps
# learned parameters from run to run, as a controller's flash would)
RUN_OUTPUTS = ("bus.log", "bus.log.failed", "run.npz", "summary.json", "firmware.log",
               "strip.png", "path.png", "status.png", "run.gif")


@dataclasses.dataclass
class RunConfig:
    scenario: str = "stand"
    seconds: float = 5.0
    bus: str = "auto"                  # auto, udp, or a SocketCAN interface
    port: int = 43113
    group: str = "239.74.163.2"
    teacher: Optional[Path] = None     # CSV; None: teachers.default_teacher()
    out: Path = Path("out/hil")
    nv_dir: Optional[Path] = None      # where store/load keep learned parameters (default <out>/nv)
    store_slot: Optional[int] = 0      # learn: store the learned parameters here at the switch
    load_slot: int = 0                 # free: load from here
    settle_s: float = 1.0
    tick_s: float = TICK_S
    retry_s: float = 0.4
    peer_timeout_s: float = 1.0
    connect_timeout_s: float = 10.0
    fw_binary: Path = FW_BIN
    fw_args: tuple[str, ...] = ()
    pictures: bool = True
    gif: bool = False
    kill_firmware_at: Optional[int] = None   # fault injection: signal the firmware just before this tick
    kill_signal: int = 9                      # SIGKILL (dies) or SIGSTOP (alive but silent)
    realtime: bool = False                    # the firmware produces SYNC on its own clock (not lockstep)
    external_controller: bool = False         # do not start cpgwalk-fw: a controller is already on the bus
    progress: bool = True
    # start conditions and hooks (lockstep only; hil/demo.py uses them)
    heading_deg: float = 0.0                  # beam heading of the robot
    start_posture: Optional[dict[str, float]] = None   # settle in this posture (default: the teacher's first / 0)
    plant_wrap: Optional[Callable[[Any], Any]] = None  # world -> the Plant the drives act on (e.g. hil.gantry)
    before_tick: Optional[Callable[[int, Any], None]] = None   # (k, world) before tick k, e.g. a push
    stop_when: Optional[Callable[[Any], bool]] = None  # world -> True ends the run early (not an error)
    store_phase: Optional[float] = None       # learn: store at this teacher phase after the switch (scenario.py)
    extra: Optional[Callable[[int, int, float], list]] = None   # (k, echo, t) -> more frames before SYNC k
    fw_load: Optional[bool] = None            # free: start cpgwalk-fw with --load (default yes)
    world_options: Optional[Any] = None       # sim.options.WorldOptions for --sim ode (default: the server's)
    # which simulator the drives act on: "ode" (ours, ground truth) or "simspark" (a running
    # rcssserver3d through sim.simspark.server_world; pose estimated; its cycle paces the lockstep)
    # the controller's CANopen start-up of the drives (cpgwalk-fw --canopen-boot): full (NMT reset,
    # SDO configuration, CiA 402 enable), enable (drives that stored their configuration), none
    # (drives already enabled). The simulated drives power up accordingly.
    canopen_boot: str = "full"
    sim: str = "ode"
    server_host: str = "127.0.0.1"
    server_port: int = 3100
    server_mode: str = "auto"                 # auto (probe), sync, realtime
    server_timeout_s: float = 2.0             # no message from the server for this long ends the run
    server_monitor_port: Optional[int] = None  # the server's monitor port: ground truth, PlayOn, placement (None: estimate only)
    server_start: Optional[tuple[float, float, float]] = None   # field x, y, heading deg (default: the lane start)
    server_launch: bool = False               # start an installed rcssserver3d for this run (sim.simspark.server)
    server_play_mode: str = "PlayOn"          # set over the monitor at the start (BeforeKickOff: the referee moves players)
    blend_in_s: Optional[float] = None        # play/learn: settle standing, blend into the teacher over this
    #                                           (None: the teacher's ramp on the server, 0 = settle in its first posture on ode)


@dataclasses.dataclass
class RunResult:
    ok: bool
    error: Optional[str]
    summary: dict[str, Any]
    lines: list[str]
    log_path: Optional[Path]
    firmware_pid: Optional[int] = None
    trace: list = dataclasses.field(default_factory=list)   # per tick: t, mode, omega, K, error, targets, teacher
    interrupted: Optional[int] = None   # the signal that ended the run (hil/signals.py), if one did


def _teacher(cfg: RunConfig) -> tuple[TeacherSource, str]:
    from teachers import default_teacher
    from teachers.playback import LoopedTeacher
    from teachers.teacher_file import check_ticks, read_teacher
    path = cfg.teacher if cfg.teacher is not None else default_teacher()
    tch = read_teacher(path)
    check_ticks(tch, cfg.tick_s)   # the controller sees the teacher once per tick
    return TeacherSource(LoopedTeacher(tch), tch.joints), str(path)


def _atomic_json(path: Path, data: Any) -> None:
    atomic.write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


SIMS = ("ode", "simspark")


def check_step(world_dt: float, tick_s: float) -> None:
    """The lockstep drivers advance the world one physics step per controller tick, so its step
    must be the tick (a 10 ms world under a 20 ms tick would walk at half speed, silently)."""
    if abs(world_dt - tick_s) > 1e-12:
        raise ValueError(f"the world's physics step is {world_dt:g} s but the controller's tick is {tick_s:g} s: "
                         f"hil run advances one step per tick, so they must be equal (sim.options.WorldOptions.dt)")


def _server_world(cfg: RunConfig) -> Any:
    """The running rcssserver3d's NAO with the World API the run uses (sim/simspark/server_world.py).
    Nothing connects before its reset(). Lockstep only: the server's cycle paces the ticks (sync mode:
    the server waits for our answer; real time: every 20 ms, and SYNC follows the server's cycle).
    With a monitor port the server's own ground truth measures the run and places the robot."""
    from sim.simspark.device import SimSparkDevice
    from sim.simspark.monitor import MonitorClient
    from sim.simspark.server_world import SimSparkWorld
    if cfg.realtime:
        raise ValueError("--realtime cannot drive the server: its own cycle paces the bus (the bridge sends "
                         "SYNC once per server cycle); run without --realtime")
    if abs(cfg.tick_s - SIMSPARK_CYCLE_S) > 1e-9:
        raise ValueError(f"the server's cycle is {SIMSPARK_CYCLE_S * 1000:g} ms; the tick must be {SIMSPARK_CYCLE_S} s, "
                         f"got {cfg.tick_s}")
    mon = (MonitorClient(cfg.server_host, cfg.server_monitor_port, timeout=cfg.server_timeout_s)
           if cfg.server_monitor_port is not None else None)
    fxy = None if cfg.server_start is None else (cfg.server_start[0], cfg.server_start[1])
    return SimSparkWorld(SimSparkDevice(cfg.server_host, cfg.server_port, mode=cfg.server_mode,
                                        timeout=cfg.server_timeout_s), monitor=mon, field_xy=fxy,
                         play_mode=cfg.server_play_mode)


class _BlendedTeacher:
    """The teacher blended in from standing: (1 - a) stand + a teacher(t), a = smoothstep(t / ramp_s)."""

    def __init__(self, src: TeacherSource, stand: dict[str, float], ramp_s: float) -> None:
        self.src, self.joints, self.ramp_s = src, src.joints, ramp_s
        self.looped = src.looped
        self.stand = {j: float(stand.get(j, 0.0)) for j in src.joints}

    def at(self, t: float) -> dict[str, float]:
        x = min(max(t / self.ramp_s, 0.0), 1.0)
        a = x * x * (3.0 - 2.0 * x)
        q = self.src.at(t)
        return {j: (1.0 - a) * self.stand[j] + a * v for j, v in q.items()}


def _blend_s(cfg: RunConfig, teacher: Optional[TeacherSource]) -> float:
    if cfg.scenario not in ("play", "learn") or teacher is None or cfg.start_posture is not None:
        return 0.0
    if cfg.blend_in_s is not None:
        return max(0.0, cfg.blend_in_s)
    if cfg.sim != "simspark":
        return 0.0
    import json
    try:   # the ramp the teacher was evaluated with (its open_loop / search metadata), else 1 s
        meta = teacher.looped.teacher.metadata      # type: ignore[attr-defined]
        for key in ("open_loop", "search"):
            v = json.loads(meta.get(key, "{}") or "{}").get("ramp_s")
            if v:
                return float(v)
    except (AttributeError, ValueError):
        pass
    return 1.0


def run_hil(cfg: RunConfig, on_tick: Optional[Callable[[TickAnswer], None]] = None) -> RunResult:
    """One run. A signal (under hil.signals.handled()) ends its tick loop at the next tick boundary,
    so the bus log holds whole ticks and agrees with the counters; the set-up, the clean-up and the
    outputs run to their end. (Without handled(), SIGINT is Python's KeyboardInterrupt, anywhere.)"""
    with signals.deferred():
        return _run(cfg, on_tick)


def _run(cfg: RunConfig, on_tick: Optional[Callable[[TickAnswer], None]]) -> RunResult:
    """The run in its pieces: _plan, _start_world, _firmware_args, _open_bus_and_log, the tick loop
    (_lockstep_loop or _realtime_loop), _clean_up (on every exit path), _summary, _write_outputs."""
    plan = _plan(cfg)
    n_ticks, proto, choice, joints, out, scen = plan.n_ticks, plan.proto, plan.choice, plan.joints, plan.out, plan.scen
    world, launched = _start_world(cfg, plan)
    try:
        rec = Recorder()
        world.record(rec)
        fw_args = _firmware_args(cfg, choice, n_ticks, joints, plan.nv_dir)
        bus, log = _open_bus_and_log(cfg, choice, out)
    except BaseException:   # no bus (or no log): the world and a launched server still end here
        world.record(None)
        if cfg.sim != "ode":
            world.close()
        if launched is not None:
            launched.close()
        raise
    live = _Live()
    fw: Optional[Firmware] = None
    trace: list[tuple[float, int, float, float, float, list[float], list[float]]] = []
    error: Optional[str] = None
    wall0 = time.perf_counter()
    ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall_run = 0.0
    cpu_run = 0.0            # this process's CPU time over the tick loop (a loaded machine inflates wall time only)
    t_fault: Optional[float] = None
    detect_ms: Optional[float] = None
    t_run: Optional[float] = None
    stopped_early = False
    interrupted: Optional[int] = None
    try:
        if cfg.canopen_boot not in ("full", "enable", "none"):
            raise ValueError(f"canopen_boot must be full, enable or none, got {cfg.canopen_boot!r}")
        # none: the drives were left configured, enabled and started (no boot-up: that would say they reset)
        nodes = BusNodes(proto, tick_s=cfg.tick_s, preconfigured=cfg.canopen_boot == "none",
                         running=cfg.canopen_boot == "none", stored_csp=cfg.canopen_boot == "enable")
        cpg_nodes = [proto.joint_names.index(j) + 1 for j in joints]
        from tqdm import tqdm
        bar = tqdm(total=n_ticks, unit="tick", desc=f"hil {cfg.scenario}", leave=False,
                   disable=not (cfg.progress and sys.stderr.isatty()))

        def record(a: TickAnswer, sample: Optional[dict[str, float]], targets: list[float]) -> None:
            st = a.status
            trace.append((a.t, int(st["mode"]), float(st["omega"]), float(st["k"]), float(st["error"]), targets,
                          [sample[j] for j in joints] if sample else [float("nan")] * len(joints)))
            scen.on_tick(a)
            if on_tick is not None:
                on_tick(a)
            bar.update(1)

        try:
            if cfg.realtime:
                _realtime_loop(cfg, plan, world, bus, log, nodes, cpg_nodes, fw_args, record, live)
            else:
                _lockstep_loop(cfg, plan, world, bus, log, nodes, cpg_nodes, fw_args, record, live)
        finally:
            fw, t_run, t_fault, stopped_early = live.fw, live.t_run, live.t_fault, live.stopped_early
            bar.close()
            if t_run is not None:
                wall_run = time.perf_counter() - t_run
                if live.cpu0 is not None:
                    cpu_run = time.process_time() - live.cpu0
    except LockstepError as exc:   # PeerLost, BusConflict
        error = str(exc)
        if t_fault is not None:
            detect_ms = (time.perf_counter() - t_fault) * 1000.0
    except SimulationError as exc:
        error = f"simulation failed: {exc}"
    except KeyboardInterrupt as exc:   # Ctrl-C, or SIGTERM / SIGHUP under hil.signals.handled()
        interrupted = signals.signum_of(exc)
        error = f"interrupted by {signals.signal_name(interrupted)}"
    except BaseException:
        log.abort()   # an unexpected error: no temporary log stays behind
        raise
    finally:
        fw_rc = _clean_up(cfg, fw, bus, world, launched, error, stopped_early)
    if error is not None and interrupted is None and signals.pending() is not None:
        # the signal also reached the firmware (Ctrl-C hits the whole process group), which was
        # seen to go before the signal was raised here: the run was interrupted all the same
        interrupted = signals.pending()
        error = f"interrupted by {signals.signal_name(interrupted)} ({error})"
    log_path = log.commit() if error is None else log.abort()
    wall = time.perf_counter() - wall0

    r = outcome(world)
    summary = _summary(cfg, plan, world, r, log, live, fw_args, fw_rc, error, interrupted, detect_ms, wall, wall_run,
                       cpu_run, ch0)
    lines = _write_outputs(cfg, out, rec, trace, joints, r, log_path, summary, wall_run)
    return RunResult(error is None, error, summary, lines, log_path, fw.pid if fw else None, trace, interrupted)


@dataclasses.dataclass
class _Plan:
    """What a run is, worked out from its RunConfig before anything starts."""
    n_ticks: int
    proto: Protocol
    choice: BusChoice
    teacher_src: Optional[str]        # where the teacher came from (summary.json)
    joints: tuple[str, ...]           # the CPG joints
    out: Path
    set_aside: list[str]              # the earlier run's outputs moved to out/previous/
    nv_dir: Path
    blend: float                      # s: settle standing, blend into the teacher over this (0: no blend)
    stand: dict[str, float]           # the standing posture the blend starts from
    scen: Scenario


@dataclasses.dataclass
class _Live:
    """What a tick loop leaves behind, written also when it raises: the clean-up stops the firmware,
    the summary reports the driver's counters, the fault injection and an early stop."""
    fw: Optional[Firmware] = None
    drv: Any = None
    t_run: Optional[float] = None     # perf_counter() at the first tick
    cpu0: Optional[float] = None      # process_time() at the first tick (lockstep)
    t_fault: Optional[float] = None   # perf_counter() when the fault was injected
    stopped_early: bool = False


def _plan(cfg: RunConfig) -> _Plan:
    """The options checked, the bus chosen, the teacher and the scenario; the output folder ready."""
    if cfg.seconds <= 0 or cfg.seconds > 24 * 3600:
        raise ValueError(f"--seconds must be in (0, 86400], got {cfg.seconds}")
    if cfg.sim not in SIMS:
        raise ValueError(f"--sim must be one of {', '.join(SIMS)}, got {cfg.sim!r}")
    n_ticks = int(round(cfg.seconds / cfg.tick_s))
    proto = Protocol()
    choice: BusChoice = pick_bus(cfg.bus, cfg.port, cfg.group)
    teacher, teacher_src = (None, None)
    if cfg.scenario in ("play", "learn", "free"):
        teacher, teacher_src = _teacher(cfg)
    joints = tuple(teacher.joints) if teacher is not None else DEFAULT_JOINTS
    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    set_aside = outputs.set_aside(out, RUN_OUTPUTS)   # the earlier run's outputs -> out/previous/
    nv_dir = cfg.nv_dir or (out / "nv")
    nv_dir.mkdir(parents=True, exist_ok=True)
    blend = _blend_s(cfg, teacher)
    stand: dict[str, float] = {}
    if blend > 0 and teacher is not None:
        # settle standing (the teacher's constant columns held, every other joint 0) and blend into
        # the gait: a gait's first posture need not stand (walk6's tipped the robot back 20 deg on the server)
        col = teacher.looped.at(np.arange(0.0, float(teacher.looped.teacher.period), cfg.tick_s))  # type: ignore[attr-defined]
        stand = {j: float(col[0, i]) for i, j in enumerate(teacher.joints) if float(np.ptp(col[:, i])) < 1e-9}
        teacher = TeacherSource(teacher.looped, teacher.joints)
        teacher = _BlendedTeacher(teacher, stand, blend)  # type: ignore[assignment]
    scen = Scenario(cfg.scenario, proto, teacher=teacher if cfg.scenario in ("play", "learn") else None,
                    store_slot=cfg.store_slot if cfg.scenario == "learn" else None, store_phase=cfg.store_phase,
                    store_period=float(teacher.looped.teacher.period) if (teacher is not None and cfg.store_phase is not None) else 0.0,
                    tick_s=cfg.tick_s)
    return _Plan(n_ticks, proto, choice, teacher_src, joints, out, set_aside, nv_dir, blend, stand, scen)


def _start_world(cfg: RunConfig, plan: _Plan) -> tuple[Any, Any]:
    """The simulator (ours, or rcssserver3d, launched for this run with server_launch), the robot
    settled in its start posture. Returns (world, the launched server or None)."""
    proto, blend, stand, scen = plan.proto, plan.blend, plan.stand, plan.scen
    launched = None
    if cfg.sim == "simspark" and cfg.server_launch:
        from sim.simspark.server import RcssServer, find_install
        launched = RcssServer(find_install(), agent_port=cfg.server_port,
                              monitor_port=cfg.server_monitor_port or 3200).start()
    try:
        world = World(cfg.world_options) if cfg.sim == "ode" else _server_world(cfg)
        check_step(world.options.dt, cfg.tick_s)
        proto.check_joint_order(world.joint_names)
        posture = np.zeros(world.n_joints)
        if cfg.start_posture is not None:
            for j, v in cfg.start_posture.items():
                posture[world.model.joint_index(j)] = v
        elif blend > 0:                   # settle standing; the teacher blends in from there
            for j, v in stand.items():
                posture[world.model.joint_index(j)] = v
        elif scen.teacher is not None:   # settle in the teacher's first posture: no jump at tick 1
            for j, v in scen.teacher.at(0.0).items():
                posture[world.model.joint_index(j)] = v
        heading = cfg.server_start[2] if (cfg.sim == "simspark" and cfg.server_start is not None) else cfg.heading_deg
        world.reset(heading_deg=heading, settle_s=cfg.settle_s, targets=posture)
    except BaseException:
        if launched is not None:
            launched.close()
        raise
    return world, launched


def _firmware_args(cfg: RunConfig, choice: BusChoice, n_ticks: int, joints: tuple[str, ...], nv_dir: Path) -> list[str]:
    """cpgwalk-fw's command line for this run (firmware/port/host/README.md)."""
    fw_args = ["--bus", choice.kind, "--channel", choice.channel, *([] if cfg.realtime else ["--lockstep"]),
               "--ticks", str(n_ticks),
               "--peer-timeout-ms", str(int(cfg.peer_timeout_s * 1000)),
               "--connect-timeout-ms", str(int(cfg.connect_timeout_s * 1000)),
               "--tick-ms", str(int(round(cfg.tick_s * 1000))), "--nv-dir", str(nv_dir)]
    if choice.kind == "udp":
        fw_args += ["--port", str(choice.port)]
    if joints != DEFAULT_JOINTS:
        fw_args += ["--joints", ",".join(joints)]
        if "rlj3" in joints:
            fw_args += ["--rhythm", "rlj3"]
    if cfg.scenario == "free" and cfg.fw_load is not False:
        fw_args += ["--load", str(cfg.load_slot)]
    fw_args += ["--canopen-boot", cfg.canopen_boot]
    # a simulated drive answers from a Python process that may stall (a loaded machine, an emulated
    # guest): the boot's SDO and boot-up waits are the peer timeout (a simulator that answers within
    # the time the controller allows it is not lost; one SDO try is also answered only after the
    # simulator has served the other drives' requests of the same round), never below the
    # firmware's defaults (100 ms per SDO try, 1 s per boot-up try). A retry after a timeout changes
    # the boot's frames on the bus; with peer_timeout_s / 3 the emulated guest (--peer-timeout 5)
    # still timed out 25 SDOs in one boot.
    peer_ms = int(cfg.peer_timeout_s * 1000)
    fw_args += ["--sdo-timeout-ms", str(min(10000, max(100, peer_ms))),
                "--bootup-timeout-ms", str(min(10000, max(1000, peer_ms)))]
    fw_args += list(cfg.fw_args)
    return fw_args


def _open_bus_and_log(cfg: RunConfig, choice: BusChoice, out: Path) -> tuple[Any, BusLog]:
    """The bus (opened before the firmware starts: we see its boot-up) and its log."""
    log_channel = choice.channel if choice.kind == "socketcan" else "udp0"
    bus = open_bus(choice.kind, choice.channel, choice.port)   # before the firmware: we see its boot-up
    try:
        log = BusLog(out / "bus.log", channel=log_channel, tick_s=cfg.tick_s)
    except BaseException:
        bus.shutdown()
        raise
    return bus, log


def _realtime_loop(cfg: RunConfig, plan: _Plan, world: Any, bus: Any, log: BusLog, nodes: BusNodes,
                   cpg_nodes: list[int], fw_args: list[str], record: Callable[..., None], live: _Live) -> None:
    """--realtime: the firmware produces SYNC on its own clock, the simulated drives answer each."""
    proto, scen, n_ticks, out = plan.proto, plan.scen, plan.n_ticks, plan.out
    fw: Optional[Firmware] = None
    drv: Any = None
    t_run: Optional[float] = None
    t_fault: Optional[float] = None
    try:
        sdrv = SlavedDriver(bus, proto, world, nodes, log=log, tick_s=cfg.tick_s,
                            peer_timeout_s=cfg.peer_timeout_s, connect_timeout_s=cfg.connect_timeout_s)
        drv = sdrv
        sdrv.boot()            # the drives are up before the controller's first tick (NMT start)
        if not cfg.external_controller:
            fw = Firmware(fw_args, out / "firmware.log", cfg.fw_binary)
            sdrv.peer_alive = fw.alive_problem
        t_run = time.perf_counter()
        sample_box: dict[str, Optional[dict[str, float]]] = {"s": None}

        def rt_extra(k: int, echo: int, t: float) -> list:
            sample_box["s"] = scen.teacher.at(t) if (scen.teacher is not None and scen.streaming) else None
            return scen.extra(k, echo, t)

        def rt_tick(info: dict) -> None:
            nonlocal t_fault
            signals.check()   # a signal ends the run here, between two whole ticks
            st = info["status"] or {"mode": 0, "omega": 0.0, "k": 0.0, "error": 1.0, "teacher_needed": 1}
            a = TickAnswer(info["k"], info["counter"], info["t"], {}, st, None, [], sdrv.answer_s[-1])
            sp = nodes.setpoints
            record(a, sample_box["s"], [float(sp[n - 1]) for n in cpg_nodes])
            if fw is not None and cfg.kill_firmware_at is not None and info["k"] + 1 == cfg.kill_firmware_at:
                os.kill(fw.pid, cfg.kill_signal)
                t_fault = time.perf_counter()

        sdrv.run(n_ticks, extra=rt_extra, on_tick=rt_tick)
    finally:
        live.fw, live.drv, live.t_run, live.t_fault = fw, drv, t_run, t_fault


def _lockstep_loop(cfg: RunConfig, plan: _Plan, world: Any, bus: Any, log: BusLog, nodes: BusNodes,
                   cpg_nodes: list[int], fw_args: list[str], record: Callable[..., None], live: _Live) -> None:
    """Lockstep: simulated time advances only when the controller's tick is done."""
    proto, scen, n_ticks, out = plan.proto, plan.scen, plan.n_ticks, plan.out
    fw: Optional[Firmware] = None
    drv: Any = None
    t_run: Optional[float] = None
    t_fault: Optional[float] = None
    stopped_early = False
    try:
        if not cfg.external_controller:
            fw = Firmware(fw_args, out / "firmware.log", cfg.fw_binary)
        plant = cfg.plant_wrap(world) if cfg.plant_wrap is not None else world
        ldrv = LockstepDriver(bus, proto, plant, nodes, log=log, tick_s=cfg.tick_s, retry_s=cfg.retry_s,
                              peer_timeout_s=cfg.peer_timeout_s, connect_timeout_s=cfg.connect_timeout_s,
                              peer_alive=fw.alive_problem if fw is not None else None,
                              canopen_boot=cfg.canopen_boot != "none")
        drv = ldrv
        ldrv.connect()
        t_run = time.perf_counter()
        live.cpu0 = time.process_time()
        for k in range(1, n_ticks + 1):
            signals.check()   # a signal ends the run here, between two whole ticks
            if fw is not None and cfg.kill_firmware_at is not None and k == cfg.kill_firmware_at:
                os.kill(fw.pid, cfg.kill_signal)   # fault injection: the controller dies / freezes
                t_fault = time.perf_counter()
            if cfg.before_tick is not None:
                cfg.before_tick(k, world)
            sample = scen.teacher.at(world.time) if (scen.teacher is not None and scen.streaming) else None
            a = ldrv.tick(scen.extra if cfg.extra is None
                          else (lambda k, e, t: [*scen.extra(k, e, t), *cfg.extra(k, e, t)]))
            record(a, sample, [a.targets.get(n, float("nan")) for n in cpg_nodes])
            if cfg.stop_when is not None and k < n_ticks and cfg.stop_when(world):
                stopped_early = True
                break
        ldrv.flush()
    finally:
        live.fw, live.drv, live.t_run, live.t_fault, live.stopped_early = fw, drv, t_run, t_fault, stopped_early


def _clean_up(cfg: RunConfig, fw: Optional[Firmware], bus: Any, world: Any, launched: Any, error: Optional[str],
              stopped_early: bool) -> Optional[int]:
    """Every exit path of a run: the firmware ended by its PID (after its own end when it ran all its
    ticks), the bus closed, the recording stopped, the server closed. Returns the firmware's status."""
    fw_rc = None
    if fw is not None:
        if error is None and not stopped_early:
            fw.wait(2.0)       # it exits by itself after --ticks
        fw_rc = fw.stop()
    bus.shutdown()
    world.record(None)
    if cfg.sim != "ode":
        world.close()
    if launched is not None:
        launched.close()
    return fw_rc


def _summary(cfg: RunConfig, plan: _Plan, world: Any, r: Any, log: BusLog, live: _Live, fw_args: list[str],
             fw_rc: Optional[int], error: Optional[str], interrupted: Optional[int], detect_ms: Optional[float],
             wall: float, wall_run: float, cpu_run: float, ch0: Any) -> dict[str, Any]:
    """summary.json of the run."""
    choice, joints, n_ticks, proto, scen = plan.choice, plan.joints, plan.n_ticks, plan.proto, plan.scen
    set_aside, teacher_src = plan.set_aside, plan.teacher_src
    fw, drv, t_fault, stopped_early = live.fw, live.drv, live.t_fault, live.stopped_early
    st = drv.stats if drv is not None else None
    if st is not None and cfg.realtime:
        st.rtt_s = list(drv.answer_s)   # real time: the simulator's answer time to each SYNC
    summary: dict[str, Any] = {
        "scenario": cfg.scenario, "timing": "realtime" if cfg.realtime else "lockstep", "bus": choice.label, "bus_choice": choice.why, "ok": error is None, "error": error,
        "interrupted_by": signals.signal_name(interrupted) if interrupted is not None else None,
        "previous_run_moved_to": f"{outputs.PREVIOUS}/ ({', '.join(set_aside)})" if set_aside else None,
        "teacher": teacher_src, "cpg_joints": list(joints), "firmware_args": fw_args, "firmware_status": fw_rc,
        "ticks": st.ticks if st else 0, "ticks_asked": n_ticks, "stopped_early": stopped_early, "sim_seconds": round(world.time, 6), "wall_seconds": round(wall, 3),
        "ticks_per_wall_s": (st.ticks / wall_run) if st and wall_run > 0 else None,
        "cpu_us_per_tick": round(cpu_run / st.ticks * 1e6, 1) if st and st.ticks and cpu_run > 0 else None,
        "frames_on_bus": log.frames, "frames_sim_tx": st.frames_tx if st else 0, "frames_ctrl_rx": st.frames_rx if st else 0,
    }
    if cfg.sim != "ode":   # the server: its statistics, and the pose is an estimate (summary says so)
        summary.update(world.summary())
        if summary.get("server_mode") == "realtime":
            summary["timing"] = "lockstep, paced by the server's real-time cycle"
    if st is not None:
        summary.update({
            "lost": st.lost, "duplicate": st.duplicate, "late": st.late, "sync_retries": st.sync_retries,
            "malformed": st.malformed, "foreign": st.foreign, "ctrl_preop_heartbeats_unlogged": st.preop_heartbeats,
            "ctrl_emcy": st.ctrl_emcy, "node_emcy": len(drv.nodes.emcy_log) if drv else 0,
            "rtt_p50_us": st.rtt_percentile_us(50), "rtt_p99_us": st.rtt_percentile_us(99),
            "rtt_max_us": (max(st.rtt_s) * 1e6) if st.rtt_s else None,
            "ctrl_diag": drv.last_diag if drv else None, "ctrl_status": drv.last_status if drv else None,
            "ctrl_cmd_diag": getattr(drv, "last_cmd_diag", None) if drv else None,
        })
    sim_s = max(world.time, cfg.tick_s)
    summary["bus_load_pct_measured"] = round(log.load_pct(sim_s), 3)
    summary["bus_overrun_cycles"] = log.overrun_cycles
    summary["canopen_boot"] = cfg.canopen_boot
    summary["boot_frames"] = log.boot_frames
    summary["boot_wire_ms"] = round(log.boot_wire_s * 1000.0, 3)
    try:
        from sim.bus.busload import bus_load_pct
        banks = len({proto.teach_bank_of[j] for j in joints}) if scen.teacher is not None else 0
        summary["bus_load_pct_dbc"] = round(bus_load_pct(tick_ms=cfg.tick_s * 1000, teach_banks=banks, db=proto.db), 3)
        summary["teach_banks"] = banks
    except Exception as exc:  # the figure is informative; never fail a run on it
        summary["bus_load_pct_dbc"] = None
        summary["bus_load_dbc_error"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    summary.update({"distance_m": r.distance, "lateral_m": r.lateral, "heading_change_deg": r.heading_change_deg,
                    "fell": r.fell, "fall_time_s": r.fall_time, "events": scen.events,
                    "switched_to_free_at_s": scen.switched_at, "teacher_ticks": scen.teacher_ticks,
                    "stored_at_s": scen.stored_at})
    if t_fault is not None:
        summary["fault_injected_before_tick"] = cfg.kill_firmware_at
        summary["fault_detect_ms"] = detect_ms   # wall time from the signal to the error
    if fw is not None:
        ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)   # the firmware was reaped by fw.stop()
        summary["firmware_cpu_s"] = round(ch1.ru_utime + ch1.ru_stime - ch0.ru_utime - ch0.ru_stime, 3)
        summary["firmware_summary"] = fw.summary()
        summary["firmware_pid"] = fw.pid
    return summary


def _write_outputs(cfg: RunConfig, out: Path, rec: Recorder, trace: list, joints: tuple[str, ...], r: Any,
                   log_path: Optional[Path], summary: dict[str, Any], wall_run: float) -> list[str]:
    """run.npz, the pictures and summary.json beside the committed bus log; returns the summary lines."""
    written: list[Path] = []
    if log_path is not None:
        written.append(log_path)
    if len(rec) > 0:
        npz = rec.save(out / "run.npz")
        written.append(npz)
        if cfg.pictures:
            written += pictures(out, npz, trace, joints, cfg.scenario, cfg.gif, r)
    _atomic_json(out / "summary.json", summary)
    written.append(out / "summary.json")
    lines = summary_lines(summary, r, wall_run)
    lines.append("wrote " + ", ".join(str(p) for p in written))
    return lines
