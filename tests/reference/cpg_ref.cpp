// cpg_ref.cpp - double-precision reference model of the cpgwalk CPG (firmware/core), the oracle
// the fixed-point core is tested against. Same equations, same discrete steps, same state
// machine and decisions as firmware/core/cpg.c, written independently in double with Eigen:
// the generator state is an Eigen::Vector4d, the readout weights a matrix W (joints x basis) and
// the readout one product W * b. Where the core avoids division, sqrt and trig (Newton
// reciprocals, Taylor rotors), this model simply divides, takes std::sqrt and std::polar.
//
// C API (extern "C", used through cffi by tests/reference/ref_model.py, and by
// tests/reference/ref_driver.cpp for the benchmark):
//   cpgref_t *cpgref_create(const cpg_config_t *cfg)   config in the core's own Q formats
//   cpgref_learn / cpgref_free_run / cpgref_tick / cpgref_run / cpgref_import / cpgref_status
#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdint>
#include <vector>

#include "cpg.h"
#include "cpg_ref.h"

namespace {

constexpr double kQ27 = 134217728.0;
constexpr double kPi = 3.14159265358979323846;
constexpr double kHMin = 1024.0 / kQ27, kHMax = 0.5;
constexpr unsigned kEmaShift = 8, kBlendShift = 6, kProbeSkip = 3, kProbeCycles = 2, kTrimMinTicks = 256, kTrimRounds = 1;
constexpr double kFLimit = 4.0;
constexpr double kSeedConst = 8.92112; // 2 pi / 0.70431
// per-joint schedule (cpg.c PJ_*)
constexpr unsigned kPjFar = 3, kPjBoostShift = 2, kPjFreeSkip = 2, kPjFreeCycles = 2, kPjTrimRounds = 2;

double q27(int32_t v) { return static_cast<double>(v) / kQ27; }
double pos(double x) { return x > 0.0 ? x : 0.0; }

struct Osc {
    Eigen::Vector4d x{0.125, 0.0, 0.0, 0.0}; // ue, uf, ve, vf
    double h = 0.0;
    double y() const { return pos(x[0]) - pos(x[1]); }
};

struct Cross {
    double y_prev = 0.0, frac = 1.0, h_sum = 0.0, period = 0.0, h_mean = 0.0;
    uint32_t steps = 0, crossings = 0;
    void init(double y) { *this = Cross(); y_prev = y; }
    bool update(double y, double h)
    {
        bool hit = false;
        steps++;
        h_sum += h;
        if (y_prev < 0.0 && y >= 0.0) {
            const double f = -y_prev / (y - y_prev);
            if (crossings > 0) {
                period = steps + f - frac;
                h_mean = h_sum / steps;
            }
            crossings++;
            frac = f;
            steps = 0;
            h_sum = 0.0;
            hit = true;
        }
        y_prev = y;
        return hit;
    }
};

struct Coef { double beta, w, u0; };

double osc_step(Osc &o, const Coef &k, double kf, bool adapt)
{
    const double pe = pos(o.x[0]), pf = pos(o.x[1]);
    const double h = o.h;
    Eigen::Vector4d rate(k.u0 - o.x[0] - k.beta * o.x[2] - k.w * pf + kf / 2.0,
                         k.u0 - o.x[1] - k.beta * o.x[3] - k.w * pe - kf / 2.0,
                         (pe - o.x[2]) / 2.0,   // tau2 = 2 tau1
                         (pf - o.x[3]) / 2.0);
    if (adapt && kf != 0.0) {
        const double d = o.x[2] - o.x[3], y = pe - pf;
        const double r = std::sqrt(d * d + y * y);
        const double s = r > 0.0 ? d / r : 0.0;
        o.h = std::clamp(h - h * h * kf * s, kHMin, kHMax); // tau1' = K F s via h = dt / tau1
    }
    o.x += h * rate;
    return o.y();
}

} // namespace

struct cpgref {
    cpg_config_t cfg{};
    Coef coef{};
    unsigned n = 1, nh = 0, S = 1, nw = 1;
    double step_s = 0.0, h0 = 0.0, mu_n = 0.0;
    int mode = CPG_MODE_IDLE, stage = CPG_STAGE_NONE;
    bool teacher_needed = true, have_params = false, have_sample = false;
    std::vector<Osc> osc;
    std::vector<Cross> cross;
    std::vector<double> k, h_mean_prev, f_prev, f_cur, mean, mad, eabs, out_hold;
    std::vector<unsigned> still, jstage;
    // per-joint snap and trim
    std::vector<double> pj_per_sum, pj_h_sum, pj_per_e;
    std::vector<unsigned> pj_n, pj_tn, pj_tsum, pj_round, pj_tarm;
    Osc probe;
    Cross probe_cross;
    std::complex<double> z{1.0, 0.0}, rot_tick{1.0, 0.0};
    double dphi = 0.0, rot_period = 0.0;
    Eigen::MatrixXd W;      // n x nw readout weights: offset, (cos, sin) per harmonic
    Eigen::VectorXd basis;  // 1, Re z, Im z, Re z^2, ...
    double f_gain = 1.0, err = 1.0, win_err0 = 1.0, blend = 0.0, since = 0.0;
    unsigned win_cycles = 0, win_stat = 0;
    bool err_flat = false;
    double h_avg = 0.0, h_avg_prev = 0.0;
    uint32_t n_samples = 0;
    double tper[2] = {0.0, 0.0}, tcross_frac = 0.0;
    uint32_t tcross_ticks = 0;
    bool tarmed = false, tseeded = false;
    unsigned tcrossings = 0;
    unsigned ok_cycles = 0, stage_cycles = 0, snap_round = 0, halvings_done = 0;
    double meas_gen = 0.0, meas_probe = 0.0;
    unsigned meas_gen_n = 0, meas_probe_n = 0;
    unsigned trim_round = 0, trim_half = 0, trim_cycle = 0, trim_span = 0;
    bool trimmed = false;
    uint32_t trim_ticks = 0, settle_ticks = 0;
    double trim_num = 0.0, trim_den = 0.0, trim_lag_a = 0.0;
    uint32_t ticks = 0, cycles = 0, missed = 0;

    void reset_learning()
    {
        const unsigned N = n;
        osc.assign(N, Osc());
        cross.assign(N, Cross());
        for (unsigned j = 0; j < N; j++) {
            osc[j].h = std::clamp(h0, kHMin, kHMax);
            cross[j].init(osc[j].y());
        }
        k.assign(N, q27(cfg.k0_q27));
        h_mean_prev.assign(N, 0.0);
        still.assign(N, 0);
        jstage.assign(N, CPG_STAGE_ADAPT);
        pj_per_sum.assign(N, 0.0);
        pj_h_sum.assign(N, 0.0);
        pj_per_e.assign(N, 0.0);
        pj_n.assign(N, 0);
        pj_tn.assign(N, 0);
        pj_tsum.assign(N, 0);
        pj_round.assign(N, 0);
        pj_tarm.assign(N, 0);
        f_prev.assign(N, 0.0);
        f_cur.assign(N, 0.0);
        mean.assign(N, 0.0);
        mad.assign(N, 0.0);
        eabs.assign(N, 0.0);
        W = Eigen::MatrixXd::Zero(N, nw);
        basis = Eigen::VectorXd::Zero(nw);
        z = {1.0, 0.0};
        rot_tick = {1.0, 0.0};
        dphi = rot_period = 0.0;
        probe = osc[0];
        probe_cross.init(0.0);
        f_gain = 1.0;
        n_samples = 0;
        tper[0] = tper[1] = 0.0;
        tcross_frac = 0.0;
        tcross_ticks = 0;
        tarmed = tseeded = false;
        tcrossings = 0;
        err = win_err0 = 1.0;
        win_cycles = win_stat = 0;
        err_flat = false;
        h_avg = h_avg_prev = 0.0;
        ok_cycles = stage_cycles = snap_round = halvings_done = 0;
        meas_gen = meas_probe = 0.0;
        meas_gen_n = meas_probe_n = 0;
        trim_round = trim_half = trim_cycle = trim_span = 0;
        trimmed = false;
        trim_ticks = settle_ticks = 0;
        trim_num = trim_den = trim_lag_a = 0.0;
        since = 0.0;
        blend = 0.0;
        have_sample = false;
    }

    // ---------------------------------------------------------------- phase rotor
    void set_period(double period)
    {
        if (period <= 1.0) return;
        rot_period = period;
        dphi = 2.0 * kPi / period;
        rot_tick = std::polar(1.0, dphi * S);
    }
    void sync(double steps_since) { z = std::polar(1.0, dphi * steps_since); }
    void advance() { z *= rot_tick; z /= std::abs(z); }
    void make_basis()
    {
        basis[0] = 1.0;
        std::complex<double> p = z;
        for (unsigned kk = 0; kk < nh; kk++) {
            basis[1 + 2 * kk] = p.real();
            basis[2 + 2 * kk] = p.imag();
            p *= z;
        }
    }
    double slope(unsigned j) const
    {
        double s = 0.0;
        for (unsigned kk = 0; kk < nh; kk++) {
            s += (kk + 1.0) * (W(j, 2 + 2 * kk) * basis[1 + 2 * kk] - W(j, 1 + 2 * kk) * basis[2 + 2 * kk]);
        }
        return s;
    }

    // ---------------------------------------------------------------- cycle logic
    bool stationary(unsigned j) const
    {
        const double now = cross[j].h_mean, prev = h_mean_prev[j];
        return prev > 0.0 && std::abs(now - prev) <= q27(cfg.stationary_q27) * now;
    }
    void update_error()
    {
        double se = 0.0, sa = 0.0;
        for (unsigned j = 0; j < n; j++) { se += eabs[j]; sa += mad[j]; }
        err = sa > 0.0 ? se / sa : 1.0;
    }
    void start_probe()
    {
        probe = osc[0];
        probe_cross.init(probe.y());
        meas_probe = 0.0;
        meas_probe_n = 0;
    }
    void start_trim()
    {
        trim_half = trim_cycle = 0;
        trim_ticks = 0;
        trim_num = trim_den = 0.0;
    }
    void trim_on_cycle()
    {
        trim_cycle++;
        if (trim_half == 0) {
            if (trim_cycle >= (cfg.measure_cycles + 1u) / 2u && trim_ticks >= kTrimMinTicks) {
                trim_lag_a = trim_den > 0.0 ? trim_num / trim_den : 0.0;
                trim_span = trim_cycle;
                trim_half = 1;
                trim_cycle = 0;
                trim_ticks = 0;
                trim_num = trim_den = 0.0;
            }
        } else if (trim_cycle >= trim_span) {
            const double lag_b = trim_den > 0.0 ? trim_num / trim_den : 0.0;
            const double drift = (lag_b - trim_lag_a) / trim_span;
            osc[0].h += osc[0].h * std::clamp(drift / (2.0 * kPi), -1.0 / 64.0, 1.0 / 64.0);
            trim_round++;
            if (trim_round >= kTrimRounds) {
                trimmed = true;
                stage = CPG_STAGE_RELEASED;
                stage_cycles = 0;
                settle_ticks = 0;
            } else {
                start_trim();
            }
        }
    }
    void two_layer_cycle()
    {
        const Cross &x = cross[0];
        update_error();
        switch (stage) {
        case CPG_STAGE_ADAPT:
            {
                h_avg_prev = h_avg;
                h_avg = h_avg == 0.0 ? x.h_mean : h_avg + (x.h_mean - h_avg) / 4.0;
                const bool stat = x.period > 0.0 && h_avg_prev > 0.0 &&
                                  std::abs(h_avg - h_avg_prev) <= q27(cfg.stationary_q27) * h_avg;
                const bool err_low = err < 6.0 * q27(cfg.lock_err_q27);
                if (stat && (err < q27(cfg.lock_err_q27) || (err_flat && err_low))) {
                    ok_cycles++; // the lock window's periods: their mean is the teacher's period
                    meas_gen += x.period;
                    meas_gen_n++;
                } else {
                    ok_cycles = 0;
                    meas_gen = 0.0;
                    meas_gen_n = 0;
                }
                win_cycles++;
                win_stat += stat ? 1 : 0;
                if (win_cycles >= 2 * cfg.lock_cycles) {
                    err_flat = std::abs(err - win_err0) <= win_err0 / 8.0;
                    const double k_half = std::floor(k[0] * kQ27 / 2.0) / kQ27;
                    if (err_flat && err_low && 2 * win_stat < win_cycles && k_half >= q27(cfg.k_min_q27)) k[0] = k_half;
                    win_cycles = win_stat = 0;
                    win_err0 = err;
                }
            }
            if (ok_cycles >= cfg.lock_cycles) {
                mode = CPG_MODE_LOCKED;
                stage = CPG_STAGE_SNAP;
                osc[0].h = h_avg;
                snap_round = 0;
                start_probe();
            }
            break;
        case CPG_STAGE_SNAP:
            if (meas_probe_n >= kProbeCycles) {
                const double ratio = (meas_probe / meas_probe_n) / (meas_gen / meas_gen_n);
                osc[0].h *= std::clamp(ratio, 1.0 - 1.0 / 16.0, 1.0 + 1.0 / 16.0);
                if (++snap_round >= 2) { stage = CPG_STAGE_ANNEAL; halvings_done = 0; }
                else start_probe();
            }
            break;
        case CPG_STAGE_ANNEAL:
            if (halvings_done < cfg.anneal_halvings) { k[0] = std::floor(k[0] * kQ27 / 2.0) / kQ27; halvings_done++; }
            else { k[0] = 0.0; stage = CPG_STAGE_RELEASED; stage_cycles = 0; }
            break;
        case CPG_STAGE_TRIM:
            trim_on_cycle();
            break;
        case CPG_STAGE_RELEASED:
            stage_cycles++;
            if (stage_cycles >= cfg.lock_cycles && !trimmed) {
                stage = CPG_STAGE_TRIM;
                trim_round = 0;
                start_trim();
            } else if (stage_cycles >= cfg.lock_cycles && blend >= 1.0 && settle_ticks * mu_n >= 36.0) {
                stage = CPG_STAGE_DONE;
                teacher_needed = false;
                have_params = true;
                if (cfg.auto_free) mode = CPG_MODE_FREE;
            }
            break;
        default:
            break;
        }
        h_mean_prev[0] = x.h_mean;
    }
    void pj_reset(unsigned j)
    {
        pj_per_sum[j] = pj_h_sum[j] = 0.0;
        pj_n[j] = pj_tsum[j] = still[j] = 0;
    }
    void pj_boost(unsigned j)
    {
        const double cap = std::min(q27(cfg.k0_q27) * (1u << kPjBoostShift), 4.0);
        k[j] = k[j] > cap / 2.0 ? cap : 2.0 * k[j];
    }
    bool adapting(unsigned j) const { return jstage[j] == CPG_STAGE_ADAPT || jstage[j] == CPG_STAGE_SNAP; }
    void per_joint_cycle(unsigned j)
    {
        const Cross &x = cross[j];
        const unsigned m = pj_tn[j]; // teacher crossings during this cycle
        pj_tn[j] = 0;
        if (jstage[j] == CPG_STAGE_ADAPT) {
            if (m >= kPjFar) {
                pj_boost(j);
                still[j] = 0;
            } else {
                still[j] = stationary(j) ? still[j] + 1 : 0;
                if (still[j] >= cfg.lock_cycles) {
                    still[j] = 0;
                    const double half = std::floor(k[j] * kQ27 / 2.0) / kQ27; // the core halves with >> 1
                    if (half >= q27(cfg.k_min_q27)) {
                        k[j] = half;
                    } else {
                        jstage[j] = CPG_STAGE_SNAP;
                        pj_reset(j);
                    }
                }
            }
        } else if (jstage[j] == CPG_STAGE_SNAP) {
            if (!stationary(j)) {
                jstage[j] = CPG_STAGE_ADAPT;
                pj_reset(j);
            } else {
                pj_per_sum[j] += x.period;
                pj_h_sum[j] += x.h_mean;
                pj_tsum[j] += m;
                if (++pj_n[j] >= cfg.measure_cycles) {
                    if (pj_tsum[j] + 1 < pj_n[j] || pj_tsum[j] > pj_n[j] + 1) { // not 1:1
                        pj_boost(j);
                        jstage[j] = CPG_STAGE_ADAPT;
                        pj_reset(j);
                    } else {
                        pj_per_e[j] = pj_per_sum[j] / pj_n[j];
                        osc[j].h = pj_h_sum[j] / pj_n[j];
                        k[j] = 0.0;
                        jstage[j] = CPG_STAGE_TRIM;
                        pj_round[j] = 0;
                        pj_reset(j);
                    }
                }
            }
        } else if (jstage[j] == CPG_STAGE_TRIM) {
            if (pj_round[j] == 0 && still[j] < kPjFreeSkip) {
                still[j]++;
            } else {
                pj_per_sum[j] += x.period;
                if (++pj_n[j] >= kPjFreeCycles) {
                    const double ratio = std::clamp(pj_per_sum[j] / (pj_per_e[j] * pj_n[j]), 1.0 - 1.0 / 16.0, 1.0 + 1.0 / 16.0);
                    osc[j].h *= ratio;
                    pj_round[j]++;
                    pj_reset(j);
                    if (pj_round[j] >= kPjTrimRounds) jstage[j] = CPG_STAGE_DONE;
                }
            }
        }
        h_mean_prev[j] = x.h_mean;
    }
    void pj_teacher_cross(unsigned j, double q)
    {
        const double d = q - mean[j];
        if (d < -mad[j] / 2.0) {
            pj_tarm[j] = 1;
        } else if (pj_tarm[j] && d >= 0.0) {
            pj_tarm[j] = 0;
            pj_tn[j]++;
        }
    }

    // ---------------------------------------------------------------- tick
    double forcing_at(unsigned j, unsigned s) const { return f_prev[j] + (f_cur[j] - f_prev[j]) * s / S; }

    static unsigned ema_shift(uint32_t ns)
    {
        unsigned sh = 0;
        while (sh < kEmaShift && (2u << sh) <= ns) sh++;
        return sh;
    }
    void teacher_stats(unsigned j, double q)
    {
        if (!have_sample) {
            mean[j] = q;
            mad[j] = 0.0;
            if (cfg.layout == CPG_LAYOUT_TWO_LAYER) W(j, 0) = q; // per-joint has no readouts
            return;
        }
        const double a = std::ldexp(1.0, -static_cast<int>(ema_shift(n_samples)));
        mean[j] += (q - mean[j]) * a;
        mad[j] += (std::abs(q - mean[j]) - mad[j]) * a;
    }
    void teacher_period(bool have)
    {
        const double f0 = f_prev[0], f1 = f_cur[0];
        tcross_ticks++;
        if (!have) return;
        if (f1 < -0.5) tarmed = true;
        if (tarmed && f0 < 0.0 && f1 >= 0.0) {
            const double fr = -f0 / (f1 - f0);
            if (tcrossings > 0) {
                tper[0] = tper[1];
                tper[1] = tcross_ticks + fr - tcross_frac;
                if (tper[0] > 0.0 && std::abs(tper[1] - tper[0]) <= tper[1] / 16.0) {
                    osc[0].h = std::clamp(kSeedConst / (tper[1] * S), kHMin, kHMax);
                    tseeded = true;
                }
            }
            if (tcrossings < 255) tcrossings++;
            tcross_frac = fr;
            tcross_ticks = 0;
            tarmed = false;
        }
    }

    void tick_two_layer(const double *teach_in, double *out)
    {
        double qv[CPG_MAX_JOINTS];
        const double *teach = nullptr;
        if (teach_in) {  // teacher clamped to the joint limits, as in the core
            for (unsigned j = 0; j < n; j++) qv[j] = std::clamp(teach_in[j], q27(cfg.lim_lo_q27[j]), q27(cfg.lim_hi_q27[j]));
            teach = qv;
        }
        const bool learning = mode == CPG_MODE_LEARNING || mode == CPG_MODE_LOCKED;
        const bool have = learning && teach != nullptr;
        const unsigned r = cfg.rhythm_joint;
        if (learning && !teach) missed++;
        // final settle: 4 LMS time constants at full rate, then a quarter of it
        const bool fine = trimmed && stage == CPG_STAGE_RELEASED && settle_ticks * mu_n >= 4.0;
        const double mu = fine ? mu_n / 4.0 : mu_n;
        make_basis();
        if (have) for (unsigned j = 0; j < n; j++) teacher_stats(j, teach[j]);
        Eigen::VectorXd y = W * basis;
        if (have) {
            Eigen::VectorXd e(n);
            for (unsigned j = 0; j < n; j++) {
                e[j] = teach[j] - y[j];
                eabs[j] += (std::abs(e[j]) - eabs[j]) / (1u << kEmaShift);
            }
            if (stage == CPG_STAGE_TRIM) {
                for (unsigned j = 0; j < n; j++) {
                    const double sl = slope(j);
                    trim_num += e[j] * sl;
                    trim_den += sl * sl;
                }
            } else if (have_sample) {
                W.noalias() += (mu * e) * basis.transpose(); // LMS, all joints at once
            }
        }
        for (unsigned j = 0; j < n; j++) {
            double o;
            if (mode == CPG_MODE_LEARNING) o = have ? teach[j] : y[j];
            else if (have) o = teach[j] + blend * (y[j] - teach[j]);
            else o = y[j];
            out[j] = std::clamp(o, q27(cfg.lim_lo_q27[j]), q27(cfg.lim_hi_q27[j]));
        }
        if (stage == CPG_STAGE_TRIM) trim_ticks++;
        else if (stage == CPG_STAGE_RELEASED) settle_ticks++;
        if (fine && blend < 1.0) blend = std::min(1.0, blend + 1.0 / (1u << kBlendShift));
        {
            const double f_older = f_prev[0];
            f_prev[0] = f_cur[0];
            if (have) {
                const double amp = mad[r] * kPi / 2.0;
                f_gain = amp > 1.0 / 16.0 ? 1.0 / amp : 0.0;
                f_cur[0] = std::clamp((teach[r] - mean[r]) * f_gain, -kFLimit, kFLimit);
                if (!have_sample) f_prev[0] = f_cur[0];
                have_sample = true;
                n_samples++;
            } else if (learning && have_sample) {
                // a lost sample: the rhythm joint's readout once it is good, else extrapolation
                const double f = err < 4.0 * q27(cfg.lock_err_q27) ? (y[r] - mean[r]) * f_gain
                                                                    : 2.0 * f_prev[0] - f_older;
                f_cur[0] = std::clamp(f, -kFLimit, kFLimit);
            } else {
                f_cur[0] = 0.0;
            }
            if (learning && cfg.seed_from_teacher && !tseeded) teacher_period(have);
        }
        bool crossed = false;
        unsigned cross_s = 0;
        double cross_f = 0.0;
        for (unsigned s = 1; s <= S; s++) {
            const double kk = mode == CPG_MODE_FREE ? 0.0 : k[0];
            const double kf = kk != 0.0 ? kk * forcing_at(0, s) : 0.0;
            const double h = osc[0].h;
            const double yo = osc_step(osc[0], coef, kf, stage == CPG_STAGE_ADAPT && mode == CPG_MODE_LEARNING);
            if (cross[0].update(yo, h)) {
                crossed = true;
                cross_s = s;
                cross_f = cross[0].frac;
                cycles++;
                if (cross[0].period > 0.0) set_period(cross[0].period);
                if (mode != CPG_MODE_FREE) two_layer_cycle();
            }
            if (stage == CPG_STAGE_SNAP && mode == CPG_MODE_LOCKED) {
                const double hp = probe.h;
                const double yp = osc_step(probe, coef, 0.0, false);
                if (probe_cross.update(yp, hp) && probe_cross.crossings > kProbeSkip &&
                    meas_probe_n < kProbeCycles) {
                    meas_probe += probe_cross.period;
                    meas_probe_n++;
                }
            }
        }
        if (crossed && rot_period > 0.0) {
            since = (S - cross_s) + (1.0 - cross_f);
            sync(since);
        } else {
            since += S;
            advance();
        }
    }

    void tick_per_joint(const double *teach, double *out)
    {
        const bool learning = mode == CPG_MODE_LEARNING || mode == CPG_MODE_LOCKED;
        const bool have = learning && teach != nullptr;
        if (learning && !teach) missed++;
        for (unsigned j = 0; j < n; j++) {
            out[j] = std::clamp(osc[j].y(), q27(cfg.lim_lo_q27[j]), q27(cfg.lim_hi_q27[j]));
            f_prev[j] = f_cur[j];
            f_cur[j] = have ? std::clamp(teach[j], -kFLimit, kFLimit) : 0.0;
            if (have) {
                teacher_stats(j, f_cur[j]);
                pj_teacher_cross(j, f_cur[j]);
                if (!have_sample) f_prev[j] = f_cur[j];
            }
        }
        if (have) {
            have_sample = true;
            n_samples++;
        }
        for (unsigned j = 0; j < n; j++) {
            for (unsigned s = 1; s <= S; s++) {
                const double kk = mode == CPG_MODE_FREE ? 0.0 : k[j];
                const double kf = kk != 0.0 ? kk * forcing_at(j, s) : 0.0;
                const double h = osc[j].h;
                const double yo = osc_step(osc[j], coef, kf, learning && adapting(j));
                if (cross[j].update(yo, h)) {
                    if (j == 0) cycles++;
                    if (learning) per_joint_cycle(j);
                }
            }
        }
        if (learning) {
            unsigned adapting_n = 0, done = 0;
            for (unsigned j = 0; j < n; j++) {
                adapting_n += jstage[j] == CPG_STAGE_ADAPT;
                done += jstage[j] == CPG_STAGE_DONE;
            }
            stage = static_cast<int>(jstage[0]);
            mode = adapting_n > 0 ? CPG_MODE_LEARNING : CPG_MODE_LOCKED;
            if (done == n && teacher_needed) {
                teacher_needed = false;
                have_params = true;
                if (cfg.auto_free) mode = CPG_MODE_FREE;
            }
        }
    }

    int tick(const double *teach, double *out)
    {
        ticks++;
        if (mode == CPG_MODE_IDLE) {
            for (unsigned j = 0; j < n; j++) out[j] = out_hold[j];
            return mode;
        }
        if (cfg.layout == CPG_LAYOUT_TWO_LAYER) tick_two_layer(teach, out);
        else tick_per_joint(teach, out);
        for (unsigned j = 0; j < n; j++) out_hold[j] = out[j];
        return mode;
    }
};

extern "C" {

cpgref_t *cpgref_create(const cpg_config_t *cfg)
{
    // the model trusts the core's validation: create it only from a config cpg_init accepted
    auto *m = new cpgref();
    m->cfg = *cfg;
    m->coef = {q27(cfg->beta_q27), q27(cfg->w_q27), q27(cfg->u0_q27)};
    m->n = cfg->n_joints;
    m->nh = cfg->n_harmonics;
    m->nw = 1 + 2 * m->nh;
    m->S = cfg->substeps;
    m->step_s = (cfg->tick_us / cfg->substeps) * 1e-6;
    m->h0 = m->step_s / q27(cfg->tau1_q27);
    m->mu_n = q27(cfg->mu_q27) / (1.0 + m->nh);
    m->out_hold.assign(m->n, 0.0);
    for (unsigned j = 0; j < m->n; j++) m->out_hold[j] = std::clamp(0.0, q27(cfg->lim_lo_q27[j]), q27(cfg->lim_hi_q27[j]));
    m->reset_learning();
    return m;
}

void cpgref_destroy(cpgref_t *m) { delete m; }

void cpgref_learn(cpgref_t *m)
{
    m->reset_learning();
    m->have_params = false;
    m->mode = CPG_MODE_LEARNING;
    m->stage = CPG_STAGE_ADAPT;
    m->teacher_needed = true;
}

int cpgref_free_run(cpgref_t *m)
{
    if (m->mode == CPG_MODE_IDLE && !m->have_params) return CPG_E_STATE;
    m->mode = CPG_MODE_FREE;
    m->blend = 1.0;
    return CPG_OK;
}

int cpgref_tick(cpgref_t *m, const double *teach, double *out) { return m->tick(teach, out); }

int cpgref_run(cpgref_t *m, const double *teach, uint32_t n_ticks, int teacher_off_when_free, double *out, uint8_t *mode)
{
    for (uint32_t t = 0; t < n_ticks; t++) {
        const double *q = teach ? teach + static_cast<size_t>(t) * m->n : nullptr;
        if (teacher_off_when_free && m->mode == CPG_MODE_FREE) q = nullptr;
        const int rc = m->tick(q, out + static_cast<size_t>(t) * m->n);
        if (mode) mode[t] = static_cast<uint8_t>(rc);
    }
    return 0;
}

int cpgref_import(cpgref_t *m, const cpg_params_t *p)
{
    if (p->layout != m->cfg.layout || p->n_joints != m->n || p->n_harmonics != m->nh) return CPG_E_BLOB;
    m->reset_learning();
    for (unsigned j = 0; j < m->n; j++) {
        const cpg_osc_t &o = p->osc[j];
        m->osc[j].x = Eigen::Vector4d(q27(o.ue_q27), q27(o.uf_q27), q27(o.ve_q27), q27(o.vf_q27));
        m->osc[j].h = q27(o.h_q27);
        m->cross[j].init(m->osc[j].y());
        m->k[j] = 0.0;
        m->jstage[j] = CPG_STAGE_DONE;
        for (unsigned i = 0; i < m->nw; i++) m->W(j, i) = q27(p->pattern[j].w_q27[i]);
    }
    m->cross[0].period = p->period_q16 / 65536.0;
    if (m->cfg.layout == CPG_LAYOUT_TWO_LAYER && p->period_q16 > 0) {
        m->cross[0].crossings = 1;
        m->cross[0].steps = p->cross_steps;
        m->cross[0].frac = q27(p->cross_frac_q27);
        m->since = p->since_q16 / 65536.0;
        m->set_period(m->cross[0].period);
        m->z = {q27(p->phase.re_q27), q27(p->phase.im_q27)};
    }
    m->blend = 1.0;
    m->stage = CPG_STAGE_DONE;
    m->teacher_needed = false;
    m->have_params = true;
    m->mode = CPG_MODE_IDLE;
    return CPG_OK;
}

void cpgref_status(const cpgref_t *m, cpgref_status_t *s)
{
    s->mode = m->mode;
    s->stage = m->stage;
    s->teacher_needed = m->teacher_needed ? 1 : 0;
    s->period = m->cross[0].period;
    s->h = m->osc[0].h;
    s->k = m->k[0];
    s->err = m->err;
    s->omega = m->cross[0].period > 0.0 ? 2.0 * kPi / (m->cross[0].period * m->step_s) : 0.0;
    s->cycles = m->cycles;
}

} // extern "C"
