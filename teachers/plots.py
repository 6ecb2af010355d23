"""The plots of an offline learning run (matplotlib, Agg backend, written atomically).

fig2: the paper's figure 2 for the walking CPG - the rhythm generator's output against the
      normalised teaching signal before learning and around teacher-off, the error over time, and
      the generator's frequency and coupling K over time.
fig3: the paper's figure 3 - teacher (red) against CPG output (blue) for every joint, at the start
      and at the end of free running.
"""
from __future__ import annotations

import os
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from teachers import atomic  # noqa: E402
from teachers.metrics import MIN_AMPLITUDE_RAD, amplitude  # noqa: E402
from teachers.trace import LearnTrace  # noqa: E402

TEACHER_COLOR = "tab:red"  # the paper's colours: red teacher, blue oscillator/CPG
CPG_COLOR = "tab:blue"
MODE_COLORS = {1: "#fff4d6", 2: "#e3f0ff", 3: "#e6f5e6"}


def _save(fig: plt.Figure, path: str | os.PathLike[str]) -> None:
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def normalised(x: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """x with its mid-range removed, scaled to a peak of 1 (over the whole array)."""
    x = np.asarray(x, dtype=np.float64)
    mid = (x.max() + x.min()) / 2.0
    half = (x.max() - x.min()) / 2.0
    return (x - mid) / half if half > 0 else x - mid


def running_rms(e: npt.ArrayLike, n: int) -> npt.NDArray[np.float64]:
    """RMS over the last n samples (fewer at the start), per column."""
    e = np.asarray(e, dtype=np.float64)
    sq = np.concatenate([np.zeros((1,) + e.shape[1:]), np.cumsum(e * e, axis=0)])
    idx = np.arange(1, e.shape[0] + 1)
    lo = np.maximum(idx - n, 0)
    cnt = (idx - lo).reshape((-1,) + (1,) * (e.ndim - 1))
    return np.sqrt(np.maximum(sq[idx] - sq[lo], 0.0) / cnt)


def _window(tr: LearnTrace, start: float, stop: float) -> npt.NDArray[np.bool_]:
    return (tr.t >= start) & (tr.t <= stop)


def _shade_modes(ax: plt.Axes, tr: LearnTrace) -> None:
    change = np.flatnonzero(np.diff(tr.mode)) + 1
    bounds = np.concatenate([[0], change, [tr.t.size - 1]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        m = int(tr.mode[a])
        if m in MODE_COLORS:
            ax.axvspan(tr.t[a], tr.t[b], color=MODE_COLORS[m], lw=0, zorder=0)


def _mark_events(ax: plt.Axes, tr: LearnTrace) -> None:
    if tr.t_locked is not None:
        ax.axvline(tr.t_locked, color="0.4", ls=":", lw=1)
    if tr.t_off is not None:
        ax.axvline(tr.t_off, color="k", ls="--", lw=1)


def plot_fig2(tr: LearnTrace, path: str | os.PathLike[str], title: str = "") -> None:
    """Rhythm generator against the normalised teaching signal, error, frequency and K."""
    j = tr.rhythm_joint
    paper = tr.layout == "per-joint"
    # two-layer: the generator is forced by the normalised teacher, so both are shown normalised;
    # per-joint (the paper's experiment): the oscillator's raw y against the raw teacher Q
    if paper:
        q_show, scale = tr.teach[:, j], (lambda y: y)
        y_label, q_label, ylab = "oscillator output y_out", f"input signal Q ({tr.joints[j]})", "rad"
    else:
        q_show, scale = normalised(tr.teach[:, j]), normalised
        y_label, q_label, ylab = "generator output y (normalised)", f"teaching signal: {tr.joints[j]} normalised", "normalised"
    n_show = 3.0 * tr.period
    fig, axs = plt.subplots(4, 1, figsize=(11, 11), gridspec_kw={"height_ratios": [1, 1, 1.2, 1.2]})
    fig.suptitle(title or f"{'Oscillator of' if paper else 'Rhythm generator learning'} {tr.joints[j]} (cf. the paper's figure 2)", fontsize=12)

    # (a) before learning: the first periods
    sel = _window(tr, tr.t[0], tr.t[0] + n_show)
    axs[0].plot(tr.t[sel], scale(tr.gen_y[sel]), color=CPG_COLOR, label=y_label)
    axs[0].plot(tr.t[sel], q_show[sel], color=TEACHER_COLOR, label=q_label)
    axs[0].set_title("(a) before adaptation", loc="left", fontsize=10)
    axs[0].legend(loc="upper right", fontsize=8)

    # (b) after learning: the periods around teacher-off
    t_end = tr.t_off if tr.t_off is not None else tr.t[-1]
    sel = _window(tr, t_end - n_show, t_end + (n_show if tr.t_off is not None else 0.0))
    axs[1].plot(tr.t[sel], scale(tr.gen_y[sel]), color=CPG_COLOR, label=y_label)
    axs[1].plot(tr.t[sel], q_show[sel], color=TEACHER_COLOR, label=q_label + " (ignored after teacher-off)")
    if tr.t_off is not None:
        # per-joint: F = 0 already from the trim on (K = 0 in (d)), the teacher goes when all are done
        axs[1].axvline(tr.t_off, color="k", ls="--", lw=1, label="teacher off" if paper else "teacher off (F = 0)")
    axs[1].set_title("(b) after adaptation, around teacher-off", loc="left", fontsize=10)
    axs[1].legend(loc="upper right", fontsize=8)
    lim = 1.6 if not paper else 1.15 * max(np.abs(tr.gen_y).max(), np.abs(q_show).max())
    for ax in axs[:2]:
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(ylab)

    # (c) the error over time, RMS over one period
    dt = float(tr.t[1] - tr.t[0]) if tr.t.size > 1 else 1.0
    per = max(1, int(round(tr.period / dt)))
    ax = axs[2]
    _shade_modes(ax, tr)
    if paper:
        # the paper's error = |y_out - Q|: it never vanishes (a Matsuoka cycle is not a sine)
        rms = running_rms(tr.out - tr.teach, per)
        for jj, name in enumerate(tr.joints):
            ax.plot(tr.t, rms[:, jj], lw=1.0, label=f"{name}: |y_out - Q|")
        ax.set_ylabel("error, rad (RMS)")
        ax.set_title("(c) error |y_out - Q|, RMS over one period; background: learning / locked / free", loc="left", fontsize=10)
    else:
        amp = amplitude(tr.teach)
        amp = np.where(amp >= MIN_AMPLITUDE_RAD, amp, np.nan)  # a held joint has no % error
        rms = 100.0 * running_rms(tr.out - tr.teach, per) / amp
        # while learning the output simply is the teacher: only the readout error means anything then
        rms[tr.mode < 2] = np.nan
        for jj, name in enumerate(tr.joints):
            ax.plot(tr.t, np.maximum(rms[:, jj], 1e-3), lw=0.8, label=f"{name} output")
        err = np.maximum(100.0 * tr.err, 1e-3)
        err[tr.mode == 3] = np.nan  # the controller stops updating it once the teacher is off
        ax.plot(tr.t, err, color="k", lw=1.5, label="readout error (controller's own figure)")
        ax.axhline(3.0, color="0.3", lw=0.8, ls="-.")
        ax.set_yscale("log")
        ax.set_ylabel("error, % of amplitude")
        ax.set_title("(c) error: output - teacher, RMS over one period, from lock on; background: learning / locked / free", loc="left", fontsize=10)
    _mark_events(ax, tr)
    ax.legend(loc="upper right", fontsize=7, ncol=4)

    # (d) frequency error (symmetric log: the approach from far away and the last 0.001 % alike)
    ax = axs[3]
    _shade_modes(ax, tr)
    rel = 100.0 * (tr.omega - tr.teacher_omega) / tr.teacher_omega
    ax.plot(tr.t, rel, color=CPG_COLOR, label=f"{'oscillator' if paper else 'generator'} omega vs teacher's {tr.teacher_omega:.4g} rad/s")
    ax.axhline(0.0, color=TEACHER_COLOR, ls="--", lw=1)
    _mark_events(ax, tr)
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_ylabel("omega error, %")
    ax.set_xlabel("simulated time, s")
    ax2 = ax.twinx()
    ax2.plot(tr.t, tr.k, color="tab:green", label="coupling K")
    ax2.set_ylabel("K")
    ax2.set_ylim(bottom=0.0)
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], loc="upper right", fontsize=8)
    ax.set_title(f"(d) {'oscillator' if paper else 'generator'} frequency error and coupling K", loc="left", fontsize=10)
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def plot_fig3(tr: LearnTrace, path: str | os.PathLike[str], rms_pct: Sequence[float | None] | None = None, title: str = "") -> None:
    """Teacher against CPG output per joint, first and last periods of free running."""
    sl = tr.free_slice()
    t = tr.t[sl]
    if t.size < 2:
        raise ValueError("plot_fig3: the run has no free-running part")
    n_show = 2.0 * tr.period
    wins = [(t[0], t[0] + n_show, "start of free running"), (t[-1] - n_show, t[-1], "end of free running")]
    m = len(tr.joints)
    fig, axs = plt.subplots(m, 2, figsize=(11, 1.7 * m + 1.2), sharex="col", squeeze=False)
    fig.suptitle(title or "Teacher (red) against CPG output (blue), teacher switched off (figure 3 of the paper)", fontsize=12)
    for c, (a, b, label) in enumerate(wins):
        sel = _window(tr, a, b)
        for jj, name in enumerate(tr.joints):
            ax = axs[jj, c]
            ax.plot(tr.t[sel], tr.teach[sel, jj], color=TEACHER_COLOR, lw=3.0, alpha=0.55, label="teacher")
            ax.plot(tr.t[sel], tr.out[sel, jj], color=CPG_COLOR, lw=1.0, label="CPG")
            ax.grid(alpha=0.3)
            if c == 0:
                v = None if rms_pct is None else list(rms_pct)[jj]
                extra = "" if rms_pct is None else ("\nheld" if v is None else f"\nRMS {v:.2f} %")
                ax.set_ylabel(f"{name}, rad{extra}", fontsize=8)
            if jj == 0:
                ax.set_title(f"{label} (t = {a:.1f}..{b:.1f} s)", fontsize=10)
        axs[-1, c].set_xlabel("simulated time, s")
    axs[0, 1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    _save(fig, path)

