"""Shared helpers for the benchmark modules."""
from __future__ import annotations


def report(name: str, value: float | int, unit: str, anchor: str | None = None) -> None:
    """Print one figure as `bench <name>: <value> <unit>` (the greppable format of make bench);
    anchor: the earlier figure it is to be read against, printed after it as `(anchor ...)`."""
    if isinstance(value, float):
        text = f"{value:.6g}"
    else:
        text = str(value)
    print(f"bench {name}: {text} {unit}" + (f" (anchor {anchor})" if anchor else ""), flush=True)
