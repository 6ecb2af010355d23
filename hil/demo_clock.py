"""The demo's wall time per stage (printed at its end, also when it fails, and kept in demo.json)."""
from __future__ import annotations

import time
from typing import Optional


class StageClock:
    """mark(name) books the time since the last mark to `name` (summed over repeats); mark(name, part)
    books `part` s of it to `name` and carries the rest to the next mark."""

    def __init__(self) -> None:
        self.stages: dict[str, float] = {}
        self._t = time.perf_counter()
        self._carry = 0.0
        self.printed = False

    def mark(self, name: str, part: Optional[float] = None) -> None:
        now = time.perf_counter()
        dt = now - self._t + self._carry
        take = dt if part is None else min(max(part, 0.0), dt)
        self.stages[name] = round(self.stages.get(name, 0.0) + take, 3)
        self._carry = dt - take
        self._t = now

    def line(self) -> str:
        return ", ".join(f"{k} {v:.1f} s" for k, v in self.stages.items()) + f"; total {sum(self.stages.values()):.1f} s"
