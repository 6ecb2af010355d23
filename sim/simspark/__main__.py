"""Demo against a running rcssserver3d: create the NAO, play a sinusoid on one joint, report.

    python -m sim.simspark --seconds 5 --joint rlj3 --amp 0.3 --freq 1.0 --plot out/simspark/demo.png

Prints one summary line per second and a final summary (mode found, messages, dropped/bad
messages, servo tracking error, pose estimate). Exit status 0 on success, 2 on a server problem
(the one-line reason is printed), 1 on bad arguments.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from tqdm import tqdm

from sim.base import atomic
from sim.base.robot import SIMSPARK_CYCLE_S

from .client import DEFAULT_HOST, DEFAULT_PORT, SimSparkError
from .device import MODES, SimSparkDevice
from .joints import JOINT_NAMES


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim.simspark", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default=DEFAULT_HOST, help="server host (default %(default)s)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT, help="agent port (default %(default)s)")
    ap.add_argument("--mode", choices=MODES, default="auto", help="server timing mode (default: probe it)")
    ap.add_argument("--team", default="cpgwalk")
    ap.add_argument("--unum", type=int, default=0, help="player number, 0 = the server assigns one")
    ap.add_argument("--beam", type=float, nargs=3, default=(-2.0, 0.0, 0.0), metavar=("X", "Y", "DEG"))
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated seconds of the sinusoid")
    ap.add_argument("--joint", default="rlj3", choices=JOINT_NAMES)
    ap.add_argument("--offset", type=float, default=0.3, help="rad")
    ap.add_argument("--amp", type=float, default=0.3, help="rad")
    ap.add_argument("--freq", type=float, default=1.0, help="Hz")
    ap.add_argument("--timeout", type=float, default=2.0, help="s without a message before giving up")
    ap.add_argument("--plot", type=Path, default=None, help="write a PNG of target vs perceived angle")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not (args.seconds > 0 and math.isfinite(args.seconds)):
        print("simspark: --seconds must be > 0", file=sys.stderr)
        return 1
    dev = SimSparkDevice(args.host, args.port, unum=args.unum, team=args.team, beam=tuple(args.beam),
                         mode=args.mode, timeout=args.timeout)
    log: list[tuple[float, float, float]] = []   # time, target, perceived
    try:
        frame = dev.start()
        print(f"simspark: connected to {args.host}:{args.port}, mode {dev.mode} "
              f"(probe saw {dev.probe_count} message(s)), t={frame.time:.2f}, feet on the ground: "
              f"{' '.join(f for f, c in frame.contact.items() if c) or 'none (beam failed?)'}", flush=True)
        t0 = frame.time
        n = int(round(args.seconds / SIMSPARK_CYCLE_S))
        for _ in tqdm(range(n), desc="cycles", disable=args.quiet, leave=False):
            target = args.offset + args.amp * math.sin(2 * math.pi * args.freq * (frame.time - t0))
            dev.set_targets({args.joint: target})
            log.append((frame.time, target, frame.positions[args.joint]))
            frame = dev.step()
    except SimSparkError as e:
        print(str(e), file=sys.stderr)
        return 2
    finally:
        dev.close()
    st = dev.client.stats
    # the perceived angle lags the target by the 2-cycle latency plus the servo's first-order lag
    lag = 2 + int(round(1 / (dev.servos.kp * SIMSPARK_CYCLE_S)))
    errs = [abs(log[k + lag][2] - log[k][1]) for k in range(len(log) - lag)]
    rms = math.sqrt(sum(e * e for e in errs) / len(errs)) if errs else float("nan")
    pose = frame.pose
    print(f"simspark: {st.messages} messages, {st.dropped} dropped, {st.bad_messages} bad, "
          f"{st.unknown} unknown predicates, {dev.time_gaps} lost cycles; "
          f"{args.joint} tracking error (lag {lag} cycles) rms {math.degrees(rms):.2f} deg")
    if pose is not None:
        x, y, z = pose.position
        print(f"simspark: pose estimate x {x:+.3f} y {y:+.3f} z {z:.3f} m, tilt {math.degrees(pose.tilt):.1f} deg, "
              f"heading {math.degrees(pose.heading):+.1f} deg, stance {pose.stance}")
    if args.plot is not None:
        _plot(args.plot, log, args.joint)
        print(f"simspark: wrote {args.plot}")
    return 0


def _plot(path: Path, log: list[tuple[float, float, float]], joint: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [r[0] for r in log]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, [math.degrees(r[1]) for r in log], label="target")
    ax.plot(t, [math.degrees(r[2]) for r in log], label="perceived")
    ax.set_xlabel("simulation time (s)")
    ax.set_ylabel(f"{joint} (deg)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        atomic.save_figure(fig, path)
    finally:
        plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
