"""CANopen boot benchmarks: the controller's start-up of the 22 simulated drives (NMT reset,
boot-ups, SDO configuration with read-back, CiA 402 enable, NMT start) in the HIL, lockstep over the
host-local UDP bus: its duration as the firmware measures it (power-up of the master to NMT start;
the first target follows with the first SYNC), its frames and bits, the same sequence's length
on a 1 Mbit/s wire back to back (the floor a real bus sets), and the bus load it makes."""
from __future__ import annotations

import re
import sys
import tempfile
from pathlib import Path

from sim.bus.buslog import BITRATE
from tests.bench.common import report


def main() -> int:
    from hil.run import RunConfig, run_hil

    with tempfile.TemporaryDirectory() as tmp:
        res = run_hil(RunConfig(bus="udp", port=45390, out=Path(tmp) / "boot", pictures=False, progress=False,
                                scenario="stand", seconds=2.0))
        if not res.ok:
            print(f"bench: canopen boot failed: {res.error}", file=sys.stderr)
            return 1
        log = (Path(tmp) / "boot" / "firmware.log").read_text()
    m = re.search(r"canopen: boot done in (\d+) us \((\d+) SDO transfers, (\d+) frames sent, (\d+) received", log)
    if m is None:
        print("bench: the firmware did not report its boot", file=sys.stderr)
        return 1
    boot_us, sdo, sent, got = (int(x) for x in m.groups())
    s = res.summary
    wire_ms = float(s["boot_wire_ms"])
    report("canopen_boot_ms", round(boot_us / 1000.0, 1), "ms")
    report("canopen_boot_to_first_target_ms", round(boot_us / 1000.0 + 20.0, 1), "ms")
    report("canopen_boot_frames", s["boot_frames"], "frames")
    report("canopen_boot_sdo_transfers", sdo, "transfers")
    report("canopen_boot_wire_ms_1mbit", round(wire_ms, 1), "ms")
    report("canopen_boot_bus_load_pct", round(100.0 * wire_ms / (boot_us / 1000.0), 1), "%")
    report("canopen_operation_bus_load_pct", round(float(s["bus_load_pct_measured"]), 1), "%")
    print(f"bench: boot over UDP (lockstep, the simulator answering at once); a 1 Mbit/s bus needs at least "
          f"{wire_ms:.0f} ms for its {s['boot_frames']} frames ({BITRATE // 1000} kbit/s, worst-case stuffing)",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
