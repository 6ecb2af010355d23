"""Starts cpgwalk-fw for a test and always ends it (by its PID), also when the test fails."""
from __future__ import annotations

import contextlib
import itertools
import os
import re
import signal
import subprocess
import tempfile
from typing import Iterator

from tests.bus.build_util import FW_BIN

_ports = itertools.count((os.getpid() % 500) * 16 + 44000)


def fresh_port() -> int:
    """A UDP port of this test process alone (so parallel runs and the default 43113 stay apart)."""
    return next(_ports)


class FwProc:
    def __init__(self, args: list[str], binary: str | os.PathLike | None = None) -> None:
        self._err = tempfile.TemporaryFile(mode="w+")
        # the peers of these tests play the drives as already enabled (the CANopen boot is
        # tested against real CANopen stacks in tests/canopen): no boot unless a test asks
        if "--canopen-boot" not in args:
            args = [*args, "--canopen-boot", "none"]
        self.args = [str(binary or FW_BIN), *args]
        self.proc = subprocess.Popen(self.args, stdout=subprocess.DEVNULL, stderr=self._err, text=True)
        self.pid = self.proc.pid

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int:
        if self.proc.poll() is None:
            os.kill(self.pid, sig)
        return self.proc.wait(timeout=timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.kill(self.pid, signal.SIGKILL)
            self.proc.wait(timeout=5.0)

    @property
    def stderr(self) -> str:
        self._err.seek(0)
        return self._err.read()

    def summary(self) -> dict[str, int]:
        """The numbers of the exit summary line."""
        m = re.search(r"summary: (.*)$", self.stderr, re.M)
        if not m:
            raise AssertionError(f"no summary line in:\n{self.stderr}")
        return {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", m.group(1))}


@contextlib.contextmanager
def firmware(*args: str, binary: str | os.PathLike | None = None) -> Iterator[FwProc]:
    fw = FwProc(list(args), binary)
    try:
        yield fw
    finally:
        fw.kill()
