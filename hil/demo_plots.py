"""The demo's figures from its bus logs and recordings (hil/demo.py): fig 3 of the walk, the
handover, the acceptance paths. matplotlib is imported where a figure is drawn: it costs seconds,
which `python -m hil --help` should not pay."""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Sequence

import numpy as np

from hil.bustrace import read_bus_log
from hil.demo_options import GOAL_M, MAX_DRIFT_M
from sim.record import load_recording
from sim.base import atomic
from teachers.metrics import MIN_AMPLITUDE_RAD, amplitude, rms_percent
from teachers.playback import LoopedTeacher
from teachers.trace import LearnTrace

if TYPE_CHECKING:   # the stages import this module
    from hil.demo_learn import Learned
    from hil.demo_walk import Walk


def walk_fig3(walk_log: Path, tch: Any, t_store: float, t_cpg: float, joints: Sequence[str],
              path: Path) -> dict[str, Optional[float]]:
    """fig 3 of the walk: teacher against the CPG's servo targets (bus log) from the instant t_cpg
    the CPG took over, the teacher taken at the phase the stored parameters continue from
    (t_store at t_cpg). Returns the per-joint RMS (% of amplitude; None: a held joint)."""
    from teachers.plots import plot_fig3   # imports matplotlib: here, not at start-up (module docstring)
    bt = read_bus_log(walk_log)
    cols = [bt.col(j) for j in joints]
    out = bt.targets[:, cols]
    ok = np.all(np.isfinite(out), axis=1) & (bt.t >= t_cpg - 1e-9)
    t = bt.t[ok]
    out = out[ok]
    ref = LoopedTeacher(tch).at(t - t_cpg + t_store)
    amp = amplitude(LoopedTeacher(tch).at(np.arange(0, tch.period, 0.001)))
    moving = amp >= MIN_AMPLITUDE_RAD
    rms: list[Optional[float]] = [float(v) if mv else None
                                  for v, mv in zip(rms_percent(out, ref, np.where(moving, amp, 1.0)), moving)]
    n = t.size
    mv = [i for i in range(len(joints)) if moving[i]]   # held joints are not plotted (a flat line)
    tr = LearnTrace(joints=tuple(joints[i] for i in mv), period=tch.period, t=t, teach=ref[:, mv], out=out[:, mv],
                    gen_y=np.zeros(n),
                    mode=np.full(n, 3, dtype=np.int8), stage=np.zeros(n, dtype=np.int8), omega=np.full(n, np.nan),
                    k=np.zeros(n), err=np.zeros(n), rhythm_joint=0, t_locked=None, t_off=float(t[0]))
    plot_fig3(tr, path, rms_pct=[rms[i] for i in mv],
              title="Walk on the CPG alone: teacher (red) against the servo targets on the bus (blue), per joint (cf. figure 3)")
    return dict(zip(joints, rms))


def handover_plot(L: Learned, joints: Sequence[str], path: Path) -> None:
    """Per joint, the servo targets on the bus against the teacher around the two steps of the
    handover: the blend (targets leave the teacher for the CPG's readouts) and F = 0."""
    import matplotlib   # here, not at start-up: seconds to import (module docstring)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    bt, h = L.bus, L.handover
    full = L.teacher_full[:, [list(L.shadow_trace.joints).index(j) for j in joints]]
    wins = [(h["t_blend"] - 0.6, h["t_blend"] + 1.9, "blend: the output leaves the teacher for the CPG"),
            (h["t_free"] - 1.0, h["t_free"] + 1.5, "teacher off, F = 0")]
    fig, axs = plt.subplots(len(joints), 2, figsize=(12, 1.5 * len(joints) + 1.4), sharex="col", squeeze=False)
    for c, (a, b, what) in enumerate(wins):
        sel = (bt.t >= a) & (bt.t <= b)
        for i, j in enumerate(joints):
            ax = axs[i, c]
            ax.plot(bt.t[sel], full[sel, i], color="tab:red", lw=3, alpha=0.5, label="teacher")
            ax.plot(bt.t[sel], bt.targets[sel, bt.col(j)], ".-", color="tab:blue", lw=0.8, ms=3, label="servo target (bus)")
            ax.axvline(h["t_blend"] if c == 0 else h["t_free"], color="k", ls="--", lw=1)
            if c == 0:
                ax.set_ylabel(f"{j}, rad", fontsize=8)
            ax.grid(alpha=0.3)
        axs[0, c].set_title(what, fontsize=10)
        axs[-1, c].set_xlabel("simulated time, s")
    axs[0, 1].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Handover teacher -> CPG on the bus: largest target step {h['max_step']:.4f} rad/tick "
                 f"(teacher's own largest {h['teacher_max_step']:.4f} rad/tick), largest step difference "
                 f"from the teacher {h['max_excess_step']:.4f} rad", fontsize=10)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)


def acceptance_plot(walks: list[Walk], path: Path, max_drift: float = MAX_DRIFT_M) -> None:
    import matplotlib   # here, not at start-up: seconds to import (module docstring)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for w in walks:
        rec = load_recording(w.out / "run.npz")
        tp = rec.field("torso_pos")
        x0, y0, h0 = rec.meta["start"]   # the start frame of every figure: the pose after settling
        h = math.radians(h0)
        d = tp[:, :2] - np.array([x0, y0])
        fwd = d[:, 0] * math.cos(h) + d[:, 1] * math.sin(h)
        lat = -d[:, 0] * math.sin(h) + d[:, 1] * math.cos(h)
        ok, _ = w.verdict()
        ax.plot(fwd, lat, lw=1.5, label=f"{w.label}: {'pass' if ok else 'FAIL'}")
        if w.fell:
            ax.plot(fwd[-1], lat[-1], "rx", ms=10, mew=2)
    ax.axhspan(-max_drift, max_drift, color="tab:green", alpha=0.08, label=f"|drift| <= {max_drift:g} m")
    ax.axvline(GOAL_M, color="k", ls="--", lw=1)
    ax.set_xlabel("forward along the start heading, m")
    ax.set_ylabel("lateral (left +), m")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title("Acceptance walks on the learned CPG, teacher off: torso paths from above, start frame")
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)

