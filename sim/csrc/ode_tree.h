/* ode_tree: the simulator's switch for dWorldStep's LCP solver. With the project's ODE build
 * (sim/ode/, compiled with SIM_ODE_TREE_LCP) it reaches cpgwalk_tree.h; with Debian's libode only
 * ODE's own dense Dantzig solver exists. */
#ifndef SIM_ODE_TREE_H
#define SIM_ODE_TREE_H

#include <ode/ode.h>

#define SIM_LCP_DANTZIG 0            /* ODE's dense Dantzig solver (rcssserver3d's) */
#define SIM_LCP_TREE 1               /* the same LCP, tree-structured elimination (sim/ode/step_tree.h) */
#define SIM_LCP_CHECK 2              /* both; the tree's answer is used, the largest difference kept */
#define SIM_LCP_REFUSE 3             /* tests: the tree refuses every island, ODE's solver runs on the fallback's A */

/* 1 if this build has the tree solver, else 0. */
int sim_lcp_available(void);
/* Selects the solver of world w; returns 0, or -1 if this build has no such solver. */
int sim_lcp_set(dWorldID w, int mode);
/* out[0..5]: islands by the tree, by Dantzig, fallbacks, checks, max |dlambda|, max |dlambda|/|lambda|;
 * returns 0, or -1 without the tree solver (out zeroed). */
int sim_lcp_stats(dWorldID w, double *out);

#endif
