/* cpgwalk_tree.h: the API the project adds to its build of ODE 0.16.2 (sim/ode/build_ode.sh installs
 * it as <ode/cpgwalk_tree.h>). dWorldStep's LCP solved exactly by a tree-structured elimination
 * (sim/ode/step_tree.h) instead of ODE's dense Dantzig solver: the same LCP, the same solution,
 * other rounding. A new world uses ODE's own solver (mode 0) until told otherwise. */
#ifndef _ODE_CPGWALK_TREE_H_
#define _ODE_CPGWALK_TREE_H_

#include <ode/common.h>

#ifdef __cplusplus
extern "C" {
#endif

#define dCPGWALK_TREE_LCP 1

#define dTREE_LCP_DANTZIG 0   /* ODE's dense Dantzig solver on A = J M^-1 J' + C (ODE's behaviour) */
#define dTREE_LCP_TREE 1      /* the tree solver; ODE's solver where it does not apply */
#define dTREE_LCP_CHECK 2     /* both on every island: the tree's lambda is used, the difference kept */
#define dTREE_LCP_REFUSE 3    /* tests: the tree solver refuses every island, so ODE's solver runs on
                                 the A the fallback builds (A is otherwise not built in mode 1) */

typedef struct dTreeLCPStats {
    unsigned long tree;        /* islands solved by the tree solver */
    unsigned long dantzig;     /* islands solved by ODE's solver (mode 0, not a forest, threads) */
    unsigned long fallbacks;   /* tree solver refused the problem (a pivot not definite): ODE's solver used */
    unsigned long checks;      /* dTREE_LCP_CHECK: islands compared */
    double max_abs_diff;       /* dTREE_LCP_CHECK: max |lambda_tree - lambda_dantzig| (N or N m) */
    double max_rel_diff;       /* ... divided by max |lambda_dantzig| of that island */
} dTreeLCPStats;

ODE_API void dWorldSetTreeLCP(dWorldID w, int mode);
ODE_API int dWorldGetTreeLCP(dWorldID w);
ODE_API void dWorldGetTreeLCPStats(dWorldID w, dTreeLCPStats *out);
ODE_API void dWorldResetTreeLCPStats(dWorldID w);

#ifdef __cplusplus
}
#endif

#endif
