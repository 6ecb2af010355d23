"""cpgwalk-fw as a child process of the HIL: started with a bounded wait, always ended by its PID.

The process gets PR_SET_PDEATHSIG = SIGKILL, so it also dies when the HIL itself is killed; in
lockstep it would in any case exit by itself (`--peer-timeout-ms`) once the SYNCs stop. Its stderr
(one line per event, and the exit summary) goes to a file in the run's folder.
"""
from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
from pathlib import Path
from typing import Optional, Sequence

from sim.bus.protocol import REPO_ROOT

FW_BIN = REPO_ROOT / "build" / "firmware" / "host" / "cpgwalk-fw"
# cpgwalk-fw writes one line per event to stderr as "cpgwalk-fw: <level>: <text>", level one of
# debug, info, warn, error (firmware/port/host/host_main.c, say() and port_log()); the errors are
# the lines that say why it stopped
ERROR_PREFIX = "cpgwalk-fw: error: "
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass


class FirmwareError(RuntimeError):
    pass


class Firmware:
    def __init__(self, args: Sequence[str], stderr_path: Path, binary: Path = FW_BIN) -> None:
        if not binary.exists():
            raise FirmwareError(f"{binary}: firmware host program not built (make -C firmware TARGET=host)")
        self.args = [str(binary), *args]
        self.stderr_path = stderr_path
        stderr_path.parent.mkdir(parents=True, exist_ok=True)
        self._err = open(stderr_path, "w")
        try:
            self.proc = subprocess.Popen(self.args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                         stderr=self._err, preexec_fn=_die_with_parent)
        except OSError as exc:
            self._err.close()
            raise FirmwareError(f"{binary}: cannot start: {exc}") from None
        self.pid = self.proc.pid
        self.returncode: Optional[int] = None

    def alive_problem(self) -> Optional[str]:
        """None while running; else a one-line reason: the exit status (the signal that killed it)
        and the firmware's last error line, never an unrelated info or warning line."""
        rc = self.proc.poll()
        if rc is None:
            return None
        self.returncode = rc
        how = f"exited with status {rc}"
        if rc < 0:
            try:
                how += f" (killed by {signal.Signals(-rc).name})"
            except ValueError:
                pass
        err = self.last_error_line()
        return f"firmware process {self.pid} {how}" + (f": {err}" if err else f", no error line in {self.stderr_path}")

    def last_error_line(self) -> str:
        """The last line cpgwalk-fw marked as an error (ERROR_PREFIX), or "" if it printed none."""
        try:
            text = self.stderr_path.read_text(errors="replace")
        except OSError:
            return ""
        errs = [ln.strip() for ln in text.splitlines() if ln.startswith(ERROR_PREFIX)]
        return errs[-1] if errs else ""

    def wait(self, timeout: float) -> Optional[int]:
        try:
            self.returncode = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None
        return self.returncode

    def stop(self, grace: float = 2.0) -> int:
        """SIGTERM (it prints its summary and exits 0), SIGKILL after `grace` s. Idempotent."""
        if self.proc.poll() is None:
            try:
                os.kill(self.pid, signal.SIGTERM)
                os.kill(self.pid, signal.SIGCONT)  # a stopped process handles its SIGTERM now
            except ProcessLookupError:
                pass
            if self.wait(grace) is None:
                try:
                    os.kill(self.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.wait(5.0)
        self.returncode = self.proc.returncode
        if not self._err.closed:
            self._err.close()
        return self.returncode if self.returncode is not None else -9

    def summary(self) -> dict[str, int]:
        """The numbers of the firmware's exit summary line (empty if it printed none)."""
        try:
            text = self.stderr_path.read_text(errors="replace")
        except OSError:
            return {}
        m = None
        for m in re.finditer(r"summary: (.*)$", text, re.M):
            pass
        return {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", m.group(1))} if m else {}
