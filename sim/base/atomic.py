"""Atomic file output: write to a temporary file next to the target, then rename over it.

A crash, a full disk or an exception half-way leaves the previous good file untouched (rename is
atomic within one file system) and no stray temporary behind. The one implementation for the
whole project (recordings, pictures, summaries, teachers, generated files).

Temporary names are `.<target name>.<random>.<pid>.tmp` (with `keep_suffix`, the target's suffix
follows, for writers that pick the format by extension such as matplotlib's savefig), so that
hil/outputs.py can recognise and remove those a killed process left behind.
"""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str], *, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on a clean exit rename it onto `target`.

    The caller writes the temporary file by name (e.g. matplotlib's savefig). The parent folder must
    exist. On an exception the temporary file is removed and the target is not touched.
    keep_suffix: the temporary name ends in the target's suffix (`.png`), for format-by-name writers.
    """
    target = Path(target)
    suffix = f".{os.getpid()}.tmp" + (target.suffix if keep_suffix else "")
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        # mkstemp creates 0600; give the result the permissions an ordinary open() would.
        os.chmod(tmp, 0o666 & ~_umask())
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text(target: str | os.PathLike[str], text: str) -> None:
    """Write `text` (UTF-8, '\\n' line ends) to `target` atomically."""
    with atomic_path(target) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)


def write_bytes(target: str | os.PathLike[str], data: bytes) -> None:
    """Write `data` to `target` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def save_figure(fig: Any, target: str | os.PathLike[str], **savefig: Any) -> Path:
    """fig.savefig to `target` atomically (never a half-written picture over a good one)."""
    target = Path(target)
    with atomic_path(target, keep_suffix=True) as tmp:
        fig.savefig(tmp, **savefig)
    return target


def save_npz(target: str | os.PathLike[str], **arrays: Any) -> Path:
    """numpy.savez to `target` atomically (numpy imported here only when called)."""
    import numpy as np
    target = Path(target)
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    return target


def write_or_check(target: str | os.PathLike[str], text: str, *, check: bool, prog: str, how: str) -> bool:
    """A generated file: with `check`, whether the committed `target` is exactly `text` (a line on
    stderr saying how to regenerate it when not); else write it atomically. Returns True when the
    file is current (or was written)."""
    target = Path(target)
    if check:
        if target.exists() and target.read_text() == text:
            print(f"{prog}: {target} is current")
            return True
        print(f"{prog}: {target} is not current: run {how}", file=sys.stderr)
        return False
    write_text(target, text)
    print(f"{prog}: wrote {target}")
    return True
