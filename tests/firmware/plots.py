"""PNG plots of the acceptance runs, written to build/tests/firmware/ for people to look at
(the assertions never depend on them)."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from sim.base.core import ROOT

OUT = ROOT / "build" / "tests" / "firmware"


def _save(fig, name: str) -> Path:
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / name
    fd, tmp = tempfile.mkstemp(prefix=f".{name}-", suffix=".png", dir=OUT)
    os.close(fd)
    fig.savefig(tmp, dpi=90)
    os.replace(tmp, path)
    return path


def plot_walk(name: str, t: np.ndarray, teach: np.ndarray, out: np.ndarray, i_off: int, amp: np.ndarray,
              joints: tuple[str, ...], freq_hz: float) -> Path:
    """Teacher against output over three periods around teacher-off and at the end, per joint,
    and the largest relative error over the whole run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = teach.shape[1]
    span = int(round(3.0 / freq_hz / (t[1] - t[0])))  # three periods, in ticks
    fig, axes = plt.subplots(n + 1, 2, figsize=(12, 2.0 * (n + 1)), squeeze=False)
    for j in range(n):
        for col, (a, b) in enumerate(((i_off - span, i_off + span), (len(t) - span, len(t)))):
            a = max(a, 0)
            ax = axes[j][col]
            ax.plot(t[a:b], teach[a:b, j], "r-", lw=1, label="teacher")
            ax.plot(t[a:b], out[a:b, j], "b.", ms=3, label="CPG output")
            if col == 0:
                ax.axvline(t[i_off], color="k", lw=0.5)
            ax.set_ylabel(joints[j] if j < len(joints) else f"joint {j}")
    axes[0][0].set_title("around teacher-off")
    axes[0][1].set_title("end of the free run")
    axes[0][0].legend(loc="upper right", fontsize=7)
    ax = axes[n][0]
    err = np.abs(out - teach) / amp
    ax.semilogy(t, np.maximum(err.max(axis=1), 1e-6), lw=0.5)
    ax.axvline(t[i_off], color="k", lw=0.5)
    ax.set_ylabel("max |e| / amplitude")
    ax.set_xlabel("t (s)")
    axes[n][1].axis("off")
    fig.tight_layout()
    path = _save(fig, name)
    plt.close(fig)
    return path


def plot_figure2(name: str, t: np.ndarray, teach: np.ndarray, y: np.ndarray, i_free: int) -> Path:
    """The paper's figure 2: oscillation against teacher before and after adaptation, and the
    instantaneous frequency over the run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = t[1] - t[0]
    fig, axes = plt.subplots(3, 1, figsize=(10, 7))
    for ax, (a, b), title in ((axes[0], (0, int(5 / dt)), "before adaptation"),
                              (axes[1], (i_free - int(3 / dt), i_free + int(3 / dt)), "around F = 0")):
        ax.plot(t[a:b], teach[a:b], "r-", lw=1, label="teacher sin 5t")
        ax.plot(t[a:b], y[a:b], "b-", lw=1, label="oscillator y")
        ax.set_title(title)
    axes[1].axvline(t[i_free], color="k", lw=0.5)
    axes[0].legend(loc="upper right", fontsize=7)
    yy = y - y.mean()
    i = np.where((yy[:-1] < 0) & (yy[1:] >= 0))[0]
    tc = (i + (-yy[i]) / (yy[i + 1] - yy[i])) * dt
    axes[2].plot(tc[1:], 2 * np.pi / np.diff(tc), "b.-", ms=2, lw=0.5)
    axes[2].axhline(5.0, color="r", lw=0.5)
    axes[2].axvline(t[i_free], color="k", lw=0.5)
    axes[2].set_ylabel("omega (rad/s)")
    axes[2].set_xlabel("t (s)")
    fig.tight_layout()
    path = _save(fig, name)
    plt.close(fig)
    return path
