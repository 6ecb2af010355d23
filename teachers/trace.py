"""What one offline learning run recorded, tick by tick (the input of the plots and the figures)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt



@dataclass
class LearnTrace:
    joints: tuple[str, ...]
    period: float  # teacher period, s
    t: npt.NDArray[np.float64]  # tick instants, s (n)
    teach: npt.NDArray[np.float64]  # teacher at the ticks, rad (n x m); continues in free running
    out: npt.NDArray[np.float64]  # controller output, rad (n x m)
    gen_y: npt.NDArray[np.float64]  # rhythm generator output y = [ue]+ - [uf]+ (n)
    mode: npt.NDArray[np.int8]  # cpg_mode_t after each tick (n)
    stage: npt.NDArray[np.int8]  # cpg_stage_t (n)
    omega: npt.NDArray[np.float64]  # generator angular frequency, rad/s; nan until measured (n)
    k: npt.NDArray[np.float64]  # coupling K (n)
    err: npt.NDArray[np.float64]  # readout error, fraction of amplitude (n)
    rhythm_joint: int
    t_locked: float | None  # first tick in LOCKED, s
    t_off: float | None  # first tick in FREE (teacher switched off), s
    layout: str = "two-layer"  # "per-joint": out is each joint's own oscillator y, gen_y that of rhythm_joint

    def free_slice(self) -> slice:
        """Ticks of the free-running part (empty if it never went free)."""
        if self.t_off is None:
            return slice(0, 0)
        start = int(np.searchsorted(self.t, self.t_off))
        return slice(start, self.t.size)

    @property
    def teacher_omega(self) -> float:
        return 2.0 * np.pi / self.period
