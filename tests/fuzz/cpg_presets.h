/* cpg_presets.h - the CPG configurations the parameter targets import blobs into (the seed
 * generator, tests/fuzz/seeds.py, learns its blobs with the same ones):
 *   0  two-layer, 6 joints, the core's defaults (the firmware's layout)
 *   1  per-joint, 1 joint, limits +-15 rad (the paper's figure 2, as teachers.learn runs it)
 *   2  per-joint, 6 joints, the core's defaults */
#ifndef CPG_PRESETS_H
#define CPG_PRESETS_H

#include <stddef.h>
#include <string.h>

#include "cpg.h"
#include "fuzz_check.h"

#define CPG_N_PRESETS 3u

static inline void cpg_preset(unsigned k, cpg_t *c)
{
    cpg_config_t cfg;
    unsigned j;
    FUZZ_CHECK(cpg_default_config(&cfg, k == 0u ? CPG_LAYOUT_TWO_LAYER : CPG_LAYOUT_PER_JOINT,
                                  k == 1u ? 1u : 6u) == CPG_OK);
    if (k == 1u)
        for (j = 0u; j < cfg.n_joints; j++) {
            cfg.lim_lo_q27[j] = -15 * FIX_ONE;
            cfg.lim_hi_q27[j] = 15 * FIX_ONE;
        }
    FUZZ_CHECK(cpg_init(c, &cfg) == CPG_OK);
}

/* Fletcher-32 over the blob before `check`, as cpg.h specifies it (written here again, not
 * taken from cpg.c: it checks the specification too) */
static inline uint32_t blob_fletcher32(const cpg_params_t *p)
{
    const uint8_t *b = (const uint8_t *)p;
    uint32_t s1 = 0xFFFFu, s2 = 0xFFFFu;
    size_t i;
    for (i = 0u; i < offsetof(cpg_params_t, check); i++) {
        s1 = (s1 + b[i]) % 65535u;
        s2 = (s2 + s1) % 65535u;
    }
    return (s2 << 16) | s1;
}

static inline int is_blob_refusal(int rc)
{
    return rc == CPG_E_BLOB || (rc <= CPG_E_BLOB_VERSION && rc >= CPG_E_BLOB_RANGE);
}

/* An accepted blob: export gives it back bit for bit, and two seconds of free running stay
 * inside the limits without one saturated fixed-point result. */
static inline void check_accepted(cpg_t *c, const cpg_params_t *p)
{
    cpg_params_t q;
    cpg_status_t st;
    int32_t out[CPG_MAX_JOINTS];
    unsigned k, j;
    FUZZ_CHECK(cpg_export(c, &q) == CPG_OK);
    FUZZ_CHECK(memcmp(&q, p, sizeof q) == 0);
    FUZZ_CHECK(cpg_free_run(c) == CPG_OK);
    for (k = 0u; k < 2000000u / c->cfg.tick_us; k++) {
        FUZZ_CHECK(cpg_tick(c, NULL, out) == (int)CPG_MODE_FREE);
        for (j = 0u; j < c->cfg.n_joints; j++)
            FUZZ_CHECK(out[j] >= c->cfg.lim_lo_q27[j] && out[j] <= c->cfg.lim_hi_q27[j]);
    }
    cpg_get_status(c, &st);
    FUZZ_CHECK(st.overflow == 0u);
}

#endif /* CPG_PRESETS_H */
