"""Shared helpers for the benchmark modules."""
from __future__ import annotations


def report(name: str, value: float | int, unit: str) -> None:
    """Print one figure as `bench <name>: <value> <unit>` (the greppable format of make bench)."""
    if isinstance(value, float):
        text = f"{value:.6g}"
    else:
        text = str(value)
    print(f"bench {name}: {text} {unit}", flush=True)
