"""The options of a run on rcssserver3d (--sim simspark) shared by `hil run` and `hil demo`, and the
private network namespace that --launch-server needs (the server binds every interface)."""
from __future__ import annotations

import argparse
import sys


def add_server_arguments(p: argparse.ArgumentParser, connection: bool = False) -> None:
    """The options of a run on rcssserver3d shared by run and demo (--sim simspark); with
    `connection` also --sim, --host, --server-port and --server-timeout (hil run has its own)."""
    if connection:
        p.add_argument("--sim", choices=("ode", "simspark"), default="ode",
                       help="the simulator the walks run on: ode (ours, default) or simspark (rcssserver3d; learning "
                            "stays on our simulator's test stand, see the description)")
        p.add_argument("--host", default="127.0.0.1", help="--sim simspark: the server's host (default 127.0.0.1)")
        p.add_argument("--server-port", type=int, default=3100, help="--sim simspark: its agent port (default 3100)")
        p.add_argument("--server-timeout", type=float, default=2.0,
                       help="--sim simspark: no message from the server for this long ends a run, s (default 2)")
    p.add_argument("--monitor-port", type=int, default=3200,
                   help="--sim simspark: the server's monitor port, for its ground truth of the torso pose, PlayOn "
                        "and placing the robot (default 3200)")
    p.add_argument("--no-monitor", action="store_true",
                   help="--sim simspark: no monitor: the robot is beamed (before kick-off, where the referee moves it "
                        "out of the other half) and measured by the pose estimate alone")
    p.add_argument("--start", type=_start_pose, default=None, metavar="X,Y,HEADING",
                   help="--sim simspark: field position (m) and heading (deg from field +x) of the start; default: "
                        "the lane start, a 25 m straight centred on the 30 m x 20 m field at that heading")
    p.add_argument("--play-mode", choices=("PlayOn", "BeforeKickOff"), default="PlayOn",
                   help="--sim simspark with the monitor: the play mode to run in (default PlayOn; before kick-off "
                        "the referee moves a robot out of the other half, which the run reports as an error)")
    p.add_argument("--launch-server", action="store_true",
                   help="--sim simspark: start an installed rcssserver3d for every run (CPGWALK_RCSSSERVER3D or on "
                        "PATH; sync mode, unpaced), all in a private network namespace (sim.simspark.server)")


def _start_pose(text: str) -> tuple[float, float, float]:
    import math
    parts = text.split(",")
    try:
        vals = tuple(float(v) for v in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected X,Y,HEADING (three numbers, m, m, deg), got {text!r}")
    x, y, h = vals
    if abs(x) > 15 or abs(y) > 10:
        raise argparse.ArgumentTypeError(f"({x:g}, {y:g}) is off the 30 m x 20 m field")
    return vals  # type: ignore[return-value]


def enter_server_namespace(a: argparse.Namespace, argv: list[str] | None) -> None:
    """--launch-server: run in a private network namespace (re-executes this command under unshare)."""
    if getattr(a, "sim", "ode") == "simspark" and getattr(a, "launch_server", False):
        from sim.simspark.server import find_install, reexec_in_private_network
        find_install()        # a one-line error before anything else when there is none
        reexec_in_private_network("hil", list(argv) if argv is not None else sys.argv[1:])




def run_fields(a: argparse.Namespace) -> dict:
    """RunConfig fields from these options."""
    return {"sim": getattr(a, "sim", "ode"), "server_host": a.host, "server_port": a.server_port,
            "server_timeout_s": a.server_timeout, "server_monitor_port": None if a.no_monitor else a.monitor_port,
            "server_start": a.start, "server_launch": a.launch_server, "server_play_mode": a.play_mode}
