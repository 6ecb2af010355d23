/* cpg_ref.h - C API of the double-precision reference model (tests/reference/cpg_ref.cpp). */
#ifndef CPG_REF_H
#define CPG_REF_H
#include <stdint.h>
#include "cpg.h"
#ifdef __cplusplus
extern "C" {
#endif
typedef struct cpgref cpgref_t;
typedef struct {
    int mode, stage, teacher_needed;
    double period; /* generator period, sub-steps */
    double h, k, err, omega;
    uint32_t cycles;
} cpgref_status_t;
cpgref_t *cpgref_create(const cpg_config_t *cfg);
void cpgref_destroy(cpgref_t *m);
void cpgref_learn(cpgref_t *m);
int cpgref_free_run(cpgref_t *m);
int cpgref_tick(cpgref_t *m, const double *teach, double *out);
int cpgref_run(cpgref_t *m, const double *teach, uint32_t n_ticks, int teacher_off_when_free,
               double *out, uint8_t *mode);
int cpgref_import(cpgref_t *m, const cpg_params_t *p);
void cpgref_status(const cpgref_t *m, cpgref_status_t *s);
#ifdef __cplusplus
}
#endif
#endif
