"""reflex.png: what the heading reflex did during a walk, from the walk's own files.

The controller's heading estimate is recomputed from the IMU_GYRO frames on the bus log with the
reflex's double model (teachers.heading; the firmware's targets match it to the wire's 1e-4 rad,
tests/hil/test_demo.py), and set against the simulator's ground truth (the recording's torso
yaw); below, the hip yaw-pitch targets the controller sent (its output), and the lateral offset
the reflex is there to hold.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np


def reflex_trace(bus_log: Path, params: Any) -> dict[str, np.ndarray]:
    """Per tick of the walk: t, the estimate psi (rad), u (rad), the rlj1 / llj1 targets on the bus."""
    from hil.bustrace import read_bus_log
    from teachers.heading import HeadingReflex
    bt = read_bus_log(bus_log)
    h = HeadingReflex(params, bt.tick_s)
    psi, u = np.zeros(bt.n), np.zeros(bt.n)
    for k, g in enumerate(bt.gyro_z):
        fresh = bool(np.isfinite(g))
        u[k] = h.tick(float(g) if fresh else 0.0, fresh)
        psi[k] = h.psi
    return {"t": bt.t, "psi": psi, "u": u, "rlj1": bt.targets[:, bt.col("rlj1")], "llj1": bt.targets[:, bt.col("llj1")]}


def reflex_plot(walk_dir: Path, params: Any, path: Path, t_cpg: float | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.record import load_recording
    from sim.world import heading_of
    from sim.base import atomic
    tr = reflex_trace(walk_dir / "bus.log", params)
    rec = load_recording(walk_dir / "run.npz")
    t = rec.field("time")
    x0, y0, h0 = rec.meta["start"]
    yaw = np.array([heading_of(q) for q in rec.field("torso_quat")])
    yaw = (yaw - h0 + 180.0) % 360.0 - 180.0
    tp = rec.field("torso_pos")
    h = math.radians(h0)
    lat = -(tp[:, 0] - x0) * math.sin(h) + (tp[:, 1] - y0) * math.cos(h)

    fig, ax = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    ax[0].plot(t, yaw, color="tab:orange", lw=3, alpha=0.45, label="torso heading, ground truth (simulator)")
    ax[0].plot(tr["t"], np.degrees(tr["psi"]), color="tab:blue", lw=1.2,
               label="controller's estimate ψ = ∫ gyro z (IMU on the bus)")
    ax[0].axhline(0.0, color="k", lw=0.6)
    ax[0].set_ylabel("heading change, deg")
    ax[0].legend(fontsize=8, loc="best")
    ax[1].plot(tr["t"], tr["rlj1"], color="tab:red", lw=1, label="rlj1 target (right toes out)")
    ax[1].plot(tr["t"], tr["llj1"], color="tab:green", lw=1, label="llj1 target (left toes out)")
    ax[1].axhline(-params.u_max, color="k", ls=":", lw=0.8, label=f"-u_max = {-params.u_max:g} rad")
    ax[1].set_ylabel("hip yaw-pitch, rad")
    ax[1].legend(fontsize=8, loc="lower right")
    ax[2].plot(t, lat, color="tab:purple", lw=1.2)
    ax[2].axhspan(-1.5, 1.5, color="tab:green", alpha=0.08, label="|lateral| <= 1.5 m")
    ax[2].set_ylabel("lateral offset, m")
    ax[2].set_xlabel("simulated time, s")
    ax[2].legend(fontsize=8, loc="best")
    for a in ax:
        a.grid(alpha=0.3)
        if t_cpg:
            a.axvline(t_cpg, color="k", ls="--", lw=0.8)
    fig.suptitle(f"Heading reflex during the walk: u = clip({params.gain:g} ψ + {params.gain_i:g} ∫ψ, ±{params.u_max:g} rad)"
                 + (f"; CPG alone from {t_cpg:.2f} s (dashed)" if t_cpg else ""), fontsize=10)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
