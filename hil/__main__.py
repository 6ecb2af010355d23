"""python -m hil run: the firmware process and the simulated NAO on one CAN bus, in lockstep.

Picks the bus (vcan0 where the kernel has CAN, created when root; else the host-local UDP bus),
starts cpgwalk-fw --lockstep as a child process, simulates the robot's 22 servo drives, IMU and foot
sensors as CANopen nodes, runs a scenario for the given simulated time, records the whole bus as a
candump -L log stamped with simulated time (so two runs give the same log), and prints a summary.

  python -m hil run                                   # stand 5 s
  python -m hil run --scenario play --seconds 10      # the example gait, played through the controller
  python -m hil run --scenario learn --seconds 100    # stream it, learn it, store, free-run
  python -m hil run --scenario free --nv-dir out/hil/learn/nv --seconds 20   # walk from stored parameters
  python -m hil run --scenario free --nv-dir out/hil/learn/nv --seconds 14 --command 300:stop   # and stop
  python -m hil run --sim simspark --scenario play   # the same against a running rcssserver3d (pose estimated)

Exit status: 0 done, 1 the run failed (controller lost, simulation error), 2 bad usage or input,
130 / 143 / 129 interrupted by SIGINT / SIGTERM / SIGHUP (the outputs are complete: firmware.log
with its summary, bus.log.failed, summary.json; the same codes from `hil demo` and `hil acceptance`).
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from hil import exits, signals
from hil.firmware import FW_BIN
from hil.run import RunConfig, run_hil
from hil.scenario import SCENARIOS
from hil.server_opts import add_server_arguments, enter_server_namespace, run_fields


def _commands(specs: list[str]) -> dict[int, list[tuple[int, int]]]:
    """--command TICK:NAME[:ARG] -> tick -> [(command, arg)]; ValueError (one line) when malformed."""
    from sim.bus.protocol import Protocol
    proto = Protocol()
    out: dict[int, list[tuple[int, int]]] = {}
    for spec in specs:
        parts = spec.split(":")
        if len(parts) not in (2, 3) or not parts[0].isdigit() or int(parts[0]) < 1:
            raise ValueError(f"--command {spec!r}: expected TICK:NAME[:ARG] with TICK >= 1")
        arg = parts[2] if len(parts) == 3 else "0"
        if not arg.isdigit() or int(arg) > 255:
            raise ValueError(f"--command {spec!r}: ARG must be 0..255")
        try:
            code = proto.command_code(parts[1])
        except ValueError as e:
            raise ValueError(f"--command {spec!r}: {e}") from None
        out.setdefault(int(parts[0]), []).append((code, int(arg)))
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m hil", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run one HIL scenario", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("--scenario", choices=SCENARIOS, default="stand",
                   help="stand (controller idle, home posture); play (teacher passed through by the "
                        "learning controller); learn (stream the teacher until it is no longer needed, then "
                        "free-run); free (start from stored parameters). Default stand")
    r.add_argument("--seconds", type=float, default=5.0, help="simulated time (default 5)")
    r.add_argument("--bus", default="auto", help="auto (default), udp, or a SocketCAN interface (vcan0, can0)")
    r.add_argument("--port", type=int, default=43113, help="UDP port of the host-local bus (default 43113)")
    r.add_argument("--group", default="239.74.163.2", help="IPv4 multicast group of the UDP bus (default python-can's)")
    r.add_argument("--teacher", type=Path, help="teacher CSV (teachers/README.md); default: the committed "
                                                "teacher, teachers.default_teacher() (teachers/walk6.csv)")
    r.add_argument("--out", type=Path, help="output folder (default out/hil/<scenario>)")
    r.add_argument("--nv-dir", type=Path, help="learned-parameter store of the firmware (default <out>/nv)")
    r.add_argument("--store", type=int, default=0, metavar="SLOT",
                   help="learn: store the learned parameters in this slot (0..3, default 0; -1: do not store)")
    r.add_argument("--load", type=int, default=0, metavar="SLOT", help="free: load from this slot (default 0)")
    r.add_argument("--settle", type=float, default=1.0, help="let the robot settle this long first, s (default 1)")
    r.add_argument("--peer-timeout", type=float, default=1.0,
                   help="no answer for this long ends the run with an error, s (default 1)")
    r.add_argument("--retry", type=float, default=0.4, help="repeat a SYNC not answered within this, s (default 0.4)")
    r.add_argument("--connect-timeout", type=float, default=10.0,
                   help="wait this long for the firmware's first heartbeat, s (default 10)")
    r.add_argument("--firmware", type=Path, default=FW_BIN, help=f"firmware host program (default {FW_BIN})")
    r.add_argument("--fw-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for cpgwalk-fw (repeatable), e.g. --fw-arg=--watchdog-ticks=5")
    r.add_argument("--no-pictures", action="store_true", help="no strip/path/status pictures")
    r.add_argument("--gif", action="store_true", help="also write run.gif")
    r.add_argument("--realtime", action="store_true",
                   help="real time instead of lockstep: cpgwalk-fw produces SYNC on its own 20 ms clock and the "
                        "simulated drives answer each SYNC (not repeatable run to run)")
    r.add_argument("--canopen-boot", choices=("full", "enable", "none"), default="full",
                   help="the controller's CANopen start-up of the drives (cpgwalk-fw --canopen-boot; the simulated "
                        "drives power up to match): full = configure and enable them (default), enable = they kept "
                        "their configuration, none = already enabled")
    r.add_argument("--external-controller", action="store_true",
                   help="do not start cpgwalk-fw: talk to a controller already on the bus (started by hand, "
                        "or a board on a real CAN bus); it must run --lockstep unless --realtime")
    r.add_argument("--sim", choices=("ode", "simspark"), default="ode",
                   help="the simulator the drives act on: ode (ours, default; ground truth) or simspark (a running "
                        "rcssserver3d: sync mode when the server has it on, else paced by its real-time cycle; "
                        "distance etc. from the pose estimate)")
    r.add_argument("--host", default="127.0.0.1", help="--sim simspark: the server's host (default 127.0.0.1)")
    r.add_argument("--server-port", type=int, default=3100,
                   help="--sim simspark: the server's agent port (default 3100; --port is the UDP bus's)")
    r.add_argument("--server-mode", choices=("auto", "sync", "realtime"), default="auto",
                   help="--sim simspark: the server's timing (default auto: probed after start-up)")
    r.add_argument("--server-timeout", type=float, default=2.0,
                   help="--sim simspark: no message from the server for this long ends the run, s (default 2)")
    add_server_arguments(r)
    r.add_argument("--blend", type=float, default=None, metavar="S",
                   help="play/learn: settle standing and blend into the teacher over S s (default: the teacher's "
                        "ramp with --sim simspark, where its first posture can tip the robot over; 0 with ode: "
                        "settle in the teacher's first posture)")
    r.add_argument("--kill-firmware-at-tick", type=int, metavar="K",
                   help="fault injection: signal the firmware process just before tick K")
    r.add_argument("--kill-signal", choices=("KILL", "STOP"), default="KILL",
                   help="with --kill-firmware-at-tick: KILL (the process dies) or STOP (alive but silent)")
    r.add_argument("--command", action="append", default=[], metavar="TICK:NAME[:ARG]",
                   help="send CTRL_CMD NAME (learn, stop, free_run, store, load, resume, hold) with ARG "
                        "(default 0) just before SYNC TICK, as an operator or a forged frame would (lockstep; "
                        "repeatable; the controller checks it against its state: firmware/app/README.md)")
    from hil import demo, demo_cli   # learn over the HIL, hand over, walk 25 m on the CPG (hil/demo.py)
    d = sub.add_parser("demo", help="learn a teacher over the HIL, hand over to the CPG, walk 25 m",
                       description=demo.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    demo_cli.add_arguments(d)
    acc = sub.add_parser("acceptance", help="walk the stored learned CPG from N start conditions (hil demo --starts)",
                         description=demo.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    demo_cli.add_arguments(acc, acceptance=True)
    return ap


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        enter_server_namespace(a, argv)
    except RuntimeError as e:
        print(f"hil{'' if a.cmd == 'run' else ' ' + a.cmd}: error: {e}", file=sys.stderr)
        return 2
    with signals.handled():
        try:
            return _main(a)
        except KeyboardInterrupt as e:   # between runs (the runs themselves return interrupted)
            signum = signals.signum_of(e)
            print(f"hil: interrupted by {signals.signal_name(signum)}", file=sys.stderr)
            return signals.exit_status(signum)


def _main(a: argparse.Namespace) -> int:
    if a.cmd in ("demo", "acceptance"):
        from hil import demo_cli
        return demo_cli.main(a, acceptance=a.cmd == "acceptance")
    if not 0 < a.seconds <= 86400:
        print(f"hil: error: --seconds must be in (0, 86400], got {a.seconds}", file=sys.stderr)
        return 2
    if not -1 <= a.store <= 3 or not 0 <= a.load <= 3:
        print("hil: error: --store must be -1..3 and --load 0..3", file=sys.stderr)
        return 2
    for name in ("peer_timeout", "retry", "connect_timeout", "server_timeout"):
        if not getattr(a, name) > 0:
            print(f"hil: error: --{name.replace('_', '-')} must be > 0", file=sys.stderr)
            return 2
    try:
        commands = _commands(a.command)
    except ValueError as e:
        print(f"hil: error: {e}", file=sys.stderr)
        return 2
    if commands and a.realtime:
        print("hil: error: --command needs lockstep (the commands go out before a given SYNC)", file=sys.stderr)
        return 2
    extra = None
    if commands:
        from sim.bus.protocol import Protocol
        proto = Protocol()

        def extra(k: int, echo: int, t: float) -> list:
            return [proto.encode("CTRL_CMD", {"command": c, "arg": g, "counter": echo}) for c, g in commands.get(k, [])]
    cfg = RunConfig(scenario=a.scenario, seconds=a.seconds, bus=a.bus, port=a.port, group=a.group,
                    teacher=a.teacher, out=a.out or Path("out/hil") / a.scenario, nv_dir=a.nv_dir,
                    store_slot=None if a.store < 0 else a.store, load_slot=a.load, settle_s=a.settle,
                    retry_s=a.retry, peer_timeout_s=a.peer_timeout, connect_timeout_s=a.connect_timeout,
                    fw_binary=a.firmware, fw_args=tuple(a.fw_arg), pictures=not a.no_pictures, gif=a.gif,
                    kill_firmware_at=a.kill_firmware_at_tick, realtime=a.realtime,
                    external_controller=a.external_controller, canopen_boot=a.canopen_boot,
                    kill_signal=int(getattr(signal, f"SIG{a.kill_signal}")),
                    server_mode=a.server_mode, blend_in_s=a.blend, extra=extra, **run_fields(a))
    try:
        res = run_hil(cfg)
    except exits.setup_errors() as e:
        # teacher file errors (one line, FILE:LINE: ...), the firmware, bus selection, bad options
        return exits.refuse("hil", e)
    for line in res.lines:
        if line.startswith("hil: error:"):
            continue
        print(line)
    if not res.ok:
        print(f"hil: error: {res.error}", file=sys.stderr)
        return signals.exit_status(res.interrupted) if res.interrupted is not None else exits.FAILED
    late = signals.pending()
    if late is not None:   # it came while the outputs were written: they are complete
        print(f"hil: interrupted by {signals.signal_name(late)} after the run had completed", file=sys.stderr)
        return signals.exit_status(late)
    return 0


if __name__ == "__main__":
    sys.exit(main())
