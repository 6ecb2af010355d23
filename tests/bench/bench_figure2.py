"""The paper's figure 2 over the range: the per-joint oscillator, configured as
`python -m teachers.learn FILE --layout per-joint` configures it (its defaults: 20 ms tick, 1 ms
steps, tau1(0) = 0.3, K0 = 0.9, 120 s), learns sin(omega t + phase) for omega = 2, 2.5, ... 15 rad/s
and 8 teacher phases each; and the two-layer CPG learns 0.8 sin 5t + 0.4 sin 10t.

    .venv/bin/python -m tests.bench bench_figure2

Per omega of 2, 5, 9 and 15 rad/s (phase 0, the command's own run): the time to lock (first
LOCKED tick), the teacher-off time and the frequency kept after F = 0 (upward crossings of the
output over 30 s of free running) against the teacher's. Over the sweep: the worst of each.
"""
from __future__ import annotations

import numpy as np

from tests.bench.common import report

FREE_S = 30.0
PHASES = 8
OMEGAS = np.arange(2.0, 15.0 + 1e-9, 0.5)


def kept_omega(y: np.ndarray, dt: float) -> float:
    """Angular frequency from the interpolated upward crossings of y - mean(y)."""
    y = y - y.mean()
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    tc = (i + (-y[i]) / (y[i + 1] - y[i])) * dt
    return float(2 * np.pi * (tc.size - 1) / (tc[-1] - tc[0]))


def per_joint(ffi, lib, omega: float, phase: float) -> tuple[float, float, float]:
    """(lock s, teacher-off s, relative error of the kept frequency); inf/nan when not free."""
    from teachers.firmware import run
    from teachers.learn import Controller, LearnOptions
    from teachers.make_sine import make_sine

    opts = LearnOptions(layout="per-joint", progress=False)
    ctl = Controller(ffi, lib, make_sine(omega), opts, 0)
    dt = opts.tick_ms / 1000.0
    t = np.arange(int(round((opts.max_learn_s + FREE_S) / dt))) * dt
    y, mode = run(ffi, lib, ctl.c, np.sin(omega * t + phase)[:, None])
    if not (mode[: int(round(opts.max_learn_s / dt))] == 3).any():
        return float("inf"), float("inf"), float("nan")
    i_lock, i_free = int(np.argmax(mode >= 2)), int(np.argmax(mode == 3))
    free = y[i_free + int(2 / dt): i_free + int(FREE_S / dt), 0]
    return float(t[i_lock]), float(t[i_free]), kept_omega(free, dt) / omega - 1.0


def two_layer_two_harmonics(ffi, lib) -> tuple[float, float]:
    """(teacher-off s, free-run RMS in % of the amplitude over 60 s) for 0.8 sin 5t + 0.4 sin 10t."""
    from teachers.firmware import default_config, run, to_q27
    from teachers.nao_joints import JOINTS

    cfg = default_config(ffi, lib, 1)
    cfg.lim_lo_q27[0], cfg.lim_hi_q27[0] = int(to_q27(JOINTS["hj1"].lower_rad)), int(to_q27(JOINTS["hj1"].upper_rad))
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    dt = cfg.tick_us * 1e-6
    t = np.arange(int(200 / dt)) * dt
    q = 0.8 * np.sin(5 * t) + 0.4 * np.sin(10 * t)
    y, mode = run(ffi, lib, c, q[:, None])
    if not (mode == 3).any():
        return float("inf"), float("nan")
    i = int(np.argmax(mode == 3))
    w = slice(i, i + int(60 / dt))
    return float(t[i]), float(100 * np.sqrt(np.mean((y[w, 0] - q[w]) ** 2)) / ((q.max() - q.min()) / 2))


def main() -> int:
    from tqdm import tqdm

    from teachers.firmware import load

    ffi, lib = load()
    for omega in (2.0, 5.0, 9.0, 15.0):
        lock, off, err = per_joint(ffi, lib, omega, 0.0)
        report(f"figure2_sin{omega:g}t_lock_s", lock, "s simulated")
        report(f"figure2_sin{omega:g}t_teacher_off_s", off, "s simulated")
        report(f"figure2_sin{omega:g}t_kept_omega", omega * (1 + err), f"rad/s ({100 * err:+.4f} %)")
    worst_off, worst_err, where_off, where_err = 0.0, 0.0, 0.0, 0.0
    runs = [(w, p) for w in OMEGAS for p in np.linspace(0, 2 * np.pi, PHASES, endpoint=False)]
    for w, p in tqdm(runs, desc="figure-2 sweep", unit="run", leave=False):
        _, off, err = per_joint(ffi, lib, float(w), float(p))
        if off > worst_off:
            worst_off, where_off = off, w
        if not abs(err) <= worst_err:  # nan (never free) counts as worst
            worst_err, where_err = abs(err), w
    report("figure2_sweep_worst_teacher_off_s", worst_off, f"s simulated (omega {where_off:g}; 2..15 rad/s x {PHASES} phases)")
    report("figure2_sweep_worst_omega_error_pct", 100 * worst_err, f"% (omega {where_err:g})")
    off, rms = two_layer_two_harmonics(ffi, lib)
    report("two_layer_two_harmonics_teacher_off_s", off, "s simulated (0.8 sin 5t + 0.4 sin 10t)")
    report("two_layer_two_harmonics_free_rms_pct", rms, "% of amplitude over 60 s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
