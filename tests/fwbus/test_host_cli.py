"""The host command line's decimal-to-fixed conversion (host_cli_decimal, firmware/port/host/host_cli.c,
strtod and a rounding) against the integer parser it replaced, on a table of its outputs (edge
cases and refusals), and against an exact model of the same rule (fractions) on random inputs."""
from __future__ import annotations

import re
import subprocess
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal, localcontext
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fwbus.build_util import FW, ROOT, build_firmware

Q24_MAX, Q27_MAX = 64 << 24, 1 << 26  # HDG_GAIN_MAX_Q24, HDG_U_MAX_MAX_Q27 (firmware/core/hdg.h)
LIMIT = {24: Q24_MAX, 27: Q27_MAX}

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "host_cli.h"
/* argv: FRAC MAX STRING...: one line per STRING, the fixed-point value or -1 (refused) */
int main(int argc, char **argv)
{
    int i;
    unsigned frac = (unsigned)strtoul(argv[1], NULL, 10);
    int32_t max = (int32_t)strtol(argv[2], NULL, 10);
    for (i = 3; i < argc; i++) {
        int32_t v = -7;
        if (host_cli_decimal(argv[i], frac, max, &v) < 0)
            v = -1;
        printf("%ld\n", (long)v);
    }
    return 0;
}
"""

# (input, fraction bits, value) as decimal_to_fixed() of firmware/port/host/host_main.c at commit
# 2618105 (the hand-rolled integer parser) returned them, None = refused; its limits were 64 for
# Q7.24 (fraction bits 24) and 0.5 for Q4.27 (27).
OLD_PARSER = [
    ('0', 24, 0),
    ('0.0', 24, 0),
    ('00', 24, 0),
    ('.5', 24, 8388608),
    ('5.', 24, 83886080),
    ('0.5', 24, 8388608),
    ('2', 24, 33554432),
    ('64', 24, 1073741824),
    ('64.0', 24, 1073741824),
    ('64.00000000', 24, 1073741824),
    ('64.00000001', 24, 1073741824),
    ('63.99999999', 24, 1073741824),
    ('64.000000001', 24, 1073741824),
    ('64.0000000049', 24, 1073741824),
    ('6.4e1', 24, 1073741824),
    ('6.5e1', 24, None),
    ('1e-05', 24, 168),
    ('1E-05', 24, 168),
    ('1e+01', 24, 167772160),
    ('1e1', 24, 167772160),
    ('1e-0', 24, 16777216),
    ('0.000000001e9', 24, 16777216),
    ('1e0010', 24, None),
    ('1e-400', 24, 0),
    ('1e400', 24, None),
    ('0e400', 24, 0),
    ('0e-99999', 24, 0),
    ('0.0000000298023224', 24, 1),
    ('0.0000000298023223', 24, 0),
    ('0.0000000298023223876953125', 24, 0),
    ('0.00000002980232238769531250001', 24, 0),
    ('0.0000000596046448', 24, 1),
    ('0.000000029802322', 24, 0),
    ('1000000000000e-12', 24, 16777216),
    ('12345678901234e-13', 24, 20712612),
    ('00000000000000000000000001', 24, 16777216),
    ('0.00000000000000000000000000001', 24, 0),
    ('99999999999999999999', 24, None),
    ('0.1', 24, 1677722),
    ('0.25', 24, 4194304),
    ('0.3333333333', 24, 5592405),
    ('0.333333333333333333', 24, 5592405),
    ('1.9999999999', 24, 33554432),
    ('12.3456789', 24, 207126122),
    ('63.999999970197678', 24, 1073741823),
    ('63.99999997', 24, 1073741823),
    ('63.99999998', 24, 1073741824),
    ('', 24, None),
    ('.', 24, None),
    ('e1', 24, None),
    ('.e1', 24, None),
    ('1e', 24, None),
    ('1e+', 24, None),
    ('1e-', 24, None),
    ('1.2.3', 24, None),
    ('1e5e5', 24, None),
    ('1,5', 24, None),
    ('-1', 24, None),
    ('-0', 24, None),
    ('+1', 24, None),
    (' 1', 24, None),
    ('1 ', 24, None),
    ('inf', 24, None),
    ('nan', 24, None),
    ('0x10', 24, None),
    ('1..', 24, None),
    ('5e-1x', 24, None),
    ('\t1', 24, None),
    ('1\n', 24, None),
    ('0', 27, 0),
    ('0.0', 27, 0),
    ('00', 27, 0),
    ('.5', 27, 67108864),
    ('5.', 27, None),
    ('0.5', 27, 67108864),
    ('2', 27, None),
    ('64', 27, None),
    ('64.0', 27, None),
    ('64.00000000', 27, None),
    ('64.00000001', 27, None),
    ('63.99999999', 27, None),
    ('64.000000001', 27, None),
    ('64.0000000049', 27, None),
    ('6.4e1', 27, None),
    ('6.5e1', 27, None),
    ('1e-05', 27, 1342),
    ('1E-05', 27, 1342),
    ('1e+01', 27, None),
    ('1e1', 27, None),
    ('1e-0', 27, None),
    ('0.000000001e9', 27, None),
    ('1e0010', 27, None),
    ('1e-400', 27, 0),
    ('1e400', 27, None),
    ('0e400', 27, 0),
    ('0e-99999', 27, 0),
    ('0.0000000298023224', 27, 4),
    ('0.0000000298023223', 27, 4),
    ('0.0000000298023223876953125', 27, 4),
    ('0.00000002980232238769531250001', 27, 4),
    ('0.0000000596046448', 27, 8),
    ('0.000000029802322', 27, 4),
    ('1000000000000e-12', 27, None),
    ('12345678901234e-13', 27, None),
    ('00000000000000000000000001', 27, None),
    ('0.00000000000000000000000000001', 27, 0),
    ('99999999999999999999', 27, None),
    ('0.1', 27, 13421773),
    ('0.25', 27, 33554432),
    ('0.3333333333', 27, 44739243),
    ('0.333333333333333333', 27, 44739243),
    ('1.9999999999', 27, None),
    ('12.3456789', 27, None),
    ('63.999999970197678', 27, None),
    ('63.99999997', 27, None),
    ('63.99999998', 27, None),
    ('', 27, None),
    ('.', 27, None),
    ('e1', 27, None),
    ('.e1', 27, None),
    ('1e', 27, None),
    ('1e+', 27, None),
    ('1e-', 27, None),
    ('1.2.3', 27, None),
    ('1e5e5', 27, None),
    ('1,5', 27, None),
    ('-1', 27, None),
    ('-0', 27, None),
    ('+1', 27, None),
    (' 1', 27, None),
    ('1 ', 27, None),
    ('inf', 27, None),
    ('nan', 27, None),
    ('0x10', 27, None),
    ('1..', 27, None),
    ('5e-1x', 27, None),
    ('\t1', 27, None),
    ('1\n', 27, None),
    ('0.50', 27, 67108864),
    ('0.5000000001', 27, 67108864),
    ('0.5000000037', 27, 67108864),
    ('0.5000000037252903', 27, 67108864),
    ('0.5000000038', 27, None),
    ('0.50000001', 27, None),
    ('0.51', 27, None),
    ('0.0000000037252903', 27, 1),
    ('0.0000000037252902', 27, 0),
    ('0.00000000372529029846191406', 27, 0),
    ('0.000000007450580597', 27, 1),
    ('0.4999999999', 27, 67108864),
    ('0.25e1', 27, None),
    ('5e-1', 27, 67108864),
    ('5E-2', 27, 6710886),
    ('1e-9', 27, 0),
    ('-0.1', 27, None),
    ('1.0000000299', 24, 16777216),
    ('1.00000003', 24, 16777217),
    ('2.98023223876953125e-8', 24, 0),
    ('29.80232238769531250e-9', 24, 0),
    ('0.000000003725290299', 27, 1),
    ('0.0000000037252903', 27, 1),
]


@pytest.fixture(scope="module")
def driver(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The driver linked with the host program's own objects (all but host_main.o)."""
    build_firmware()
    obj = ROOT / "build" / "firmware" / "host"
    objs = sorted(p for p in (obj / "obj").rglob("*.o") if p.name != "host_main.o")
    d = tmp_path_factory.mktemp("cli")
    (d / "driver.c").write_text(DRIVER)
    exe = d / "driver"
    inc = [f"-I{FW / s}" for s in ("core", "proto", "port", "app", "canopen", "port/host")]
    r = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", *inc, str(d / "driver.c"),
                        *map(str, objs), str(obj / "libcpgcore.a"), "-o", str(exe)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return exe


def convert(exe: Path, frac: int, strings: list[str]) -> list[int | None]:
    r = subprocess.run([str(exe), str(frac), str(LIMIT[frac]), *strings], capture_output=True,
                       text=True, timeout=60, check=True)
    vals = [int(x) for x in r.stdout.split()]
    assert len(vals) == len(strings)
    return [None if v < 0 else v for v in vals]


def model(s: str, frac: int) -> int | None:
    """The rule both parsers implement, exactly: the syntax, digits past the tenth significant one
    count as 0, the value times 2^frac rounded half up, refused above the limit."""
    m = NUMBER.fullmatch(s)
    if m is None:
        return None
    mant, ex = m.group(1), m.group(2)
    int_len = mant.find(".") if "." in mant else len(mant)
    digits = mant.replace(".", "")
    kept, sig = "", 0
    for ch in digits:
        if sig >= 10:
            ch = "0"
        elif sig or ch != "0":
            sig += 1
        kept += ch
    x = int(kept) * Fraction(10) ** (int_len - len(digits) + int(ex or "0"))
    v = int(x * 2 ** frac + Fraction(1, 2))  # floor(x 2^frac + 1/2), x >= 0
    return v if v <= LIMIT[frac] else None


NUMBER = re.compile(r"([0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE]([+-]?[0-9]+))?")


def test_table_of_the_old_parser(driver: Path) -> None:
    for frac in (24, 27):
        rows = [(s, v) for s, f, v in OLD_PARSER if f == frac]
        got = convert(driver, frac, [s for s, _ in rows])
        wrong = [(s, v, g) for (s, v), g in zip(rows, got) if g != v]
        assert not wrong, f"Q{31 - frac}.{frac}: (input, old, new): {wrong}"


def test_the_model_is_the_old_parser() -> None:
    """The exact model against the table, so that the random test below holds the C to the old
    parser's rule and not to something else."""
    wrong = [(s, f, v, model(s, f)) for s, f, v in OLD_PARSER if model(s, f) != v]
    assert not wrong


def near_tie(frac: int) -> st.SearchStrategy[str]:
    """Decimals of 1 to 10 significant digits next to a rounding tie (k + 1/2) 2^-frac, below or
    above it, written plainly or with an exponent."""
    def make(k: int, digits: int, up: bool, sci: bool) -> str:
        with localcontext() as ctx:
            ctx.prec = 60
            t = Decimal(2 * k + 1) / Decimal(2 ** (frac + 1))  # exact
            q = t.quantize(Decimal(1).scaleb(t.adjusted() - digits + 1), rounding=ROUND_CEILING if up else ROUND_FLOOR)
            return format(q, "e" if sci else "f")
    return st.builds(make, st.integers(0, LIMIT[frac]), st.integers(1, 10), st.booleans(), st.booleans())


numbers = st.one_of(
    st.floats(0, 70, allow_nan=False).map(lambda v: f"{v:g}"),
    st.floats(0, 70, allow_nan=False).map(lambda v: f"{v:.17g}"),
    st.floats(0, 0.6, allow_nan=False).map(lambda v: f"{v:.12e}"),
    st.from_regex(r"\A[0-9]{0,14}(\.[0-9]{0,14})?([eE][+-]?[0-9]{1,3})?\Z"),
    st.text("0123456789.eE+- ", max_size=10),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(numbers, min_size=1, max_size=40), st.sampled_from([24, 27]))
def test_random_inputs_against_the_exact_rule(driver: Path, ss: list[str], frac: int) -> None:
    assert convert(driver, frac, ss) == [model(s, frac) for s in ss]


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_near_ties_against_the_exact_rule(driver: Path, data: st.DataObject) -> None:
    frac = data.draw(st.sampled_from([24, 27]))
    ss = data.draw(st.lists(near_tie(frac), min_size=1, max_size=40))
    assert convert(driver, frac, ss) == [model(s, frac) for s in ss]
