/* ode_tree: see ode_tree.h. */
#include "ode_tree.h"

#ifdef SIM_ODE_TREE_LCP
#include <ode/cpgwalk_tree.h>
#endif

int sim_lcp_available(void)
{
#ifdef SIM_ODE_TREE_LCP
    return 1;
#else
    return 0;
#endif
}

int sim_lcp_set(dWorldID w, int mode)
{
    if (mode < SIM_LCP_DANTZIG || mode > SIM_LCP_REFUSE) return -1;
#ifdef SIM_ODE_TREE_LCP
    dWorldSetTreeLCP(w, mode);
    return 0;
#else
    (void)w;
    return mode == SIM_LCP_DANTZIG ? 0 : -1;
#endif
}

int sim_lcp_stats(dWorldID w, double *out)
{
#ifdef SIM_ODE_TREE_LCP
    dTreeLCPStats st;
    dWorldGetTreeLCPStats(w, &st);
    out[0] = (double)st.tree;
    out[1] = (double)st.dantzig;
    out[2] = (double)st.fallbacks;
    out[3] = (double)st.checks;
    out[4] = st.max_abs_diff;
    out[5] = st.max_rel_diff;
    return 0;
#else
    int i;
    (void)w;
    for (i = 0; i < 6; i++) out[i] = 0.0;
    return -1;
#endif
}
