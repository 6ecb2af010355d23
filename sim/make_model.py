"""Generates sim/nao_type0.json from the SimSpark reference (sim/reference/nao_model.json;
sim/reference/PROVENANCE.md says where its numbers come from).

`python -m sim.make_model` rewrites the model file; `--check` only compares and exits 1 on a
difference. The numbers are copied unchanged (no rounding, no normalisation: e.g. the hip yaw-pitch
axis stays (-0.7071, 0, ±0.7071) and ODE normalises it exactly as SimSpark's ODE did); only the
layout is ours. tests/sim/test_model.py runs the same conversion and compares it with the file.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
REFERENCE = REPO / "sim" / "reference" / "nao_model.json"
MODEL = Path(__file__).resolve().parent / "nao_type0.json"

# The canonical joint order of every array in sim/ (targets, angles, recordings, bus node ids):
# the order of the SimSpark perceptor list, head, right arm, left arm, right leg, left leg.
JOINT_ORDER = ["hj1", "hj2",
               "raj1", "raj2", "raj3", "raj4", "laj1", "laj2", "laj3", "laj4",
               "rlj1", "rlj2", "rlj3", "rlj4", "rlj5", "rlj6",
               "llj1", "llj2", "llj3", "llj4", "llj5", "llj6"]


def _shape(b: dict[str, Any]) -> dict[str, Any]:
    dims = b["shape_dims_m"]
    kind = b["mass_shape"]
    if kind == "box":
        return {"kind": "box", "lengths_m": list(dims["box_lengths_xyz"])}
    if kind == "sphere":
        return {"kind": "sphere", "radius_m": dims["radius"]}
    if kind == "capsule":
        return {"kind": "capsule", "radius_m": dims["radius"], "length_m": dims["cylinder_length"],
                "axis": dims["axis"]}
    raise ValueError(f"reference body {b['name']}: unknown mass_shape {kind!r}")


def convert(ref: dict[str, Any]) -> dict[str, Any]:
    """The reference model (SimSpark type 0) in the layout sim/model.py loads."""
    common = ref["joint_common_params"]
    tot = ref["totals_derived"]
    joints = {j["perceptor"]: j for j in ref["joints"]}
    return {
        "format": "cpgwalk-nao-model/1",
        "robot_type": 0,
        "provenance": {
            "generated_by": "python -m sim.make_model",
            "from": "sim/reference/nao_model.json",
            "upstream": ref["repository"],
            "upstream_commit": ref["commit"],
            "upstream_version": ref["version"],
            "note": "numbers copied unchanged from the reference; units SI except the joint limits, "
                    "which stay in degrees as SimSpark's rsg files give them",
        },
        "frame": "model frame at the rest pose (all angles 0): x = robot's right, y = forward, "
                 "z = up, origin at the torso centre; every body starts with identity rotation",
        "joint_order": JOINT_ORDER,
        "feet": {"right": "rfoot", "left": "lfoot"},
        "imu_body": "torso",
        "bodies": [
            {"name": b["name"], "mass_kg": b["mass_kg"], "shape": _shape(b),
             "rest_pos_m": list(b["rest_pos_rel_torso_m"]), "collider": b["has_collider"]}
            for b in ref["bodies"]
        ],
        "joints": [
            {"name": n, "effector": joints[n]["effector"],
             "parent": joints[n]["parent_body(ODE body2)"], "child": joints[n]["child_body(ODE body1)"],
             "anchor_m": list(joints[n]["anchor_rel_torso_m"]),
             "axis": list(joints[n]["axis_model_frame"]),
             "lower_deg": joints[n]["lower_deg"], "upper_deg": joints[n]["upper_deg"],
             "max_speed_rad_s": joints[n]["max_abs_speed_rad_s"], "fmax_Nm": joints[n]["fmax_Nm"]}
            for n in JOINT_ORDER
        ],
        "hinge_params": {
            "cfm": common["dParamCFM (setCFM 0)"],
            "stop_cfm": common["dParamStopCFM"],
            "stop_erp": common["dParamStopERP"],
            "fudge_factor": common["dParamFudgeFactor"],
            "bounce": common["dParamBounce (joint-stop bounce)"],
        },
        "totals": {
            "n_bodies": tot["n_bodies"], "n_joints": tot["n_hinge_joints"],
            "total_mass_kg": tot["total_mass_kg"],
            "standing_height_m": tot["standing_height_m"],
            "sole_z_rel_torso_m": tot["sole_z_rel_torso_m"],
            "head_top_z_rel_torso_m": tot["head_top_z_rel_torso_m"],
            "torso_centre_height_m": tot["torso_centre_height_when_standing_m"],
        },
    }


def render(model: dict[str, Any]) -> str:
    return json.dumps(model, indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.make_model", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reference", type=Path, default=REFERENCE, help="reference nao_model.json")
    ap.add_argument("--out", type=Path, default=MODEL, help="model file to write")
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 if the file differs")
    a = ap.parse_args(argv)
    try:
        text = render(convert(json.loads(a.reference.read_text())))
    except (OSError, ValueError, KeyError) as e:
        print(f"make_model: {a.reference}: {e!r}", file=sys.stderr)
        return 2
    if a.check:
        same = a.out.exists() and a.out.read_text() == text
        print(f"make_model: {a.out} {'matches' if same else 'DIFFERS from'} {a.reference}")
        return 0 if same else 1
    fd, tmp = tempfile.mkstemp(dir=a.out.parent, prefix=".model-", suffix=".json")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    _umask = os.umask(0)
    os.umask(_umask)
    os.chmod(tmp, 0o666 & ~_umask)   # mkstemp makes 0600; give the file normal permissions
    os.replace(tmp, a.out)
    print(f"make_model: wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
