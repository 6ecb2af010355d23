"""Measure the pose estimate against our simulator's ground truth (the server has none to offer).

    python -m sim.simspark.pose_check [--gait sim/examples/example_walk6.csv] [--seconds 6] [--plot out/simspark/pose.png]

Plays a teacher gait open loop on our ODE simulator through OdeDevice, feeds the estimator exactly
what the server would send (rounded as it prints), and compares with the simulator's torso pose.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim.base import atomic
from sim.base.robot import SIMSPARK_CYCLE_S
from sim.options import AGENT_LOOPS, WorldOptions
from sim.trajectory import read_trajectory
from sim.world import World

from .joints import JOINT_NAMES
from .ode_device import OdeDevice

DEFAULT_GAIT = Path(__file__).resolve().parents[1] / "examples" / "example_walk6.csv"


@dataclass
class PoseCheck:
    t: np.ndarray            # (n,) s
    truth: np.ndarray        # (n, 3) m, start frame (x right, y forward, z up)
    est: np.ndarray          # (n, 3) m, same frame
    heading_err: np.ndarray  # (n,) rad
    tilt_err: np.ndarray     # (n,) rad
    fallen: bool

    @property
    def walked(self) -> float:
        return float(np.linalg.norm(self.truth[-1, :2]))

    @property
    def est_walked(self) -> float:
        return float(np.linalg.norm(self.est[-1, :2]))

    def summary(self) -> str:
        return (f"walked {self.walked:.3f} m, estimated {self.est_walked:.3f} m "
                f"({100 * (self.est_walked / self.walked - 1):+.1f} %), final xy error "
                f"{np.linalg.norm(self.est[-1, :2] - self.truth[-1, :2]):.3f} m, max height error "
                f"{1000 * np.abs(self.est[:, 2] - self.truth[:, 2]).max():.0f} mm, max heading error "
                f"{math.degrees(np.abs(self.heading_err).max()):.2f} deg, max tilt error "
                f"{math.degrees(np.abs(self.tilt_err).max()):.2f} deg" + (", FELL" if self.fallen else ""))


def check(gait: Path = DEFAULT_GAIT, seconds: float = 6.0, heading_deg: float = 30.0, ramp_s: float = 0.5,
          progress: bool = False, agent_loop: str = "server") -> PoseCheck:
    """agent_loop: our simulator's (sim.options.AGENT_LOOPS); "server" gives the estimator the
    server's timing (its accelerometer value is one cycle older than the angles)."""
    tr = read_trajectory(gait, known_joints=JOINT_NAMES)
    dev = OdeDevice(World(WorldOptions(agent_loop=agent_loop)), beam=(0.0, 0.0, heading_deg))
    f = dev.start()
    p0 = f.truth["position"]
    h0 = math.radians(f.truth["heading_deg"])
    fwd, right = np.array([math.cos(h0), math.sin(h0), 0.0]), np.array([math.sin(h0), -math.cos(h0), 0.0])
    rows: list[tuple[float, np.ndarray, np.ndarray, float, float]] = []
    n = int(round(seconds / SIMSPARK_CYCLE_S))
    for k in tqdm(range(n), desc="pose check", disable=not progress, leave=False):
        t = (k + 1) * SIMSPARK_CYCLE_S
        target = tr.targets(JOINT_NAMES, np.array([t]))[0] * min(1.0, t / ramp_s)
        dev.set_targets(dict(zip(JOINT_NAMES, target)))
        f = dev.step()
        d = f.truth["position"] - p0
        truth = np.array([d @ right, d @ fwd, f.truth["position"][2]])
        dh = math.radians(f.truth["heading_deg"]) - h0
        he = (f.pose.heading - dh + math.pi) % (2 * math.pi) - math.pi
        te = f.pose.tilt - math.acos(max(-1.0, min(1.0, float(f.truth["rotation"][2, 2]))))
        rows.append((f.time, truth, np.array(f.pose.position), he, te))
        if f.truth["fallen"]:
            break
    return PoseCheck(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), np.array([r[2] for r in rows]),
                     np.array([r[3] for r in rows]), np.array([r[4] for r in rows]), bool(f.truth["fallen"]))


def plot(res: PoseCheck, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    ax[0].plot(res.truth[:, 0], res.truth[:, 1], label="truth (our simulator)")
    ax[0].plot(res.est[:, 0], res.est[:, 1], label="estimate (server data)")
    ax[0].set_xlabel("x right (m)")
    ax[0].set_ylabel("y forward (m)")
    ax[0].axis("equal")
    ax[0].legend()
    ax[1].plot(res.t, res.truth[:, 2], label="truth")
    ax[1].plot(res.t, res.est[:, 2], label="estimate")
    ax[1].set_xlabel("t (s)")
    ax[1].set_ylabel("torso height (m)")
    ax[1].legend()
    ax[2].plot(res.t, np.degrees(res.heading_err), label="heading error")
    ax[2].plot(res.t, np.degrees(res.tilt_err), label="tilt error")
    ax[2].set_xlabel("t (s)")
    ax[2].set_ylabel("deg")
    ax[2].legend()
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(res.summary(), fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        atomic.save_figure(fig, path)
    finally:
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.simspark.pose_check", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gait", type=Path, default=DEFAULT_GAIT, help="teacher CSV (default: the example walk)")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--heading", type=float, default=30.0, help="start heading, deg")
    ap.add_argument("--plot", type=Path, default=None)
    ap.add_argument("--agent-loop", choices=AGENT_LOOPS[:2], default="server",
                    help="our simulator's servo loop (default: the server's)")
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        print("pose_check: --seconds must be > 0", file=sys.stderr)
        return 1
    try:
        res = check(args.gait, args.seconds, args.heading, progress=True, agent_loop=args.agent_loop)
    except (OSError, ValueError) as e:
        print(f"pose_check: {e}", file=sys.stderr)
        return 1
    print(f"pose_check: {res.summary()}")
    if args.plot:
        plot(res, args.plot)
        print(f"pose_check: wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
