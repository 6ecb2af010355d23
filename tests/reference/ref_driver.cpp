// ref_driver.cpp - the double-precision reference model on the same work as
// tests/firmware/bench_driver.c (same arguments, same teacher, same measured-tick wrapper name),
// for the benchmark's side-by-side figures.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "cpg_ref.h"
extern "C" {
#include "drv_teacher.h"
}

static constexpr double kFreqHz = 4.5;

extern "C" __attribute__((noinline)) int bench_tick(cpgref_t *m, const double *teach, double *out)
{
    return cpgref_tick(m, teach, out);
}

int main(int argc, char **argv)
{
    if (argc != 4 || (std::strcmp(argv[2], "learn") && std::strcmp(argv[2], "free"))) {
        std::fprintf(stderr, "usage: %s N_JOINTS learn|free TICKS\n", argv[0]);
        return 2;
    }
    const unsigned n = static_cast<unsigned>(std::atoi(argv[1]));
    const bool free_run = std::strcmp(argv[2], "free") == 0;
    const uint32_t ticks = static_cast<uint32_t>(std::atol(argv[3]));
    cpg_config_t cfg;
    static cpg_t check;
    if (cpg_default_config(&cfg, CPG_LAYOUT_TWO_LAYER, n) != CPG_OK || cpg_init(&check, &cfg) != CPG_OK) {
        std::fprintf(stderr, "ref_driver: bad joint count %u\n", n);
        return 2;
    }
    cpgref_t *m = cpgref_create(&cfg);
    cpgref_learn(m);
    const double dt = cfg.tick_us * 1e-6;
    std::vector<double> teach(n), out(n);
    cpgref_status_t st;
    int mode = 0;
    std::chrono::steady_clock::time_point t0, t1;
    if (free_run) {
        for (uint32_t k = 0; k < static_cast<uint32_t>(300.0 / dt); k++) {
            cpgref_status(m, &st);
            if (st.mode == CPG_MODE_FREE) break;
            for (unsigned j = 0; j < n; j++) teach[j] = drv_walk(k * dt, kFreqHz, j);
            cpgref_tick(m, teach.data(), out.data());
        }
        cpgref_status(m, &st);
        if (st.mode != CPG_MODE_FREE) {
            std::fprintf(stderr, "ref_driver: did not reach free running\n");
            return 1;
        }
        t0 = std::chrono::steady_clock::now();
        for (uint32_t i = 0; i < ticks; i++) mode = bench_tick(m, nullptr, out.data());
        t1 = std::chrono::steady_clock::now();
    } else {
        std::vector<double> tq(static_cast<size_t>(n) * ticks);
        for (uint32_t i = 0; i < ticks; i++)
            for (unsigned j = 0; j < n; j++) tq[static_cast<size_t>(i) * n + j] = drv_walk(i * dt, kFreqHz, j);
        t0 = std::chrono::steady_clock::now();
        for (uint32_t i = 0; i < ticks; i++) mode = bench_tick(m, tq.data() + static_cast<size_t>(i) * n, out.data());
        t1 = std::chrono::steady_clock::now();
    }
    const double ns = std::chrono::duration<double, std::nano>(t1 - t0).count();
    std::printf("ticks %u ns_per_tick %.1f mode %d overflow 0\n", static_cast<unsigned>(ticks), ns / ticks, mode);
    cpgref_destroy(m);
    return 0;
}
