"""Open-loop playback of a joint trajectory and its outcome: the cheap evaluation the gait search
(CMA-ES over thousands of 10 s rollouts) calls.

    from sim.rollout import rollout
    r = rollout(targets)        # (steps, 22) rad at the world's step, or a Trajectory
    r.distance, r.lateral, r.heading_change_deg, r.fell

Distance and lateral drift are the torso's displacement measured in the frame of the robot's
start pose: `distance` along its initial heading (forward +), `lateral` to its left (+).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.options import WorldOptions
from sim.record import Recorder
from sim.trajectory import Trajectory
from sim.world import World, heading_of


@dataclass(frozen=True)
class RolloutResult:
    distance: float            # m, forward along the start heading
    lateral: float             # m, to the left of the start heading
    heading_change_deg: float  # deg, counter-clockwise +, wrapped to (-180, 180]
    fell: bool
    fall_time: float | None    # s after the start, when the fall was detected
    duration: float            # s simulated (shorter than asked if it stopped at a fall)
    final_pos: tuple[float, float, float]

    def line(self) -> str:
        fell = f"yes, at {self.fall_time:.2f} s" if self.fell and self.fall_time is not None else "no"

        def z(v: float, nd: int) -> float:   # no "-0.000"
            return round(v, nd) + 0.0
        return (f"{self.duration:.2f} s simulated: distance {z(self.distance, 3):+.3f} m, lateral drift "
                f"{z(self.lateral, 3):+.3f} m, heading change {z(self.heading_change_deg, 1):+.1f} deg, fell: {fell}")


def outcome(world: World) -> RolloutResult:
    """The outcome so far, relative to the world's start pose (World.start)."""
    x0, y0, h0 = world.start
    s = world.sensors()
    dx, dy = s.torso_pos[0] - x0, s.torso_pos[1] - y0
    c, sn = math.cos(math.radians(h0)), math.sin(math.radians(h0))
    dh = (heading_of(s.torso_quat) - h0 + 180.0) % 360.0 - 180.0
    return RolloutResult(distance=float(c * dx + sn * dy), lateral=float(-sn * dx + c * dy),
                         heading_change_deg=float(dh), fell=s.fallen, fall_time=world.fall_time,
                         duration=world.time, final_pos=tuple(float(v) for v in s.torso_pos))  # type: ignore[arg-type]


def rollout(trajectory: np.ndarray | Trajectory, seconds: float = 10.0, *, world: World | None = None,
            options: WorldOptions | None = None, x: float = 0.0, y: float = 0.0, heading_deg: float = 0.0,
            settle_s: float = 0.0, ramp_s: float = 0.0, loop: bool = True, stop_on_fall: bool = True,
            recorder: Recorder | None = None) -> RolloutResult:
    """Resets the world (a beam to x, y, heading), optionally settles, and plays the trajectory
    open-loop for `seconds` (or until a fall with stop_on_fall). `trajectory`: an (n, 22) array of
    targets, one row per step (n >= steps; the extra rows are ignored), or a Trajectory sampled
    at the step times (looped if `loop`). ramp_s blends from the rest pose into it."""
    w = world or World(options)
    n = int(round(seconds / w.options.dt))
    if n < 1:
        raise ValueError(f"rollout: seconds must cover at least one step, got {seconds}")
    times = (np.arange(n) + 1) * w.options.dt
    if isinstance(trajectory, Trajectory):
        targets = trajectory.targets(w.joint_names, times, loop)
    else:
        targets = np.asarray(trajectory, dtype=np.float64)
        if targets.ndim != 2 or targets.shape[1] != w.n_joints or targets.shape[0] < n:
            raise ValueError(f"rollout: targets must be ({n}+, {w.n_joints}), got {targets.shape}")
        targets = targets[:n]
    if ramp_s > 0:
        a = np.clip(times / ramp_s, 0.0, 1.0)[:, None]
        targets = targets * a
    w.reset(x=x, y=y, heading_deg=heading_deg, settle_s=settle_s)
    w.record(recorder)
    try:
        done = w.step(n, targets=targets, stop_on_fall=stop_on_fall)
    finally:
        w.record(None)
    return outcome(w)


# ---------------------------------------------------------------------------- parallel rollouts
_worker_world: World | None = None
_worker_kw: dict = {}


def _init_worker(options: WorldOptions | None, kw: dict) -> None:
    global _worker_world, _worker_kw
    _worker_world = World(options)
    _worker_kw = kw


def _run_one(targets: np.ndarray) -> RolloutResult:
    assert _worker_world is not None
    return rollout(targets, world=_worker_world, **_worker_kw)


class RolloutPool:
    """Rollouts in worker processes, one World each (the search's hot loop):

        with RolloutPool(workers=2, seconds=10.0) as pool:
            results = pool.map([targets_a, targets_b, ...])

    Results are identical to serial `rollout` calls (each rollout resets and reseeds its world).
    `timeout` (s) bounds a whole map call; on expiry it raises TimeoutError and the pool is shut."""

    def __init__(self, workers: int | None = None, options: WorldOptions | None = None, **rollout_kw: object) -> None:
        import concurrent.futures as cf
        import multiprocessing as mp
        import os as _os

        self.workers = workers or min(2, _os.cpu_count() or 1)
        self._ex = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                          initializer=_init_worker, initargs=(options, dict(rollout_kw)))

    def map(self, trajectories: list[np.ndarray], timeout: float | None = 600.0) -> list[RolloutResult]:
        try:
            return list(self._ex.map(_run_one, trajectories, timeout=timeout))
        except TimeoutError:
            self.close()
            raise

    def close(self) -> None:
        self._ex.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "RolloutPool":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
