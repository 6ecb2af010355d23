/*
 * A recorded input sequence for the golden runner, prefix golden_. The data are generated
 * (tests/cross/gen_vectors.py -> build/firmware/golden-vectors/vectors_<N>j.c) and linked into both the
 * Cortex-M images and the host build, so all of them see the very same bytes.
 *
 * Teacher samples are int16 in the bus's position unit (1e-4 rad/LSB, firmware/CONTRACT.md), i.e.
 * what a teacher node would send on CAN; the runner converts them with fix_from_pos_bus() like
 * the application does.
 */
#ifndef GOLDEN_VECTORS_H
#define GOLDEN_VECTORS_H

#include <stdint.h>

typedef struct {
    uint8_t n_joints;         /* joints of the controller configuration */
    uint8_t layout;           /* cpg_layout_t */
    uint32_t learn_ticks;     /* ticks with a teacher sample (cpg_learn() before the first) */
    uint32_t free_ticks;      /* ticks without one, after cpg_free_run() */
    const int16_t *teach_pos; /* learn_ticks * n_joints samples, tick-major, 1e-4 rad/LSB */
    const int32_t *lim_lo_q27; /* n_joints joint limits, rad (Q4.27) */
    const int32_t *lim_hi_q27;
    const char *source;       /* what generated the data (for the log) */
} golden_vectors_t;

extern const golden_vectors_t golden_vectors;

#endif /* GOLDEN_VECTORS_H */
