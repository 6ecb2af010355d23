"""The exit statuses of `hil run`, `hil demo` and `hil acceptance`: one rule for all three
(hil/README.md, "Exit status").

- 0 done;
- 1 a run that started failed: the controller lost, the simulation failed, a walk that fell or
  missed its goal (the commands report it as a result, not an exception);
- 2 it could not start as asked: bad options or input (a teacher file, `FILE:LINE: what`), no
  firmware, no bus, no server: every exception that escapes a command is one of these;
- 128 + N interrupted by signal N (hil/signals.py).
"""
from __future__ import annotations

import sys

OK, FAILED, USAGE = 0, 1, 2


def setup_errors() -> tuple[type[BaseException], ...]:
    """What a command turns into one line and USAGE (imported late: can is heavy)."""
    import can
    return (ValueError, OSError, RuntimeError, can.CanError)


def refuse(prog: str, e: BaseException) -> int:
    """Print the exception's first line as `PROG: error: ...` on stderr; USAGE."""
    print(f"{prog}: error: {str(e).splitlines()[0] if str(e) else type(e).__name__}", file=sys.stderr)
    return USAGE
