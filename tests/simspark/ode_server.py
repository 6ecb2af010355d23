"""The fake rcssserver3d with real physics: our ODE simulator behind the server's protocol.

FakeServer (fake_server.py) has a kinematic joint model and no ground, so a robot it plays cannot
walk. This subclass keeps its protocol side (framing, sync/real-time timing, the cycle order with
its T + 0.04 latency, the command checks and records) and replaces the body with sim.world.World:

- the hinge effectors take velocities (rad/s) as the server's do: the world runs without a servo
  (WorldOptions(agent_loop="external")) and every effector command received is realised at the
  start of the next cycle as the server's HingeEffector does it (a float into dParamVel, clamped to
  the joint's max speed, ignored while the joint is not strictly inside its range, a non-zero
  command re-enabling the body), in the server's cycle order: realise, send the perception of the
  previous cycle, step, compute the next perception;
- the perception is built from the world's sensors and printed as the server prints: HJ in deg,
  GYR in deg/s, ACC (a - g, torso frame, computed before the step as the server does), FRP
  (contact point and force in the foot frame, only while the foot touches), all with 2 decimals;
  `beam` rebuilds the robot at (x, y, heading).

So a test can run the whole chain (firmware -> bus -> bridge -> server protocol -> physics) and
compare the bridge's pose *estimate* with this server's ground truth (`truth()`), which a real
server does not offer to an agent.
"""
from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from sim.options import WorldOptions
from sim.world import World
from tests.simspark.fake_server import FakeServer


class OdeServer(FakeServer):
    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self.world = World(WorldOptions(agent_loop="external"))
        self.world.reset(x=-2.0, y=0.0, heading_deg=0.0)
        self._names = self.world.joint_names
        self._truth_lock = threading.Lock()
        self.truth_at: dict[float, tuple[np.ndarray, float, bool]] = {}   # message time -> torso truth
        self._sync_q()

    def _sync_q(self) -> None:
        s = self.world.sensors()
        for n, v in zip(self._names, s.q):
            self.q[n] = float(v)

    def _realize(self) -> None:
        beam = self.beam
        received: dict[str, float] = {}
        for head, args in self._queue:      # the commands as the server reads them
            if head in self.eff_to_joint:
                try:
                    received[self.eff_to_joint[head]] = float(args[0])
                except (ValueError, IndexError):
                    pass
        super()._realize()                 # init, beam, the fake's own joint bookkeeping
        with self._truth_lock:
            if self.beam is not None and self.beam is not beam:
                x, y, deg = self.beam
                self.world.reset(x=x, y=y, heading_deg=deg)
            if received:
                self.world.set_velocities(received)   # realised at the start of the next step
        self._sync_q()

    def _step(self) -> None:
        self.sim_time = round(self.sim_time + 0.02, 6)
        with self._truth_lock:
            self.world.step(1)
        self._sync_q()

    def truth(self) -> dict[str, Any]:
        """The torso's ground truth now: position (world, m), heading (deg), fallen."""
        with self._truth_lock:
            s = self.world.sensors()
            return {"position": np.array(s.torso_pos), "heading_deg": s.heading_deg, "fallen": bool(s.fallen)}

    def _perception(self, idx: int) -> str:
        s = self.world.sensors()
        with self._truth_lock:   # what the message stamped sim_time shows: the truth at that instant
            self.truth_at[round(self.sim_time, 2)] = (np.array(s.torso_pos), s.heading_deg, bool(s.fallen))

        def v3(v: Any) -> str:
            return " ".join(f"{float(x):.2f}" for x in v)

        def hj(name: str) -> str:
            return f"(HJ (n {name}) (ax {math.degrees(self.q[name]):.2f}))"

        def frp(i: int, foot: str) -> str:
            if int(s.foot_contacts[i]) <= 0:
                return ""                  # the server sends FRP only while the foot touches
            return f"(FRP (n {foot}) (c {v3(s.foot_cop[i])}) (f {v3(s.foot_force[i])}))"

        gs = "(GS (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
        if self._gs_unum_pending and self.init is not None:
            gs = f"(GS (unum {self.init[0] or 1}) (team left) (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
            self._gs_unum_pending = False
        parts = [f"(time (now {self.sim_time:.2f}))", gs,
                 f"(GYR (n torso) (rt {v3(np.degrees(s.gyro))}))", f"(ACC (n torso) (a {v3(s.acc)}))",
                 hj("hj1"), hj("hj2")]
        if idx % 3 == 0:
            parts.append(self._see)
        parts += [hj(n) for n in ("raj1", "raj2", "raj3", "raj4", "laj1", "laj2", "laj3", "laj4")]
        for i, (side, foot) in enumerate((("r", "rf"), ("l", "lf"))):
            parts += [hj(f"{side}lj{k}") for k in range(1, 6)]
            parts.append(frp(i, foot))
            parts.append(hj(f"{side}lj6"))
        return "".join(parts)


def main(argv: list[str] | None = None) -> int:
    """Serve one agent on 127.0.0.1 (a stand-in for rcssserver3d when trying the HIL without it)."""
    import argparse
    import sys
    ap = argparse.ArgumentParser(prog="python -m tests.simspark.ode_server", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", type=int, default=3100, help="agent port on 127.0.0.1 (default 3100)")
    ap.add_argument("--mode", choices=("sync", "realtime"), default="sync")
    ap.add_argument("--wait", type=float, default=60.0, help="wait this long for the agent, s (default 60)")
    a = ap.parse_args(argv)
    try:
        fs = OdeServer(mode=a.mode, port=a.port, accept_timeout=a.wait)
    except OSError as e:
        print(f"ode_server: cannot listen on 127.0.0.1:{a.port}: {e.strerror or e}", file=sys.stderr)
        return 2
    fs.start()
    print(f"ode_server: {a.mode} mode on 127.0.0.1:{fs.port}, one agent, then exit", file=sys.stderr, flush=True)
    try:
        while not fs.finished.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        fs.stop()
    p, h, fell = fs.truth_at[max(fs.truth_at)] if fs.truth_at else (np.zeros(3), 0.0, False)
    print(f"ode_server: {len(fs.sent)} messages; ground truth at the end: torso x {p[0]:+.3f} y {p[1]:+.3f} "
          f"z {p[2]:.3f} m, heading {h:+.1f} deg, fallen: {'yes' if fell else 'no'}"
          + (f"; protocol errors: {'; '.join(fs.errors)}" if fs.errors else ""), file=sys.stderr)
    return 1 if fs.errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
