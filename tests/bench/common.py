"""Shared helpers for the benchmark modules."""
from __future__ import annotations


def report(name: str, value: float | int, unit: str, anchor: str | None = None) -> None:
    """Print one figure as `bench <name>: <value> <unit>` (the greppable format of make bench),
    followed by ` (anchor <earlier figure>)` when there is one to compare with."""
    if isinstance(value, float):
        text = f"{value:.6g}"
    else:
        text = str(value)
    tail = f" (anchor {anchor})" if anchor else ""
    print(f"bench {name}: {text} {unit}{tail}", flush=True)
