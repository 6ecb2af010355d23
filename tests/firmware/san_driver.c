/* san_driver.c - runs the core under AddressSanitizer + UndefinedBehaviorSanitizer (built and run
 * by tests/firmware/test_build.py): every init error path, learning a walk to free running,
 * 60 s free running, export/import (good and corrupted), the per-joint layout, the full pool of
 * 22 joints, and teacher values at the int32 extremes (saturation paths). Prints one line per
 * check; exit status 0 only if every check passed. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "cpg.h"
#include "drv_teacher.h"

static int failures;
#define CHECK(cond, ...)                                                                            \
    do {                                                                                            \
        if (!(cond)) {                                                                              \
            failures++;                                                                             \
            printf("FAIL %s:%d: ", __FILE__, __LINE__);                                             \
            printf(__VA_ARGS__);                                                                    \
            printf("\n");                                                                           \
        }                                                                                           \
    } while (0)

static cpg_t cpg, cpg2; /* static: the controller never lives on the heap */

static void init_errors(void)
{
    cpg_config_t cfg;
    int n = 0;
    struct { int field; int32_t value; int err; } bad[] = {
        {0, 0, CPG_E_JOINTS}, {0, CPG_MAX_JOINTS + 1, CPG_E_JOINTS}, {1, 9, CPG_E_HARMONICS},
        {2, 0, CPG_E_TIMING}, {3, 999, CPG_E_TIMING}, {4, 0, CPG_E_PARAM}, {5, -1, CPG_E_PARAM},
        {6, 0, CPG_E_PARAM}, {7, 17, CPG_E_PARAM}, {8, 5, CPG_E_LAYOUT}, {9, 0, CPG_E_LIMITS},
    };
    size_t i;
    for (i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        CHECK(cpg_default_config(&cfg, CPG_LAYOUT_TWO_LAYER, 6) == CPG_OK, "default config");
        switch (bad[i].field) {
        case 0: cfg.n_joints = (uint8_t)bad[i].value; break;
        case 1: cfg.n_harmonics = (uint8_t)bad[i].value; break;
        case 2: cfg.substeps = (uint16_t)bad[i].value; break;
        case 3: cfg.tick_us = (uint32_t)bad[i].value; break;
        case 4: cfg.tau1_q27 = bad[i].value; break;
        case 5: cfg.beta_q27 = bad[i].value; break;
        case 6: cfg.mu_q27 = bad[i].value; break;
        case 7: cfg.anneal_halvings = (uint8_t)bad[i].value; break;
        case 8: cfg.layout = (uint8_t)bad[i].value; break;
        default: cfg.lim_lo_q27[2] = FIX_ONE; cfg.lim_hi_q27[2] = -FIX_ONE; break;
        }
        CHECK(cpg_init(&cpg, &cfg) == bad[i].err, "init error case %u", (unsigned)i);
        n++;
    }
    CHECK(cpg_init(NULL, &cfg) == CPG_E_NULL, "null");
    CHECK(cpg_tick(NULL, NULL, NULL) == CPG_E_NULL, "null tick");
    printf("init errors: %d cases\n", n);
}

static double walk_run(unsigned n_joints, double freq, uint32_t tick_us, uint16_t substeps, int extremes)
{
    cpg_config_t cfg;
    cpg_status_t st;
    cpg_params_t p;
    int32_t teach[CPG_MAX_JOINTS], out[CPG_MAX_JOINTS], out2[CPG_MAX_JOINTS];
    const double dt = tick_us * 1e-6;
    double t_off = -1.0;
    uint32_t k, j;
    CHECK(cpg_default_config(&cfg, CPG_LAYOUT_TWO_LAYER, n_joints) == CPG_OK, "config");
    cfg.tick_us = tick_us;
    cfg.substeps = substeps;
    if (extremes) {
        for (j = 0; j < n_joints; j++) { /* let the garbage through to the saturation paths */
            cfg.lim_lo_q27[j] = INT32_MIN;
            cfg.lim_hi_q27[j] = INT32_MAX;
        }
    }
    CHECK(cpg_init(&cpg, &cfg) == CPG_OK, "init");
    CHECK(cpg_learn(&cpg) == CPG_OK, "learn");
    for (k = 0; k < (uint32_t)(200.0 / dt); k++) {
        const double t = k * dt;
        int rc;
        for (j = 0; j < n_joints; j++) {
            teach[j] = drv_q27(drv_walk(t, freq, j));
        }
        if (extremes && k % 97u == 5u) {
            teach[0] = INT32_MAX; /* garbage samples: must saturate, never overflow */
            teach[n_joints - 1u] = INT32_MIN;
        }
        rc = cpg_tick(&cpg, cpg.mode == CPG_MODE_FREE ? NULL : teach, out);
        CHECK(rc >= 0, "tick rc %d", rc);
        if (rc == CPG_MODE_FREE && t_off < 0) {
            t_off = t;
            break;
        }
    }
    if (extremes) {
        /* garbage samples: only no UB and outputs inside the limits are expected */
        for (j = 0; j < n_joints; j++) {
            CHECK(out[j] >= cfg.lim_lo_q27[j] && out[j] <= cfg.lim_hi_q27[j], "limit");
        }
        cpg_get_status(&cpg, &st);
        printf("walk with garbage samples: mode %u, overflow %u\n", (unsigned)st.mode, (unsigned)st.overflow);
        return t_off;
    }
    CHECK(t_off > 0, "teacher never switched off");
    CHECK(cpg_export(&cpg, &p) == CPG_OK, "export");
    CHECK(cpg_init(&cpg2, &cfg) == CPG_OK, "init 2");
    CHECK(cpg_import(&cpg2, &p) == CPG_OK, "import");
    CHECK(cpg_free_run(&cpg2) == CPG_OK, "free run 2");
    for (k = 0; k < (uint32_t)(60.0 / dt); k++) {
        cpg_tick(&cpg, NULL, out);
        cpg_tick(&cpg2, NULL, out2);
        CHECK(memcmp(out, out2, n_joints * sizeof out[0]) == 0, "imported copy diverged at %u", (unsigned)k);
        if (failures) break;
    }
    ((uint8_t *)&p)[40] ^= 0x01u;
    CHECK(cpg_import(&cpg2, &p) == CPG_E_BLOB_CHECKSUM, "corrupted blob accepted");
    cpg_get_status(&cpg, &st);
    printf("walk %u joints %.1f Hz tick %u us / %u: teacher off at %.2f s, overflow %u\n", n_joints, freq,
           (unsigned)tick_us, (unsigned)substeps, t_off, (unsigned)st.overflow);
    return t_off;
}

static void per_joint_run(void)
{
    cpg_config_t cfg;
    cpg_status_t st;
    int32_t teach[1], out[1];
    uint32_t k;
    CHECK(cpg_default_config(&cfg, CPG_LAYOUT_PER_JOINT, 1) == CPG_OK, "config");
    cfg.tick_us = 10000;
    cfg.substeps = 10;
    CHECK(cpg_init(&cpg, &cfg) == CPG_OK, "init");
    CHECK(cpg_learn(&cpg) == CPG_OK, "learn");
    for (k = 0; k < 30000u; k++) {
        teach[0] = drv_q27(sin(5.0 * k * 0.01));
        cpg_tick(&cpg, cpg.mode == CPG_MODE_FREE ? NULL : teach, out);
    }
    cpg_get_status(&cpg, &st);
    CHECK(st.mode == CPG_MODE_FREE, "figure 2 did not finish");
    printf("figure 2: omega %.5f rad/s\n", st.omega_q16 / 65536.0);
}

int main(void)
{
    init_errors();
    walk_run(6, 1.6, 20000, 4, 0);
    walk_run(6, 4.5, 20000, 20, 0);
    walk_run(6, 4.5, 20000, 20, 1);
    walk_run(CPG_MAX_JOINTS, 1.6, 10000, 10, 0);
    per_joint_run();
    printf(failures ? "FAILED %d\n" : "ALL OK\n", failures);
    return failures ? 1 : 0;
}
