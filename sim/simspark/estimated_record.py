"""A recording of a run on the server, in our simulator's recording format, from the estimate.

rcssserver3d's perceptions carry no body poses. What we have each cycle is the joint angles (HJ),
the gyro, the accelerometer and the foot forces, and from them the pose estimate of the torso
(`pose.PoseEstimator`: gyro attitude with an accelerometer tilt correction, leg odometry on the
stance foot). This module turns that into the rows `sim.record.Recorder` would have written, so
that `sim.render` (snapshot strip, top-view path, GIF) and `load_recording` work unchanged:

- torso pose: the estimate, placed in the world at the beam position and heading (the frame of
  our simulator: the robot faces `heading_deg` from world +x; its start frame x right, y forward
  becomes world (-y, +x) for heading 0). The server adds up to 0.05 m / 10 deg of beam noise,
  which the estimate cannot see: the world placement is nominal, the path relative to it is what
  the odometry says.
- every other body: forward kinematics from the perceived joint angles through the model's hinges
  (product of exponentials over the rest-pose anchors and axes of sim/nao_type0.json, the same
  hinges as the server's, see README.md), attached to the estimated torso pose.
- every body's pose and the centre of mass are filled for many rows at once (`fill_bodies`, when a
  recording is detached or saved), not every cycle: per cycle it would cost more than the rest of
  the bridge.
- with the server's monitor (`add(..., torso=)`), the torso is placed at its true pose instead.
- centre of mass: the body masses at those poses. `effort` is NaN (the server reports no torque);
  `cmd` is the velocity the bridge sent; `fallen` is latched from the estimate with our
  simulator's thresholds (torso centre below `fall_height` or tilted more than `fall_tilt_deg`),
  counted from the first foot contact on (before it the estimate has no height).

`meta["pose"] = "estimated"` marks such a recording. `server_world.SimSparkWorld` writes these rows
into a `sim.record.Recorder` as `World` does; `save()` writes them on their own.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from sim.model import DEFAULT_MODEL, Model, load_model
from sim.options import WorldOptions
from sim.world import FIELDS, frame_layout

from .pose import rotation

__all__ = ["BodyKinematics", "EstimatedRecorder", "rot_to_quat"]


def rot_to_quat_batch(r: np.ndarray) -> np.ndarray:
    """rot_to_quat for (..., 3, 3) rotations at once: the same branch choice, the same result."""
    m = np.asarray(r, dtype=float)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    q = np.empty(m.shape[:-2] + (4,))
    with np.errstate(invalid="ignore", divide="ignore"):
        s0 = 2.0 * np.sqrt(np.maximum(tr + 1.0, 0.0))
        s1 = 2.0 * np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 0.0))
        s2 = 2.0 * np.sqrt(np.maximum(1.0 + m11 - m00 - m22, 0.0))
        s3 = 2.0 * np.sqrt(np.maximum(1.0 + m22 - m00 - m11, 0.0))
        c0 = np.stack([0.25 * s0, (m[..., 2, 1] - m[..., 1, 2]) / s0, (m[..., 0, 2] - m[..., 2, 0]) / s0,
                       (m[..., 1, 0] - m[..., 0, 1]) / s0], -1)
        c1 = np.stack([(m[..., 2, 1] - m[..., 1, 2]) / s1, 0.25 * s1, (m[..., 0, 1] + m[..., 1, 0]) / s1,
                       (m[..., 0, 2] + m[..., 2, 0]) / s1], -1)
        c2 = np.stack([(m[..., 0, 2] - m[..., 2, 0]) / s2, (m[..., 0, 1] + m[..., 1, 0]) / s2, 0.25 * s2,
                       (m[..., 1, 2] + m[..., 2, 1]) / s2], -1)
        c3 = np.stack([(m[..., 1, 0] - m[..., 0, 1]) / s3, (m[..., 0, 2] + m[..., 2, 0]) / s3,
                       (m[..., 1, 2] + m[..., 2, 1]) / s3, 0.25 * s3], -1)
    b0 = tr > 0
    b1 = ~b0 & (m00 > m11) & (m00 > m22)
    b2 = ~b0 & ~b1 & (m11 > m22)
    q[...] = c3
    q[b2] = c2[b2]
    q[b1] = c1[b1]
    q[b0] = c0[b0]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] >= 0, q, -q)


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """3x3 rotation -> unit quaternion (w, x, y, z), w >= 0 (the inverse of sim.world.quat_to_rot)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


class BodyKinematics:
    """Every body's pose in the torso frame from the joint angles (rest pose: all bodies axis-aligned
    at their rest positions; hinge i rotates everything beyond it about its rest-pose line)."""

    def __init__(self, model: Model) -> None:
        self.model = model
        self.body_names = tuple(b.name for b in model.bodies)
        by_child = {j.child: (i, j) for i, j in enumerate(model.joints)}
        # bodies in an order where every parent comes before its children
        order: list[int] = []
        placed = set()
        root = [i for i, b in enumerate(model.bodies) if b.name not in by_child]
        if len(root) != 1:
            raise ValueError(f"{model.path}: expected one root body, found {len(root)}")
        order.append(root[0])
        placed.add(model.bodies[root[0]].name)
        while len(order) < len(model.bodies):
            grew = False
            for i, b in enumerate(model.bodies):
                if b.name in placed:
                    continue
                _, j = by_child[b.name]
                if j.parent in placed:
                    order.append(i)
                    placed.add(b.name)
                    grew = True
            if not grew:
                raise ValueError(f"{model.path}: the joint tree does not reach every body")
        self._order = order
        self._joint_of = {i: by_child.get(b.name) for i, b in enumerate(model.bodies)}
        self._index = {b.name: i for i, b in enumerate(model.bodies)}
        self._rest = np.array([b.rest_pos for b in model.bodies], dtype=float)
        self.masses = np.array([b.mass for b in model.bodies], dtype=float)

    def poses_batch(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """poses() for N rows of joint angles (N, nj) at once: ((N, B, 3), (N, B, 3, 3))."""
        q = np.asarray(q, dtype=float)
        n, nb = q.shape[0], len(self.model.bodies)
        rot = np.zeros((n, nb, 3, 3))
        off = np.zeros((n, nb, 3))
        pos = np.zeros((n, nb, 3))
        eye = np.eye(3)
        for i in self._order:
            jj = self._joint_of[i]
            if jj is None:
                rot[:, i] = eye
            else:
                k, j = jj
                p = self._index[j.parent]
                ax = np.asarray(j.axis, dtype=float)
                ax = ax / np.linalg.norm(ax)
                kx = np.array([[0.0, -ax[2], ax[1]], [ax[2], 0.0, -ax[0]], [-ax[1], ax[0], 0.0]])
                th = q[:, k][:, None, None]
                g = eye + np.sin(th) * kx + (1.0 - np.cos(th)) * (kx @ kx)      # (N, 3, 3), Rodrigues
                a = np.asarray(j.anchor, dtype=float)
                rot[:, i] = rot[:, p] @ g
                off[:, i] = np.einsum("nij,nj->ni", rot[:, p], a - g @ a) + off[:, p]
            pos[:, i] = rot[:, i] @ self._rest[i] + off[:, i]
        return pos, rot

    def poses(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """(positions (B, 3), rotations (B, 3, 3)) in the torso frame for joint angles q (model order)."""
        nb = len(self.model.bodies)
        rot = np.zeros((nb, 3, 3))
        off = np.zeros((nb, 3))        # the rigid motion x -> rot x + off accumulated from the root
        pos = np.zeros((nb, 3))
        for i in self._order:
            jj = self._joint_of[i]
            if jj is None:
                rot[i], off[i] = np.eye(3), np.zeros(3)
            else:
                k, j = jj
                p = self._index[j.parent]
                g = rotation(j.axis, float(q[k]))
                a = np.asarray(j.anchor, dtype=float)
                # parent motion composed with the rotation about the hinge's rest-pose line
                rot[i] = rot[p] @ g
                off[i] = rot[p] @ (a - g @ a) + off[p]
            pos[i] = rot[i] @ self._rest[i] + off[i]
        return pos, rot


class EstimatedRecorder:
    def __init__(self, beam: tuple[float, float, float] = (0.0, 0.0, 0.0), *, model: Model | str | Path | None = None,
                 options: Optional[WorldOptions] = None, source: str = "rcssserver3d") -> None:
        self.model = model if isinstance(model, Model) else load_model(model or DEFAULT_MODEL)
        self.options = options or WorldOptions()
        self.kin = BodyKinematics(self.model)
        self.beam = beam
        self.source = source
        yaw = math.radians(beam[2] - 90.0)        # model +y faces the beam heading (sim.world)
        self._yaw_r = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0],
                                [0.0, 0.0, 1.0]])
        nj, nb = len(self.model.joints), len(self.model.bodies)
        sizes = frame_layout(nj, nb, {f: 0 for f in FIELDS})
        offsets, o = {}, 0
        for f in FIELDS:
            offsets[f] = o
            o += math.prod(sizes[f][1])
        self.layout = frame_layout(nj, nb, offsets)
        self.n_out = o
        self._slots = {f: off for f, (off, _) in self.layout.items()}
        self.rows: list[np.ndarray] = []
        self._fall_time: Optional[float] = None
        self._grounded = False
        self._cos_tilt = math.cos(math.radians(self.options.fall_tilt_deg))
        self.pose_source = "estimated"    # "truth" once a row carried the monitor's torso pose

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def fall_time(self) -> Optional[float]:
        """Run time of the first row that looked fallen (estimate), or None."""
        return self._fall_time

    def world_pose(self, frame: Any) -> tuple[np.ndarray, np.ndarray]:
        """(torso position, torso rotation) in the world from a frame's pose estimate."""
        est = frame.pose
        p = np.array([self.beam[0], self.beam[1], 0.0]) + self._yaw_r @ np.asarray(est.position, dtype=float)
        return p, self._yaw_r @ est.rotation

    def add(self, frame: Any, t: float, *, targets: Optional[Sequence[float]] = None,
            cmd: Optional[Mapping[str, float]] = None,
            torso: Optional[tuple[np.ndarray, np.ndarray]] = None) -> np.ndarray:
        """One row from a device frame (sim.simspark.device.SensorFrame with its pose) at run time t.
        targets: the servo targets (model order); cmd: velocities sent, by perceptor name; torso: the
        torso's true (world position, rotation) from the server's monitor, used instead of the estimate."""
        if frame.pose is None:
            raise ValueError("EstimatedRecorder.add: the frame has no pose estimate")
        names = self.model.joint_names
        q = np.array([frame.positions[n] for n in names])
        if torso is None:
            tp, tr = self.world_pose(frame)
        else:
            tp, tr = np.asarray(torso[0], dtype=float), np.asarray(torso[1], dtype=float)
            self.pose_source = "truth"
        est = frame.pose
        # the estimate has a height only from the first foot contact on (before it, the robot may be
        # dropping from the beam and the position is the start frame's origin)
        self._grounded = self._grounded or est.stance is not None
        fallen = self._fall_time is not None
        if not fallen and self._grounded and (tp[2] < self.options.fall_height or tr[2, 2] < self._cos_tilt):
            self._fall_time = t
            fallen = True
        # one list in the layout's field order (time, q, dq, ..., body_quat), one array conversion:
        # this runs every server cycle
        nj = len(names)
        nan = math.nan
        sl = self._slots
        vals: list[float] = [nan] * self.n_out
        vals[sl["time"]] = t
        o = sl["q"]
        vals[o:o + nj] = q.tolist()
        o = sl["dq"]
        vals[o:o + nj] = [frame.velocities[n] for n in names]
        if targets is not None:
            o = sl["target"]
            vals[o:o + nj] = [float(v) for v in targets]
        if cmd is not None:
            o = sl["cmd"]
            vals[o:o + nj] = [cmd.get(n, nan) for n in names]
        o = sl["gyro"]
        vals[o:o + 3] = frame.gyro
        o = sl["acc"]
        vals[o:o + 3] = frame.acc
        o = sl["foot_force"]
        vals[o:o + 6] = [*frame.foot_force["rf"], *frame.foot_force["lf"]]
        o = sl["foot_cop"]
        vals[o:o + 6] = [*(frame.foot_point["rf"] or (0.0, 0.0, 0.0)), *(frame.foot_point["lf"] or (0.0, 0.0, 0.0))]
        o = sl["foot_n"]
        vals[o:o + 2] = [1.0 if frame.contact["rf"] else 0.0, 1.0 if frame.contact["lf"] else 0.0]
        o = sl["torso_pos"]
        vals[o:o + 3] = tp.tolist()
        o = sl["torso_quat"]
        vals[o:o + 4] = rot_to_quat(tr).tolist()
        yr, v = self._yaw_r, est.velocity
        o = sl["torso_vel"]
        vals[o:o + 3] = [yr[k, 0] * v[0] + yr[k, 1] * v[1] + yr[k, 2] * v[2] for k in range(3)]
        g = frame.gyro
        o = sl["torso_angvel"]
        vals[o:o + 3] = [tr[k, 0] * g[0] + tr[k, 1] * g[1] + tr[k, 2] * g[2] for k in range(3)]
        vals[sl["fallen"]] = 1.0 if fallen else 0.0
        # effort (the server reports no torque) stays NaN; body_pos, body_quat and com are filled by
        # fill_bodies() for many rows at once (forward kinematics per cycle would cost more than the
        # rest of the bridge)
        row = np.array(vals)
        self.rows.append(row)
        return row

    def fill_bodies(self, rows: np.ndarray) -> None:
        """Every body's world pose and the centre of mass, in place, for rows made by add(): forward
        kinematics from their joint angles, placed at their torso pose."""
        if rows.shape[0] == 0:
            return
        lay = self.layout
        nj, nb = len(self.model.joints), len(self.model.bodies)

        def get(name: str) -> np.ndarray:
            off, shape = lay[name]
            return rows[:, off:off + math.prod(shape)].reshape((rows.shape[0],) + tuple(shape))

        q = get("q").reshape(-1, nj)
        tp = get("torso_pos").reshape(-1, 3)
        tq = get("torso_quat").reshape(-1, 4)
        w, x, y, z = tq[:, 0], tq[:, 1], tq[:, 2], tq[:, 3]
        tr = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                       2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                       2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1).reshape(-1, 3, 3)
        bpos, brot = self.kin.poses_batch(q)
        wpos = tp[:, None, :] + np.einsum("nij,nbj->nbi", tr, bpos)
        wquat = rot_to_quat_batch(tr[:, None] @ brot)
        for name, v in (("body_pos", wpos), ("body_quat", wquat),
                        ("com", (wpos * self.kin.masses[None, :, None]).sum(axis=1) / self.kin.masses.sum())):
            off, shape = lay[name]
            rows[:, off:off + math.prod(shape)] = v.reshape(rows.shape[0], -1)
        del nb

    def frames(self) -> np.ndarray:
        if not self.rows:
            return np.empty((0, self.n_out))
        out = np.array(self.rows)
        self.fill_bodies(out)
        return out

    def meta(self) -> dict[str, Any]:
        m = self.model
        return {
            "options": self.options.to_dict(), "model": str(m.path.name), "provenance": m.provenance,
            "joint_names": list(m.joint_names), "body_names": [b.name for b in m.bodies],
            "bodies": [{"name": b.name, "shape": b.shape, "lengths": b.lengths, "radius": b.radius,
                        "length": b.length, "collider": b.collider} for b in m.bodies],
            "layout": {k: [v[0], list(v[1])] for k, v in self.layout.items()}, "n_out": self.n_out,
            "start": list(self.beam), "pose": self.pose_source, "source": self.source,
        }

    def save(self, path: str | Path) -> Path:
        """The rows as a sim.record recording (.npz; temp file + rename, never a partial file)."""
        if not self.rows:
            raise ValueError("EstimatedRecorder.save: nothing recorded")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".npz")
        os.close(fd)
        try:
            with open(tmp, "wb") as f:
                np.savez(f, frames=self.frames(), meta=np.array(json.dumps(self.meta())))
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o666 & ~mask)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path
