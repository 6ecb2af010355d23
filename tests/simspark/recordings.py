"""The messages recorded from a live rcssserver3d 0.7.3 (tests/simspark/recordings/*.txt,
provenance in recordings/PROVENANCE.md).

Each file is a transcript; every line that starts with "(time" is one complete server message
payload. Names: "<file stem>:<label>" with label scene / init / standing (the order in the files).
"""
from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
RECORDINGS = Path(__file__).resolve().parent / "recordings"
FILES = ("messages_realtime.txt", "messages_type4.txt")
LABELS = ("scene", "init", "standing")


def recorded_messages() -> dict[str, bytes]:
    """All recorded perception payloads by name; ValueError if a file lacks one of them."""
    out: dict[str, bytes] = {}
    for fname in FILES:
        lines = [ln.rstrip("\n") for ln in (RECORDINGS / fname).read_text(encoding="ascii").splitlines()]
        msgs = [ln for ln in lines if ln.startswith("(time")]
        if len(msgs) != len(LABELS):
            raise ValueError(f"{fname}: expected {len(LABELS)} messages, found {len(msgs)}")
        stem = fname.removeprefix("messages_").removesuffix(".txt")
        for label, m in zip(LABELS, msgs):
            out[f"{stem}:{label}"] = m.encode("ascii")
    return out


def sync_transcript() -> str:
    return (RECORDINGS / "messages_sync.txt").read_text(encoding="ascii")


def he1_trace(fname: str = "messages_realtime.txt") -> list[tuple[float, float]]:
    """The recorded (sim time, hj1 deg) pairs while (he1 1.0) was commanded for 30 cycles."""
    text = (RECORDINGS / fname).read_text(encoding="ascii")
    line = next(ln for ln in text.splitlines() if ln.startswith("[(") and "5." in ln)
    pairs = []
    for chunk in line.strip("[]").split("), ("):
        t, q = chunk.strip("()").split(", ")
        pairs.append((float(t), float(q)))
    return pairs
