"""Native SocketCAN detection, and one call that runs a command where a vcan0 exists.

`have_vcan()` answers "can this process use vcan0 right now?" without a guest; `run_on_vcan()` runs a
command natively when it can, else in the QEMU guest, with the same environment rules either way,
so a test written against it runs unchanged on a CAN-enabled kernel and on this machine.
"""
from __future__ import annotations

import errno
import functools
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from tests.guest.runner import BASE_ENV, GuestResult, GuestTimeout, run_in_guest

SYS_NET = Path("/sys/class/net")


def _can_bind(iface: str) -> bool:
    """True when a raw CAN socket can be bound to `iface` (the interface exists and is CAN)."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
            s.bind((iface,))
        return True
    except OSError:
        return False


def _is_up(iface: str) -> bool:
    try:
        flags = int((SYS_NET / iface / "flags").read_text(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)  # IFF_UP


def _ip(*args: str) -> bool:
    ip = shutil.which("ip") or "/sbin/ip"
    if not os.path.exists(ip):
        return False
    try:
        r = subprocess.run([ip, *args], stdin=subprocess.DEVNULL, capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def kernel_has_can() -> bool:
    """True when the running kernel offers raw CAN sockets (can + can-raw, built in or loadable)."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return True
    except OSError as e:
        # EAFNOSUPPORT/EPROTONOSUPPORT: no CAN in this kernel (or the module cannot be loaded)
        return e.errno not in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT)


@functools.lru_cache(maxsize=None)
def have_vcan(iface: str = "vcan0", create: bool = True) -> bool:
    """True when `iface` is a usable, up SocketCAN interface in this kernel.

    If it is missing (or down) and we are root and `create` is set, it is created with
    `ip link add dev IFACE type vcan` (the kernel loads the vcan module) and brought up. Inside the
    test guest this is always True: init.sh created vcan0. The answer is cached per process.
    """
    if not kernel_has_can():
        return False
    exists = (SYS_NET / iface).exists()
    if not exists:
        if not (create and os.geteuid() == 0 and _ip("link", "add", "dev", iface, "type", "vcan")):
            return False
    if not _is_up(iface):
        if not (create and os.geteuid() == 0 and _ip("link", "set", "up", iface)):
            return False
    return _can_bind(iface)


def run_on_vcan(cmd: Sequence[str] | str, timeout: float = 120.0, *,
                cwd: str | os.PathLike | None = None,
                env: Mapping[str, str] | None = None,
                rw_dirs: Sequence[str | os.PathLike] = (),
                text: bool = True, check: bool = False,
                force_guest: bool = False) -> subprocess.CompletedProcess:
    """Runs `cmd` where vcan0 exists: natively if have_vcan(), else via run_in_guest().

    Same arguments and environment rules as run_in_guest (BASE_ENV + env, the host environment is
    not inherited); natively the command runs in its own session, whose process group is killed
    when it ends (as the guest's power-off would) or on timeout (then GuestTimeout is raised, as in
    the guest). The result has `.in_guest` set.
    """
    if force_guest or not have_vcan():
        res = run_in_guest(cmd, timeout, cwd=cwd, env=env, rw_dirs=rw_dirs, text=text, check=check)
        res.in_guest = True
        return res
    argv = ["/bin/sh", "-c", cmd] if isinstance(cmd, str) else [str(a) for a in cmd]
    full_env = {k: v for k, v in BASE_ENV.items() if k != "CPGWALK_IN_GUEST"}
    full_env.update(env or {})
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, cwd=cwd, env=full_env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=text,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        # the session leader's PID is its process group id: this kills what this call started only
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=10)
        raise GuestTimeout(f"native: timeout after {timeout:g} s (the command was still running; "
                           f"killed): {' '.join(argv)}", "", out, err, True) from None
    finally:
        # like the guest's power-off: nothing the command started outlives it (its own group only)
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        if proc.poll() is None:
            proc.wait(timeout=10)
    wall = time.monotonic() - t0
    res = GuestResult(argv, proc.returncode, out, err, "", 0.0, wall)
    res.in_guest = False
    if check:
        res.check_returncode()
    return res
