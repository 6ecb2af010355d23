"""python -m tests.hil.buslog_digest: the sha256 of the bus logs of four lockstep HIL runs.

A refactoring that claims "behaviour does not change" records the digests before it and checks
them after: the bus log (candump -L, simulated-time stamps) holds every frame of the run, so equal
digests mean the controller and the simulated robot exchanged the same bits.

  unshare -rn sh -c 'ip link set lo up && .venv/bin/python -m tests.hil.buslog_digest --record out/digests.json'
  unshare -rn sh -c 'ip link set lo up && .venv/bin/python -m tests.hil.buslog_digest --check out/digests.json'

Runs (fixed --port, UDP bus): stand 5 s, play teachers/walk6.csv 10 s, learn 60 s, free 10 s from
the learn run's store; peer timeout 10 s and SYNC retry 5 s so that a loaded machine changes
nothing. Run it in a private network namespace (the bus is multicast).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TEACHER = "teachers/walk6.csv"
PORT = "43199"


def _runs(out: Path) -> list[tuple[str, list[str]]]:
    # generous timeouts: a SYNC repeated on a loaded machine (--retry) would be a frame more in the
    # log, and a peer timeout would end the run; neither is what the digest is about
    common = ["--bus", "udp", "--port", PORT, "--no-pictures", "--peer-timeout", "10", "--retry", "5"]
    return [
        ("stand", ["--scenario", "stand", "--seconds", "5", *common]),
        ("play", ["--scenario", "play", "--teacher", TEACHER, "--seconds", "10", *common]),
        ("learn", ["--scenario", "learn", "--teacher", TEACHER, "--seconds", "60", *common]),
        ("free", ["--scenario", "free", "--teacher", TEACHER, "--seconds", "10",
                  "--nv-dir", str(out / "learn" / "nv"), *common]),
    ]


def digests(out: Path, timeout_s: float = 900.0) -> dict[str, str]:
    """Run the four scenarios into `out` and return {name: sha256 of bus.log}."""
    result: dict[str, str] = {}
    for name, args in _runs(out):
        cmd = [sys.executable, "-m", "hil", "run", *args, "--out", str(out / name)]
        proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout_s)
        if proc.returncode != 0:
            raise RuntimeError(f"{name}: exit {proc.returncode}: {proc.stderr.strip()[-400:]}")
        result[name] = hashlib.sha256((out / name / "bus.log").read_bytes()).hexdigest()
        print(f"{name}: {result[name]}", flush=True)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.hil.buslog_digest", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--record", type=Path, help="write the digests to this JSON file")
    g.add_argument("--check", type=Path, help="compare with the digests in this JSON file")
    ap.add_argument("--out", type=Path, help="run folder (default: a temporary one)")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="buslog_digest.") as tmp:
        got = digests(a.out or Path(tmp))
    if a.record:
        a.record.parent.mkdir(parents=True, exist_ok=True)
        a.record.write_text(json.dumps(got, indent=1) + "\n")
        return 0
    want = json.loads(a.check.read_text())
    bad = [k for k in want if want[k] != got.get(k)]
    for k in want:
        print(f"{k}: {'same' if k not in bad else 'DIFFERENT'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
