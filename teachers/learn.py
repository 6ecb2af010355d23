"""Offline learning: run the fixed-point CPG controller (the C core, through cffi) on a teacher file.

    python -m teachers.learn FILE [--out DIR] [--tick-ms 20] [--substeps N] [--max-learn-s 120]
        [--free-s 60] [--harmonics 4] [--rhythm-joint NAME] [--layout two-layer|per-joint]
        [--no-progress]

The teacher (looped over its whole periods) is fed to cpg_tick() once per controller tick until
the CPG locks, anneals its coupling and switches itself to free running; from then on the teacher
is switched off (cpg_tick gets NULL) and the CPG runs on its own for --free-s seconds while the
teacher is only used as the reference. Printed: the convergence time (simulated and wall-clock),
the per-joint RMS error in % of the joint's amplitude and the phase drift during free running.
--layout per-joint runs the paper's one-oscillator-per-joint layout instead (its figure 2: learn
sin 5t, see teachers.make_sine) and reports the learned and kept frequency.
Written into DIR (under temporary names, renamed into place together once all three are complete;
nothing at all when the run fails):
  fig2_rhythm.png  the paper's figure 2: rhythm generator vs teaching signal, error, omega and K
  fig3_joints.png  the paper's figure 3: teacher vs CPG output per joint in free running
  summary.json     the figures above, machine-readable

Exit status: 0 done; 1 bad teacher file (one line `FILE:LINE: what is wrong`); 2 bad options;
3 the CPG did not reach free running within --max-learn-s; 4 the controller core failed (build,
init or tick error).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from teachers import atomic
from teachers.metrics import MIN_AMPLITUDE_RAD, amplitude, phase_drift, rms_percent, window_omegas
from teachers.nao_joints import JOINTS
from teachers.playback import LoopedTeacher
from teachers.teacher_file import Teacher, TeacherFileError, check_ticks, read_teacher
from teachers.firmware import enum_names
from teachers.trace import LearnTrace

Q27 = float(1 << 27)
Q16 = float(1 << 16)
# The acceptance (issue 2, item 4), reported beside the measured figures.
ACCEPT_OFF_S = 120.0
ACCEPT_RMS_PCT = 3.0
ACCEPT_DRIFT_RAD = 0.01
# issue 11, item 6 (the paper's figure 2, per-joint layout; issue 2 asked 0.5 %): the frequency
# learned and kept within 0.1 % for sin(omega t), omega 2..15 rad/s
PER_JOINT_OMEGA_PCT = 0.1
PER_JOINT_WINDOW_S = 10.0

# Longest learning or free-running time: one hour is 180 000 ticks at 20 ms, tens of MB recorded.
MAX_RUN_S = 3600.0

FIG2 = "fig2_rhythm.png"
FIG3 = "fig3_joints.png"
SUMMARY = "summary.json"

CPG_ERRORS = {
    -1: "CPG_E_NULL", -2: "CPG_E_JOINTS", -3: "CPG_E_HARMONICS", -4: "CPG_E_TIMING", -5: "CPG_E_LIMITS",
    -6: "CPG_E_PARAM", -7: "CPG_E_STATE", -8: "CPG_E_BLOB", -9: "CPG_E_LAYOUT",
}


class LearnError(RuntimeError):
    """A failed run; str() is the one-line message, exit_code the process status."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


@dataclass(frozen=True)
class LearnOptions:
    tick_ms: float = 20.0
    substeps: int | None = None  # None: 1 ms sub-steps
    max_learn_s: float = 120.0
    free_s: float = 60.0
    harmonics: int | None = None  # None: the core's default
    rhythm_joint: str | None = None  # None: the joint with the largest fundamental
    progress: bool = True
    layout: str = "two-layer"  # or "per-joint" (the paper's: one oscillator per joint)


def to_q27(x: npt.ArrayLike) -> npt.NDArray[np.int32]:
    v = np.round(np.asarray(x, dtype=np.float64) * Q27)
    return np.clip(v, -(2**31), 2**31 - 1).astype(np.int32)


def pick_rhythm_joint(teacher: Teacher) -> int:
    """The joint whose fundamental has the largest amplitude: the cleanest rhythm to entrain to."""
    w = 2 * np.pi / teacher.period
    t = teacher.t
    basis = np.stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, teacher.q, rcond=None)
    return int(np.argmax(np.hypot(coef[1], coef[2])))


def cpg_reason(rc: int) -> str:
    """The core's reason for a return code in words, with the code's name: 'a gain, ... (CPG_E_PARAM)'."""
    from teachers.firmware import load
    ffi, lib = load()
    return f"{ffi.string(lib.cpg_strerror(rc)).decode()} ({CPG_ERRORS.get(rc, rc)})"


def _check(rc: int, what: str) -> int:
    if rc < 0:
        raise LearnError(f"learn: {what} failed: {cpg_reason(rc)}", 4)
    return rc


# Per-joint outputs are the oscillators' raw y (about +-2.4 with the paper's gains), not joint
# angles: offline they are left unclamped (Q4.27 holds +-16) so the plots show the real signal.
PER_JOINT_LIMIT_RAD = 15.0


class Controller:
    """The C core's CPG for one teacher, driven one tick at a time."""

    def __init__(self, ffi: Any, lib: Any, teacher: Teacher, opts: LearnOptions, rhythm: int) -> None:
        self.ffi, self.lib = ffi, lib
        n = len(teacher.joints)
        self.n = n
        self.per_joint = opts.layout == "per-joint"
        self.rhythm = rhythm
        cfg = ffi.new("cpg_config_t *")
        layout = lib.CPG_LAYOUT_PER_JOINT if self.per_joint else lib.CPG_LAYOUT_TWO_LAYER
        _check(lib.cpg_default_config(cfg, layout, n), "cpg_default_config")
        tick_us = int(round(opts.tick_ms * 1000))
        cfg.tick_us = tick_us
        cfg.substeps = opts.substeps if opts.substeps is not None else max(1, tick_us // 1000)
        if opts.harmonics is not None:
            cfg.n_harmonics = opts.harmonics
        cfg.rhythm_joint = rhythm
        cfg.auto_free = 1
        for j, name in enumerate(teacher.joints):
            lo, hi = (-PER_JOINT_LIMIT_RAD, PER_JOINT_LIMIT_RAD) if self.per_joint else (JOINTS[name].lower_rad, JOINTS[name].upper_rad)
            cfg.lim_lo_q27[j] = int(to_q27(lo))
            cfg.lim_hi_q27[j] = int(to_q27(hi))
        self.cfg = cfg
        self.c = ffi.new("cpg_t *")
        rc = lib.cpg_init(self.c, cfg)
        if rc < 0:
            hint = ""
            if rc == -4:
                hint = f" (tick {opts.tick_ms:g} ms = {tick_us} us in {cfg.substeps} sub-steps: the core takes 1000..100000 us, divisible by the sub-steps)"
            elif rc == -3:
                hint = f" ({cfg.n_harmonics} harmonics)"
            raise LearnError(f"learn: cpg_init failed: {cpg_reason(rc)}{hint}", 2 if rc in (-3, -4) else 4)
        _check(lib.cpg_learn(self.c), "cpg_learn")
        self.status = ffi.new("cpg_status_t *")
        self.out = np.zeros(n, dtype=np.int32)
        self._out_p = ffi.cast("int32_t *", ffi.from_buffer(self.out))

    def tick(self, teach_q27: npt.NDArray[np.int32] | None) -> int:
        p = self.ffi.NULL if teach_q27 is None else self.ffi.cast("int32_t *", self.ffi.from_buffer(teach_q27))
        return _check(self.lib.cpg_tick(self.c, p, self._out_p), "cpg_tick")

    def read_status(self) -> Any:
        """Status of the rhythm generator (two-layer) or of the plotted joint's oscillator."""
        if self.per_joint:
            _check(self.lib.cpg_get_joint_status(self.c, self.rhythm, self.status), "cpg_get_joint_status")
        else:
            self.lib.cpg_get_status(self.c, self.status)
        return self.status

    def joint_summary(self, names: Sequence[str], stage_names: dict[int, str]) -> str:
        """Per-joint layout: every oscillator's stage, measured omega and K, for a message."""
        parts = []
        for j, name in enumerate(names):
            _check(self.lib.cpg_get_joint_status(self.c, j, self.status), "cpg_get_joint_status")
            st = self.status
            omega = f"{st.omega_q16 / Q16:.4g} rad/s" if st.omega_q16 > 0 else "no period yet"
            parts.append(f"{name} {stage_names.get(st.stage, st.stage)}, omega {omega}, K {st.k_q27 / Q27:.3g}")
        return "; ".join(parts)

    def generator_output(self) -> int:
        """y = [ue]+ - [uf]+ of the rhythm generator / of the plotted joint's oscillator."""
        return int(self.lib.cpg_osc_output(self.c.osc + (self.rhythm if self.per_joint else 0)))


class _Recorder:
    def __init__(self, n_ticks: int, n: int) -> None:
        self.out = np.zeros((n_ticks, n))
        self.gen_y = np.zeros(n_ticks)
        self.mode = np.zeros(n_ticks, dtype=np.int8)
        self.stage = np.zeros(n_ticks, dtype=np.int8)
        self.omega = np.full(n_ticks, np.nan)
        self.k = np.zeros(n_ticks)
        self.err = np.zeros(n_ticks)
        self.n = 0

    def add(self, ctl: Controller, mode: int) -> Any:
        i = self.n
        st = ctl.read_status()
        self.out[i] = ctl.out / Q27
        self.gen_y[i] = ctl.generator_output() / Q27
        self.mode[i] = mode
        self.stage[i] = st.stage
        self.omega[i] = st.omega_q16 / Q16 if st.omega_q16 > 0 else np.nan
        self.k[i] = st.k_q27 / Q27
        self.err[i] = st.err_q27 / Q27
        self.n += 1
        return st


def _progress(total: float, desc: str, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=round(total), desc=desc, unit="sim s", disable=not enabled, mininterval=0.3,
                bar_format="{desc}: {percentage:3.0f}%|{bar:24}| {n_fmt}/{total_fmt} sim s [{elapsed}] {postfix}", file=sys.stderr)


def run(teacher: Teacher, ffi: Any, lib: Any, opts: LearnOptions) -> tuple[LearnTrace, dict[str, float]]:
    """Learn, then free-run; returns the trace and the wall-clock times. Raises LearnError."""
    if opts.rhythm_joint:
        rhythm = teacher.joints.index(opts.rhythm_joint)
    else:
        rhythm = 0 if opts.layout == "per-joint" else pick_rhythm_joint(teacher)
    ctl = Controller(ffi, lib, teacher, opts, rhythm)
    mode_names, stage_names = enum_names(lib, "CPG_MODE_"), enum_names(lib, "CPG_STAGE_")
    tick = opts.tick_ms / 1000.0
    n_learn = int(math.ceil(opts.max_learn_s / tick))
    n_free = int(round(opts.free_s / tick))
    loop = LoopedTeacher(teacher)
    t_all = np.arange(n_learn + n_free, dtype=np.float64) * tick
    teach_all = loop.at(t_all)
    teach_q = to_q27(teach_all)
    rec = _Recorder(n_learn + n_free, ctl.n)
    t_locked: float | None = None
    t_off: float | None = None

    wall0 = time.perf_counter()
    bar = _progress(opts.max_learn_s, "learning", opts.progress)
    per_s = max(1, int(round(1.0 / tick)))
    k = 0
    st = None
    while k < n_learn:
        mode = ctl.tick(teach_q[k])
        st = rec.add(ctl, mode)
        if t_locked is None and mode >= lib.CPG_MODE_LOCKED:
            t_locked = float(t_all[k])
        k += 1
        if mode == lib.CPG_MODE_FREE:
            t_off = float(t_all[k]) if k < t_all.size else None  # the first tick without a teacher
            bar.total = bar.n  # done early: show the bar complete at the time it took
            break
        if k % per_s == 0:
            bar.update(1)
            detail = f"K {rec.k[k - 1]:.3g}" if ctl.per_joint else f"err {100 * rec.err[k - 1]:.1f} %"
            bar.set_postfix_str(f"{mode_names.get(mode, mode)}/{stage_names.get(st.stage, st.stage)} "
                                f"omega {rec.omega[k - 1]:.4g} rad/s {detail}", refresh=False)
    bar.close()
    wall_learn = time.perf_counter() - wall0
    if t_off is None:
        assert st is not None
        omega = rec.omega[k - 1]
        if ctl.per_joint:  # the paper's layout has no readouts: each oscillator's own figures
            raise LearnError(
                f"learn: the CPG did not reach free running within --max-learn-s {opts.max_learn_s:g} s of simulated time "
                f"(mode {mode_names.get(int(rec.mode[k - 1]))}; teacher's omega {2 * np.pi / teacher.period:.4g} rad/s; "
                f"{ctl.joint_summary(teacher.joints, stage_names)}); nothing written", 3)
        raise LearnError(
            f"learn: the CPG did not reach free running within --max-learn-s {opts.max_learn_s:g} s of simulated time "
            f"(mode {mode_names.get(int(rec.mode[k - 1]))}, stage {stage_names.get(int(rec.stage[k - 1]))}, "
            f"omega {omega:.4g} rad/s against the teacher's {2 * np.pi / teacher.period:.4g}, readout error "
            f"{100 * rec.err[k - 1]:.1f} %); nothing written", 3)

    bar = _progress(opts.free_s, "free-running", opts.progress)
    end = k + n_free
    start_free = k
    while k < end:
        mode = ctl.tick(None)  # teacher switched off
        rec.add(ctl, mode)
        k += 1
        if (k - start_free) % per_s == 0:
            bar.update(1)
    bar.close()
    wall_total = time.perf_counter() - wall0
    st = ctl.read_status()
    n = rec.n
    trace = LearnTrace(
        joints=teacher.joints, period=teacher.period, t=t_all[:n], teach=teach_all[:n], out=rec.out[:n],
        gen_y=rec.gen_y[:n], mode=rec.mode[:n], stage=rec.stage[:n], omega=rec.omega[:n], k=rec.k[:n],
        err=rec.err[:n], rhythm_joint=rhythm, t_locked=t_locked, t_off=t_off, layout=opts.layout,
    )
    info = {"wall_learn_s": wall_learn, "wall_total_s": wall_total, "overflow": int(st.overflow),
            "missed": int(st.missed), "ticks": int(st.ticks), "substeps": int(ctl.cfg.substeps),
            "harmonics": int(ctl.cfg.n_harmonics)}
    return trace, info


def figures(trace: LearnTrace, teacher: Teacher, info: dict[str, float], opts: LearnOptions) -> dict[str, Any]:
    """The summary: convergence and free-running figures, with the acceptance verdicts."""
    assert trace.t_off is not None
    sl = trace.free_slice()
    tick = float(trace.t[1] - trace.t[0])
    free_s = float(trace.t[sl][-1] - trace.t[sl][0] + tick)
    amp = amplitude(teacher.q)
    moving = np.flatnonzero(amp >= MIN_AMPLITUDE_RAD)  # held joints have no phase or % error
    ref = int(np.searchsorted(moving, trace.rhythm_joint)) if trace.rhythm_joint in moving else 0
    drift = phase_drift(trace.t[sl], trace.out[sl][:, moving], trace.teach[sl][:, moving], trace.period, ref_joint=ref)
    fig: dict[str, Any] = {
        "teacher": {"file": teacher.path, "joints": list(teacher.joints), "period_s": teacher.period,
                    "omega_rad_s": trace.teacher_omega, "dt_s": teacher.dt, "duration_s": teacher.duration,
                    "source": teacher.source,
                    "amplitude_rad": {j: float(a) for j, a in zip(teacher.joints, amplitude(teacher.q))}},
        "controller": {"layout": trace.layout, "tick_ms": opts.tick_ms, "substeps": info["substeps"],
                       "harmonics": info["harmonics"], "rhythm_joint": trace.joints[trace.rhythm_joint]},
        "convergence": {"locked_s": trace.t_locked, "teacher_off_s": trace.t_off,
                        "wall_s": info["wall_learn_s"], "wall_total_s": info["wall_total_s"]},
        "core": {"overflow": info["overflow"], "missed": info["missed"], "ticks": info["ticks"]},
        "files": {"fig2": FIG2, "fig3": FIG3},
    }
    free: dict[str, Any] = {
        "duration_s": free_s,
        "phase_drift_between_joints_rad": drift.between_joints_rad,
        "phase_drift_vs_teacher_rad": drift.vs_teacher_rad,
    }
    if trace.layout == "per-joint":
        # the paper's figure-2 experiment (issue 2, item 3): the frequency learned and kept
        w = trace.teacher_omega
        # windows of >= 10 s (and >= 4 periods): a crossing interpolated between 20 ms samples is
        # off by ~0.1 ms, 0.05 % of a 4-period window at 15 rad/s
        win = max(4, min(math.ceil(PER_JOINT_WINDOW_S / trace.period), math.floor(free_s / (2 * trace.period))))
        per_joint = [window_omegas(trace.t[sl], trace.out[sl, j], trace.period, win) for j in moving]
        first = np.array([o[0] if o.size else np.nan for o in per_joint])
        dev = max(float(np.max(np.abs(o / w - 1.0))) if o.size else np.inf for o in per_joint)
        free.update({
            "omega_window_periods": win,
            "omega_learned_rad_s": {trace.joints[j]: float(v) for j, v in zip(moving, first)},
            "omega_learned_error_pct": float(100.0 * np.max(np.abs(first / w - 1.0))),
            "omega_max_deviation_pct": 100.0 * dev,
            "error_rms_rad": {j: float(v) for j, v in zip(trace.joints, np.sqrt(np.mean((trace.out[sl] - trace.teach[sl]) ** 2, axis=0)))},
        })
        fig["acceptance"] = {
            "omega_within_pct": PER_JOINT_OMEGA_PCT,
            "omega_learned_ok": free["omega_learned_error_pct"] <= PER_JOINT_OMEGA_PCT,
            "omega_kept_ok": free["omega_max_deviation_pct"] <= PER_JOINT_OMEGA_PCT,
        }
    else:
        safe = np.where(amp >= MIN_AMPLITUDE_RAD, amp, np.nan)
        rms_rad = np.sqrt(np.mean((trace.out[sl] - trace.teach[sl]) ** 2, axis=0))
        rms = rms_percent(trace.out[sl], trace.teach[sl], safe)
        aligned = rms_percent(trace.out[sl], _phase_aligned_teacher(trace, teacher, drift, ref), safe)
        omega_free = trace.omega[sl][np.isfinite(trace.omega[sl])]
        omega_end = float(omega_free[-1]) if omega_free.size else float("nan")
        free.update({
            "rms_pct": {j: (float(v) if np.isfinite(v) else None) for j, v in zip(trace.joints, rms)},
            "rms_pct_max": float(np.nanmax(rms)),
            "rms_rad": {j: float(v) for j, v in zip(trace.joints, rms_rad)},
            "held_joints": [trace.joints[j] for j in range(len(trace.joints)) if j not in moving],
            "rms_pct_phase_aligned": {j: (float(v) if np.isfinite(v) else None) for j, v in zip(trace.joints, aligned)},
            "rms_pct_phase_aligned_max": float(np.nanmax(aligned)),
            "omega_rad_s": omega_end,
            "omega_error_pct": 100.0 * (omega_end - trace.teacher_omega) / trace.teacher_omega,
        })
        fig["acceptance"] = {
            "teacher_off_within_s": ACCEPT_OFF_S, "rms_pct_max": ACCEPT_RMS_PCT, "drift_rad_max": ACCEPT_DRIFT_RAD,
            "teacher_off_ok": trace.t_off <= ACCEPT_OFF_S,
            "rms_ok": bool(np.nanmax(rms) <= ACCEPT_RMS_PCT),
            "drift_ok": drift.between_joints_rad <= ACCEPT_DRIFT_RAD,
        }
    fig["free_run"] = free
    return fig


def _phase_aligned_teacher(trace: LearnTrace, teacher: Teacher, drift: Any, ref_col: int) -> npt.NDArray[np.float64]:
    """The teacher shifted in time, window by window, by the reference joint's measured lag: what
    the output is compared with to see the shape error alone, without the phase drift."""
    sl = trace.free_slice()
    t = trace.t[sl]
    loop = LoopedTeacher(teacher)
    ref = np.empty((t.size, len(trace.joints)))
    lag = drift.lag[:, ref_col]
    win = np.searchsorted(drift.window_t, t, side="right") - 1
    win = np.clip(win, 0, lag.size - 1)
    shift = lag[win] / trace.teacher_omega  # out(t) ~ teacher(t + lag / omega)
    ref[:] = loop.at(t + shift)
    return ref


def report_lines(fig: dict[str, Any]) -> list[str]:
    c, f, a = fig["convergence"], fig["free_run"], fig["acceptance"]
    ok = {True: "ok", False: "FAIL"}
    ctl = fig["controller"]
    lines = [
        f"teacher: {fig['teacher']['file']} ({len(fig['teacher']['joints'])} joints, period {fig['teacher']['period_s']:.6g} s, "
        f"omega {fig['teacher']['omega_rad_s']:.6g} rad/s); {ctl['layout']} CPG, "
        + (f"rhythm from {ctl['rhythm_joint']}, " if ctl["layout"] == "two-layer" else "")
        + f"tick {ctl['tick_ms']:g} ms x {ctl['substeps']} sub-steps"
        + (f", {ctl['harmonics']} harmonics" if ctl["layout"] == "two-layer" else ""),
    ]
    off = f"locked at {c['locked_s']:.2f} s; teacher off at {c['teacher_off_s']:.2f} s simulated ({c['wall_s']:.2f} s wall)"
    if ctl["layout"] == "per-joint":
        lines.append(off)
        lines.append(f"free running {f['duration_s']:.1f} s: frequency measured from the outputs ({f['omega_window_periods']}-period windows):")
        lines += [f"  {j:5s} learned {v:.6g} rad/s" for j, v in f["omega_learned_rad_s"].items()]
        lines += [
            f"  learned within {f['omega_learned_error_pct']:.4f} % of the teacher  [acceptance <= {a['omega_within_pct']:g} %: {ok[a['omega_learned_ok']]}]",
            f"  kept within {f['omega_max_deviation_pct']:.4f} % over the free run  [acceptance <= {a['omega_within_pct']:g} %: {ok[a['omega_kept_ok']]}]",
        ]
        if len(f["omega_learned_rad_s"]) > 1:
            lines.append(f"phase drift between joints: {f['phase_drift_between_joints_rad']:.2e} rad")
    else:
        lines.append(f"{off}  [acceptance <= {a['teacher_off_within_s']:g} s: {ok[a['teacher_off_ok']]}]")
        lines.append(f"free running {f['duration_s']:.1f} s: RMS error, % of amplitude:")
        lines += [f"  {j:5s} {v:6.3f} %" if v is not None else f"  {j:5s} held (moves < {1000 * MIN_AMPLITUDE_RAD:g} mrad): RMS {1000 * f['rms_rad'][j]:.3f} mrad"
                  for j, v in f["rms_pct"].items()]
        lines += [
            f"  max   {f['rms_pct_max']:6.3f} %  [acceptance <= {a['rms_pct_max']:g} %: {ok[a['rms_ok']]}]",
            f"  shape alone (teacher re-aligned to the drifting phase every 4 periods): max {f['rms_pct_phase_aligned_max']:.3f} %",
            f"phase drift between joints: {f['phase_drift_between_joints_rad']:.2e} rad  [acceptance <= {a['drift_rad_max']:g} rad: {ok[a['drift_ok']]}]",
            f"phase drift against the teacher: {f['phase_drift_vs_teacher_rad']:+.4f} rad over {f['duration_s']:.0f} s "
            f"(generator omega {f['omega_rad_s']:.6g} rad/s, {f['omega_error_pct']:+.4f} %)",
        ]
    lines.append(f"fixed-point overflows: {fig['core']['overflow']}")
    return lines


def write_outputs(out_dir: Path, trace: LearnTrace, fig: dict[str, Any]) -> None:
    """All three files are made under temporary names first and renamed only when every one of
    them is complete, so a failure leaves the previous set untouched."""
    from teachers.plots import plot_fig2, plot_fig3

    out_dir.mkdir(parents=True, exist_ok=True)
    name = Path(fig["teacher"]["file"]).name
    with contextlib.ExitStack() as stack:
        f2, f3, sj = (stack.enter_context(atomic.atomic_path(out_dir / n)) for n in (FIG2, FIG3, SUMMARY))
        who = "oscillator of" if trace.layout == "per-joint" else "rhythm generator learning"
        plot_fig2(trace, f2, title=f"{name}: {who} {trace.joints[trace.rhythm_joint]} (cf. the paper's figure 2)")
        plot_fig3(trace, f3, rms_pct=list(fig["free_run"]["rms_pct"].values()) if "rms_pct" in fig["free_run"] else None,
                  title=f"{name}: teacher (red) against CPG output (blue) after teacher-off (cf. the paper's figure 3)")
        sj.write_text(json.dumps(fig, indent=2) + "\n", encoding="utf-8")


def _positive(kind: type, what: str):  # noqa: ANN202 - argparse type factory
    def conv(s: str):  # noqa: ANN202
        try:
            v = kind(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, not {s!r}") from None
        if not (v > 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"{what} must be positive, not {s!r}")
        return v
    return conv


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.learn", description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 2)[2], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", help="teacher CSV (teachers/README.md)")
    ap.add_argument("--out", default="out/learn", help="folder for the plots and summary.json (default out/learn)")
    ap.add_argument("--tick-ms", type=_positive(float, "--tick-ms"), default=20.0, help="controller tick (default 20 ms)")
    ap.add_argument("--substeps", type=_positive(int, "--substeps"), default=None, help="oscillator steps per tick (default: 1 ms steps)")
    ap.add_argument("--max-learn-s", type=_positive(float, "--max-learn-s"), default=120.0, help="give up learning after this much simulated time (default 120 s)")
    ap.add_argument("--free-s", type=_positive(float, "--free-s"), default=60.0, help="free-running time after teacher-off (default 60 s)")
    ap.add_argument("--harmonics", type=_positive(int, "--harmonics"), default=None, help="readout harmonics per joint (default: the core's)")
    ap.add_argument("--rhythm-joint", default=None, help="joint that teaches the rhythm (default: largest fundamental); "
                    "per-joint layout: the joint shown in figure 2 (default: the first)")
    ap.add_argument("--layout", choices=("two-layer", "per-joint"), default="two-layer",
                    help="two-layer walking CPG (default), or the paper's one oscillator per joint (figure 2: sin 5t)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)

    # Everything that can be checked is checked before anything is built, run or written.
    try:
        teacher = read_teacher(args.file)
    except TeacherFileError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    if args.rhythm_joint is not None and args.rhythm_joint not in teacher.joints:
        print(f"learn: --rhythm-joint {args.rhythm_joint!r} is not a column of {args.file} ({', '.join(teacher.joints)})", file=sys.stderr)
        return 2
    for name, v in (("--max-learn-s", args.max_learn_s), ("--free-s", args.free_s)):
        if v > MAX_RUN_S:  # every tick is kept in memory for the plots
            print(f"learn: {name} {v:g} s is more than this command records ({MAX_RUN_S:g} s)", file=sys.stderr)
            return 2
    min_free = 8 * teacher.period  # two phase windows of 4 periods
    if args.free_s < min_free:
        print(f"learn: --free-s {args.free_s:g} s is too short to measure a phase drift; need at least {min_free:.3g} s (8 periods)", file=sys.stderr)
        return 2
    opts = LearnOptions(tick_ms=args.tick_ms, substeps=args.substeps, max_learn_s=args.max_learn_s, free_s=args.free_s,
                        harmonics=args.harmonics, rhythm_joint=args.rhythm_joint, progress=not args.no_progress,
                        layout=args.layout)
    try:
        check_ticks(teacher, opts.tick_ms / 1000.0, max_omega=None)   # offline: no bus in between
    except TeacherFileError as exc:
        print(f"{exc}; use a shorter --tick-ms", file=sys.stderr)
        return 2
    try:
        from teachers.firmware import load

        ffi, lib = load()
    except Exception as exc:  # a build failure: one line, the compiler's first error if there is one
        text = str(exc).strip().splitlines() or [type(exc).__name__]
        first = next((ln for ln in text if "error" in ln.lower()), text[0])
        print(f"learn: cannot build/load the controller core: {first.strip()}", file=sys.stderr)
        return 4
    try:
        trace, info = run(teacher, ffi, lib, opts)
        fig = figures(trace, teacher, info, opts)
    except LearnError as exc:
        print(str(exc), file=sys.stderr)
        return exc.exit_code
    for line in report_lines(fig):
        print(line)
    out_dir = Path(args.out)
    try:
        write_outputs(out_dir, trace, fig)
    except OSError as exc:
        print(f"learn: cannot write into {out_dir}: {exc.strerror or exc}", file=sys.stderr)
        return 4
    print(f"wrote {out_dir / FIG2}, {out_dir / FIG3}, {out_dir / SUMMARY}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
