"""The whole bus as a candump -L log (python-can's CanutilsLogWriter), stamped with simulated time.

Wall-clock stamps would make two identical lockstep runs differ in every line. Instead each frame
is placed on a virtual classic-CAN wire at 1 Mbit/s: a cycle starts at its simulated time, and
every frame, in the order it was seen, occupies its worst-case length (ISO 11898-1: 47 + 8n bits
plus at most floor((34 + 8n - 1) / 4) stuff bits; sim/bus/busload.py uses the same count).
The stamp is the frame's end on that wire. So the log shows what the cycle would look like on a
real 1 Mbit/s bus, the busy time gives the bus load, and a cycle whose frames do not fit in the
tick is visible (`overrun_cycles`).

The log is written to a temporary file and renamed into place by `commit()`; `abort()` keeps
what was written under `<name>.failed` (useful after a lost peer) and never replaces a good log.
"""
from __future__ import annotations

import os
import pathlib
from typing import Any, Optional

import can

from sim.base.robot import TICK_S
from sim.bus import fastpath

BITRATE = 1_000_000


def frame_bits(n_bytes: int, stuffing: bool = True) -> int:
    """Bits of one classic standard-id data frame with n_bytes data bytes (worst-case stuffing)."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, not {n_bytes}")
    return 47 + 8 * n_bytes + ((34 + 8 * n_bytes - 1) // 4 if stuffing else 0)


class BusLog:
    """The log. With the C fast path (sim/bus/fastpath.py) the lines are formatted and buffered
    in C (bf_log_*), the same bytes as python-can's writer; without it, python-can writes them.
    `fast_frame` takes a frame the C UDP bus received (no can.Message made for the log)."""

    def __init__(self, path: str | pathlib.Path | None, channel: str = "vcan0", tick_s: float = TICK_S,
                 bitrate: int = BITRATE, fast: bool = True) -> None:
        self.path = pathlib.Path(path) if path is not None else None
        self.channel = channel
        self.tick_s = tick_s
        self.bitrate = bitrate
        self.boot_frames = 0        # the controller's CANopen boot (before simulated time runs)
        self.boot_bits = 0
        self.boot_wire_s = 0.0      # its length on the 1 Mbit/s wire, back to back
        self._tmp: Optional[pathlib.Path] = None
        self._writer: Optional[can.CanutilsLogWriter] = None
        self._open = False
        self._c: Any = None
        ff = fastpath.load() if fast and _c_channel_ok(channel) else None
        if ff is not None:
            self._ffi, self._lib = ff
            self._c = self._ffi.new("bf_log_t *")
            self._c.channel = channel.encode()
            self._c.bitrate = float(bitrate)
            self._cf = self._ffi.new("bf_frame_t *")
        self._w: Any = self._c if self._c is not None else _Wire()
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
            if self._c is not None:
                if self._lib.bf_log_open(self._c, str(self._tmp).encode()) != 0:
                    err = self._ffi.errno
                    raise OSError(err, f"cannot write the bus log {self._tmp}: {os.strerror(err)}")
            else:
                self._writer = can.CanutilsLogWriter(str(self._tmp), channel=channel)
            self._open = True

    # the wire's state: in the C struct with the fast path, else in a _Wire with the same fields
    @property
    def frames(self) -> int:
        return int(self._w.frames)

    @property
    def busy_bits(self) -> int:
        return int(self._w.busy_bits)

    @property
    def overrun_cycles(self) -> int:
        return int(self._w.overrun_cycles)

    def boot_end(self) -> None:
        """The frames so far were the CANopen boot, which happens before simulated time runs: the
        cycles after it are stamped after it (by whole ticks), and load_pct() counts without it."""
        w = self._w
        self.boot_frames, self.boot_bits = self.frames, self.busy_bits
        self.boot_wire_s = max(0.0, w.wire_t - w.cycle_t)
        ticks = -(-self.boot_wire_s // self.tick_s) if self.tick_s > 0 else 0
        w.offset += ticks * self.tick_s

    def cycle(self, t: float) -> None:
        """A new cycle starts at simulated time t (s)."""
        if self._c is not None:
            self._lib.bf_log_cycle(self._c, t)
            return
        w = self._w
        t += w.offset
        if t > w.cycle_t + 1e-12:
            if w.frames and w.wire_t > t + 1e-12:
                w.overrun_cycles += 1  # the last cycle's frames did not fit in it
            w.cycle_t = t
        w.wire_t = max(w.wire_t, t)

    def frame(self, msg: can.Message, rx: bool) -> None:
        if self._c is not None and not msg.is_fd:
            f = self._cf
            f.id = msg.arbitration_id
            f.flags = (1 if msg.is_extended_id else 0) | (2 if msg.is_remote_frame else 0) | (
                4 if msg.is_error_frame else 0)
            f.dlc = msg.dlc
            data = bytes(msg.data)
            if len(data) > 8:
                raise ValueError(f"bus log: classic CAN carries 0..8 data bytes, not {len(data)}")
            f.len = len(data)
            self._ffi.memmove(f.data, data, len(data))
            self._lib.bf_log_frame(self._c, f, 1 if rx else 0)
            return
        if self._c is not None:
            raise ValueError("bus log: CAN FD frames are not part of the protocol")
        w = self._w
        bits = frame_bits(min(len(msg.data), 8))
        w.busy_bits += bits
        w.wire_t += bits / self.bitrate
        w.frames += 1
        if self._writer is not None:
            self._writer.on_message_received(can.Message(
                timestamp=round(w.wire_t, 6), arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, dlc=msg.dlc,
                data=bytes(msg.data), is_rx=rx, channel=self.channel))

    @property
    def c_log(self) -> Any:
        """The C log (bf_log_t *) for the C UDP bus to log into, or None."""
        return self._c

    def load_pct(self, seconds: float) -> float:
        """Busy share of the wire over `seconds` of simulated time, percent (the boot not counted)."""
        return 100.0 * (self.busy_bits - self.boot_bits) / (self.bitrate * seconds) if seconds > 0 else 0.0

    def _close(self) -> None:
        self._open = False
        if self._c is not None:
            if self._lib.bf_log_close(self._c) != 0:
                err = self._ffi.errno
                raise OSError(err, f"bus log {self._tmp}: write failed: {os.strerror(err)}")
        elif self._writer is not None:
            self._writer.stop()
            self._writer = None

    def commit(self) -> Optional[pathlib.Path]:
        if not self._open or self._tmp is None or self.path is None:
            return None
        try:
            self._close()
        except OSError:
            self._tmp.unlink(missing_ok=True)   # never a partial log under the good name
            raise
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> Optional[pathlib.Path]:
        if not self._open or self._tmp is None or self.path is None:
            return None
        try:
            self._close()
        except OSError:
            pass   # what was written is kept all the same (a .failed log is a diagnostic)
        failed = self.path.with_name(self.path.name + ".failed")
        os.replace(self._tmp, failed)
        return failed


class _Wire:
    """The virtual wire without the C module (the fields of bf_log_t)."""
    def __init__(self) -> None:
        self.offset = self.wire_t = self.cycle_t = 0.0
        self.frames = self.busy_bits = self.overrun_cycles = 0


def _c_channel_ok(channel: str) -> bool:
    """The C writer writes the channel as given: python-can renames a numeric one (can<n>)."""
    return not channel.isdigit() and len(channel.encode()) < 64 and channel.isprintable() and " " not in channel
