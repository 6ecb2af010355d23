"""Which bus to use: SocketCAN vcan0 where the kernel has CAN (created when we are root), else the
host-local UDP multicast bus (python-can's udp_multicast wire format, loopback only, TTL 0)."""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
from dataclasses import dataclass

from sim.bus.transport import have_socketcan
from sim.bus.udp_loopback import DEFAULT_GROUP, DEFAULT_PORT


@dataclass(frozen=True)
class BusChoice:
    kind: str        # "socketcan" or "udp"
    channel: str     # interface name, or the multicast group
    port: int        # UDP port (unused for socketcan)
    why: str         # one line: how it was chosen

    @property
    def label(self) -> str:
        return self.channel if self.kind == "socketcan" else f"udp {self.channel}:{self.port} (lo, TTL 0)"


def kernel_has_can() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return True
    except OSError:
        return False


def create_vcan(iface: str = "vcan0", timeout: float = 10.0) -> str | None:
    """As root: modprobe vcan, add and bring up `iface`. Returns None on success, else why not."""
    if os.geteuid() != 0:
        return f"not root; as root: ip link add dev {iface} type vcan && ip link set up {iface}"
    ip = shutil.which("ip")
    if ip is None:
        return "no `ip` command (iproute2)"
    steps = []
    if shutil.which("modprobe"):
        steps.append(["modprobe", "vcan"])
    if not os.path.exists(f"/sys/class/net/{iface}"):
        steps.append([ip, "link", "add", "dev", iface, "type", "vcan"])
    steps.append([ip, "link", "set", "up", iface])
    for cmd in steps:
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return f"{' '.join(cmd)}: {exc}"
        if r.returncode != 0 and cmd[0] != "modprobe":
            return f"{' '.join(cmd)}: {(r.stderr or r.stdout).strip().splitlines()[-1:] or ['failed']}"
    return None if have_socketcan(iface) else f"{iface} not up after creating it"


def pick_bus(requested: str = "auto", port: int = DEFAULT_PORT, group: str = DEFAULT_GROUP) -> BusChoice:
    """requested: auto, udp, or a SocketCAN interface name (vcan0, can0, ...)."""
    if requested == "udp":
        return BusChoice("udp", group, port, "asked for the UDP bus")
    if requested != "auto":
        if have_socketcan(requested):
            return BusChoice("socketcan", requested, port, f"asked for {requested}")
        if requested.startswith("vcan") and kernel_has_can():
            why = create_vcan(requested)
            if why is None:
                return BusChoice("socketcan", requested, port, f"created {requested}")
            raise RuntimeError(f"bus {requested}: cannot create it ({why})")
        raise RuntimeError(f"bus {requested}: no such SocketCAN interface "
                           f"({'the kernel has CAN' if kernel_has_can() else 'this kernel has no CAN support'}); "
                           "use --bus udp or --bus auto")
    if have_socketcan("vcan0"):
        return BusChoice("socketcan", "vcan0", port, "vcan0 is up")
    if kernel_has_can():
        why = create_vcan("vcan0")
        if why is None:
            return BusChoice("socketcan", "vcan0", port, "created vcan0")
        return BusChoice("udp", group, port, f"kernel has CAN but no vcan0 ({why}): UDP bus")
    return BusChoice("udp", group, port, "this kernel has no CAN support: host-local UDP bus")
