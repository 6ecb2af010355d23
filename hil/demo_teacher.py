"""The teacher as the demo teaches it (hil/demo.py): read, its posture held as constant columns,
and the servo loop, heading reflex and blend-in time it was tuned with (its metadata)."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from sim.bus.protocol import Protocol
from teachers import metadata
from teachers.teacher_file import read_teacher, write_teacher
from teachers.walk_eval import loop_of


def _teacher(path: Path) -> Any:
    return read_teacher(path)


def cpg_teacher(tch: Any, out: Path) -> tuple[Any, Path, list[str]]:
    """The teacher as the controller is taught it: the file's columns, plus a constant column for
    every joint of its `posture` metadata that is not 0. Why: the joints the CPG does not drive
    hold the firmware's home posture, which is 0 and cannot be set from outside (cpgwalk-fw has no
    option for it), and the posture matters (the example teachers.walk6 with its arms at 0 instead
    of its shoulder pitch fell within 23 s where it otherwise walked 60 s, open loop). A constant
    column is learned as the readout's offset alone (error 0), so the controller holds it.
    Returns (teacher, its file, the held joints); the file is the original when nothing is added."""
    posture = metadata.posture(tch)
    held = [j for j, v in posture.items() if j not in tch.joints and abs(v) > 1e-9]
    if not held:
        return tch, Path(tch.path), []
    order = Protocol().joint_names
    held.sort(key=order.index)
    q = np.hstack([tch.q, np.tile([float(posture[j]) for j in held], (tch.q.shape[0], 1))])
    meta = dict(tch.metadata)
    meta["held_by_cpg"] = " ".join(held) + " (constant columns from the posture metadata, added by hil.demo)"
    t2 = dataclasses.replace(tch, joints=tuple(tch.joints) + tuple(held), q=q, metadata=meta)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "teacher_cpg.csv"
    write_teacher(path, t2)
    return _teacher(path), path, held


def teacher_loop(tch: Any) -> dict:
    """The servo loop the teacher was tuned and measured in (its open_loop metadata:
    teachers.walk_eval.loop_of), as WorldOptions keywords; {} = the simulator's defaults."""
    return loop_of(metadata.open_loop_figures(tch))


def teacher_reflex(tch: Any) -> Any:
    """The heading reflex the teacher was tuned and measured with (its heading_reflex metadata:
    teachers.heading.HeadingParams), or None for a teacher that walks open loop."""
    return metadata.heading_reflex(tch)


def teacher_ramp_s(tch: Any) -> float:
    """The blend-in time the teacher was evaluated with (its open_loop, else search metadata), else 1 s."""
    return metadata.ramp_s(tch, 1.0)

