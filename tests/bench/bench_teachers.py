"""Teacher search throughput: rollouts per second through the Dask engine with 1 and 2 workers.

    .venv/bin/python -m tests.bench bench_teachers

Each figure times the same fixed work (24 rollouts of 3 s of the search's start gait from 3 start
conditions) through teachers.search.Engine on a fresh LocalCluster, after one warm-up round that
builds every worker's World, so cluster start-up is not counted.
"""
from __future__ import annotations

import time

from tests.bench.common import report

ROLLOUTS = 24
SECONDS = 3.0


def rollouts_per_s(workers: int) -> float:
    from teachers.gait import GaitSpec
    from teachers.search import Engine, repair, run_rollout, start_gait
    from teachers.walk_eval import start_conditions
    g, _ = repair(start_gait(GaitSpec()))
    conds = start_conditions(3, seed=0)
    items = [(g.to_json(), conds[i % 3], SECONDS, 0.5) for i in range(ROLLOUTS)]
    eng = Engine(workers, None)
    try:
        eng.map(run_rollout, items[:2 * workers])     # warm-up: every worker builds its World
        t0 = time.perf_counter()
        eng.map(run_rollout, items)
        return ROLLOUTS / (time.perf_counter() - t0)
    finally:
        eng.close()


def main() -> int:
    for w in (1, 2):
        report(f"teacher_search_rollouts_per_s_{w}w", rollouts_per_s(w), f"rollouts/s ({SECONDS:g} s rollouts)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
