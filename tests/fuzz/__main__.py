"""Fuzzing cpgwalk's decoders of outside bytes (tests/fuzz/README.md).

    python -m tests.fuzz list                        the targets and their committed inputs
    python -m tests.fuzz run [TARGET...]             the bounded, deterministic run of make test
    python -m tests.fuzz campaign [--seconds 300] [--out build/fuzz] [TARGET...]
                                                     random campaigns (make fuzz); finds go to
                                                     OUT/finds/TARGET, never into tests/fuzz
    python -m tests.fuzz repro TARGET FILE...        run inputs once, with the sanitizer's report
    python -m tests.fuzz add-regression TARGET FILE [--name NAME]
                                                     copy a find into TARGET/regressions/
    python -m tests.fuzz seeds [TARGET...]           remake the corpus/seed-* files

Exit status: 0 nothing found, 1 a target crashed (or a run failed), 2 bad usage.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from tests.fuzz.targets import BUILD, ROOT, TARGETS, Target, campaign, run_bounded, run_inputs


def _targets(names: list[str]) -> list[Target]:
    bad = [n for n in names if n not in TARGETS]
    if bad:
        raise SystemExit(f"fuzz: unknown target {bad[0]!r} (targets: {', '.join(TARGETS)})")
    return [TARGETS[n] for n in names] if names else list(TARGETS.values())


def _rel(p: Path) -> str:
    try:
        return str(p.relative_to(Path.cwd()))
    except ValueError:
        return str(p)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.fuzz", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="the targets and their committed inputs")
    p = sub.add_parser("run", help="bounded deterministic runs (as make test)")
    p.add_argument("targets", nargs="*")
    p = sub.add_parser("campaign", help="random campaigns (make fuzz)")
    p.add_argument("--seconds", type=int, default=300, help="per target (default 300)")
    p.add_argument("--out", type=Path, default=BUILD, help=f"working corpora and finds (default {_rel(BUILD)})")
    p.add_argument("targets", nargs="*")
    p = sub.add_parser("repro", help="run inputs once")
    p.add_argument("target")
    p.add_argument("files", nargs="+", type=Path)
    p = sub.add_parser("add-regression", help="commit a find as a regression input")
    p.add_argument("target")
    p.add_argument("file", type=Path)
    p.add_argument("--name", help="file name in regressions/ (default: the find's name)")
    p = sub.add_parser("seeds", help="remake the seed corpora")
    p.add_argument("targets", nargs="*")
    a = ap.parse_args(argv)

    if a.cmd == "list":
        for t in TARGETS.values():
            print(f"{t.name:13s} {t.kind:6s} corpus {len(t.inputs('corpus')):3d}  regressions {len(t.inputs('regressions')):3d}"
                  f"  runs {t.runs:7d}  {t.what}")
        return 0
    if a.cmd == "seeds":
        from tests.fuzz import seeds
        for t in _targets(a.targets):
            paths = seeds.write(t.name)
            print(f"{t.name}: {len(paths)} seeds in {_rel(t.corpus)}")
        return 0
    if a.cmd == "add-regression":
        t = _targets([a.target])[0]
        if not a.file.is_file():
            raise SystemExit(f"fuzz: {a.file}: no such file")
        t.regressions.mkdir(parents=True, exist_ok=True)
        dst = t.regressions / (a.name or a.file.name)
        shutil.copyfile(a.file, dst)
        print(f"{_rel(dst)}: added; fix the bug, check with `python -m tests.fuzz repro {t.name} {_rel(dst)}`, commit both")
        return 0
    status = 0
    for t in _targets([a.target] if a.cmd == "repro" else a.targets):
        t0 = time.monotonic()
        if a.cmd == "repro":
            with tempfile.TemporaryDirectory() as tmp:
                r = run_inputs(t, a.files, Path(tmp))
            sys.stderr.write(r.stderr)
            return 0 if r.returncode == 0 else 1
        if a.cmd == "run":
            with tempfile.TemporaryDirectory(dir=BUILD if BUILD.is_dir() else None) as tmp:
                r = run_bounded(t, Path(tmp))
                found = [c.name for c in r.crashes]
        else:
            r = campaign(t, a.seconds, a.out)
            found = [_rel(c) for c in r.crashes]
        units = r.stat("number_of_executed_units")
        ok = r.returncode == 0 and not r.crashes
        print(f"{t.name}: {'ok' if ok else 'FOUND'}: {units} runs in {time.monotonic() - t0:.0f} s"
              + (f", {len(found)} find(s): {' '.join(found)}" if found else ""), flush=True)
        if not ok:
            print(r.tail(), file=sys.stderr)
            status = 1
    if a.cmd == "campaign" and status:
        print("fuzz: turn a find into a regression: python -m tests.fuzz add-regression TARGET FILE "
              "(tests/fuzz/README.md)", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
