"""Q4.27 arithmetic (firmware/core/fix.c) against exact integer expectations computed here in
Python's unbounded integers, plus hypothesis properties for rounding, saturation and the
overflow counter."""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

I32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
I16 = st.integers(min_value=-(2**15), max_value=2**15 - 1)
ONE = 1 << 27
FIX = settings(max_examples=400, deadline=None)  # per test: never touch the session's profile


def sat32(v: int) -> tuple[int, int]:
    """(saturated value, 1 if it saturated)"""
    if v > 2**31 - 1:
        return 2**31 - 1, 1
    if v < -(2**31):
        return -(2**31), 1
    return v, 0


def rshift_round(v: int, s: int) -> int:
    """round to nearest, ties toward +infinity (the documented rule); Python's >> floors."""
    return (v + (1 << (s - 1))) >> s


def ctx(core):
    ffi, lib = core
    c = ffi.new("fix_ctx_t *")
    lib.fix_ctx_init(c)
    return c


def test_format_constants(core):
    _, lib = core
    assert lib.FIX_FRAC == 27 and lib.FIX_ONE == 1 << 27 and lib.FIX_HALF == 1 << 26


def test_mul_exact_cases(core):
    _, lib = core
    c = ctx(core)
    assert lib.fix_mul(c, ONE, ONE) == ONE
    assert lib.fix_mul(c, 3 * ONE, -(ONE // 2)) == -3 * ONE // 2
    # ties: 1 * 0.5 LSB = 0.5 LSB -> rounds up to 1; -0.5 LSB -> rounds up to 0
    assert lib.fix_mul(c, 1, ONE // 2) == 1
    assert lib.fix_mul(c, -1, ONE // 2) == 0
    assert lib.fix_mul(c, 3, ONE // 2) == 2
    assert lib.fix_mul(c, -3, ONE // 2) == -1
    assert c.overflow == 0
    assert lib.fix_mul(c, 8 * ONE, 2 * ONE) == 2**31 - 1  # 16 does not fit
    assert lib.fix_mul(c, -8 * ONE, 2 * ONE) == -(2**31)   # -16 does fit exactly
    assert c.overflow == 1


@FIX
@given(I32, I32)
def test_mul_matches_exact_rounding_and_counts_saturation(core, a, b):
    _, lib = core
    c = ctx(core)
    want, ovf = sat32(rshift_round(a * b, 27))
    assert lib.fix_mul(c, a, b) == want
    assert c.overflow == ovf


@FIX
@given(I32, I32, I32)
def test_mac(core, acc, a, b):
    _, lib = core
    c = ctx(core)
    want, ovf = sat32(acc + rshift_round(a * b, 27))
    assert lib.fix_mac(c, acc, a, b) == want and c.overflow == ovf


@FIX
@given(I32, I32)
def test_add_sub_saturate(core, a, b):
    _, lib = core
    c = ctx(core)
    s, o1 = sat32(a + b)
    d, o2 = sat32(a - b)
    assert lib.fix_add(c, a, b) == s
    assert lib.fix_sub(c, a, b) == d
    assert c.overflow == o1 + o2


@FIX
@given(I32, st.integers(min_value=0, max_value=31))
def test_shr_rounds_to_nearest(core, x, s):
    _, lib = core
    want = x if s == 0 else rshift_round(x, s)
    assert lib.fix_shr(x, s) == want
    # never further than half an output LSB from the exact quotient
    assert abs(Fraction(x, 2**s) - lib.fix_shr(x, s)) <= Fraction(1, 2)


def test_abs_and_clamp(core):
    _, lib = core
    c = ctx(core)
    assert lib.fix_abs(c, -5) == 5 and lib.fix_abs(c, 7) == 7 and c.overflow == 0
    assert lib.fix_abs(c, -(2**31)) == 2**31 - 1 and c.overflow == 1
    assert lib.fix_clamp(10, -3, 4) == 4 and lib.fix_clamp(-10, -3, 4) == -3 and lib.fix_clamp(1, -3, 4) == 1


def test_overflow_counter_saturates_and_is_per_context(core):
    _, lib = core
    a, b = ctx(core), ctx(core)
    a.overflow = 2**32 - 1
    lib.fix_mul(a, 2**31 - 1, 2**31 - 1)
    assert a.overflow == 2**32 - 1  # sticks at UINT32_MAX, never wraps to 0
    lib.fix_add(b, 2**31 - 1, 1)
    assert b.overflow == 1


def test_clz32(core):
    _, lib = core
    assert lib.fix_clz32(0) == 32
    for k in range(32):
        assert lib.fix_clz32(1 << k) == 31 - k
        assert lib.fix_clz32((1 << k) | ((1 << k) - 1)) == 31 - k


@FIX
@given(st.integers(min_value=ONE // 16 + 1, max_value=2**31 - 1))
def test_recip_newton(core, x):
    _, lib = core
    c = ctx(core)
    exact = Fraction(2**54, x)  # 1/x in Q27 units
    got = lib.fix_recip(c, x)
    assert c.overflow == 0
    assert abs(got - exact) <= max(Fraction(2), exact * Fraction(1, 2**24))


def test_recip_out_of_range_saturates(core):
    _, lib = core
    c = ctx(core)
    assert lib.fix_recip(c, ONE // 32) == 2**31 - 1  # 1/(1/32) = 32 does not fit
    assert lib.fix_recip(c, 0) == 2**31 - 1
    assert c.overflow == 2
    assert lib.fix_recip(c, -ONE) == -ONE


@FIX
@given(I32, I32.filter(lambda d: d != 0))
def test_div(core, n, d):
    _, lib = core
    c = ctx(core)
    exact = Fraction(n * 2**27, d)
    got = lib.fix_div(c, n, d)
    if -(2**31) <= exact <= 2**31 - 1:
        assert abs(got - exact) <= max(Fraction(2), abs(exact) * Fraction(1, 2**24))
    else:
        assert got == (2**31 - 1 if exact > 0 else -(2**31)) and c.overflow == 1


@FIX
@given(st.integers(min_value=-(2**62), max_value=2**62), st.integers(min_value=1, max_value=2**32 - 1))
def test_div_s64_u32(core, num, den):
    _, lib = core
    c = ctx(core)
    exact = Fraction(num, den)
    got = lib.fix_div_s64_u32(c, num, den)
    if abs(exact) < 2**31 - 2:
        assert abs(got - exact) <= max(Fraction(1), abs(exact) * Fraction(1, 2**28))
    else:
        assert abs(got) >= 2**31 - 4


@FIX
@given(I32, I32)
def test_unit_ratio(core, d, y):
    _, lib = core
    c = ctx(core)
    got = lib.fix_unit_ratio(c, d, y) / ONE
    want = 0.0 if d == 0 and y == 0 else d / math.hypot(d, y)
    assert abs(got - want) <= 1.5 / ONE  # 1.5 LSB: Newton residual 3e-9 plus output rounding
    assert c.overflow == 0


def test_unit_ratio_over_its_kernels_domain(core):
    """The inverse square root inside fix_unit_ratio sees r = D^2 + Y^2 in [0.25, 2) (the larger of
    |D|, |Y| scaled to [0.5, 1)): swept here by the angle, at the ends and middle of that scale."""
    _, lib = core
    c = ctx(core)
    worst = 0.0
    for m in (ONE // 2, 3 * ONE // 4, ONE - 1, 5, 12345):
        for t in np.linspace(0.0, 1.0, 401):  # tan of the angle, 0..45 degrees
            d, y = m, int(round(m * t))
            got = lib.fix_unit_ratio(c, d, y) / ONE
            worst = max(worst, abs(got - d / math.hypot(d, y)))
    assert worst <= 1.5 / ONE
    assert c.overflow == 0


def test_cos_sin_small(core):
    ffi, lib = core
    c = ctx(core)
    cc, ss = ffi.new("int32_t *"), ffi.new("int32_t *")
    for a in np.linspace(-1.0, 1.0, 801):
        q = int(round(a * ONE))
        lib.fix_cos_sin_small(c, q, cc, ss)
        assert abs(cc[0] / ONE - math.cos(q / ONE)) < 3e-8
        assert abs(ss[0] / ONE - math.sin(q / ONE)) < 3e-8
    assert c.overflow == 0


def test_bus_position_exhaustive(core):
    _, lib = core
    c = ctx(core)
    for raw in range(-(2**15), 2**15):
        # exact quotient raw * 2^27 / 10^4 rounded to nearest (never a tie: the denominator
        # after reduction is 625)
        assert lib.fix_from_pos_bus(c, raw) == round(Fraction(raw * 2**27, 10**4))
    assert c.overflow == 0


def test_bus_velocity_effort_exhaustive(core):
    _, lib = core
    c = ctx(core)
    n_sat = 0
    for raw in range(-(2**15), 2**15):
        exact = round(Fraction(raw * 2**27, 10**3))
        want, o = sat32(exact)
        n_sat += o
        assert lib.fix_from_vel_bus(c, raw) == want
        assert lib.fix_from_eff_bus(c, raw) == want
    assert c.overflow == 2 * n_sat and n_sat > 0  # |v| >= 16 rad/s does not fit Q4.27


@FIX
@given(I32)
def test_to_bus(core, x):
    _, lib = core
    c = ctx(core)

    def want(scale: int) -> tuple[int, int]:
        v = rshift_round(x * scale, 27)
        return (max(-(2**15), min(2**15 - 1, v)), int(not -(2**15) <= v <= 2**15 - 1))

    p, op = want(10**4)
    v, ov = want(10**3)
    assert lib.fix_to_pos_bus(c, x) == p
    assert lib.fix_to_vel_bus(c, x) == v
    assert lib.fix_to_eff_bus(c, x) == v
    assert c.overflow == op + 2 * ov


@FIX
@given(I16)
def test_bus_round_trip(core, raw):
    _, lib = core
    c = ctx(core)
    assert lib.fix_to_pos_bus(c, lib.fix_from_pos_bus(c, raw)) == raw
    if abs(raw) < 16000:
        assert lib.fix_to_vel_bus(c, lib.fix_from_vel_bus(c, raw)) == raw
