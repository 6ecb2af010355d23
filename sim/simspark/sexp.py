"""Framing and a strict, bounded S-expression parser for the rcssserver3d agent protocol.

Wire format (both directions; sim/reference/physics.json "network" "framing"): every message
is a 4-byte big-endian unsigned payload length followed by that many bytes of ASCII text holding
one or more S-expressions, e.g. ``(time (now 5.14))(GS (sl 0) ...)``.

The parser is iterative (an explicit stack, never Python recursion), rejects anything that is not
printable ASCII or whitespace, and bounds the nesting depth, the atom length and the node count,
so a hostile or corrupt message costs at most O(len) time and memory and ends in a ParseError
whose text is one line naming the problem and the byte offset.
"""
from __future__ import annotations

import re
import struct
from collections.abc import Iterator

__all__ = [
    "MAX_MESSAGE_BYTES",
    "ParseError",
    "FramingError",
    "Node",
    "Atom",
    "parse",
    "encode_frame",
    "FrameDecoder",
    "format_expr",
]

# A full perception of one NAO is about 1.2 kB, with the vision of a full 11-a-side field a few kB;
# 256 KiB is far above anything legitimate and small enough that a bogus length cannot exhaust memory.
MAX_MESSAGE_BYTES = 256 * 1024
MAX_DEPTH = 16          # deepest legitimate nesting is 4: (See (P (team X) (rlowerarm (pol ..))))
MAX_ATOM_BYTES = 256    # say-messages are at most 20 characters, names and numbers are short
MAX_NODES = 100_000     # lists + atoms per message

HEADER = struct.Struct(">I")

Atom = str


class ParseError(ValueError):
    """A malformed message. str() is one line: what is wrong and at which byte offset."""

    def __init__(self, what: str, offset: int) -> None:
        self.what = what
        self.offset = offset
        super().__init__(f"{what} at offset {offset}")


class FramingError(ParseError):
    """The length prefix itself is unacceptable (too large); the stream cannot be resynchronised."""


class Node(list):
    """A parenthesised list: its items are Atoms (str) or Nodes; `offset` is where its '(' is."""

    __slots__ = ("offset",)

    def __init__(self, offset: int) -> None:
        super().__init__()
        self.offset = offset

    @property
    def head(self) -> str | None:
        """The first item when it is an atom (the predicate name), else None."""
        if self and isinstance(self[0], str):
            return self[0]
        return None


# Atoms: printable ASCII without parentheses and space.
_ATOM = re.compile(rb"[!-'*-~]+")
_TOKEN_WS = re.compile(rb"[ \t\r\n]*(?:(\()|(\))|([!-'*-~]+)|([^ \t\r\n]))")


def _describe(byte: int) -> str:
    if 0x21 <= byte <= 0x7E:
        return repr(chr(byte))
    return f"byte 0x{byte:02x}"


def parse(data: bytes | bytearray | memoryview, *, max_depth: int = MAX_DEPTH,
          max_atom: int = MAX_ATOM_BYTES, max_nodes: int = MAX_NODES) -> list[Node]:
    """Parse one message payload into its top-level lists.

    Only lists may appear at top level; an empty payload gives []. Raises ParseError on: a byte that
    is not printable ASCII/whitespace, an atom outside parentheses, ')' without '(', an unclosed '('
    at the end (a truncated message), nesting deeper than max_depth, an atom longer than max_atom,
    more than max_nodes items.
    """
    if isinstance(data, str):  # a programming error, but give the same kind of answer
        raise ParseError("payload is str, expected bytes", 0)
    buf = bytes(data)
    n = len(buf)
    if n > MAX_MESSAGE_BYTES:
        raise ParseError(f"message of {n} bytes exceeds the limit of {MAX_MESSAGE_BYTES}", 0)
    top: list[Node] = []
    stack: list[Node] = []
    nodes = 0
    # _TOKEN_WS always matches at the current position (optional whitespace, then one token or, as
    # group 4, the offending byte), so finditer walks the whole buffer without gaps.
    for m in _TOKEN_WS.finditer(buf):
        kind = m.lastindex
        pos = m.start(kind)
        nodes += 1
        if nodes > max_nodes:
            raise ParseError(f"more than {max_nodes} items", pos)
        if kind == 1:  # '('
            if len(stack) >= max_depth:
                raise ParseError(f"nesting deeper than {max_depth}", pos)
            node = Node(pos)
            if stack:
                stack[-1].append(node)
            else:
                top.append(node)
            stack.append(node)
        elif kind == 2:  # ')'
            if not stack:
                raise ParseError("')' without matching '('", pos)
            stack.pop()
        elif kind == 3:  # atom
            if m.end() - pos > max_atom:
                raise ParseError(f"atom longer than {max_atom} bytes", pos)
            if not stack:
                raise ParseError("atom outside parentheses", pos)
            stack[-1].append(m.group(3).decode("ascii"))
        else:
            raise ParseError(f"unexpected {_describe(buf[pos])}", pos)
    if stack:
        raise ParseError(
            f"message ends inside {len(stack)} open list(s) (truncated?; innermost '(' at {stack[-1].offset})", n)
    return top


def format_expr(head: str, *args: float | int | str) -> str:
    """One command expression, e.g. format_expr('rle3', 0.5) -> '(rle3 0.500000)'.

    Floats are written in fixed notation (never exponent form, never nan/inf) because the server's
    number reader is only known to accept plain decimals.
    """
    parts = [head]
    for a in args:
        if isinstance(a, bool):
            raise TypeError("bool is not a protocol value")
        if isinstance(a, int):
            parts.append(str(a))
        elif isinstance(a, float):
            if a != a or a in (float("inf"), float("-inf")):
                raise ValueError(f"{head}: non-finite value {a!r}")
            parts.append(f"{a:.6f}")
        else:
            s = str(a)
            if not s.isascii() or _ATOM.fullmatch(s.encode("ascii")) is None:
                raise ValueError(f"{head}: {s!r} is not a single protocol atom")
            parts.append(s)
    return "(" + " ".join(parts) + ")"


def encode_frame(payload: bytes | str) -> bytes:
    """Prefix a payload with its 4-byte big-endian length."""
    if isinstance(payload, str):
        payload = payload.encode("ascii")
    if len(payload) > MAX_MESSAGE_BYTES:
        raise ValueError(f"payload of {len(payload)} bytes exceeds the limit of {MAX_MESSAGE_BYTES}")
    return HEADER.pack(len(payload)) + payload


class FrameDecoder:
    """Incremental splitter of a byte stream into message payloads.

    feed() the bytes as they arrive, then iterate frames(). `offset` counts bytes consumed from the
    stream, so errors name a stream position. A length prefix above max_message raises FramingError
    (the stream cannot be trusted after that).
    """

    def __init__(self, max_message: int = MAX_MESSAGE_BYTES) -> None:
        if not 0 < max_message <= MAX_MESSAGE_BYTES:
            raise ValueError(f"max_message must be in 1..{MAX_MESSAGE_BYTES}")
        self.max_message = max_message
        self._buf = bytearray()
        self.offset = 0  # stream offset of _buf[0]

    def feed(self, data: bytes) -> None:
        self._buf += data

    @property
    def pending(self) -> int:
        """Bytes received that do not yet form a complete frame."""
        return len(self._buf)

    def describe_pending(self) -> str:
        """What a partial frame in the buffer looks like (for 'connection closed mid-message')."""
        if len(self._buf) < HEADER.size:
            return f"{len(self._buf)} of {HEADER.size} header bytes"
        (length,) = HEADER.unpack_from(self._buf)
        return f"{len(self._buf) - HEADER.size} of {length} payload bytes"

    def next_frame(self) -> bytes | None:
        """The next complete payload, or None when more bytes are needed."""
        if len(self._buf) < HEADER.size:
            return None
        (length,) = HEADER.unpack_from(self._buf)
        if length > self.max_message:
            raise FramingError(
                f"length prefix {length} exceeds the message limit of {self.max_message} bytes", self.offset)
        end = HEADER.size + length
        if len(self._buf) < end:
            return None
        payload = bytes(self._buf[HEADER.size:end])
        del self._buf[:end]
        self.offset += end
        return payload

    def frames(self) -> Iterator[bytes]:
        while (p := self.next_frame()) is not None:
            yield p
