"""Property tests of the parser, the decoder and the framing (hypothesis, derandomized: the same
examples every run): only ParseError / FramingError, never anything else.

Random bytes, printable junk in the protocol's alphabet, and recorded messages mutated by flips,
insertions, deletions, duplications, truncations, paren swaps and number edits. The long,
coverage-guided random search over the same code is the atheris targets tests/fuzz/sexp and
tests/fuzz/perception (bounded in make test, long in make fuzz: tests/fuzz/README.md). The parser
has no recursion and bounded work per byte, so it cannot hang; a hang would show as this test
never finishing.
"""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.simspark.perception import decode_fast, decode_message
from sim.simspark.sexp import FrameDecoder, FramingError, ParseError, encode_frame
from tests.simspark.recordings import recorded_messages

RECORDED = [recorded_messages()[k] for k in sorted(recorded_messages())]
SNIPPETS = [b"(", b")", b"((", b"))", b" ", b"\x00", b"\xff", b"-", b".", b"e9", b"nan", b"(HJ (n hj1) (ax ",
            b"(time (now ", b"(FRP (n rf) (c 0 0 0) (f ", b"(See ", b"1e400", b"_", b"\n", b"(" * 40]


@st.composite
def mutated_messages(draw: st.DrawFn) -> bytes:
    buf = bytearray(draw(st.sampled_from(RECORDED)))
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "dup", "truncate", "paren", "number", "snippet"]))
        i = draw(st.integers(0, len(buf)))
        j = min(len(buf), i + draw(st.integers(0, 64)))
        if op == "flip" and i < len(buf):
            buf[i] = draw(st.integers(0, 255))
        elif op == "insert":
            buf[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del buf[i:j]
        elif op == "dup":
            buf[i:i] = buf[i:j]
        elif op == "truncate":
            del buf[i:]
        elif op == "paren" and i < len(buf):
            buf[i] = draw(st.sampled_from(b"() "))
        elif op == "number":
            buf[i:j] = draw(st.sampled_from([b"-0.00", b"9" * 40, b"1e-400", b"+.5", b"1.2.3", b"--1", b"inf"]))
        elif op == "snippet":
            buf[i:i] = draw(st.sampled_from(SNIPPETS))
    return bytes(buf)


protocol_junk = st.text(alphabet="() \tHJGYRACFPnaxrtcfimeow0123456789.-+eE", max_size=600).map(str.encode)
payloads = st.one_of(st.binary(max_size=3000), protocol_junk, mutated_messages())


def _check(payload: bytes) -> None:
    fast = decode_fast(payload)       # the bridge's fast path: the strict result, or None (use the strict path)
    try:
        p = decode_message(payload)
    except ParseError as e:
        msg = str(e)
        assert msg and "\n" not in msg and msg.endswith(f"at offset {e.offset}")
        assert 0 <= e.offset <= len(payload)
        assert fast is None, "the fast path accepted what the strict path refuses"
        return
    assert fast is None or fast == p, "the fast path decoded differently"
    # whatever decodes is finite and in SI units
    assert math.isfinite(p.time)
    assert all(math.isfinite(v) for v in p.joints.values())
    for vec in (p.gyro, p.acc):
        assert vec is None or all(math.isfinite(v) for v in vec)


@settings(max_examples=1000, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
@given(payload=payloads)
def test_parser_and_decoder_raise_only_parse_error(payload: bytes) -> None:
    _check(payload)


def test_mutations_really_hit_the_decoder() -> None:
    """The unmutated recordings decode, by the fast path too; the fuzz strategies are not only feeding
    trivially bad input."""
    for m in RECORDED:
        _check(m)
        assert decode_message(m).joints
        assert decode_fast(m) == decode_message(m)


def test_the_fast_path_takes_the_servers_own_shape_and_only_that() -> None:
    from tests.simspark.fake_server import FakeServer
    fs = FakeServer(mode="sync")     # generates perceptions in the recorded layout (See every 3rd cycle)
    fs.beam = (0.0, 0.0, 0.0)        # standing: with FRP
    msgs = [fs._perception(k).encode() for k in range(6)]
    for m in RECORDED + msgs:
        assert decode_fast(m) is not None
    base = RECORDED[-1]
    for other in (base.replace(b"(ax ", b"(ax  ", 1),                       # another spacing
                  base.replace(b"(HJ (n hj1) (ax", b"(HJ (ax 0.00) (n hj1) (ax", 1),   # another field order
                  base + b"(time (now 1.00))",                                # a duplicate
                  base.replace(b"(ax 0.00)", b"(ax 1e999)", 1)):             # a number the strict path refuses
        assert decode_fast(other) is None
        _check(other)


@settings(max_examples=300, deadline=None, database=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(frames=st.lists(st.one_of(st.binary(max_size=200), mutated_messages()), max_size=5),
       junk=st.binary(max_size=12), chunk=st.integers(1, 700))
def test_framing_of_any_stream_gives_frames_or_framing_error(frames: list[bytes], junk: bytes, chunk: int) -> None:
    stream = b"".join(encode_frame(f) for f in frames) + junk
    dec = FrameDecoder()
    got: list[bytes] = []
    try:
        for i in range(0, len(stream), chunk):
            dec.feed(stream[i:i + chunk])
            got.extend(dec.frames())
    except FramingError as e:
        assert "\n" not in str(e) and "length prefix" in str(e)
    assert got == frames[:len(got)]           # complete frames come out intact and in order
    if len(got) < len(frames):                # only the junk tail can stop the well-formed frames
        pytest.fail("a well-formed frame was lost")
