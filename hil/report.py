"""What a HIL run leaves behind for people: the summary lines and the pictures (headless, Agg)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from hil.scenario import MODE_NAMES


def pictures(out: Path, npz: Path, trace: list, joints: tuple[str, ...], scenario: str, gif: bool, r: Any) -> list[Path]:
    """strip.png, path.png (sim.render), status.png, and run.gif when asked."""
    from sim import render
    from sim.record import load_recording
    recording = load_recording(npz)
    title = f"hil {scenario}: {r.distance:+.2f} m, drift {r.lateral:+.2f} m, fell: {'yes' if r.fell else 'no'}"
    if recording.meta.get("pose") == "estimated":   # a run on rcssserver3d: no ground truth
        title += f" (estimated pose, {recording.meta.get('source', 'server')})"
    paths = [render.snapshot_strip(recording, out / "strip.png"), render.path_plot(recording, out / "path.png", title=title)]
    if gif:
        paths.append(render.animation(recording, out / "run.gif"))
    if trace:
        paths.append(status_plot(out / "status.png", trace, joints, scenario))
    return paths


def status_plot(path: Path, trace: list, joints: tuple[str, ...], scenario: str) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array([x[0] for x in trace])
    mode = np.array([x[1] for x in trace])
    omega = np.array([x[2] for x in trace])
    kk = np.array([x[3] for x in trace])
    err = np.array([x[4] for x in trace])
    tgt = np.array([x[5] for x in trace])
    tch = np.array([x[6] for x in trace])
    fig = plt.figure(figsize=(10, 8))
    gs = fig.add_gridspec(3, 2)
    a0 = fig.add_subplot(gs[0, :])
    a1 = fig.add_subplot(gs[1, :], sharex=a0)
    a0.plot(t, omega, label="omega (rad/s)")
    a0.plot(t, mode, drawstyle="steps-post", label="mode (0 idle 1 learn 2 locked 3 free)")
    a0.legend(loc="upper right", fontsize=8)
    a1.plot(t, kk, label="K")
    a1.plot(t, err, label="readout error")
    a1.legend(loc="upper right", fontsize=8)
    a1.set_xlabel("simulated time (s)")
    span = min(2.0, float(t[-1] - t[0]) if t.size > 1 else 0.0)
    for col, (lo, what) in enumerate(((t[0], "first"), (t[-1] - span, "last"))):
        ax = fig.add_subplot(gs[2, col])
        sel = (t >= lo) & (t <= lo + span)
        for i, j in enumerate(joints[:3]):
            line, = ax.plot(t[sel], tgt[sel, i], label=f"{j} target (bus)")
            if np.isfinite(tch[sel, i]).any():
                ax.plot(t[sel], tch[sel, i], "--", color=line.get_color(), alpha=0.7, label=f"{j} teacher")
        ax.set_title(f"{what} {span:g} s", fontsize=9)
        ax.set_xlabel("simulated time (s)")
        ax.set_ylabel("rad")
        if col == 0:
            ax.legend(loc="upper left", fontsize=7, ncol=2)
    fig.suptitle(f"hil {scenario}: controller status and targets as seen on the bus")
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def summary_lines(s: dict[str, Any], r: Any, wall_run: float) -> list[str]:
    L = [f"hil: {s['scenario']} ({s['timing']}) on {s['bus']} ({s['bus_choice']})"]
    if s.get("previous_run_moved_to"):
        L.append(f"hil: the earlier run's outputs in this folder moved to {s['previous_run_moved_to']}")
    if s.get("teacher"):
        L.append(f"hil: teacher {s['teacher']}, CPG joints {' '.join(s['cpg_joints'])}")
    tps = s.get("ticks_per_wall_s")
    L.append(f"hil: ticks {s['ticks']} ({s['sim_seconds']:.2f} s simulated) in {wall_run:.2f} s wall"
             + (f" = {tps:.0f} ticks/s ({tps * 0.02:.1f}x real time)" if tps else ""))
    if "lost" in s:
        L.append(f"hil: frames {s['frames_on_bus']} on the bus (simulator sent {s['frames_sim_tx']}, received "
                 f"{s['frames_ctrl_rx']}); lost {s['lost']}, duplicate {s['duplicate']}, late {s['late']}, "
                 f"SYNC retries {s['sync_retries']}, malformed {s['malformed']}, foreign {s['foreign']}")
        d = s.get("ctrl_diag") or {}
        if d:
            L.append(f"hil: controller counted (CTRL_DIAG): malformed {d['rx_malformed']}, lost {d['rx_lost']}, "
                     f"duplicate {d['rx_duplicate']}, fixed-point overflows {d['overflow']}; EMCY from controller "
                     f"{s['ctrl_emcy']}, from nodes {s['node_emcy']}")
        if not s["ticks"]:
            pass
        elif s.get("timing") == "realtime":
            L.append(f"hil: simulator answer time p50 {s['rtt_p50_us']:.0f} us, p99 {s['rtt_p99_us']:.0f} us "
                     f"(wall, SYNC received -> last state frame sent; {s['late']} answers later than a tick, "
                     f"{s['lost']} SYNCs missed)")
        else:
            L.append(f"hil: tick round trip p50 {s['rtt_p50_us']:.0f} us, p99 {s['rtt_p99_us']:.0f} us "
                     "(wall time, SYNC sent -> CTRL_STATUS received)")
    dbc = s.get("bus_load_pct_dbc")
    L.append(f"hil: bus load {s['bus_load_pct_measured']:.1f} % of 1 Mbit/s measured on the log (worst-case stuffing)"
             + (f"; {dbc:.1f} % from the DBC ({s.get('teach_banks', 0)} teacher banks)" if dbc is not None else "")
             + (f"; {s['bus_overrun_cycles']} cycles overran the tick" if s['bus_overrun_cycles'] else ""))
    if s.get("boot_frames"):
        L.append(f"hil: CANopen boot ({s.get('canopen_boot')}): {s['boot_frames']} frames before SYNC 1, "
                 f"{s['boot_wire_ms']:.0f} ms on a 1 Mbit/s wire")
    if s.get("sim") == "simspark":
        L.extend(server_lines(s, r))
    else:
        L.append(f"hil: robot {r.line()}")
    st = s.get("ctrl_status")
    if st:
        L.append(f"hil: CPG mode {MODE_NAMES.get(st['mode'], st['mode'])}, stage {st['stage']}, omega "
                 f"{st['omega']:.3f} rad/s, K {st['k']:.4f}, error {st['error']:.4f}, teacher needed {st['teacher_needed']}")
    for e in s.get("events", []):
        L.append(f"hil: {e}")
    if s.get("error"):
        L.append(f"hil: error: {s['error']}")
    return L


def server_lines(s: dict[str, Any], r: Any) -> list[str]:
    """A run on rcssserver3d: the server's figures, then the truth (monitor port) beside the estimate."""
    L = [f"hil: server {s.get('server')}: {s.get('server_mode')} mode, {s.get('server_messages')} messages, "
         f"{s.get('server_cycles')} cycles, {s.get('server_dropped')} dropped, {s.get('server_time_gaps')} lost "
         f"cycles, {s.get('server_bad_messages')} bad, {s.get('server_unknown_predicates')} unknown predicates"]
    est, err = s.get("estimate"), s.get("estimate_error")
    if s.get("pose") == "truth":
        m = s.get("monitor") or {}
        L.append(f"hil: robot (the server's ground truth, monitor {m.get('server')}, {m.get('frames')} frames) {r.line()}")
        for mv in (s.get("truth") or {}).get("referee_moves", []):
            L.append(f"hil: referee move at {mv['t_s']:.2f} s: {mv['jump_m']:.2f} m ({mv['play_mode']}), not counted")
        if est is not None and err is not None:
            pct = err.get("distance_pct")
            L.append(f"hil: pose estimate (leg odometry): distance {est['distance_m']:+.3f} m, lateral "
                     f"{est['lateral_m']:+.3f} m, heading change {est['heading_change_deg']:+.1f} deg, fell: "
                     f"{'yes' if est['fell'] else 'no'}; error {err['distance_m']:+.3f} m"
                     + (f" ({pct:+.1f} %)" if pct is not None else "")
                     + f", lateral {err['lateral_m']:+.3f} m, heading {err['heading_deg']:+.1f} deg")
    else:
        L.append(f"hil: robot (estimated from joint angles, foot forces, gyro and accelerometer: leg odometry; "
                 f"no monitor, so no ground truth) {r.line()}")
    return L
