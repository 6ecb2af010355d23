/*
 * The golden runner, prefix golden_: plays the recorded input sequence (golden_vectors.h)
 * through the fixed-point controller and writes a trace of everything it produced.
 *
 * Trace format (little-endian, independent of the target's struct layout):
 *   header: "CPGT" magic, u32 version = 1, u32 n_joints, u32 learn_ticks, u32 free_ticks
 *   per tick: i32 out_q27[n_joints], then i32 rc (cpg_tick's return: the mode), mode, stage,
 *             teacher_needed, omega_q16, period_q16, h_q27, tau1_q27, k_q27, err_q27,
 *             u32 ticks, cycles, overflow, missed  (GOLDEN_STATUS_WORDS words)
 * The log ends with "golden: digest <16 hex digits>" (FNV-1a 64 over the whole trace) and a
 * few spot values, then "golden: done" (status 0) or "golden: FAIL ..." (status != 0).
 * When the image carries the host's expected results (golden_expected.h, generated from the host
 * run), the runner compares its digest and final outputs with them and exits GOLDEN_E_MISMATCH
 * on any difference: the emulator's exit status is the verdict.
 */
#ifndef GOLDEN_RUNNER_H
#define GOLDEN_RUNNER_H

#define GOLDEN_TRACE_MAGIC 0x54475043u /* "CPGT" */
#define GOLDEN_TRACE_VERSION 1u
#define GOLDEN_STATUS_WORDS 14u
/* Empty marker pairs at the start; their instruction count is the fixed cost of a pair. */
#define GOLDEN_CALIBRATION_PAIRS 8u

/* Exit statuses. */
#define GOLDEN_OK 0
#define GOLDEN_E_CONFIG 2 /* the controller rejected the configuration */
#define GOLDEN_E_TICK 3   /* cpg_tick returned an error */
#define GOLDEN_E_IO 4     /* the trace could not be written */
#define GOLDEN_E_VECTORS 5
#define GOLDEN_E_MISMATCH 6 /* the run's digest or spot values differ from the host's */

/* Tick and joint whose teacher sample a perturbed run changes by one LSB (1e-4 rad). */
#define GOLDEN_PERTURB_TICK 100u
#define GOLDEN_PERTURB_JOINT 0u

int golden_run(void);

#endif /* GOLDEN_RUNNER_H */
