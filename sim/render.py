"""Pictures from a recording, headless: a strip of snapshots (like the paper's figure 5), a top view
of the torso path, and an animated GIF.

The robot is drawn by a small software renderer (orthographic camera, painter's algorithm, flat
shading, PIL): collision boxes as shaded boxes, the head as a shaded sphere, the neck as a
capsule, mass-only joint spheres as small dark discs, and shadows on a checkered ground. Right
limbs are orange, left limbs blue, so the gait reads at a glance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from sim.record import Recording
from sim.world import quat_to_rot

SUPERSAMPLE = 2
BG = (236, 240, 245)
LIGHT = np.array([-0.4, -0.5, 0.8]) / np.linalg.norm([-0.4, -0.5, 0.8])


def _colour(name: str) -> tuple[int, int, int]:
    if name.startswith("r"):
        return (235, 130, 45)      # right side
    if name.startswith("l"):
        return (60, 120, 210)      # left side
    return (215, 215, 220)         # torso, neck, head


@dataclass
class Camera:
    """Orthographic camera looking at `target` from azimuth/elevation (deg), `scale` px per m."""
    target: np.ndarray
    azimuth: float = -60.0
    elevation: float = 15.0
    scale: float = 420.0
    size: tuple[int, int] = (300, 360)

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        back = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])  # towards viewer
        right = np.cross([0.0, 0.0, 1.0], back)
        right /= np.linalg.norm(right)
        up = np.cross(back, right)
        return right, up, back

    def project(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,3) world points -> (N,2) pixels (supersampled) and (N,) depth (larger = nearer)."""
        right, up, back = self.basis()
        d = np.atleast_2d(p) - self.target
        s = self.scale * SUPERSAMPLE
        w, h = self.size[0] * SUPERSAMPLE, self.size[1] * SUPERSAMPLE
        x = w / 2 + s * (d @ right)
        y = h * 0.62 - s * (d @ up)
        return np.stack([x, y], axis=1), d @ back


_BOX_FACES = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
_BOX_NORMALS = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], dtype=float)


def _box_corners(pos: np.ndarray, R: np.ndarray, lengths: Sequence[float]) -> np.ndarray:
    hx, hy, hz = (v / 2 for v in lengths)
    local = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return pos + local @ R.T


def _shade(rgb: tuple[int, int, int], normal: np.ndarray) -> tuple[int, int, int]:
    k = 0.45 + 0.55 * max(0.0, float(normal @ LIGHT))
    return tuple(int(min(255, c * k)) for c in rgb)  # type: ignore[return-value]


def render_frame(bodies: list[dict[str, Any]], body_pos: np.ndarray, body_quat: np.ndarray, cam: Camera,
                 label: str | None = None) -> Image.Image:
    """One picture of the robot in the pose given by body_pos (B,3) / body_quat (B,4)."""
    W, H = cam.size[0] * SUPERSAMPLE, cam.size[1] * SUPERSAMPLE
    img = Image.new("RGB", (W, H), BG)
    dr = ImageDraw.Draw(img)
    right, up, back = cam.basis()
    # checkered ground around the target, 0.1 m squares
    cx, cy = (math.floor(v * 10) / 10 for v in cam.target[:2])
    for i in range(-12, 13):
        for j in range(-12, 13):
            x0, y0 = cx + i * 0.1, cy + j * 0.1
            quad = np.array([[x0, y0, 0], [x0 + 0.1, y0, 0], [x0 + 0.1, y0 + 0.1, 0], [x0, y0 + 0.1, 0]])
            px, _ = cam.project(quad)
            shade = 205 if (round(x0 * 10) + round(y0 * 10)) % 2 == 0 else 222
            dr.polygon([tuple(p) for p in px], fill=(shade, shade, shade - 8))
    items: list[tuple[float, str, Any]] = []   # (depth, kind, data)
    shadows = []
    for b, p, q in zip(bodies, body_pos, body_quat):
        R = quat_to_rot(q)
        col = _colour(b["name"])
        if b["collider"] and b["shape"] == "box":
            corners = _box_corners(p, R, b["lengths"])
            px, depth = cam.project(corners)
            flat = corners.copy()
            flat[:, 2] = 0.0
            shadows.append(flat)
            for face, n_local in zip(_BOX_FACES, _BOX_NORMALS):
                n = R @ n_local
                if n @ back <= 0:
                    continue   # faces away from the camera
                items.append((float(depth[list(face)].mean()), "poly", ([tuple(px[k]) for k in face], _shade(col, n))))
        elif b["shape"] == "sphere":
            px, depth = cam.project(p)
            r = b["radius"] * cam.scale * SUPERSAMPLE
            if b["collider"]:
                items.append((float(depth[0]), "sphere", (px[0], r, col)))
                shadows.append(np.array([[p[0] + dx, p[1] + dy, 0] for dx, dy in
                                         ((-b["radius"], -b["radius"]), (b["radius"], -b["radius"]),
                                          (b["radius"], b["radius"]), (-b["radius"], b["radius"]))]))
            else:
                items.append((float(depth[0]) + 0.02, "joint", (px[0], max(r, 2.5 * SUPERSAMPLE))))
        elif b["shape"] == "capsule":
            axis = R[:, 2] * b["length"] / 2
            ends = np.array([p - axis, p + axis])
            px, depth = cam.project(ends)
            items.append((float(depth.mean()), "capsule", (px, b["radius"] * cam.scale * SUPERSAMPLE, col)))
    for flat in shadows:
        px, _ = cam.project(flat)
        hull = _hull(px)
        dr.polygon([tuple(v) for v in hull], fill=(175, 178, 182))
    for _, kind, data in sorted(items, key=lambda it: it[0]):
        if kind == "poly":
            pts, fill = data
            dr.polygon(pts, fill=fill, outline=tuple(int(c * 0.6) for c in fill))
        elif kind == "sphere":
            c, r, col = data
            for k in range(6):   # concentric discs, lighter towards the lit side: a shaded ball
                f = 1.0 - k / 6.0
                off = (1 - f) * r * 0.35
                cc = (c[0] - off, c[1] - off)
                shade = tuple(int(min(255, v * (0.6 + 0.5 * (1 - f)))) for v in col)
                dr.ellipse([cc[0] - r * f, cc[1] - r * f, cc[0] + r * f, cc[1] + r * f], fill=shade)
        elif kind == "joint":
            c, r = data
            dr.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], fill=(70, 70, 78))
        elif kind == "capsule":
            (a, b2), r, col = data
            dr.line([tuple(a), tuple(b2)], fill=_shade(col, back), width=max(1, int(2 * r)))
            for e in (a, b2):
                dr.ellipse([e[0] - r, e[1] - r, e[0] + r, e[1] + r], fill=_shade(col, back))
    img = img.resize(cam.size, Image.LANCZOS)
    if label:
        d2 = ImageDraw.Draw(img)
        d2.text((8, 6), label, fill=(40, 40, 40), font=_font())
    return img


def _hull(pts: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points (monotone chain)."""
    p = sorted(map(tuple, pts))
    if len(p) < 3:
        return np.array(p)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out
    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _font() -> ImageFont.ImageFont:
    try:
        return ImageFont.truetype("DejaVuSans.ttf", 14)
    except OSError:
        return ImageFont.load_default()


def _pose(rec: Recording, k: int) -> tuple[np.ndarray, np.ndarray]:
    return rec.field("body_pos")[k], rec.field("body_quat")[k]


def _camera_for(rec: Recording, k: int, **kw: Any) -> Camera:
    tp = rec.field("torso_pos")[k]
    return Camera(target=np.array([tp[0], tp[1], 0.22]), **kw)


def snapshot_strip(rec: Recording, path: str | Path, n: int = 8, t0: float | None = None,
                   t1: float | None = None, azimuth: float = -60.0) -> Path:
    """n snapshots evenly spaced in [t0, t1] side by side, each following the torso."""
    t = rec.field("time")
    if t.size == 0:
        raise ValueError("snapshot_strip: empty recording")
    lo = t[0] if t0 is None else t0
    hi = t[-1] if t1 is None else t1
    ks = [int(np.argmin(np.abs(t - v))) for v in np.linspace(lo, hi, n)]
    frames = []
    for k in ks:
        cam = _camera_for(rec, k, azimuth=azimuth)
        frames.append(render_frame(rec.meta["bodies"], *_pose(rec, k), cam, label=f"t = {t[k]:.2f} s"))
    W, H = frames[0].size
    strip = Image.new("RGB", (W * len(frames), H), BG)
    for i, f in enumerate(frames):
        strip.paste(f, (i * W, 0))
    return _save(strip, path)


def animation(rec: Recording, path: str | Path, fps: float = 10.0, max_frames: int = 200,
              azimuth: float = -60.0) -> Path:
    """Animated GIF at (about) real time: one frame every 1/fps s of simulated time."""
    t = rec.field("time")
    if t.size == 0:
        raise ValueError("animation: empty recording")
    every = max(1, int(round(1.0 / (fps * rec.dt))))
    ks = list(range(0, t.size, every))[:max_frames]
    frames = []
    for k in ks:
        cam = _camera_for(rec, k, azimuth=azimuth, size=(360, 400))
        frames.append(render_frame(rec.meta["bodies"], *_pose(rec, k), cam, label=f"t = {t[k]:.2f} s")
                      .convert("P", palette=Image.ADAPTIVE, colors=64))
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                   duration=int(round(1000 * every * rec.dt)), loop=0)
    tmp.replace(path)
    return path


def path_plot(rec: Recording, path: str | Path, title: str = "") -> Path:
    """Top view of the torso path (and the feet), start and end marked, fall marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tp = rec.field("torso_pos")
    bp = rec.field("body_pos")
    names = rec.meta["body_names"]
    fallen = rec.field("fallen")
    fig, ax = plt.subplots(figsize=(6, 5))
    for foot, col in (("rfoot", "#eb822d"), ("lfoot", "#3c78d2")):
        fp = bp[:, names.index(foot)]
        ax.plot(fp[:, 0], fp[:, 1], color=col, lw=0.8, alpha=0.7, label=f"{foot} centre")
    ax.plot(tp[:, 0], tp[:, 1], color="k", lw=1.8, label="torso")
    ax.plot(*tp[0, :2], "go", label="start")
    ax.plot(*tp[-1, :2], "ks", label="end")
    if fallen.any():
        k = int(np.argmax(fallen > 0))
        ax.plot(*tp[k, :2], "rx", ms=12, mew=2.5, label=f"fall detected ({rec.field('time')[k]:.2f} s)")
    # heading arrows every second
    q = rec.field("torso_quat")
    every = max(1, int(round(1.0 / rec.dt)))
    span = max(np.ptp(tp[:, 0]), np.ptp(tp[:, 1]), 0.3)
    for k in range(0, len(tp), every):
        f = quat_to_rot(q[k])[:, 1]
        ax.arrow(tp[k, 0], tp[k, 1], 0.06 * span * f[0], 0.06 * span * f[1], head_width=0.02 * span,
                 color="0.35", length_includes_head=True, zorder=3)
    cx, cy = tp[:, 0].mean(), tp[:, 1].mean()
    ax.set_xlim(cx - span * 0.7, cx + span * 0.7)
    ax.set_ylim(cy - span * 0.7, cy + span * 0.7)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world y (m)")
    ax.set_title(title or "torso path, top view (arrows: heading each second)")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def _save(img: Image.Image, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    img.save(tmp)
    tmp.replace(path)
    return path
