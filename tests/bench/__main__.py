"""Runs every benchmark module (tests/bench/bench_*.py) in name order: `python -m tests.bench [NAME ...]`."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import tests.bench as pkg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench", description=__doc__)
    ap.add_argument("names", nargs="*", help="run only these modules (e.g. bench_firmware)")
    args = ap.parse_args(argv)
    names = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name.startswith("bench_"))
    if args.names:
        unknown = set(args.names) - set(names)
        if unknown:
            print(f"bench: unknown benchmark module(s): {', '.join(sorted(unknown))}", file=sys.stderr)
            return 2
        names = [n for n in names if n in args.names]
    status = 0
    for name in names:
        mod = importlib.import_module(f"tests.bench.{name}")
        rc = mod.main() or 0
        if rc:
            print(f"bench: {name} failed with status {rc}", file=sys.stderr)
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
