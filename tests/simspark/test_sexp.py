"""The framing and the S-expression parser, on the recorded messages and on broken input."""
from __future__ import annotations

import struct

import pytest

from sim.simspark.sexp import (MAX_MESSAGE_BYTES, FrameDecoder, FramingError, Node, ParseError, encode_frame,
                               format_expr, parse)
from tests.simspark.recordings import recorded_messages

RECORDED = recorded_messages()


def _count_parens(b: bytes) -> int:
    return b.count(b"(")


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_every_recorded_message_parses_into_its_top_level_predicates(name: str) -> None:
    payload = RECORDED[name]
    exprs = parse(payload)
    # independent expectation: the top-level predicates are the '(' at paren depth 0
    depth, starts = 0, []
    for i, ch in enumerate(payload):
        if ch == ord("("):
            if depth == 0:
                starts.append(i)
            depth += 1
        elif ch == ord(")"):
            depth -= 1
    assert [e.offset for e in exprs] == starts
    assert exprs[0] == ["time", ["now", payload.split(b"(now ")[1].split(b")")[0].decode()]]

    # every list becomes one Node: count them against the '(' in the text
    def nodes(x: object) -> int:
        return 1 + sum(nodes(c) for c in x) if isinstance(x, Node) else 0
    assert sum(nodes(e) for e in exprs) == _count_parens(payload)


def test_atoms_whitespace_and_nesting() -> None:
    out = parse(b" (a b  (c (d 1.5) -2))\n(e)\t")
    assert out == [["a", "b", ["c", ["d", "1.5"], "-2"]], ["e"]]
    assert out[0].head == "a" and out[0][2].head == "c" and out[0][2].offset == 7
    assert parse(b"") == [] and parse(b"   ") == []


@pytest.mark.parametrize("data, what, offset", [
    (b"(a b", "message ends inside 1 open list(s) (truncated?; innermost '(' at 0)", 4),
    (b"(a (b (c", "message ends inside 3 open list(s)", 8),
    (b"(a))", "')' without matching '('", 3),
    (b"abc (d)", "atom outside parentheses", 0),
    (b"(a \x00)", "unexpected byte 0x00", 3),
    (b"(a \xff)", "unexpected byte 0xff", 3),
    (b"(a \x1b[31m)", "unexpected byte 0x1b", 3),
])
def test_errors_are_one_line_and_name_the_offset(data: bytes, what: str, offset: int) -> None:
    with pytest.raises(ParseError) as ei:
        parse(data)
    msg = str(ei.value)
    assert what in msg and "\n" not in msg
    assert ei.value.offset == offset and msg.endswith(f"at offset {offset}")


def test_limits_depth_atom_length_node_count_and_size() -> None:
    deep = b"(" * 17 + b")" * 17
    with pytest.raises(ParseError, match="nesting deeper than 16 at offset 16"):
        parse(deep)
    assert parse(b"(" * 16 + b")" * 16)  # exactly the limit is fine
    with pytest.raises(ParseError, match="atom longer than 256"):
        parse(b"(" + b"x" * 257 + b")")
    with pytest.raises(ParseError, match="more than 10 items"):
        parse(b"(" + b"a " * 10 + b")", max_nodes=10)
    with pytest.raises(ParseError, match="exceeds the limit"):
        parse(b"(" + b" " * MAX_MESSAGE_BYTES + b")")
    # 200 000 nested '(' costs one error, not a RecursionError
    with pytest.raises(ParseError, match="nesting"):
        parse(b"(" * 200_000)


def test_frame_decoder_reassembles_any_split() -> None:
    msgs = [RECORDED["realtime:scene"], b"", RECORDED["type4:standing"], b"(syn)"]
    stream = b"".join(encode_frame(m) for m in msgs)
    for chunk in (1, 3, 7, 1000, len(stream)):
        dec = FrameDecoder()
        got = []
        for i in range(0, len(stream), chunk):
            dec.feed(stream[i:i + chunk])
            got.extend(dec.frames())
        assert got == msgs and dec.pending == 0
    # the header is big-endian, as on the wire
    assert encode_frame(b"(syn)") == b"\x00\x00\x00\x05(syn)"


def test_frame_decoder_rejects_a_bogus_length_without_allocating_it() -> None:
    dec = FrameDecoder(max_message=1024)
    dec.feed(struct.pack(">I", 1025) + b"(x)")
    with pytest.raises(FramingError, match="length prefix 1025 exceeds the message limit of 1024 bytes at offset 0"):
        dec.next_frame()
    dec = FrameDecoder()
    dec.feed(encode_frame(b"(a)") + b"\x00\x00\x00\x10(b")
    assert dec.next_frame() == b"(a)"
    assert dec.next_frame() is None
    assert dec.describe_pending() == "2 of 16 payload bytes"


def test_format_expr_writes_plain_decimals_and_refuses_bad_values() -> None:
    assert format_expr("rle3", 0.5) == "(rle3 0.500000)"
    assert format_expr("rle3", -1e-9) == "(rle3 -0.000000)"
    assert format_expr("beam", -2.0, 0.0, 90.0) == "(beam -2.000000 0.000000 90.000000)"
    assert format_expr("scene", "rsg/agent/nao/nao_hetero.rsg", 0) == "(scene rsg/agent/nao/nao_hetero.rsg 0)"
    assert format_expr("he1", 1e-7) == "(he1 0.000000)" and format_expr("he1", 123456.0) == "(he1 123456.000000)"
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="non-finite"):
            format_expr("he1", bad)
    for bad_atom in ("two words", "(x", "", "caf\u00e9"):
        with pytest.raises(ValueError, match="not a single protocol atom"):
            format_expr("teamname", bad_atom)
    # what we write parses back to what we meant
    assert parse(format_expr("rle3", 1.25).encode()) == [["rle3", "1.250000"]]
