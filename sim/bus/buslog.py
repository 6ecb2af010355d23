"""The whole bus as a candump -L log (python-can's CanutilsLogWriter), stamped with simulated time.

Wall-clock stamps would make two identical lockstep runs differ in every line. Instead each frame
is placed on a virtual classic-CAN wire at 1 Mbit/s: a cycle starts at its simulated time, and
every frame, in the order it was seen, occupies its worst-case length (ISO 11898-1: 47 + 8n bits
plus at most floor((34 + 8n - 1) / 4) stuff bits; firmware/proto/busload.py uses the same count).
The stamp is the frame's end on that wire. So the log shows what the cycle would look like on a
real 1 Mbit/s bus, the busy time gives the bus load, and a cycle whose frames do not fit in the
tick is visible (`overrun_cycles`).

The log is written to a temporary file and renamed into place by `commit()`; `abort()` keeps
what was written under `<name>.failed` (useful after a lost peer) and never replaces a good log.
"""
from __future__ import annotations

import os
import pathlib
from typing import Optional

import can

BITRATE = 1_000_000


def frame_bits(n_bytes: int, stuffing: bool = True) -> int:
    """Bits of one classic standard-id data frame with n_bytes data bytes (worst-case stuffing)."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, not {n_bytes}")
    return 47 + 8 * n_bytes + ((34 + 8 * n_bytes - 1) // 4 if stuffing else 0)


class BusLog:
    def __init__(self, path: str | pathlib.Path | None, channel: str = "vcan0", tick_s: float = 0.02,
                 bitrate: int = BITRATE) -> None:
        self.path = pathlib.Path(path) if path is not None else None
        self.channel = channel
        self.tick_s = tick_s
        self.bitrate = bitrate
        self.frames = 0
        self.busy_bits = 0
        self.overrun_cycles = 0
        self.boot_frames = 0        # the controller's CANopen boot (before simulated time runs)
        self.boot_bits = 0
        self.boot_wire_s = 0.0      # its length on the 1 Mbit/s wire, back to back
        self._offset = 0.0
        self._wire_t = 0.0
        self._cycle_t = 0.0
        self._tmp: Optional[pathlib.Path] = None
        self._writer: Optional[can.CanutilsLogWriter] = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
            self._writer = can.CanutilsLogWriter(str(self._tmp), channel=channel)

    def boot_end(self) -> None:
        """The frames so far were the CANopen boot, which happens before simulated time runs: the
        cycles after it are stamped after it (by whole ticks), and load_pct() counts without it."""
        self.boot_frames, self.boot_bits = self.frames, self.busy_bits
        self.boot_wire_s = max(0.0, self._wire_t - self._cycle_t)
        ticks = -(-self.boot_wire_s // self.tick_s) if self.tick_s > 0 else 0
        self._offset += ticks * self.tick_s

    def cycle(self, t: float) -> None:
        """A new cycle starts at simulated time t (s)."""
        t += self._offset
        if t > self._cycle_t + 1e-12:
            if self.frames and self._wire_t > t + 1e-12:
                self.overrun_cycles += 1  # the last cycle's frames did not fit in it
            self._cycle_t = t
        self._wire_t = max(self._wire_t, t)

    def frame(self, msg: can.Message, rx: bool) -> None:
        bits = frame_bits(min(len(msg.data), 8))
        self.busy_bits += bits
        self._wire_t += bits / self.bitrate
        self.frames += 1
        if self._writer is not None:
            self._writer.on_message_received(can.Message(
                timestamp=round(self._wire_t, 6), arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, dlc=msg.dlc,
                data=bytes(msg.data), is_rx=rx, channel=self.channel))

    def load_pct(self, seconds: float) -> float:
        """Busy share of the wire over `seconds` of simulated time, percent (the boot not counted)."""
        return 100.0 * (self.busy_bits - self.boot_bits) / (self.bitrate * seconds) if seconds > 0 else 0.0

    def commit(self) -> Optional[pathlib.Path]:
        if self._writer is None or self._tmp is None or self.path is None:
            return None
        self._writer.stop()
        self._writer = None
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> Optional[pathlib.Path]:
        if self._writer is None or self._tmp is None or self.path is None:
            return None
        self._writer.stop()
        self._writer = None
        failed = self.path.with_name(self.path.name + ".failed")
        os.replace(self._tmp, failed)
        return failed
