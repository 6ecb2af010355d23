/* Shared pieces of the application-level golden run (app_golden.h). */
#include "app_golden.h"

#include "golden_trace.h"

void golden_app_config(ctrl_config_t *cfg)
{
    ctrl_default_config(cfg);
    cfg->produce_sync = 0u; /* lockstep: SYNC comes from the recording */
    cfg->watch_mask = 0u;
    for (unsigned i = 0; i < cfg->n_joints; i++) {
        cfg->watch_mask |= 1u << cfg->joint[i];
    }
}

int golden_app_put_frame(const proto_frame_t *f)
{
    uint32_t lo = 0u, hi = 0u;
    for (unsigned i = 0; i < 4u; i++) {
        lo |= (uint32_t)f->data[i] << (8u * i);
        hi |= (uint32_t)f->data[4u + i] << (8u * i);
    }
    int bad = golden_trace_u32(f->id);
    bad |= golden_trace_u32((uint32_t)f->len | (uint32_t)f->flags << 8);
    bad |= golden_trace_u32(lo);
    bad |= golden_trace_u32(hi);
    return bad;
}
