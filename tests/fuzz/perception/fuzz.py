"""perception - the server's perception message decoder (sim/simspark/perception.py) on top of
the S-expression parser.

Input: one message payload. Checks: it decodes, or raises only ParseError (PerceptionError is
one) with a one-line message ending in its offset; what decodes is finite and in SI units.
"""
from __future__ import annotations

import math

from sim.simspark.perception import decode_message
from sim.simspark.sexp import ParseError


def one_input(data: bytes) -> None:
    try:
        p = decode_message(data)
    except ParseError as e:
        msg = str(e)
        assert msg and "\n" not in msg and msg.endswith(f"at offset {e.offset}"), msg
        assert 0 <= e.offset <= len(data), (e.offset, len(data))
        return
    assert math.isfinite(p.time)
    assert all(isinstance(k, str) and math.isfinite(v) for k, v in p.joints.items())
    for vec in (p.gyro, p.acc):
        assert vec is None or (len(vec) == 3 and all(math.isfinite(v) for v in vec))
    for foot in p.feet.values():
        assert all(math.isfinite(v) for v in (*foot.point, *foot.force))
