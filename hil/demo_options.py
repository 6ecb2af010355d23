"""What a demo run is told (hil/demo.py): its options, the acceptance limits, the error a stage
stops with, and the hil.run.RunConfig each of its runs is made of."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Optional

from hil.run import RunConfig
from sim.options import WorldOptions

GOAL_M = 25.0
MAX_DRIFT_M = 1.5
MIN_SPEED = 0.8
# issue 12's acceptance on the real server: 10 starts, each 25 m, >= 1.0 m/s, |lateral drift| <= 0.5 m, no fall
SERVER_MIN_SPEED, SERVER_MAX_DRIFT_M = 1.0, 0.5
SERVER_HEADING_SPAN = 15.0    # deg: server starts face the lane within this (25 m fit on the field only along it)


def default_teacher() -> Path:
    """The committed teacher (teachers.default_teacher(): a new default there follows here)."""
    from teachers import default_teacher as committed
    return committed()


class DemoError(RuntimeError):
    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


@dataclasses.dataclass
class DemoOptions:
    teacher: Path = dataclasses.field(default_factory=default_teacher)
    out: Path = Path("out/demo")
    learn_on: str = "stand"            # stand (held on the test stand) | ground
    learn_s: float = 150.0             # limit for reaching free running, simulated s
    after_s: float = 3.0               # keep the learn run going this long after F = 0 (handover)
    start_phase: float = 0.0           # teacher phase the stored parameters (and so the walk) start from
    walk_m: float = GOAL_M
    walk_s: float = 60.0               # time limit of a walk, simulated s
    settle_s: float = 1.0
    starts: int = 0
    seed: int = 0                      # start conditions (CLI default: teachers.walk_eval's held-out seed)
    bus: str = "auto"
    port: int = 43113
    group: str = "239.74.163.2"
    nv_dir: Optional[Path] = None      # acceptance only: reuse stored parameters (no learning)
    hold_posture: bool = True          # teach the teacher's non-zero posture joints as constant columns
    soft_start: bool = True            # walks start from standing through the teacher's blend-in (softstart.py)
    servo_kp: Optional[float] = None   # simulator servo gain (default: the teacher's open_loop.servo_kp, else the simulator's)
    loop: Optional[dict] = None        # the simulator's servo loop, WorldOptions keywords (default: the teacher's open_loop)
    reflex: bool = True                # walks run the firmware's heading reflex when the teacher names one
    heading_reflex: Any = None         # teachers.heading.HeadingParams the walks use (from the teacher), or None
    compare_open_loop: bool = True     # acceptance: also play the teacher open loop from each start
    sim: str = "ode"                   # where the walks run: ode, or simspark (learning stays on ode's test stand)
    server: dict = dataclasses.field(default_factory=dict)   # hil.run.RunConfig fields of the server (server_opts)
    peer_timeout_s: float = 1.0        # a controller or simulator silent for this long ends a run (a loaded machine: more)
    min_speed: Optional[float] = None  # acceptance limits (default: MIN_SPEED / MAX_DRIFT_M, on the server issue 12's)
    max_drift: Optional[float] = None
    gif: bool = False
    progress: bool = True


def _say(msg: str) -> None:
    print(msg, flush=True)


def world_options(o: DemoOptions) -> Any:
    return WorldOptions(**{**(o.loop or {}), **({} if o.servo_kp is None else {"servo_kp": o.servo_kp})})


def _run_cfg(o: DemoOptions, on_server: bool = False, **kw: Any) -> Any:
    """A run of the demo; `on_server`: on rcssserver3d when the walks go there (o.sim)."""
    srv = dict(o.server, sim="simspark", blend_in_s=0.0) if (on_server and o.sim == "simspark") else {}
    return RunConfig(bus=o.bus, port=o.port, group=o.group, teacher=o.teacher, settle_s=o.settle_s,
                     progress=o.progress, world_options=world_options(o), peer_timeout_s=o.peer_timeout_s, **srv, **kw)


def limits(o: DemoOptions) -> tuple[float, float]:
    """(min speed m/s, max |lateral drift| m) of the acceptance verdict."""
    dflt = (SERVER_MIN_SPEED, SERVER_MAX_DRIFT_M) if o.sim == "simspark" else (MIN_SPEED, MAX_DRIFT_M)
    return (o.min_speed if o.min_speed is not None else dflt[0], o.max_drift if o.max_drift is not None else dflt[1])

