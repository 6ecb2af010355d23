"""Recording a run: every step's sensor frame (joints, IMU, feet, every body's pose) into
preallocated numpy blocks that the C layer writes directly (no per-step Python), saved as .npz.

    rec = Recorder(); world.record(rec); world.step(500); world.record(None)
    rec.save("build/run.npz");  r = load_recording("build/run.npz");  r.field("torso_pos")
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.base import atomic
from sim.world import frame_field


class Recorder:
    def __init__(self, block_steps: int = 4096) -> None:
        if block_steps < 1:
            raise ValueError("Recorder: block_steps must be >= 1")
        self._block_steps = block_steps
        self._blocks: list[np.ndarray] = []
        self._used = 0            # rows used in the last block
        self._pending = 0
        self.meta: dict[str, Any] | None = None
        self._n_out = 0

    def _attach(self, world: Any) -> None:
        meta = world.describe()
        if self.meta is not None and (meta["n_out"] != self._n_out or meta["layout"] != self.meta["layout"]):
            raise ValueError("Recorder: attached to a world with a different frame layout")
        if self.meta is None:
            self.meta = meta
            self._n_out = meta["n_out"]

    def _reserve(self, n: int) -> np.ndarray:
        if not self._blocks or self._used == self._blocks[-1].shape[0]:
            self._blocks.append(np.empty((max(self._block_steps, 1), self._n_out)))
            self._used = 0
        b = self._blocks[-1]
        k = min(n, b.shape[0] - self._used)
        self._pending = k
        return b[self._used:self._used + k]

    def _commit(self, k: int) -> None:
        self._used += max(0, min(k, self._pending))
        self._pending = 0

    def __len__(self) -> int:
        if not self._blocks:
            return 0
        return sum(b.shape[0] for b in self._blocks[:-1]) + self._used

    def frames(self) -> np.ndarray:
        if not self._blocks:
            return np.empty((0, self._n_out))
        parts = self._blocks[:-1] + [self._blocks[-1][:self._used]]
        return np.concatenate(parts, axis=0)

    def save(self, path: str | Path) -> Path:
        """Writes frames + metadata to an .npz (temp file + rename: never a partial file)."""
        if self.meta is None:
            raise ValueError("Recorder.save: nothing recorded (never attached to a world)")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return atomic.save_npz(path, frames=self.frames(), meta=np.array(json.dumps(self.meta)))


@dataclass
class Recording:
    frames: np.ndarray                 # (steps, n_out)
    meta: dict[str, Any]

    @property
    def layout(self) -> dict[str, tuple[int, tuple[int, ...]]]:
        return {k: (int(v[0]), tuple(v[1])) for k, v in self.meta["layout"].items()}

    def field(self, name: str) -> np.ndarray:
        return frame_field(self.frames, self.layout, name)

    @property
    def dt(self) -> float:
        return float(self.meta["options"]["dt"])


def load_recording(path: str | Path) -> Recording:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            frames = np.array(z["frames"])
            meta = json.loads(str(z["meta"]))
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{path}: not a sim recording ({e})") from None
    if frames.ndim != 2 or frames.shape[1] != meta.get("n_out"):
        raise ValueError(f"{path}: frames have shape {frames.shape}, expected (*, {meta.get('n_out')})")
    return Recording(frames, meta)
