"""An output folder holds one run's outputs: the earlier run's are set aside first, not mixed in.

A run that fails writes `bus.log.failed`; a run that succeeds, `bus.log`. Reusing `--out` used to
leave the earlier run's `bus.log`, pictures and summary beside the new failure. Clearing them at
start would lose a good result to a run that then fails (against "never write a partial result
over a good one"), so `set_aside()` moves them into `<out>/previous/` instead (one generation:
an older `previous/` is removed). Temporary files of a run that was killed outright (SIGKILL, no
chance to clean up) are removed at the same time.
"""
from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterable
from pathlib import Path

PREVIOUS = "previous"
# temporary names with the writer's PID: .bus.log.<pid>.tmp (sim/bus/buslog.py), .summary.json.<pid>.tmp
_PID_TMP = re.compile(r"^\..+\.(\d+)\.tmp(\.d)?$")   # .d: a staging folder of set_aside()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True   # another user's process
    return True


def remove_stale_temporaries(out: Path) -> list[str]:
    """Removes `.<name>.<pid>.tmp` files (and set_aside's staging folders) in `out` whose writer
    is gone; returns their names."""
    gone = []
    if not out.is_dir():
        return gone
    for p in out.iterdir():
        m = _PID_TMP.match(p.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            gone.append(p.name)
    return gone


def set_aside(out: Path, patterns: Iterable[str]) -> list[str]:
    """Moves the entries of `out` that match `patterns` (globs, directly in `out`) into
    `out/previous/`, replacing an older one. Returns the names moved (sorted)."""
    remove_stale_temporaries(out)
    if not out.is_dir():
        return []
    names = sorted({p.name for pat in patterns for p in out.glob(pat) if p.name != PREVIOUS})
    if not names:
        return []
    staging = out / f".{PREVIOUS}.{os.getpid()}.tmp.d"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    for n in names:
        os.replace(out / n, staging / n)
    prev = out / PREVIOUS
    if prev.exists():
        shutil.rmtree(prev)
    os.replace(staging, prev)
    return names
