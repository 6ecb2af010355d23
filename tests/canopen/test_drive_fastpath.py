"""The drive's TPDO hot path (a struct, not cantools) against the DBC's encoding through cantools:
the same bytes for random, edge and out-of-range values (saturated as the sensors saturate)."""
from __future__ import annotations

import random

import numpy as np

from sim.bus.nodes import BusNodes
from sim.bus.protocol import Protocol


def test_state_frame_is_the_dbc_encoding_byte_for_byte() -> None:
    proto = Protocol()
    nodes = BusNodes(proto, autostart=True)
    nodes.boot()
    rng = random.Random(7)
    edges = [0.0, 1e-4, -1e-4, 0.5e-4, -0.5e-4, 1.5e-4, 3.2767, -3.2767, 3.27675, -3.27675, 5.0, -5.0, 40.0, -40.0]
    for k in range(3000):
        sv = nodes.servos[k % 22]
        q = rng.choice(edges) if k % 3 == 0 else rng.uniform(-4, 4)
        dq = rng.choice(edges) * 10 if k % 5 == 0 else rng.uniform(-40, 40)
        eff = rng.uniform(-40, 40)
        sv.setpoint = q + rng.choice([0.0, 0.005, 0.02])
        counter = rng.randrange(241)
        if k % 7 == 0:
            sv.cia.fault()
        elif k % 7 == 1:
            sv.cia.controlword(0x80)
            sv.cia.controlword(0x06)
            sv.cia.controlword(0x0F)
        got = sv.state_frame(counter, q, dq, eff)
        j = sv.joint
        want = proto.encode(f"SERVO_STATE_{j.name.upper()}", {
            "position": q, "velocity": dq, "effort": eff, "enabled": int(sv.enabled and sv.operational),
            "fault": int(sv.fault), "target_reached": int(abs(q - sv.setpoint) < sv.reached_rad),
            "limit_active": int(q <= j.lo + sv.limit_band_rad or q >= j.hi - sv.limit_band_rad),
            "counter": counter}, saturate=True)
        assert (got.arbitration_id, bytes(got.data)) == (want.arbitration_id, bytes(want.data)), (k, q, dq, eff)
        assert proto.decode(got).values["counter"] == counter
    assert np.isfinite(nodes.setpoints).all()
