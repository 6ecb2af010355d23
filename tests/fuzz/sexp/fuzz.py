"""sexp - the server stream's framing and S-expression parser (sim/simspark/sexp.py).

Input: byte 0 = chunk size - 1 for the stream decoder, then the byte stream from the server
(4-byte length prefixes and payloads). Checks: the decoder raises only FramingError, every frame
it gives parses or raises only ParseError (one line, ending in its offset, offset inside the
payload), and what parses prints back to text that parses to the same tree.
"""
from __future__ import annotations

from sim.simspark.sexp import FrameDecoder, FramingError, Node, ParseError, parse


def _one(node: list) -> bytes:
    return b"(" + b" ".join(_one(x) if isinstance(x, list) else x.encode("ascii") for x in node) + b")"


def _text(top: list) -> bytes:
    return b"".join(_one(n) for n in top)


def _plain(items: list) -> list:
    return [_plain(x) if isinstance(x, Node) else x for x in items]


def check_payload(payload: bytes) -> None:
    try:
        top = parse(payload)
    except ParseError as e:
        msg = str(e)
        assert msg and "\n" not in msg and msg.endswith(f"at offset {e.offset}"), msg
        assert 0 <= e.offset <= len(payload), (e.offset, len(payload))
        return
    again = parse(_text(top))
    assert _plain(again) == _plain(top)


def one_input(data: bytes) -> None:
    if not data:
        return
    chunk, stream = data[0] + 1, data[1:]
    dec = FrameDecoder()
    try:
        for i in range(0, len(stream), chunk):
            dec.feed(stream[i:i + chunk])
            for payload in dec.frames():
                check_payload(payload)
    except FramingError as e:
        assert "\n" not in str(e) and "length prefix" in str(e), str(e)
    check_payload(stream)  # the same bytes as one payload
