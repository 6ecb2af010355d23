"""CMA-ES search for a fast, straight, stable open-loop walk (teachers.gait), rollouts on Dask.

    python -m teachers.search --out build/teachers/search6 --generations 40 --seconds 10
    python -m teachers.search --out build/teachers/search6b --init build/teachers/search6/gait.json \\
        --sigma 0.3 --seconds 20 --generations 20                      # a second, longer stage
    python -m teachers.search --scheduler tcp://127.0.0.1:8786 ...     # an existing Dask cluster

Every rollout runs in the server's agent loop (sim.options: the bridge's servo at --servo-kp, the
two-cycle delay, printed angles; --agent-loop in-step for the old in-step servo), because a gait is
tuned for the loop it runs in and the real server has that one. Every candidate gait is played open-loop (or, with --heading-reflex, with the controller's heading
reflex on the hip yaw-pitch joints: teachers.heading) from several perturbed start conditions
(teachers.walk_eval: beam heading, start phase, initial joint offset, a push), each rollout an
independent Dask task. By default a LocalCluster of --workers processes (one thread each) is
started, bound to 127.0.0.1 with its dashboard off. The start conditions change every generation
(drawn from the seed and the generation number; all candidates of a generation share them), so
the search optimises the expected walk rather than a few lucky chaotic paths.

Cost of one rollout of D seconds (lower is better):

    not fallen: -v + head |heading change| max(v, 0) (10/D) + lat |lateral| / D
    fallen:      fall + fall_time (1 - t_fall/D) - progress v_before_fall

(v = forward distance / D in m/s, capped at --w-speed-cap when that is > 0; heading in rad;
lateral in m). The heading term is scaled by
the speed: turning only costs while walking, so standing still straight (cost 0) never beats a
turning walk, and the 10/D keeps the weight per second of walking the same for any D. A candidate's cost is (1 - worst) times the mean of
its rollouts' costs plus `worst` times the worst one, plus a penalty for the repair that kept it inside
the joint and motor speed limits (see `repair`).

Outputs in --out: checkpoint.pkl (after every generation, atomically; --resume continues from it),
history.json, convergence.png, and at the end gait.json (the chosen gait with its parameters,
seed, search settings and the open-loop figures of the final check: --final-seconds long walks
from --final-starts held-out start conditions) and teacher.csv (`python -m teachers.gait
--params gait.json --out teacher.csv` writes the same bytes).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sim.base import atomic
from teachers.gait import (ARM_PITCH_RANGE, JOINT_SETS, PERIOD_RANGE_S, TARGET_SPEED_LIMIT, Gait, GaitError, GaitSpec,
                           load_params, save_params, teacher_from_params)
from teachers.heading import HeadingError, HeadingParams
from teachers.nao_joints import JOINTS



@dataclass(frozen=True)
class Weights:
    """The cost's weights (--w-* options); the defaults make a fall always cost more than the
    best walk gains, and let a late fall cost less than an early one."""
    head: float = 1.0         # relative speed lost per rad of heading change in 10 s
    lat: float = 1.0          # cost per m/s of mean lateral drift
    fall: float = 1.5
    fall_time: float = 2.0
    progress: float = 0.3     # a fall after walking fast costs a little less
    worst: float = 0.5        # weight of the worst rollout against the mean
    speed_cap: float = 0.0    # m/s; speed above it earns nothing (0 = no cap): buys margin instead


SPEED_MARGIN = 0.97   # repaired gaits keep their peak target speed below 97 % of the bound
LIMIT_MARGIN = 0.02   # rad inside every joint limit
W_REPAIR = 0.2     # small: the repair already makes every candidate feasible; this only keeps the search near the feasible set

# The start (pitch6, 2 harmonics): sim/example_gait.py's 10 s CMA-ES demo gait (0.35 s period),
# re-timed to 0.30 s and repaired into the motor speed limit (which the demo ignored). It walks
# about 0.25 m/s without falling; a hand-made quick-stepping start fell within 1.3 s.
START_PITCH6 = {
    "period": 0.30,
    "lj3": (0.2197, 0.1502, 0.0105, 0.0817, -0.0018),     # hip
    "lj4": (-0.372, -0.0581, -0.0957, 0.0878, -0.0085),   # knee (bent)
    "lj5": (0.3307, -0.2661, -0.0423, -0.0091, 0.0042),   # ankle
    "aj1": 0.0,                                           # arms stretched forward
}


def start_gait(spec: GaitSpec) -> Gait:
    coef = {j: tuple(START_PITCH6.get(j, (0.0,) * 5)) for j in ("lj3", "lj4", "lj5")}  # type: ignore[misc]
    g = Gait(GaitSpec("pitch6", 2), float(START_PITCH6["period"]), coef, float(START_PITCH6["aj1"]))  # type: ignore[arg-type]
    return g.with_harmonics(spec.harmonics).with_joint_set(spec.joint_set)


def search_stds(spec: GaitSpec) -> np.ndarray:
    """Per-parameter scale of the initial step (multiplied by --sigma)."""
    out = []
    for name in spec.names():
        if name == "period":
            out.append(0.03)
        elif name == "aj1":
            out.append(0.3)
        elif name.startswith("aj1."):
            out.append(0.3)          # arm swing: light joints, large useful amplitudes
        elif name.endswith(".c"):
            out.append(0.08)
        else:
            out.append(0.05 if name[-1] in "12" else 0.02)
    return np.array(out)


def repair(gait: Gait, speed_limit: float = TARGET_SPEED_LIMIT) -> tuple[Gait, float]:
    """The nearest feasible gait by two cheap moves, and how much had to be moved:
    per joint, scale the harmonics down until the peak target speed is below SPEED_MARGIN of
    `speed_limit` (rad/s: the targets' bound, teachers.gait.TARGET_SPEED_LIMIT; the motor limit
    SPEED_LIMIT asks for targets the joints can follow, which holds fast gaits back: the search's
    --target-speed-limit) and the swing fits inside the limits (minus LIMIT_MARGIN); then shift the
    offset inside. The period and the arm pitch are clipped to their ranges."""
    penalty = 0.0
    lo, hi = PERIOD_RANGE_S
    period = min(max(gait.period, lo + 1e-6), hi - 1e-6)
    penalty += abs(period - gait.period) * 10
    arm = min(max(gait.arm_pitch, ARM_PITCH_RANGE[0]), ARM_PITCH_RANGE[1])
    penalty += abs(arm - gait.arm_pitch)
    g = Gait(gait.spec, period, dict(gait.coef), arm, dict(gait.extra_posture))
    peak = g.peak_speed()
    t = np.arange(256) * (period / 256)
    ang = g.angles(t)
    coef = {}
    for j in g.spec.leg_joints:
        c = list(g.coef[j])
        left = "l" + j
        # both legs share the swing (mirrored), so the left leg's limits and the mirrored right
        # leg's limits together bound it
        los, his = [], []
        for side in "lr":
            spec = JOINTS[side + j]
            lo_j, hi_j = spec.lower_rad + LIMIT_MARGIN, spec.upper_rad - LIMIT_MARGIN
            if side == "r" and j in ("lj2", "lj6"):
                lo_j, hi_j = -hi_j, -lo_j      # right = -left
            los.append(lo_j)
            his.append(hi_j)
        lo_j, hi_j = max(los), min(his)
        osc = ang[left] - c[0]
        scale = 1.0
        if peak[left] > SPEED_MARGIN * speed_limit:
            scale = SPEED_MARGIN * speed_limit / peak[left]
        span = float(osc.max() - osc.min()) * scale
        if span > hi_j - lo_j:
            scale *= (hi_j - lo_j) / span
        mx, mn = float(osc.max()) * scale, float(osc.min()) * scale
        off = min(max(c[0], lo_j - mn), hi_j - mx)
        penalty += (1.0 - scale) + 5.0 * abs(off - c[0])
        coef[j] = tuple([off] + [v * scale for v in c[1:]])
    return Gait(g.spec, period, coef, arm, dict(g.extra_posture)), penalty


def rollout_cost(r: Any, seconds: float, w: Weights = Weights()) -> float:
    """Cost of one walk (teachers.walk_eval.WalkResult); see the module docstring."""
    if r.fell:
        tf = r.fall_time if r.fall_time is not None else r.duration
        return w.fall + w.fall_time * (1.0 - tf / seconds) - w.progress * r.distance / max(tf, 1e-6)
    v = r.speed if w.speed_cap <= 0 else min(r.speed, w.speed_cap)
    return -v + w.head * abs(math.radians(r.heading_change_deg)) * max(v, 0.0) * 10.0 / seconds \
        + w.lat * abs(r.lateral) / seconds


def candidate_cost(costs: Sequence[float], repair_penalty: float, w: Weights = Weights()) -> float:
    return (1.0 - w.worst) * float(np.mean(costs)) + w.worst * float(np.max(costs)) + W_REPAIR * repair_penalty


# ------------------------------------------------------------------------------ the Dask task
_WORLD: Any = None


def run_rollout(gait_json: dict[str, Any], cond: Any, seconds: float, ramp_s: float,
                loop: dict[str, Any] | None = None, reflex: dict[str, float] | None = None,
                as_file: bool = False) -> dict[str, Any]:
    """One rollout in a worker process (its World is built once per process and reused).
    loop: the servo loop (sim.options.WorldOptions keywords agent_loop, servo_kp, servo_predict;
    None = the simulator's defaults, the server's agent loop); reflex: the heading reflex's parameters
    (teachers.heading, as JSON) or None for a pure open-loop walk; as_file: play the rows of the
    teacher file the gait makes (as committed: 9 decimals, interpolated between samples) instead
    of the analytic gait. A walk is chaotic, so the final choice is made on what is committed."""
    global _WORLD
    from sim.options import WorldOptions
    from sim.world import World
    from teachers.walk_eval import gait_targets, play
    opts = WorldOptions(**(loop or {}))
    if _WORLD is None or _WORLD.options != opts:
        _WORLD = World(opts)
    g = Gait.from_json(gait_json)
    hp = HeadingParams.from_json(reflex) if reflex is not None else None
    if as_file:
        from teachers.teacher_file import format_teacher, parse_teacher
        from teachers.walk_eval import teacher_targets
        fn = teacher_targets(parse_teacher(format_teacher(teacher_from_params(g, {}))), _WORLD.joint_names)
    else:
        fn = gait_targets(g, _WORLD.joint_names)
    r = play(_WORLD, fn, seconds, cond, ramp_s, reflex=hp)
    return asdict(r)


class Engine:
    """Dask client on a LocalCluster (127.0.0.1, no dashboard) or an existing scheduler."""

    def __init__(self, workers: int, scheduler: str | None) -> None:
        from distributed import Client, LocalCluster
        self.cluster = None
        if scheduler:
            self.client = Client(scheduler, timeout=30)
        else:
            # Loopback only: the scheduler, the workers and their nannies bind 127.0.0.1; the
            # dashboard is off, and the scheduler's remaining HTTP endpoints (health) take a free
            # port on 127.0.0.1 instead of the default :8787 (which other clusters may hold).
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                        dashboard_address=None, scheduler_port=0, silence_logs=40,
                                        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            self.client = Client(self.cluster, timeout=30)

    def map(self, fn: Any, items: list[tuple[Any, ...]], bar: Any = None, timeout: float = 1800.0) -> list[Any]:
        from distributed import as_completed
        futs = [self.client.submit(fn, *it, pure=False) for it in items]
        index = {f.key: i for i, f in enumerate(futs)}
        out: list[Any] = [None] * len(futs)
        for f in as_completed(futs, timeout=timeout):
            out[index[f.key]] = f.result()
            if bar is not None:
                bar.update(1)
        return out

    def close(self) -> None:
        self.client.close(timeout=30)
        if self.cluster is not None:
            self.cluster.close(timeout=30)


# ------------------------------------------------------------------------------ the search
@dataclass
class Settings:
    joint_set: str
    harmonics: int
    seconds: float
    starts: int
    popsize: int
    generations: int
    sigma: float
    seed: int
    ramp_s: float
    init: str | None
    weights: Weights = Weights()
    servo_kp: float | None = None
    agent_loop: str = "server"
    servo_predict: bool = True
    target_speed_limit: float = TARGET_SPEED_LIMIT
    heading_reflex: dict[str, float] | None = None   # teachers.heading.HeadingParams.to_json()


def loop_options(st: Settings) -> dict[str, Any]:
    """The rollouts' servo loop as WorldOptions keywords."""
    out: dict[str, Any] = {"agent_loop": st.agent_loop, "servo_predict": st.servo_predict}
    if st.servo_kp is not None:
        out["servo_kp"] = st.servo_kp
    return out


def _write_pickle(path: Path, obj: object) -> None:
    atomic.write_bytes(path, pickle.dumps(obj))


def _plot(history: list[dict[str, Any]], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    g = [h["gen"] for h in history]
    fig, ax = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax[0].plot(g, [h["best_cost"] for h in history], label="best of generation")
    ax[0].plot(g, [h["median_cost"] for h in history], label="median")
    ax[0].set_ylabel("cost")
    ax[0].legend()
    ax[1].plot(g, [h["best_speed"] for h in history], label="speed of the best (mean over starts)")
    ax[1].plot(g, [h["best_falls"] for h in history], ".", label="falls of the best")
    ax[1].set_xlabel("generation")
    ax[1].legend()
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)


def evaluate_candidates(engine: Engine, xs: list[np.ndarray], spec: GaitSpec, conds: list[Any], st: Settings,
                        bar: Any) -> list[dict[str, Any]]:
    gaits = []
    for x in xs:
        g, pen = repair(Gait.from_vector(spec, x), st.target_speed_limit)
        gaits.append((g, pen))
    seconds, w = st.seconds, st.weights
    items = [(g.to_json(), c, seconds, st.ramp_s, loop_options(st), st.heading_reflex) for g, _ in gaits for c in conds]
    res = engine.map(run_rollout, items, bar)
    out = []
    for i, (g, pen) in enumerate(gaits):
        runs = res[i * len(conds):(i + 1) * len(conds)]
        costs = [rollout_cost(_Result(r), seconds, w) for r in runs]
        out.append({"gait": g, "repair": pen, "cost": candidate_cost(costs, pen, w), "runs": runs,
                    "speed": float(np.mean([r["distance"] / seconds for r in runs])),
                    "falls": int(sum(r["fell"] for r in runs))})
    return out


class _Result:
    """Attribute view of a WalkResult dict (the task returns plain dicts)."""

    def __init__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)

    @property
    def speed(self) -> float:
        return self.distance / self.seconds   # type: ignore[attr-defined,no-any-return]


def run_search(st: Settings, out: Path, engine: Engine, resume: bool, progress: bool,
               final_seconds: float, final_starts: int, final_candidates: int) -> dict[str, Any]:
    import cma
    from tqdm import tqdm

    from teachers.walk_eval import HELD_OUT_SEED, start_conditions
    spec = GaitSpec(st.joint_set, st.harmonics)
    out.mkdir(parents=True, exist_ok=True)
    ck = out / "checkpoint.pkl"
    if resume and ck.exists():
        state = pickle.loads(ck.read_bytes())
        if state["settings"] != asdict(st):
            raise SystemExit(f"search: {ck}: was written with other settings; use a new --out or the same options")
        es, history, gen0, top = state["es"], state["history"], state["gen"], state["top"]
    else:
        if st.init:
            g0, _ = load_params(st.init)
            g0 = g0.with_harmonics(spec.harmonics).with_joint_set(spec.joint_set)
        else:
            g0 = start_gait(spec)
        g0, _ = repair(g0, st.target_speed_limit)
        opts = {"seed": st.seed + 1, "popsize": st.popsize, "verbose": -9, "CMA_stds": list(search_stds(spec))}
        es = cma.CMAEvolutionStrategy(list(g0.to_vector()), st.sigma, opts)
        history, gen0, top = [], 0, []
    n_total = (st.generations - gen0) * st.popsize * st.starts
    bar = tqdm(total=n_total, desc=f"cma-es {st.joint_set}", unit="rollout", disable=not progress, dynamic_ncols=True)
    t0 = time.time()
    for gen in range(gen0, st.generations):
        xs = [np.asarray(x) for x in es.ask()]
        conds = start_conditions(st.starts, seed=st.seed * 100003 + gen)
        ev = evaluate_candidates(engine, xs, spec, conds, st, bar)
        es.tell(xs, [e["cost"] for e in ev])
        costs = [e["cost"] for e in ev]
        b = ev[int(np.argmin(costs))]
        history.append({"gen": gen, "best_cost": b["cost"], "median_cost": float(np.median(costs)),
                        "best_speed": b["speed"], "best_falls": b["falls"], "sigma": float(es.sigma),
                        "wall_s": time.time() - t0})
        # keep the best few of the whole run (re-checked at the end: a cost is one noisy sample)
        top.append((b["cost"], gen, b["gait"].to_json()))
        top = sorted(top, key=lambda v: v[0])[:max(final_candidates, 1)]
        bar.set_postfix(gen=gen, best=f"{b['cost']:.3f}", v=f"{b['speed']:.2f}", falls=b["falls"])
        _write_pickle(ck, {"settings": asdict(st), "es": es, "history": history, "gen": gen + 1, "top": top})
        atomic.write_text(out / "history.json", json.dumps(history, indent=1) + "\n")
    bar.close()
    if history:
        _plot(history, out / "convergence.png")
    # final check: the distribution mean and the best few, long walks from held-out starts, each
    # played as the teacher file it would be (the figures then are those of the file)
    mean_gait, _ = repair(Gait.from_vector(spec, es.result.xfavorite), st.target_speed_limit)
    cands = [("mean", mean_gait)] + [(f"best of gen {g}", Gait.from_json(j)) for _, g, j in top]
    conds = start_conditions(final_starts, seed=HELD_OUT_SEED)
    fbar = tqdm(total=len(cands) * len(conds), desc="final check", unit="walk", disable=not progress, dynamic_ncols=True)
    items = [(g.to_json(), c, final_seconds, st.ramp_s, loop_options(st), st.heading_reflex, True) for _, g in cands for c in conds]
    res = engine.map(run_rollout, items, fbar)
    fbar.close()
    scored = []
    for i, (name, g) in enumerate(cands):
        runs = res[i * len(conds):(i + 1) * len(conds)]
        costs = [rollout_cost(_Result(r), final_seconds, st.weights) for r in runs]
        scored.append((candidate_cost(costs, 0.0, st.weights), name, g, runs))
        print(f"search: final check {name}: cost {scored[-1][0]:.3f}, falls {sum(r['fell'] for r in runs)}/{len(runs)}, "
              f"speed {np.mean([r['distance'] / final_seconds for r in runs]):.3f} m/s, "
              f"lateral {[round(r['lateral'], 2) for r in runs]}, heading {[round(r['heading_change_deg'], 1) for r in runs]}")
    scored.sort(key=lambda s: s[0])
    cost, name, gait, runs = scored[0]
    # the figures the teacher file carries: its own rows played (not the analytic gait), in process
    from teachers.walk_eval import measure_params
    base = {"seed": st.seed}
    reflex = HeadingParams.from_json(st.heading_reflex) if st.heading_reflex is not None else None
    open_loop, summary = measure_params(gait, base, final_seconds, final_starts, HELD_OUT_SEED, st.ramp_s, progress,
                                        loop=loop_options(st), reflex=reflex)
    meta: dict[str, Any] = {
        "seed": st.seed,
        **({"heading_reflex": st.heading_reflex} if st.heading_reflex is not None else {}),
        "search": {**asdict(st), "chosen": name, "generations_done": history[-1]["gen"] + 1 if history else gen0,
                   "final_cost": round(cost, 4),
                   "final_check": {"seconds": final_seconds, "starts": final_starts, "seed": HELD_OUT_SEED}},
        "open_loop": open_loop,
        "falls": f"{summary.falls}/{len(summary.runs)}",
    }
    save_params(out / "gait.json", gait, meta)
    from teachers.teacher_file import write_teacher
    write_teacher(out / "teacher.csv", teacher_from_params(gait, meta))
    return {"cost": cost, "chosen": name, "meta": meta}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.search", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--out", type=Path, default=Path("build/teachers/search"), help="output folder (default build/teachers/search)")
    ap.add_argument("--joints", choices=tuple(JOINT_SETS), default="pitch6",
                    help="driven joints (default pitch6, the paper's; pitch6arms adds the arm swing)")
    ap.add_argument("--harmonics", type=int, default=2, help="harmonics per joint, 1..6 (default 2)")
    ap.add_argument("--seconds", type=float, default=10.0, help="rollout length, s (default 10)")
    ap.add_argument("--starts", type=int, default=3, help="start conditions per candidate (default 3)")
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--sigma", type=float, default=1.0, help="initial step, times the per-parameter scales (default 1)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--ramp", type=float, default=0.5, help="blend-in from the start pose, s")
    ap.add_argument("--init", help="start from this gait parameter file (gait.json)")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (default 2)")
    ap.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://127.0.0.1:8786")
    ap.add_argument("--resume", action="store_true", help="continue from --out/checkpoint.pkl")
    ap.add_argument("--final-seconds", type=float, default=30.0, help="length of the final check walks (default 30)")
    ap.add_argument("--final-starts", type=int, default=5, help="held-out start conditions of the final check (default 5)")
    ap.add_argument("--final-candidates", type=int, default=3, help="best-of-generation gaits re-checked at the end (default 3)")
    for f in fields(Weights):
        ap.add_argument(f"--w-{f.name.replace('_', '-')}", type=float, default=f.default,
                        help=f"cost weight {f.name} (default {f.default})")
    ap.add_argument("--servo-kp", type=float, default=None,
                    help="servo (drive position loop) gain in the simulator, 1/s (default: the simulator's, which the "
                         "bridge to the real server uses too); recorded in the teacher's open_loop metadata, and the "
                         "HIL's drives use it")
    ap.add_argument("--agent-loop", choices=("server", "in-step"), default="server",
                    help="the simulator's servo loop (default: the server's agent loop, with its two-cycle delay, "
                         "which a teacher for the real server must be tuned in)")
    ap.add_argument("--no-predict", action="store_true",
                    help="server loop: the agent servo's P law on the perceived angle, not the predicted one")
    ap.add_argument("--target-speed-limit", type=float, default=TARGET_SPEED_LIMIT,
                    help=f"bound on the teacher's target speed, rad/s (default {TARGET_SPEED_LIMIT:.4f}, 5x the motor "
                         "limit: the servo clamps the joint; the motor limit 6.1395 asks for followable targets)")
    ap.add_argument("--heading-reflex", metavar="GAIN,GAIN_I,U_MAX[,GAIN_Y]",
                    help="walk every rollout with the controller's heading reflex (teachers.heading), e.g. 0.5,0.5,0.1; "
                         "the teacher file records it, and the HIL configures the firmware with it")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    errs = []
    reflex = None
    if a.heading_reflex:
        try:
            reflex = HeadingParams.parse(a.heading_reflex).to_json()
        except HeadingError as e:
            errs.append(f"--heading-reflex: {e}")
    if not (a.target_speed_limit > 0 and math.isfinite(a.target_speed_limit)):
        errs.append("--target-speed-limit must be > 0")
    if not 1 <= a.harmonics <= 6:
        errs.append("--harmonics must be 1..6")
    for name in ("seconds", "sigma", "final_seconds"):
        if not (getattr(a, name) > 0 and math.isfinite(getattr(a, name))):
            errs.append(f"--{name.replace('_', '-')} must be > 0")
    for name in ("starts", "popsize", "generations", "workers", "final_starts"):
        if getattr(a, name) < (2 if name == "popsize" else 1):
            errs.append(f"--{name.replace('_', '-')} is too small")
    if errs:
        print("search: " + "; ".join(errs), file=sys.stderr)
        return 2
    if a.init:
        try:
            load_params(a.init)
        except GaitError as e:
            print(str(e), file=sys.stderr)
            return 1
    wts = Weights(**{f.name: getattr(a, "w_" + f.name) for f in fields(Weights)})
    try:
        from sim.options import WorldOptions
        WorldOptions(**({"agent_loop": a.agent_loop} | ({} if a.servo_kp is None else {"servo_kp": a.servo_kp})))
    except ValueError as e:
        print(f"search: {e}", file=sys.stderr)
        return 2
    st = Settings(a.joints, a.harmonics, a.seconds, a.starts, a.popsize, a.generations, a.sigma, a.seed, a.ramp, a.init, wts,
                  a.servo_kp, a.agent_loop, not a.no_predict, a.target_speed_limit, reflex)
    try:
        engine = Engine(a.workers, a.scheduler)
    except (OSError, TimeoutError) as e:
        print(f"search: cannot reach the Dask scheduler {a.scheduler or '(local cluster)'}: {e}".splitlines()[0], file=sys.stderr)
        return 1
    try:
        r = run_search(st, a.out, engine, a.resume, not a.no_progress, a.final_seconds, a.final_starts, a.final_candidates)
    finally:
        engine.close()
    ol = r["meta"]["open_loop"]
    print(f"search: chose {r['chosen']}: {a.final_starts} walks of {a.final_seconds:g} s: falls {ol['falls']}, "
          f"speed {ol['speed_m_s']} m/s, lateral {ol['lateral_m']} m, heading {ol['heading_deg']} deg, "
          f"25 m reached {ol['reached_25m']}/{ol['starts']} in {ol['t_25m_s']} s")
    print(f"search: wrote {a.out / 'gait.json'} and {a.out / 'teacher.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
