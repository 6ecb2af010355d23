"""A shadow of the controller: the same fixed-point CPG core (firmware/core through cffi,
sim.base.core), configured as cpgwalk-fw configures it (firmware/app/ctrl_app.c: default
two-layer config, 1 ms sub-steps, joint limits from the bus's 1e-4 rad table), fed with exactly
what the firmware received on the bus (the teacher samples and commands of the bus log).

The firmware sends only its outputs and a few status figures; the paper's figure 2 needs the
rhythm oscillator's own output. The core is deterministic (same inputs, bit-identical outputs), so
the shadow's state is the firmware's state - and that is checked, not assumed: every target the
shadow computes must equal the SERVO_CMD target on the bus, to the bit of the 1e-4 rad wire unit
(`ShadowRun.mismatched_ticks`, 0 when the shadow is the firmware).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from hil.bustrace import BusTrace
from sim.base.robot import SUBSTEP_US
from sim.bus.protocol import CMD_FREE_RUN, CMD_LEARN, CMD_STOP, Protocol
from teachers.trace import LearnTrace

Q27 = float(1 << 27)
Q16 = float(1 << 16)


@dataclass
class ShadowRun:
    trace: LearnTrace              # t, teacher (from the bus), out, gen_y, mode, stage, omega, K, err
    mismatched_ticks: int          # ticks whose shadow targets differ from the bus's
    compared_ticks: int


def _raw(x: float) -> int:
    return int(round(x * 1e4))


def shadow(bt: BusTrace, joints: Sequence[str], rhythm: str, period: float, teacher_full: np.ndarray,
           proto: Protocol | None = None) -> ShadowRun:
    """Replays the controller's inputs from the bus log through the core. teacher_full: (n, m) the
    teacher at every tick instant (also after teacher-off, as the reference of the plots)."""
    from sim.base.core import load
    ffi, lib = load()
    proto = proto or Protocol()
    m = len(joints)
    cols = [bt.col(j) for j in joints]
    fx = ffi.new("fix_ctx_t *")
    lib.fix_ctx_init(fx)
    cfg = ffi.new("cpg_config_t *")
    if lib.cpg_default_config(cfg, lib.CPG_LAYOUT_TWO_LAYER, m) != 0:
        raise RuntimeError("shadow: cpg_default_config failed")
    cfg.tick_us = int(round(bt.tick_s * 1e6))
    cfg.substeps = cfg.tick_us // SUBSTEP_US   # as ctrl_app.c: 1 ms oscillator steps
    cfg.rhythm_joint = list(joints).index(rhythm)
    lims = {j.name: (j.lo, j.hi) for j in proto.joints}
    raw_lo = [_raw(lims[j][0]) for j in joints]
    raw_hi = [_raw(lims[j][1]) for j in joints]
    for i in range(m):
        cfg.lim_lo_q27[i] = lib.fix_from_pos_bus(fx, raw_lo[i])
        cfg.lim_hi_q27[i] = lib.fix_from_pos_bus(fx, raw_hi[i])
    c = ffi.new("cpg_t *")
    if lib.cpg_init(c, cfg) != 0:
        raise RuntimeError("shadow: cpg_init failed")
    st = ffi.new("cpg_status_t *")
    teach = ffi.new("int32_t[]", m)
    out = ffi.new("int32_t[]", m)
    n = bt.n
    rec_out = np.zeros((n, m))
    gen_y = np.zeros(n)
    mode = np.zeros(n, dtype=np.int8)
    stage = np.zeros(n, dtype=np.int8)
    omega = np.full(n, np.nan)
    kk = np.zeros(n)
    err = np.zeros(n)
    cmds: dict[int, list[tuple[int, int]]] = {}
    for k, cmd, arg in bt.commands:
        cmds.setdefault(k, []).append((cmd, arg))
    active = False
    target = np.zeros(m, dtype=np.int64)
    mismatched = compared = 0
    t_locked = t_off = None
    for k in range(n):
        for cmd, _arg in cmds.get(k + 1, []):   # commands are applied before the tick's cpg_tick
            if cmd == CMD_LEARN:
                lib.cpg_learn(c)
            elif cmd == CMD_FREE_RUN:
                lib.cpg_free_run(c)
            elif cmd == CMD_STOP:
                lib.cpg_stop(c)
        sample = bt.teacher[k, cols]
        have = bool(np.all(np.isfinite(sample)))
        if have:
            for i in range(m):
                teach[i] = lib.fix_from_pos_bus(fx, _raw(float(sample[i])))
        md = lib.cpg_tick(c, teach if have else ffi.NULL, out)
        if md < 0:
            raise RuntimeError(f"shadow: cpg_tick failed with {md} at tick {k + 1}")
        if md != 0:
            active = True
        if active:
            for i in range(m):
                target[i] = min(max(int(lib.fix_to_pos_bus(fx, out[i])), raw_lo[i]), raw_hi[i])
            bus = bt.targets[k, cols]
            if np.all(np.isfinite(bus)):
                compared += 1
                if np.any(np.rint(bus * 1e4).astype(np.int64) != target):
                    mismatched += 1
        lib.cpg_get_status(c, st)
        rec_out[k] = target / 1e4 if active else bt.targets[k, cols]
        gen_y[k] = lib.cpg_osc_output(c.osc) / Q27
        mode[k], stage[k] = md, st.stage
        omega[k] = st.omega_q16 / Q16 if st.omega_q16 > 0 else np.nan
        kk[k], err[k] = st.k_q27 / Q27, st.err_q27 / Q27
        if t_locked is None and md >= 2:
            t_locked = float(bt.t[k])
        if t_off is None and md == 3:
            t_off = float(bt.t[k])
    tr = LearnTrace(joints=tuple(joints), period=period, t=bt.t.copy(), teach=teacher_full, out=rec_out,
                    gen_y=gen_y, mode=mode, stage=stage, omega=omega, k=kk, err=err,
                    rhythm_joint=list(joints).index(rhythm), t_locked=t_locked, t_off=t_off)
    return ShadowRun(tr, mismatched, compared)
