"""The fixed-point heading reflex (firmware/core/hdg.c) against the double-precision reference
model teachers.heading.HeadingReflex, tick by tick, and against closed forms.

Error bound (derived in firmware/core/hdg.h and asserted per tick here), for the model run with
the same quantised parameters (gain, gain_i in Q7.24 and u_max in Q4.27 are exact doubles):

    |u_fix - u_double| <= 2^-27                      two roundings of half a Q4.27 LSB
                        + 2^-29 (|gain psi| + S_k)   the 29-bit coefficient mantissas, relative
                        + k 2^-49                    the integrator's rounding in Q15.48
                        + 1e-12                      the double model's own rounding

with S_k = sum over the integrated ticks of |gain_i psi dt| (the integral term's path length).
The heading itself is exact in the firmware (an integer in 1e-9 rad). The clamps are
1-Lipschitz and identical on both sides, so they never increase the error.

With the line-holding term (gain_y > 0) psi is replaced by the heading error e = psi + gain_y lat
(lat = the heading's integral, exact in the firmware in 1e-15 rad s), which carries its own error
de <= 0.5e-9 + gain_y 2^19 1e-15 + 2^-29 |gain_y lat| rad; it adds gain de_k + sum_j gain_i de_j dt
to the bound. With gain_y = 0 the firmware's output is the same integer as before the term
existed (test_gain_y_zero_is_the_pi_bit_for_bit, against a transcription of the PI alone).
"""
from __future__ import annotations

import numpy as np
import pytest

from teachers.heading import HeadingParams, HeadingReflex

Q24 = float(1 << 24)
Q27 = float(1 << 27)
TICK_US = 20000
DT = TICK_US * 1e-6


def fixed_params(gain: float, gain_i: float, u_max: float) -> tuple[int, int, int]:
    return round(gain * Q24), round(gain_i * Q24), round(u_max * Q27)


def make(core, gain: float, gain_i: float, u_max: float, tick_us: int = TICK_US, gain_y: float = 0.0):
    """(hdg_t*, the model on the same quantised parameters)."""
    ffi, lib = core
    g, gi, um = fixed_params(gain, gain_i, u_max)
    gy = round(gain_y * Q24)
    cfg = ffi.new("hdg_config_t *", {"gain_q24": g, "gain_i_q24": gi, "u_max_q27": um, "tick_us": tick_us,
                                     "gain_y_q24": gy})
    h = ffi.new("hdg_t *")
    assert lib.hdg_init(h, cfg) == lib.HDG_OK
    model = HeadingReflex(HeadingParams(g / Q24, gi / Q24, um / Q27, gy / Q24), tick_us * 1e-6)
    return h, model


def status(core, h) -> dict[str, float]:
    ffi, lib = core
    st = ffi.new("hdg_status_t *")
    lib.hdg_get_status(h, st)
    return {"psi": st.psi_q27 / Q27, "ui": st.ui_q27 / Q27, "u": st.u_q27 / Q27, "ticks": st.ticks,
            "lat": st.lat_q24 / Q24, "e": st.e_q27 / Q27,
            "stale": st.stale, "sat_psi": st.sat_psi, "sat_lat": st.sat_lat, "sat_int": st.sat_int, "sat_u": st.sat_u}


def run_both(core, h, model, gyro_e3: np.ndarray, fresh: np.ndarray | None = None):
    """u of the firmware and of the model per tick, and the per-tick error bound."""
    ffi, lib = core
    n = len(gyro_e3)
    fresh = np.ones(n, dtype=bool) if fresh is None else fresh
    u_fix, u_dbl, bound = np.zeros(n), np.zeros(n), np.zeros(n)
    out = ffi.new("int32_t *")
    path = 0.0  # S_k
    p = model.p
    de = 0.0      # the heading error's own error (0 without the line-holding term)
    de_path = 0.0  # sum_j gain_i de_j dt
    for k in range(n):
        g = int(gyro_e3[k])
        assert lib.hdg_tick(h, g, int(fresh[k]), out) == lib.HDG_OK
        u_fix[k] = out[0] / Q27
        u_dbl[k] = model.tick(g * 1e-3, bool(fresh[k]))
        if fresh[k]:
            path += abs(p.gain_i * model.e * model.dt)
            if p.gain_y:
                de = 0.5e-9 + p.gain_y * 2.0**19 * 1e-15 + 2.0**-29 * abs(p.gain_y * model.lat) + 1e-12
                de_path += p.gain_i * de * model.dt
        bound[k] = (2.0**-27 + 2.0**-29 * (abs(p.gain * model.e) + path) + (k + 1) * 2.0**-49 + 1e-12
                    + p.gain * de + de_path)
    return u_fix, u_dbl, bound


def assert_matches(u_fix, u_dbl, bound, what: str) -> float:
    err = np.abs(u_fix - u_dbl)
    worst = int(np.argmax(err - bound))
    assert np.all(err <= bound), f"{what}: tick {worst}: |{u_fix[worst]} - {u_dbl[worst]}| > {bound[worst]}"
    print(f"{what}: max |u_fix - u_double| = {err.max():.3g} rad (bound there {bound[int(np.argmax(err))]:.3g})")
    return float(err.max())


def test_constant_yaw_rate_closed_form(core) -> None:
    """w = 0.05 rad/s: psi_k = w k dt, ipsi_k = sum_j psi_j dt = w dt^2 k (k+1) / 2 (the forward
    sum of w t: w t^2/2 plus half a step), until u reaches u_max; then u stays at u_max."""
    gain, gain_i, u_max, w_e3 = 0.5, 0.5, 0.1, 50
    h, model = make(core, gain, gain_i, u_max)
    n = 1500
    u_fix, u_dbl, bound = run_both(core, h, model, np.full(n, w_e3))
    assert_matches(u_fix, u_dbl, bound, "constant 0.05 rad/s")
    # closed form, tick by tick (a fresh instance, reading the state too)
    h, _ = make(core, gain, gain_i, u_max)
    ffi, lib = core
    out = ffi.new("int32_t *")
    w = w_e3 * 1e-3
    k_sat = None
    for k in range(1, n + 1):
        lib.hdg_tick(h, w_e3, 1, out)
        s = status(core, h)
        psi, ipsi = w * k * DT, w * DT * DT * k * (k + 1) / 2
        assert abs(s["psi"] - psi) <= 2.0**-26, k
        # the integral term is gain_i ipsi until the anti-windup bound u_max
        assert abs(s["ui"] - min(gain_i * ipsi, u_max)) <= 2.0**-26, k
        u = min(gain * psi + gain_i * ipsi, u_max)
        assert abs(out[0] / Q27 - u) <= 2.0**-25, (k, out[0] / Q27, u)
        if k_sat is None and gain * psi + gain_i * ipsi >= u_max:
            k_sat = k
    # the closed form saturates: 0.025 t + 0.0125 t (t + 0.02) = 0.1 -> t = 2.0 s (k = 100)
    assert k_sat == 100
    s = status(core, h)
    assert s["sat_u"] == n - k_sat + 1 and s["sat_psi"] == 0 and s["stale"] == 0
    # the sign: turned left (u > 0) -> the right toes turn out (rlj1 < 0), llj1 untouched
    r, l = ffi.new("int32_t *"), ffi.new("int32_t *")
    lib.hdg_offsets(out[0], r, l)
    assert r[0] == -out[0] < 0 and l[0] == 0
    lib.hdg_offsets(-out[0], r, l)
    assert r[0] == 0 and l[0] == -out[0] < 0


@pytest.mark.parametrize("params", [(0.5, 0.5, 0.1), (2.0, 0.05, 0.3), (64.0, 64.0, 0.5), (4.0, 8.0, 0.5), (0.01, 3.0, 0.05),
                                    (1e-6, 1e-6, 0.5)])
def test_random_gyro_trace_60s(core, params) -> None:
    """60 s of 20 ms ticks: a bias, a gait-frequency yaw oscillation and noise, within +-3 rad/s."""
    rng = np.random.default_rng(12345)
    n = 3000
    t = np.arange(n) * DT
    w = 0.03 + 1.2 * np.sin(2 * np.pi * 1.6 * t + 0.3) + 0.4 * np.sin(2 * np.pi * 0.07 * t) + rng.normal(0, 0.6, n)
    w = np.clip(w, -3.0, 3.0)
    gyro_e3 = np.array([round(x / 1e-3) for x in w])
    h, model = make(core, *params)
    u_fix, u_dbl, bound = run_both(core, h, model, gyro_e3)
    err = assert_matches(u_fix, u_dbl, bound, f"random trace {params}")
    assert err < 1e-6
    assert np.ptp(u_dbl) > 0  # the run did something


@pytest.mark.parametrize("params", [(0.5, 0.5, 0.1, 0.3), (1.0, 1.0, 0.1, 0.5), (64.0, 64.0, 0.5, 64.0),
                                    (2.0, 0.05, 0.3, 1e-6), (0.0, 3.0, 0.2, 2.0), (4.0, 0.0, 0.5, 8.0)])
def test_random_gyro_trace_60s_with_line_term(core, params) -> None:
    """The same 60 s trace with the line-holding term: the bound above, and the heading error the
    firmware reports is psi + gain_y lat of the model."""
    rng = np.random.default_rng(777)
    n = 3000
    t = np.arange(n) * DT
    w = 0.03 + 1.2 * np.sin(2 * np.pi * 1.6 * t + 0.3) + 0.4 * np.sin(2 * np.pi * 0.07 * t) + rng.normal(0, 0.6, n)
    gyro_e3 = np.array([round(x / 1e-3) for x in np.clip(w, -3.0, 3.0)])
    *gains, u_max, gain_y = params
    h, model = make(core, *gains, u_max, gain_y=gain_y)
    u_fix, u_dbl, bound = run_both(core, h, model, gyro_e3)
    err = assert_matches(u_fix, u_dbl, bound, f"random trace, line term {params}")
    assert err < 1e-5
    s = status(core, h)
    assert s["lat"] == pytest.approx(model.lat, abs=1e-6) and s["e"] == pytest.approx(model.e, abs=1e-6)
    assert np.ptp(u_dbl) > 0


def _pi_alone(gain_q24: int, gain_i_q24: int, u_max_q27: int, tick_us: int, gyro_e3, fresh) -> list[int]:
    """The PI reflex as hdg.c computed it before the line-holding term, transcribed in Python
    integers (the same coefficients, read from a gain_y = 0 instance): the reference for bit-exactness."""
    from fractions import Fraction

    def norm(n: int, d: int) -> tuple[int, int]:
        # m 2^-sh = n / d, m in [2^28, 2^29), rounded half up (hdg.c's norm_ratio)
        f = Fraction(n, d)
        sh = 0
        while f * 2**sh < 2**28:
            sh += 1
        while f * 2**sh >= 2**29:
            sh -= 1
        x = f * 2**sh
        m = int(x) + (1 if x - int(x) >= Fraction(1, 2) else 0)
        if m == 2**29:
            m, sh = m >> 1, sh - 1
        return m, sh

    def rsr(v: int, s: int) -> int:
        return (v + (1 << (s - 1))) >> s

    kp = norm(gain_q24, 125_000_000) if gain_q24 else (0, 0)
    ki = norm(gain_i_q24 * tick_us, 10**15) if gain_i_q24 else (0, 0)
    ki = (ki[0], ki[1] - 24)
    ui_max = u_max_q27 << 21
    psi = ui = 0
    out = []
    for g, f in zip(gyro_e3, fresh):
        if f:
            psi = max(min(psi + int(g) * tick_us, 8 * 10**9), -8 * 10**9)
            if ki[0]:
                ui = max(min(ui + rsr(psi * ki[0], ki[1]), ui_max), -ui_max)
        u = rsr(ui, 21) + (rsr(psi * kp[0], kp[1]) if kp[0] else 0)
        out.append(max(min(u, u_max_q27), -u_max_q27))
    return out


@pytest.mark.parametrize("params", [(0.5, 0.5, 0.1), (1.0, 1.0, 0.1), (64.0, 64.0, 0.5), (0.01, 3.0, 0.05)])
def test_gain_y_zero_is_the_pi_bit_for_bit(core, params) -> None:
    """gain_y = 0 (the 3-field option, every configuration before the term): the output integers
    are those of the PI alone, tick by tick, with stale samples, clamps and all."""
    ffi, lib = core
    rng = np.random.default_rng(5)
    n = 3000
    gyro = rng.integers(-3000, 3001, n) + 40
    fresh = rng.random(n) > 0.1
    h, _ = make(core, *params)
    out = ffi.new("int32_t *")
    got = []
    for g, f in zip(gyro, fresh):
        lib.hdg_tick(h, int(g), int(f), out)
        got.append(out[0])
    assert got == _pi_alone(*fixed_params(*params), TICK_US, gyro, fresh)
    assert h.ky_m == 0


def test_line_term_holds_the_line_where_the_pi_holds_an_offset(core) -> None:
    """A walk that turns left by itself unless a foot turns out: the plant dpsi/dt = b - K u
    (b = 0.05 rad/s bias, K = 1 rad/s per rad of toe-out), 60 s closed loop through the firmware.
    The PI alone ends with the heading at 0 but lat = b / (K gain_i) (0.05 rad s = 5 cm at 1 m/s
    for gain_i 1 - here gain_i 0.5: 0.1 rad s); with gain_y the integral of the heading returns to 0
    (the line), the plain closed-form consequence of the law."""
    ffi, lib = core
    b, K = 0.05, 1.0
    res = {}
    for gy in (0.0, 0.3):
        h, _ = make(core, 1.0, 0.5, 0.3, gain_y=gy)
        out = ffi.new("int32_t *")
        u = 0.0
        for _ in range(3000):
            lib.hdg_tick(h, round((b - K * u) / 1e-3), 1, out)   # the yaw rate the toe-out leaves
            u = out[0] / Q27
        res[gy] = status(core, h)
    assert abs(res[0.0]["psi"]) < 1e-3 and res[0.0]["lat"] == pytest.approx(b / (K * 0.5), rel=0.02)
    assert abs(res[0.3]["psi"]) < 1e-3 and abs(res[0.3]["lat"]) < 2e-3
    assert res[0.3]["ui"] == pytest.approx(b / K, rel=0.02) == res[0.0]["ui"]  # the same steady toe-out


def test_lat_clamp(core) -> None:
    """3 rad/s: psi reaches its clamp at 8 rad and lat its clamp at 8 rad s (exactly) and stays."""
    ffi, lib = core
    h, model = make(core, 0.1, 0.1, 0.5, gain_y=0.5)
    u_fix, u_dbl, bound = run_both(core, h, model, np.full(400, 3000))
    assert_matches(u_fix, u_dbl, bound, "lat clamp")
    s = status(core, h)
    assert s["lat"] == pytest.approx(8.0, abs=1e-6) and s["sat_lat"] > 0 and model.lat == 8.0
    assert s["e"] == pytest.approx(8.0, abs=1e-6)   # psi + gain_y lat clamped at 8 rad


def test_heading_clamp_and_anti_windup(core) -> None:
    """3 rad/s for 4 s drives psi to its +8 rad clamp (at 2.67 s) and the integral to u_max; the
    reversal at 4 s then acts at once: psi falls from exactly 8 rad, the integral from exactly
    u_max (no wound-up excess to unwind), and the model agrees throughout."""
    ffi, lib = core
    gain, gain_i, u_max = 0.01, 0.2, 0.2
    h, model = make(core, gain, gain_i, u_max)
    gyro = np.r_[np.full(200, 3000), np.full(200, -3000)]
    u_fix, u_dbl, bound = run_both(core, h, model, gyro)
    assert_matches(u_fix, u_dbl, bound, "clamps")
    s = status(core, h)
    assert s["sat_psi"] == 200 - 133 and s["sat_int"] > 0
    # replay and look at the state around the reversal
    h, _ = make(core, gain, gain_i, u_max)
    out = ffi.new("int32_t *")
    for _ in range(200):
        lib.hdg_tick(h, 3000, 1, out)
    s = status(core, h)
    assert s["psi"] == pytest.approx(8.0, abs=2**-26) and abs(s["ui"] - u_max) <= 2.0**-27
    # psi falls at once; the integral of a still positive heading stays at u_max (no excess)
    for _ in range(133):
        lib.hdg_tick(h, -3000, 1, out)
    s = status(core, h)
    assert s["psi"] == pytest.approx(8.0 - 133 * 0.06, abs=2**-26) and abs(s["ui"] - u_max) <= 2.0**-27
    # the first tick with psi < 0 already takes the integral off its bound
    lib.hdg_tick(h, -3000, 1, out)
    s = status(core, h)
    assert s["psi"] == pytest.approx(-0.04, abs=2**-26)
    assert abs(s["ui"] - (u_max - gain_i * 0.04 * DT)) <= 2.0**-26
    # and the negative clamps
    for _ in range(600):
        lib.hdg_tick(h, -3000, 1, out)
    s = status(core, h)
    assert s["psi"] == pytest.approx(-8.0, abs=2**-26) and abs(s["ui"] + u_max) <= 2.0**-27
    assert out[0] / Q27 == pytest.approx(-u_max, abs=2**-27)


def test_stale_samples_are_not_integrated(core) -> None:
    ffi, lib = core
    rng = np.random.default_rng(7)
    n = 1500
    gyro = rng.integers(-3000, 3001, n)
    fresh = rng.random(n) > 0.2
    h, model = make(core, 0.8, 0.4, 0.3)
    u_fix, u_dbl, bound = run_both(core, h, model, gyro, fresh)
    assert_matches(u_fix, u_dbl, bound, "20 % stale")
    # a stale tick holds the output exactly, whatever its (old) sample says
    for k in range(1, n):
        if not fresh[k]:
            assert u_fix[k] == u_fix[k - 1], k
    assert status(core, h)["stale"] == int((~fresh).sum())
    # the value carried by stale ticks does not matter
    h2, _ = make(core, 0.8, 0.4, 0.3)
    garbage = np.where(fresh, gyro, 32767)
    out = ffi.new("int32_t *")
    for k in range(n):
        lib.hdg_tick(h2, int(garbage[k]), int(fresh[k]), out)
        assert out[0] / Q27 == u_fix[k]


@pytest.mark.parametrize("params", [(0.0, 0.0, 0.5), (0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (64.0, 0.0, 0.0)])
def test_off_gives_zero(core, params) -> None:
    ffi, lib = core
    h, model = make(core, *params)
    out = ffi.new("int32_t *")
    cfg = ffi.new("hdg_config_t *", dict(zip(("gain_q24", "gain_i_q24", "u_max_q27"), fixed_params(*params)),
                                          tick_us=TICK_US))
    assert lib.hdg_active(cfg) == 0
    for k in range(500):
        lib.hdg_tick(h, 32767 if k % 2 else -32767, 1, out)
        assert out[0] == 0 and model.tick(32.767 if k % 2 else -32.767) == 0.0


def test_each_term_alone(core) -> None:
    """gain only: u = gain psi exactly; gain_i only: u = gain_i ipsi."""
    ffi, lib = core
    out = ffi.new("int32_t *")
    h, _ = make(core, 0.25, 0.0, 0.5)
    for k in range(1, 101):
        lib.hdg_tick(h, 100, 1, out)
        assert abs(out[0] / Q27 - 0.25 * 0.1 * k * DT) <= 2.0**-27
    h, _ = make(core, 0.0, 0.25, 0.5)
    for k in range(1, 101):
        lib.hdg_tick(h, 100, 1, out)
        assert abs(out[0] / Q27 - 0.25 * 0.1 * DT * DT * k * (k + 1) / 2) <= 2.0**-27


def test_other_ticks(core) -> None:
    """dt enters exactly: 1 ms and 100 ms ticks against the model."""
    rng = np.random.default_rng(3)
    for tick_us in (1000, 7000, 100000):
        h, model = make(core, 0.7, 0.9, 0.4, tick_us)
        gyro = rng.integers(-2000, 2001, 1000)
        assert_matches(*run_both(core, h, model, gyro), f"tick {tick_us} us")


def test_init_validates(core) -> None:
    ffi, lib = core
    h = ffi.new("hdg_t *")

    def rc(g: int, gi: int, um: int, tick: int = TICK_US, gy: int = 0) -> int:
        cfg = ffi.new("hdg_config_t *", {"gain_q24": g, "gain_i_q24": gi, "u_max_q27": um, "tick_us": tick,
                                         "gain_y_q24": gy})
        return lib.hdg_init(h, cfg)

    assert rc(64 << 24, 64 << 24, 1 << 26, gy=64 << 24) == lib.HDG_OK  # the limits themselves
    assert rc(0, 0, 0) == lib.HDG_OK
    for bad in [((64 << 24) + 1, 0, 0), (0, (64 << 24) + 1, 0), (-1, 0, 0), (0, -1, 0), (0, 0, -1),
                (0, 0, (1 << 26) + 1)]:
        assert rc(*bad) == lib.HDG_E_PARAM, bad
    assert rc(0, 0, 0, gy=-1) == lib.HDG_E_PARAM and rc(0, 0, 0, gy=(64 << 24) + 1) == lib.HDG_E_PARAM
    assert rc(0, 0, 0, 999) == lib.HDG_E_TIMING and rc(0, 0, 0, 100001) == lib.HDG_E_TIMING
    assert lib.hdg_init(ffi.NULL, ffi.new("hdg_config_t *")) == lib.HDG_E_NULL
    assert lib.hdg_tick(h, 0, 1, ffi.NULL) == lib.HDG_E_NULL


def test_reset(core) -> None:
    ffi, lib = core
    h, model = make(core, 0.5, 0.5, 0.1)
    out = ffi.new("int32_t *")
    for _ in range(50):
        lib.hdg_tick(h, 1000, 1, out)
    assert out[0] != 0
    lib.hdg_reset(h)
    s = status(core, h)
    assert s["psi"] == 0 and s["ui"] == 0 and s["u"] == 0 and s["ticks"] == 0 and s["lat"] == 0 and s["e"] == 0
    lib.hdg_tick(h, 1000, 1, out)
    assert abs(out[0] / Q27 - model.tick(1.0)) <= 2.0**-26  # the same as a new instance's first tick


def test_coefficients_are_the_exact_ratios_rounded(core) -> None:
    """hdg_init's bit-serial division against exact rationals: kp = gain_q24 / 1.25e8 and
    ki = gain_i_q24 tick_us 2^24 / 1e15 as m 2^-sh with m in [2^28, 2^29), within half an LSB of m
    (relative 2^-29), shifts inside 1..62, over the corners and random configurations."""
    from fractions import Fraction

    ffi, lib = core
    h = ffi.new("hdg_t *")
    rng = np.random.default_rng(11)
    cases = [(1, 1, 1000), (64 << 24, 64 << 24, 100000), (1, 1, 100000), (64 << 24, 64 << 24, 1000)]
    cases += [(int(rng.integers(1, (64 << 24) + 1)), int(rng.integers(1, (64 << 24) + 1)),
               int(rng.integers(1000, 100001))) for _ in range(2000)]
    for n, (g, gi, tick) in enumerate(cases):
        gy = (1, 64 << 24, 1, 64 << 24)[n] if n < 4 else gi   # gain_y: the corners, then random
        cfg = ffi.new("hdg_config_t *", {"gain_q24": g, "gain_i_q24": gi, "u_max_q27": 1 << 26, "tick_us": tick,
                                         "gain_y_q24": gy})
        assert lib.hdg_init(h, cfg) == lib.HDG_OK
        for m, sh, exact in ((h.kp_m, h.kp_sh, Fraction(g, 125_000_000)),
                             (h.ki_m, h.ki_sh, Fraction(gi * tick * 2**24, 10**15)),
                             (h.ky_m, h.ky_sh, Fraction(gy, 16_000_000))):
            assert 2**28 <= m < 2**29 and 1 <= sh <= 62, (g, gi, tick, m, sh)
            assert abs(Fraction(m, 2**sh) - exact) <= Fraction(1, 2 ** (sh + 1)), (g, gi, tick)
