"""A parameter blob as cpgwalk-fw would store it after learning, made offline by the core (cffi):
the firmware's default CPG (two-layer, its six default --joints, 20 ms tick, 1 ms steps, the
joints' limits) after learning tests/firmware/walk_teacher.walk6 in the firmware's joint order."""
from __future__ import annotations

from typing import Any

import numpy as np

from teachers.firmware import default_config, run
from teachers.nao_joints import JOINTS
from tests.firmware.walk_teacher import walk6

Q = 2**27
FW_JOINTS = ("rlj3", "rlj4", "rlj5", "llj3", "llj4", "llj5")  # cpgwalk-fw's default --joints


def firmware_blob(core: tuple[Any, Any], learn_ticks: int | None = None) -> bytes:
    """After learning to the end (free running), or after only `learn_ticks` ticks of learning."""
    ffi, lib = core
    cfg = default_config(ffi, lib, len(FW_JOINTS), "two_layer")
    for j, name in enumerate(FW_JOINTS):
        cfg.lim_lo_q27[j], cfg.lim_hi_q27[j] = int(JOINTS[name].lower_rad * Q), int(JOINTS[name].upper_rad * Q)
    c = ffi.new("cpg_t *")
    assert lib.cpg_init(c, cfg) == 0 and lib.cpg_learn(c) == 0
    t = np.arange(learn_ticks if learn_ticks is not None else int(200 / 0.02)) * 0.02
    _, mode = run(ffi, lib, c, walk6(t, 1.6)[:, [3, 4, 5, 0, 1, 2]])  # walk6 is left leg first
    assert learn_ticks is not None or mode[-1] == lib.CPG_MODE_FREE
    p = ffi.new("cpg_params_t *")
    assert lib.cpg_export(c, p) == 0
    return bytes(ffi.buffer(p))
