/* cpgwalk: step_tree.h, included into ODE 0.16.2's ode/src/step.cpp by sim/ode/build_ode.sh
 * (sim/ode/tree-lcp.patch adds the include and the hooks). Written for cpgwalk; ODE's licence
 * (BSD or LGPL) applies to the library it is built into.
 *
 * dWorldStep solves one LCP per island,
 *     A lambda = rhs + w,  lo <= lambda <= hi (findex: friction bounds from a normal's lambda),
 *     A = J M^-1 J' + diag(cfm),
 * with a dense Dantzig pivoting solver: O(m^3) in the constraint rows m (156 for the NAO on both
 * feet: 22 hinges x 6 + 8 contacts x 3). This file solves the same LCP exactly with its structure:
 *
 *  - U, the rows without bounds (lo = -inf, hi = +inf, no findex: a hinge's five positional rows,
 *    contact friction rows with mu = dInfinity and no Approx1), are equalities. With the bodies
 *    they form the quasi-definite KKT matrix K = [M J_U'; J_U -C_U] whose graph (bodies and joints
 *    as nodes) is a forest when the joints are (a joint to the static environment is a leaf). A
 *    block LDL' of K in leaves-first order has no fill-in: O(bodies) (D. Baraff, "Linear-time
 *    dynamics using Lagrange multipliers", SIGGRAPH 1996).
 *  - B, the bounded rows (motors and limits, contact normals, findex rows), keep the LCP: U is
 *    eliminated exactly, S = J_B P J_B' + C_B with P = (M + J_U' C_U^-1 J_U)^-1 (one tree solve
 *    per row of B) and rhs_B' = rhs_B - A_BU A_UU^-1 rhs_U, the |B| x |B| LCP goes to ODE's own
 *    Dantzig code (dxSolveLCP), and lambda_U = A_UU^-1 (rhs_U - A_UB lambda_B) by one more solve.
 *
 * The rows of U stay in Dantzig's clamped set from its first step on, so in exact arithmetic
 * Dantzig on the reduced problem makes the same pivots and finds the same lambda as on the whole;
 * with cfm > 0 on every row A is positive definite and the solution is unique anyway. Only the
 * rounding differs (tests/sim/test_tree_lcp.py compares both on every step of a walk).
 *
 * Single thread only (the stepper's threaded stages are left to ODE); memory is a thread-local
 * scratch that grows to the largest island seen, so a step allocates nothing in steady state.
 */

#include <ode/cpgwalk_tree.h>

#include <vector>

namespace cpgwalk_tree {

enum { NMAX = 6 };   // largest node: a body's 6 velocity coordinates, a joint's <= 6 rows

struct Scratch {
    std::vector<dReal> r;       // doubles of SolveIsland (grown to the largest island, kept)
    std::vector<int> i;         // integers of SolveIsland and IsForest
    std::vector<dReal> lambda;  // the tree's answer before it is written back
};
static thread_local Scratch tl_scratch;

// ---------------------------------------------------------------- small dense blocks (stride NMAX)
#if defined(__GNUC__) && !defined(__clang__)
#define CPGWALK_UNROLL _Pragma("GCC unroll 6")   // the sizes are template constants: unroll fully
#else
#define CPGWALK_UNROLL
#endif
// A node is a body (6 coordinates) or a joint (its k <= 6 unbounded rows); an edge couples a joint
// and a body, so one of (n, np) is always 6. The kernels are templates on the sizes, dispatched
// once per block, so that the compiler unrolls the tiny loops.

template <int N, int NP>   // y[NP] -= G' x, G: N x NP
static inline void MulSubT(const dReal *G, const dReal *x, dReal *y)
{
    CPGWALK_UNROLL
    for (int a = 0; a < NP; ++a) {
        dReal s = 0;
        CPGWALK_UNROLL
        for (int i = 0; i < N; ++i) s += G[i * NMAX + a] * x[i];
        y[a] -= s;
    }
}

template <int N, int NP>   // y[N] -= G x, G: N x NP
static inline void MulSub(const dReal *G, const dReal *x, dReal *y)
{
    CPGWALK_UNROLL
    for (int i = 0; i < N; ++i) {
        dReal s = 0;
        CPGWALK_UNROLL
        for (int a = 0; a < NP; ++a) s += G[i * NMAX + a] * x[a];
        y[i] -= s;
    }
}

template <int N>           // y = A x, A: N x N
static inline void MulSq(const dReal *A, const dReal *x, dReal *y)
{
    CPGWALK_UNROLL
    for (int i = 0; i < N; ++i) {
        dReal s = 0;
        CPGWALK_UNROLL
        for (int k = 0; k < N; ++k) s += A[i * NMAX + k] * x[k];
        y[i] = s;
    }
}

// inv = a^-1 for a = sign * (symmetric positive definite), N x N; false unless so
template <int N>
static bool InvertDefinite(const dReal *a, dReal *inv, dReal sign)
{
    dReal l[NMAX * NMAX], w[NMAX * NMAX];
    CPGWALK_UNROLL
    for (int i = 0; i < N; ++i) {              // Cholesky of sign * a
        CPGWALK_UNROLL
        for (int j = 0; j <= i; ++j) {
            dReal s = sign * a[i * NMAX + j];
            CPGWALK_UNROLL
            for (int k = 0; k < j; ++k) s -= l[i * NMAX + k] * l[j * NMAX + k];
            if (i == j) {
                if (!(s > 0)) return false;    // also a NaN
                l[i * NMAX + i] = dSqrt(s);
            }
            else {
                l[i * NMAX + j] = s / l[j * NMAX + j];
            }
        }
    }
    CPGWALK_UNROLL
    for (int j = 0; j < N; ++j) {              // w = l^-1 (lower)
        CPGWALK_UNROLL
        for (int i = j; i < N; ++i) {
            dReal s = (i == j) ? REAL(1.0) : REAL(0.0);
            CPGWALK_UNROLL
            for (int k = j; k < i; ++k) s -= l[i * NMAX + k] * w[k * NMAX + j];
            w[i * NMAX + j] = s / l[i * NMAX + i];
        }
    }
    CPGWALK_UNROLL
    for (int i = 0; i < N; ++i) {              // inv = sign * w' w
        CPGWALK_UNROLL
        for (int j = 0; j <= i; ++j) {
            dReal s = 0;
            CPGWALK_UNROLL
            for (int k = i; k < N; ++k) s += w[k * NMAX + i] * w[k * NMAX + j];
            inv[i * NMAX + j] = inv[j * NMAX + i] = sign * s;
        }
    }
    return true;
}

// G = Dinv K (N x NP) and Dp -= K' G (NP x NP), K: N x NP
template <int N, int NP>
static inline void EdgeFactor(const dReal *Dinv, const dReal *K, dReal *G, dReal *Dp)
{
    CPGWALK_UNROLL
    for (int i = 0; i < N; ++i)
        CPGWALK_UNROLL
        for (int a = 0; a < NP; ++a) {
            dReal s = 0;
            CPGWALK_UNROLL
            for (int k = 0; k < N; ++k) s += Dinv[i * NMAX + k] * K[k * NMAX + a];
            G[i * NMAX + a] = s;
        }
    CPGWALK_UNROLL
    for (int a = 0; a < NP; ++a)
        CPGWALK_UNROLL
        for (int c = 0; c <= a; ++c) {
            dReal s = 0;
            CPGWALK_UNROLL
            for (int k = 0; k < N; ++k) s += K[k * NMAX + a] * G[k * NMAX + c];
            Dp[a * NMAX + c] -= s;
            if (c != a) Dp[c * NMAX + a] -= s;
        }
}

#define CPGWALK_EDGE_CASES(F, ...) \
    case 6 * 8 + 1: F<6, 1>(__VA_ARGS__); break;  case 1 * 8 + 6: F<1, 6>(__VA_ARGS__); break; \
    case 6 * 8 + 2: F<6, 2>(__VA_ARGS__); break;  case 2 * 8 + 6: F<2, 6>(__VA_ARGS__); break; \
    case 6 * 8 + 3: F<6, 3>(__VA_ARGS__); break;  case 3 * 8 + 6: F<3, 6>(__VA_ARGS__); break; \
    case 6 * 8 + 4: F<6, 4>(__VA_ARGS__); break;  case 4 * 8 + 6: F<4, 6>(__VA_ARGS__); break; \
    case 6 * 8 + 5: F<6, 5>(__VA_ARGS__); break;  case 5 * 8 + 6: F<5, 6>(__VA_ARGS__); break; \
    case 6 * 8 + 6: F<6, 6>(__VA_ARGS__); break;
#define CPGWALK_NODE_CASES(F, ...) \
    case 1: F<1>(__VA_ARGS__); break;  case 2: F<2>(__VA_ARGS__); break;  case 3: F<3>(__VA_ARGS__); break; \
    case 4: F<4>(__VA_ARGS__); break;  case 5: F<5>(__VA_ARGS__); break;  case 6: F<6>(__VA_ARGS__); break;

static inline void EdgeMulSubT(int n, int np, const dReal *G, const dReal *x, dReal *y)
{
    switch (n * 8 + np) { CPGWALK_EDGE_CASES(MulSubT, G, x, y) default: dIASSERT(0); }
}
static inline void EdgeMulSub(int n, int np, const dReal *G, const dReal *x, dReal *y)
{
    switch (n * 8 + np) { CPGWALK_EDGE_CASES(MulSub, G, x, y) default: dIASSERT(0); }
}
static inline void NodeMul(int n, const dReal *A, const dReal *x, dReal *y)
{
    switch (n) { CPGWALK_NODE_CASES(MulSq, A, x, y) default: dIASSERT(0); }
}
static inline bool NodeInvert(int n, const dReal *a, dReal *inv, dReal sign)
{
    switch (n) {
    case 1: return InvertDefinite<1>(a, inv, sign);
    case 2: return InvertDefinite<2>(a, inv, sign);
    case 3: return InvertDefinite<3>(a, inv, sign);
    case 4: return InvertDefinite<4>(a, inv, sign);
    case 5: return InvertDefinite<5>(a, inv, sign);
    case 6: return InvertDefinite<6>(a, inv, sign);
    default: return false;
    }
}
static inline void EdgeFactorAny(int n, int np, const dReal *Dinv, const dReal *K, dReal *G, dReal *Dp)
{
    switch (n * 8 + np) { CPGWALK_EDGE_CASES(EdgeFactor, Dinv, K, G, Dp) default: dIASSERT(0); }
}

// ---------------------------------------------------------------- the island's structure

// true when the island's joints form a forest over its bodies (joints to the environment are leaves)
static bool IsForest(const dJointWithInfo1 *jointinfos, unsigned nj, unsigned nb)
{
    std::vector<int> &p = tl_scratch.i;
    p.resize(nb);
    for (unsigned b = 0; b < nb; ++b) p[b] = (int)b;
    for (unsigned k = 0; k < nj; ++k) {
        const dxJoint *j = jointinfos[k].joint;
        const dxBody *b0 = j->node[0].body, *b1 = j->node[1].body;
        if (b0 == NULL || b1 == NULL) continue;
        int a = b0->tag, c = b1->tag;
        while (p[a] != a) a = p[a] = p[p[a]];
        while (p[c] != c) c = p[c] = p[p[c]];
        if (a == c) return false;
        p[a] = c;
    }
    return true;
}

struct Tree {
    unsigned nb, nj, m, nU, nB, N, nv;
    // rows
    int *rowJoint;    // m: the joint of each row
    int *rowB;        // m: index in B, or -1 for a row of U
    int *Brow;        // nB: the row of each index of B
    int *Urow;        // nU: the row of each index of U (grouped by joint)
    int *jU0, *jNU;   // nj: first index in U and count of a joint's U rows
    int *jb0, *jb1;   // nj: body tags (jb1 = -1: the environment)
    // nodes: id < nb is body id, id >= nb is joint (id - nb), only joints with U rows
    int *ord;         // N: breadth-first order from the roots
    int *qpos;        // nb + nj: position in ord
    int *par;         // nb + nj: parent node id, -1 for a root
    int *dim, *voff;  // nb + nj: block size, offset in a node vector
    dReal *D, *Dinv, *G;   // per node id, NMAX x NMAX each
    dReal *JU0, *JU1;      // nU x 6: a U row's Jacobian for body 0 and body 1 (0 if none)
};

// K_xp, the coupling of node x to its parent p (dim(x) x dim(p)) into k (stride NMAX).
static void Coupling(const Tree &t, int x, int p, dReal *k)
{
    if (x >= (int)t.nb) {   // joint x, body p: its U rows' Jacobian for p
        int ji = x - (int)t.nb, n = t.jNU[ji];
        const dReal *E = (t.jb0[ji] == p ? t.JU0 : t.JU1) + (sizeint)t.jU0[ji] * 6;
        for (int i = 0; i < n; ++i)
            for (int c = 0; c < 6; ++c) k[i * NMAX + c] = E[i * 6 + c];
    }
    else {                  // body x, joint p: the transpose of p's U rows for x
        int ji = p - (int)t.nb, n = t.jNU[ji];
        const dReal *E = (t.jb0[ji] == x ? t.JU0 : t.JU1) + (sizeint)t.jU0[ji] * 6;
        for (int r = 0; r < 6; ++r)
            for (int i = 0; i < n; ++i) k[r * NMAX + i] = E[i * 6 + r];
    }
}

// v <- K^-1 v through the factorisation (K = L D L', L_px = K_px D_x^-1 = G_x', G_x = D_x^-1 K_xp).
static void Solve(const Tree &t, dReal *v)
{
    for (int q = (int)t.N - 1; q >= 0; --q) {      // forward, leaves first: v_p -= G_x' v_x
        int x = t.ord[q], p = t.par[x];
        if (p >= 0) EdgeMulSubT(t.dim[x], t.dim[p], t.G + (sizeint)x * NMAX * NMAX, v + t.voff[x], v + t.voff[p]);
    }
    for (unsigned q = 0; q < t.N; ++q) {           // diagonal: v_x = D_x^-1 v_x
        int x = t.ord[q];
        dReal tmp[NMAX];
        NodeMul(t.dim[x], t.Dinv + (sizeint)x * NMAX * NMAX, v + t.voff[x], tmp);
        for (int i = 0; i < t.dim[x]; ++i) v[t.voff[x] + i] = tmp[i];
    }
    for (unsigned q = 0; q < t.N; ++q) {           // backward, roots first: v_x -= G_x v_p
        int x = t.ord[q], p = t.par[x];
        if (p >= 0) EdgeMulSub(t.dim[x], t.dim[p], t.G + (sizeint)x * NMAX * NMAX, v + t.voff[p], v + t.voff[x]);
    }
}

// The Jacobian blocks of a row: body 0's and (j1 != NULL) body 1's.
static inline void RowJ(const Tree &t, const unsigned *mindex, const dReal *J, int r,
                        const dReal **j0, const dReal **j1, int *b0, int *b1)
{
    int ji = t.rowJoint[r];
    unsigned ofs = mindex[ji], infom = mindex[ji + 1] - ofs, lr = (unsigned)r - ofs;
    *j0 = J + ((sizeint)ofs * 2 + lr) * JME__MAX;
    *b0 = t.jb0[ji];
    *b1 = t.jb1[ji];
    *j1 = (*b1 >= 0) ? J + ((sizeint)ofs * 2 + infom + lr) * JME__MAX : NULL;
}

// Breadth-first from root over its component (bodies and the joints with U rows), appending to
// q[*n] and setting par; stamp[x] == gen marks this pass. false on a loop.
static bool Bfs(const Tree &t, const int *adj0, const int *adj, int root, int *q, unsigned *n,
                int *par, int *stamp, int gen)
{
    const int nb = (int)t.nb;
    unsigned head = *n;
    stamp[root] = gen;
    par[root] = -1;
    q[(*n)++] = root;
    while (head < *n) {
        int x = q[head++];
        if (x < nb) {
            for (int a = adj0[x]; a < adj0[x + 1]; ++a) {
                int y = nb + adj[a];
                if (y == par[x]) continue;
                if (stamp[y] == gen) return false;
                stamp[y] = gen;
                par[y] = x;
                q[(*n)++] = y;
            }
        }
        else {
            int ji = x - nb, bs[2] = {t.jb0[ji], t.jb1[ji]};
            for (int k = 0; k < 2; ++k) {
                int y = bs[k];
                if (y < 0 || y == par[x]) continue;
                if (stamp[y] == gen) return false;
                stamp[y] = gen;
                par[y] = x;
                q[(*n)++] = y;
            }
        }
    }
    return true;
}

// Solves the island's LCP into lambda (m values); false when the problem is not for this solver
// (not a forest, a pivot not definite, a findex to a row without bounds): nothing is changed then.
static bool SolveIsland(dxWorldProcessMemArena *memarena, dxBody *const *body, unsigned nb,
                        const dReal *invI, const dJointWithInfo1 *jointinfos, unsigned nj,
                        const unsigned *mindex, unsigned m, const dReal *J,
                        const dReal *pairsRhsCfm, const dReal *pairsLoHi, const int *findex,
                        dReal *lambda)
{
    Scratch &sc = tl_scratch;
    Tree t;
    t.nb = nb; t.nj = nj; t.m = m;
    const unsigned NN = nb + nj;

    // ---- integers of the structure (the support lists of B come later)
    const sizeint ni_fixed = (sizeint)4 * m + 4 * (sizeint)nj + 8 * (sizeint)NN + nb + 1 + 2 * (sizeint)nj + 2 * (sizeint)m + 2;
    if (sc.i.size() < ni_fixed) sc.i.resize(ni_fixed);
    int *ip = &sc.i[0];
    t.rowJoint = ip; ip += m;
    t.rowB = ip; ip += m;
    t.Brow = ip; ip += m;
    t.Urow = ip; ip += m;
    t.jU0 = ip; ip += nj;
    t.jNU = ip; ip += nj;
    t.jb0 = ip; ip += nj;
    t.jb1 = ip; ip += nj;
    t.ord = ip; ip += NN;
    t.qpos = ip; ip += NN;
    t.par = ip; ip += NN;
    t.dim = ip; ip += NN;
    t.voff = ip; ip += NN;
    int *seen = ip; ip += NN;
    int *adj0 = ip; ip += nb + 1;
    int *adj = ip; ip += 2 * nj;
    int *fB = ip; ip += m;
    int *sStart = ip; ip += m + 1;
    int *tmpq = ip; ip += NN;
    int *tmppar = ip; ip += NN;

    // ---- classify the rows
    unsigned nU = 0, nB = 0;
    for (unsigned ji = 0; ji < nj; ++ji) {
        const dxJoint *j = jointinfos[ji].joint;
        t.jb0[ji] = j->node[0].body->tag;
        t.jb1[ji] = j->node[1].body != NULL ? j->node[1].body->tag : -1;
        t.jU0[ji] = (int)nU;
        for (unsigned r = mindex[ji]; r < mindex[ji + 1]; ++r) {
            const dReal *lh = pairsLoHi + (sizeint)r * LHE__LO_HI_MAX;
            t.rowJoint[r] = (int)ji;
            if (lh[LHE_LO] == -dInfinity && lh[LHE_HI] == dInfinity && findex[r] < 0) {
                t.rowB[r] = -1;
                t.Urow[nU++] = (int)r;
            }
            else {
                t.rowB[r] = (int)nB;
                t.Brow[nB++] = (int)r;
            }
        }
        t.jNU[ji] = (int)nU - t.jU0[ji];
        if (t.jNU[ji] > NMAX) return false;
    }
    t.nU = nU; t.nB = nB;
    for (unsigned k = 0; k < nB; ++k) {      // a findex must name a bounded row (a contact normal)
        int f = findex[t.Brow[k]];
        if (f >= 0 && t.rowB[f] < 0) return false;
    }

    // ---- adjacency body -> joints with U rows, then breadth-first order from each root body
    for (unsigned b = 0; b <= nb; ++b) adj0[b] = 0;
    for (unsigned ji = 0; ji < nj; ++ji) {
        if (t.jNU[ji] == 0) continue;
        adj0[t.jb0[ji] + 1]++;
        if (t.jb1[ji] >= 0) adj0[t.jb1[ji] + 1]++;
    }
    for (unsigned b = 0; b < nb; ++b) adj0[b + 1] += adj0[b];
    for (unsigned b = 0; b < nb; ++b) seen[b] = adj0[b];   // fill cursor
    for (unsigned ji = 0; ji < nj; ++ji) {
        if (t.jNU[ji] == 0) continue;
        adj[seen[t.jb0[ji]]++] = (int)ji;
        if (t.jb1[ji] >= 0) adj[seen[t.jb1[ji]]++] = (int)ji;
    }
    // each component is rooted at its centre (the middle of a longest path), which keeps the paths
    // from the rows' bodies to the root short: a foot is 12 nodes from the torso, 24 from the other foot
    for (unsigned x = 0; x < NN; ++x) seen[x] = 0;
    unsigned N = 0;
    int gen = 0;
    for (unsigned first = 0; first < nb; ++first) {
        if (seen[first]) continue;
        unsigned n1 = 0;
        if (!Bfs(t, adj0, adj, (int)first, tmpq, &n1, tmppar, seen, ++gen)) return false;
        const int a = tmpq[n1 - 1];
        n1 = 0;
        if (!Bfs(t, adj0, adj, a, tmpq, &n1, tmppar, seen, ++gen)) return false;
        int c = tmpq[n1 - 1], len = 0;
        for (int x = c; tmppar[x] >= 0; x = tmppar[x]) len++;
        for (int k = 0; k < len / 2; ++k) c = tmppar[c];
        if (c >= (int)nb) c = t.jb0[c - (int)nb];
        if (!Bfs(t, adj0, adj, c, t.ord, &N, t.par, seen, ++gen)) return false;
    }
    t.N = N;
    for (unsigned q = 0; q < N; ++q) t.qpos[t.ord[q]] = (int)q;
    unsigned nv = 0;
    for (unsigned b = 0; b < nb; ++b) { t.dim[b] = 6; t.voff[b] = (int)nv; nv += 6; }
    for (unsigned ji = 0; ji < nj; ++ji) { t.dim[nb + ji] = t.jNU[ji]; t.voff[nb + ji] = (int)nv; nv += (unsigned)t.jNU[ji]; }
    t.nv = nv;

    // ---- the support of each bounded row in the tree: its bodies and all their ancestors
    // (y_k = L^-1 J_Bk' is zero elsewhere), listed root first
    for (unsigned x = 0; x < NN; ++x) seen[x] = -1;
    sizeint nsupp = 0;
    for (unsigned k = 0; k < nB; ++k) {
        int r = t.Brow[k], ji = t.rowJoint[r];
        sStart[k] = (int)nsupp;
        int starts[2] = {t.jb0[ji], t.jb1[ji]};
        for (int s = 0; s < 2; ++s)
            for (int x = starts[s]; x >= 0 && seen[x] != (int)k; x = t.par[x]) {
                seen[x] = (int)k;
                nsupp++;
            }
    }
    sStart[nB] = (int)nsupp;
    const sizeint ni_all = ni_fixed + 3 * nsupp + NN + 1;
    if (sc.i.size() < ni_all) {    // grow, then start again (resize may move the buffer)
        sc.i.resize(ni_all);
        return SolveIsland(memarena, body, nb, invI, jointinfos, nj, mindex, m, J, pairsRhsCfm, pairsLoHi, findex, lambda);
    }
    int *sNode = &sc.i[ni_fixed];
    int *bucket = sNode + nsupp, *rowOf = bucket + nsupp, *bucket0 = rowOf + nsupp;   // bucket0: NN + 1
    for (unsigned x = 0; x < NN; ++x) seen[x] = -1;
    for (unsigned k = 0; k < nB; ++k) {
        int r = t.Brow[k], ji = t.rowJoint[r], *list = sNode + sStart[k], n = 0;
        int starts[2] = {t.jb0[ji], t.jb1[ji]};
        for (int s = 0; s < 2; ++s)
            for (int x = starts[s]; x >= 0 && seen[x] != (int)k; x = t.par[x]) {
                seen[x] = (int)k;
                int at = n++;                           // insertion sort by position, root first
                while (at > 0 && t.qpos[list[at - 1]] > t.qpos[x]) { list[at] = list[at - 1]; at--; }
                list[at] = x;
            }
    }

    // ---- doubles
    const unsigned sskip = dPAD(nB);
    const sizeint nd = (sizeint)3 * NN * NMAX * NMAX + (sizeint)12 * nU + 2 * (sizeint)nv + nB
        + (sizeint)nB * sskip + (sizeint)PBX__MAX * nB + (sizeint)PLH__MAX * nB + 2 * NMAX * nsupp + 8;
    if (sc.r.size() < nd) sc.r.resize(nd);
    dReal *rp = &sc.r[0];
    t.D = rp; rp += (sizeint)NN * NMAX * NMAX;
    t.Dinv = rp; rp += (sizeint)NN * NMAX * NMAX;
    t.G = rp; rp += (sizeint)NN * NMAX * NMAX;
    t.JU0 = rp; rp += (sizeint)6 * nU;
    t.JU1 = rp; rp += (sizeint)6 * nU;
    dReal *v = rp; rp += nv;
    dReal *z0 = rp; rp += nv;
    dReal *rB = rp; rp += nB;
    dReal *S = rp; rp += (sizeint)nB * sskip;
    dReal *bx = rp; rp += (sizeint)PBX__MAX * nB;
    dReal *lh = rp; rp += (sizeint)PLH__MAX * nB;
    dReal *sY = rp; rp += (sizeint)NMAX * nsupp;
    dReal *sW = rp; rp += (sizeint)NMAX * nsupp;

    // ---- gather the U rows' Jacobians
    for (unsigned u = 0; u < nU; ++u) {
        const dReal *j0, *j1;
        int b0, b1;
        RowJ(t, mindex, J, t.Urow[u], &j0, &j1, &b0, &b1);
        for (int c = 0; c < 6; ++c) {
            t.JU0[u * 6 + c] = j0[c];
            t.JU1[u * 6 + c] = j1 != NULL ? j1[c] : REAL(0.0);
        }
    }

    // ---- the diagonal blocks of K: M for a body, -C_U for a joint
    for (unsigned q = 0; q < N; ++q) {
        int x = t.ord[q];
        dReal *D = t.D + (sizeint)x * NMAX * NMAX;
        for (int k = 0; k < NMAX * NMAX; ++k) D[k] = 0;
        if (x < (int)nb) {
            const dReal mass = REAL(1.0) / body[x]->invMass;   // M as ODE's M^-1 has it
            D[0 * NMAX + 0] = D[1 * NMAX + 1] = D[2 * NMAX + 2] = mass;
            dReal a[NMAX * NMAX], inertia[NMAX * NMAX];
            const dReal *ii = invI + (sizeint)x * dM3E__MAX;
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) a[r * NMAX + c] = ii[r * dV3E__MAX + c];
            if (!InvertDefinite<3>(a, inertia, REAL(1.0))) return false;
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) D[(3 + r) * NMAX + 3 + c] = inertia[r * NMAX + c];
        }
        else {
            int ji = x - (int)nb;
            for (int k = 0; k < t.jNU[ji]; ++k)
                D[k * NMAX + k] = -(pairsRhsCfm + (sizeint)t.Urow[t.jU0[ji] + k] * RCE__RHS_CFM_MAX)[RCE_CFM];
        }
    }

    // ---- block LDL', leaves first
    for (int q = (int)N - 1; q >= 0; --q) {
        int x = t.ord[q], n = t.dim[x], p = t.par[x];
        dReal *Di = t.Dinv + (sizeint)x * NMAX * NMAX;
        // a body's pivot is positive definite, a joint's negative definite
        if (!NodeInvert(n, t.D + (sizeint)x * NMAX * NMAX, Di, x < (int)nb ? REAL(1.0) : REAL(-1.0))) return false;
        if (p < 0) continue;
        dReal K[NMAX * NMAX];
        Coupling(t, x, p, K);
        EdgeFactorAny(n, t.dim[p], Di, K, t.G + (sizeint)x * NMAX * NMAX, t.D + (sizeint)p * NMAX * NMAX);
    }

    // ---- rhs_B' = rhs_B - A_BU A_UU^-1 rhs_U: K [z; x] = [0; -rhs_U] gives rhs_B + J_B z
    for (unsigned k = 0; k < 6 * nb; ++k) z0[k] = 0;
    for (unsigned u = 0; u < nU; ++u) z0[6 * nb + u] = -(pairsRhsCfm + (sizeint)t.Urow[u] * RCE__RHS_CFM_MAX)[RCE_RHS];
    Solve(t, z0);
    for (unsigned k = 0; k < nB; ++k) {
        const dReal *j0, *j1;
        int b0, b1, r = t.Brow[k];
        RowJ(t, mindex, J, r, &j0, &j1, &b0, &b1);
        dReal s = (pairsRhsCfm + (sizeint)r * RCE__RHS_CFM_MAX)[RCE_RHS];
        for (int c = 0; c < 6; ++c) s += j0[c] * z0[6 * b0 + c];
        if (j1 != NULL) for (int c = 0; c < 6; ++c) s += j1[c] * z0[6 * b1 + c];
        rB[k] = s;
    }

    // ---- S = J_B P J_B' + C_B = Y' D^-1 Y with Y = L^-1 [J_B'; 0]: each column of Y lives on its
    // row's support (the paths from its bodies to the root), so only those nodes are visited
    int *slot = seen;                                  // node -> index in the current support
    for (unsigned k = 0; k < nB; ++k) {
        const dReal *j0, *j1;
        int b0, b1;
        RowJ(t, mindex, J, t.Brow[k], &j0, &j1, &b0, &b1);
        const int *list = sNode + sStart[k], n = sStart[k + 1] - sStart[k];
        dReal *Y = sY + (sizeint)NMAX * sStart[k], *W = sW + (sizeint)NMAX * sStart[k];
        for (int a = 0; a < n; ++a) {
            slot[list[a]] = a;
            for (int c = 0; c < NMAX; ++c) Y[a * NMAX + c] = 0;
        }
        for (int c = 0; c < 6; ++c) Y[slot[b0] * NMAX + c] += j0[c];
        if (j1 != NULL) for (int c = 0; c < 6; ++c) Y[slot[b1] * NMAX + c] += j1[c];
        for (int a = n - 1; a >= 0; --a) {             // forward, leaves first
            int x = list[a], p = t.par[x];
            if (p >= 0) EdgeMulSubT(t.dim[x], t.dim[p], t.G + (sizeint)x * NMAX * NMAX, Y + a * NMAX, Y + slot[p] * NMAX);
        }
        for (int a = 0; a < n; ++a) {               // W = D^-1 Y, zero-padded to NMAX like Y
            const int d = t.dim[list[a]];
            NodeMul(d, t.Dinv + (sizeint)list[a] * NMAX * NMAX, Y + a * NMAX, W + a * NMAX);
            for (int c = d; c < NMAX; ++c) W[a * NMAX + c] = 0;
        }
    }
    // S_ik = sum over the nodes x both supports hold of y_i(x) . D_x^-1 y_k(x): node by node, over
    // the rows whose paths meet at x (all of them at the root, a leg's at its joints)
    int *cursor = seen;
    for (unsigned x = 0; x < NN; ++x) bucket0[x + 1] = 0;
    bucket0[0] = 0;
    for (sizeint e = 0; e < nsupp; ++e) bucket0[sNode[e] + 1]++;
    for (unsigned x = 0; x < NN; ++x) bucket0[x + 1] += bucket0[x];
    for (unsigned x = 0; x < NN; ++x) cursor[x] = bucket0[x];
    for (unsigned k = 0; k < nB; ++k)
        for (int e = sStart[k]; e < sStart[k + 1]; ++e) {
            bucket[cursor[sNode[e]]++] = e;     // rows in increasing k within a bucket
            rowOf[e] = (int)k;
        }
    for (unsigned k = 0; k < nB; ++k)
        for (unsigned i = 0; i <= k; ++i) S[(sizeint)k * sskip + i] = 0;
    for (unsigned x = 0; x < NN; ++x) {
        const int *bx0 = bucket + bucket0[x], nbx = bucket0[x + 1] - bucket0[x];
        for (int ia = 0; ia < nbx; ++ia) {
            const dReal *Ya = sY + (sizeint)NMAX * bx0[ia];
            dReal *Srow = S + (sizeint)rowOf[bx0[ia]] * sskip;
            for (int ib = 0; ib <= ia; ++ib) {
                const dReal *Wb = sW + (sizeint)NMAX * bx0[ib];
                dReal sum = 0;
                CPGWALK_UNROLL
                for (int c = 0; c < NMAX; ++c) sum += Ya[c] * Wb[c];   // zero beyond dim(x): exact
                Srow[rowOf[bx0[ib]]] += sum;
            }
        }
    }
    for (unsigned k = 0; k < nB; ++k) {
        for (unsigned i = 0; i < k; ++i) S[(sizeint)i * sskip + k] = S[(sizeint)k * sskip + i];
        S[(sizeint)k * sskip + k] += (pairsRhsCfm + (sizeint)t.Brow[k] * RCE__RHS_CFM_MAX)[RCE_CFM];
    }

    // ---- the bounded rows' LCP by ODE's Dantzig solver
    bool any_findex = false;
    for (unsigned k = 0; k < nB; ++k) {
        int r = t.Brow[k];
        bx[k * PBX__MAX + PBX_B] = rB[k];
        bx[k * PBX__MAX + PBX_X] = 0;
        lh[k * PLH__MAX + PLH_LO] = (pairsLoHi + (sizeint)r * LHE__LO_HI_MAX)[LHE_LO];
        lh[k * PLH__MAX + PLH_HI] = (pairsLoHi + (sizeint)r * LHE__LO_HI_MAX)[LHE_HI];
        fB[k] = findex[r] >= 0 ? t.rowB[findex[r]] : -1;
        if (fB[k] >= 0) any_findex = true;
    }
    if (nB > 0) {
        BEGIN_STATE_SAVE(memarena, reducedstate) {
            dxSolveLCP(memarena, nB, S, bx, NULL, 0, lh, any_findex ? fB : NULL);
        } END_STATE_SAVE(memarena, reducedstate);
    }

    // ---- lambda_U: K [z; lambda_U] = [-J_B' lambda_B; -rhs_U]
    for (unsigned q = 0; q < 6 * nb; ++q) v[q] = 0;
    for (unsigned u = 0; u < nU; ++u) v[6 * nb + u] = -(pairsRhsCfm + (sizeint)t.Urow[u] * RCE__RHS_CFM_MAX)[RCE_RHS];
    for (unsigned k = 0; k < nB; ++k) {
        const dReal *j0, *j1;
        int b0, b1;
        const dReal lk = bx[k * PBX__MAX + PBX_X];
        RowJ(t, mindex, J, t.Brow[k], &j0, &j1, &b0, &b1);
        for (int c = 0; c < 6; ++c) v[6 * b0 + c] -= lk * j0[c];
        if (j1 != NULL) for (int c = 0; c < 6; ++c) v[6 * b1 + c] -= lk * j1[c];
    }
    Solve(t, v);
    for (unsigned k = 0; k < nB; ++k) lambda[t.Brow[k]] = bx[k * PBX__MAX + PBX_X];
    for (unsigned u = 0; u < nU; ++u) lambda[t.Urow[u]] = v[6 * nb + u];
    for (unsigned r = 0; r < m; ++r)
        if (!(dFabs(lambda[r]) < dInfinity)) return false;   // also a NaN
    return true;
}

// A = J M^-1 J' + diag(cfm) for ODE's solver when the tree solver refused a problem whose A was
// not built (the stepper skips building it when the tree solver is on).
static void BuildA(dReal *A, unsigned m, dxBody *const *body, const dReal *invI,
                   const dJointWithInfo1 *jointinfos, unsigned nj, const unsigned *mindex,
                   const dReal *J, const dReal *pairsRhsCfm)
{
    const unsigned mskip = dPAD(m);
    for (sizeint k = 0; k < (sizeint)m * mskip; ++k) A[k] = 0;
    for (unsigned ji = 0; ji < nj; ++ji) {
        const dxJoint *jo = jointinfos[ji].joint;
        const unsigned ofs = mindex[ji], infom = mindex[ji + 1] - ofs;
        for (unsigned side = 0; side < 2; ++side) {
            const dxBody *b = jo->node[side].body;
            if (b == NULL) continue;
            const dReal *ii = invI + (sizeint)b->tag * dM3E__MAX;
            for (unsigned lr = 0; lr < infom; ++lr) {
                const dReal *jr = J + ((sizeint)ofs * 2 + side * infom + lr) * JME__MAX;
                dReal jm[6];
                for (int c = 0; c < 3; ++c) jm[c] = jr[c] * b->invMass;
                for (int c = 0; c < 3; ++c)
                    jm[3 + c] = ii[c * dV3E__MAX + 0] * jr[3] + ii[c * dV3E__MAX + 1] * jr[4] + ii[c * dV3E__MAX + 2] * jr[5];
                // every row (of any joint) that acts on the same body
                for (unsigned jk = 0; jk < nj; ++jk) {
                    const dxJoint *ok = jointinfos[jk].joint;
                    const unsigned ofs2 = mindex[jk], infom2 = mindex[jk + 1] - ofs2;
                    for (unsigned side2 = 0; side2 < 2; ++side2) {
                        if (ok->node[side2].body != b) continue;
                        for (unsigned lr2 = 0; lr2 < infom2; ++lr2) {
                            const dReal *js = J + ((sizeint)ofs2 * 2 + side2 * infom2 + lr2) * JME__MAX;
                            dReal s = 0;
                            for (int c = 0; c < 6; ++c) s += jm[c] * js[c];
                            A[(sizeint)(ofs + lr) * mskip + ofs2 + lr2] += s;
                        }
                    }
                }
            }
        }
    }
    for (unsigned r = 0; r < m; ++r) A[(sizeint)r * mskip + r] += (pairsRhsCfm + (sizeint)r * RCE__RHS_CFM_MAX)[RCE_CFM];
}

}   // namespace cpgwalk_tree

// Stage 1: whether this island goes to the tree solver, and whether A must still be built.
static void dxTreeLCP_Decide(dxStepperLocalContext *lc, const dxStepperProcessingCallContext *cc, unsigned m)
{
    const int mode = cc->m_world->tree_lcp_mode;
    lc->m_tree = 0;
    lc->m_skipA = 0;
    if (mode == dTREE_LCP_DANTZIG || m == 0 || cc->m_stepperAllowedThreads != 1) return;
    if (!cpgwalk_tree::IsForest(lc->m_jointinfos, lc->m_nj, cc->m_islandBodiesCount)) return;
    lc->m_tree = 1;
    lc->m_skipA = (mode == dTREE_LCP_CHECK) ? 0 : 1;
}

// Stage 3: lambda into pairsRhsLambda (the cfm slots), by the tree solver or ODE's.
static void dxTreeLCP_Stage3(dxWorldProcessMemArena *memarena, const dxStepperProcessingCallContext *cc,
                             const dxStepperLocalContext *lc)
{
    dxWorld *world = cc->m_world;
    dTreeLCPStats &st = world->tree_lcp_stats;
    const unsigned m = lc->m_m;
    dReal *pairsRhsLambda = lc->m_pairsRhsCfm;
    std::vector<dReal> &lam = cpgwalk_tree::tl_scratch.lambda;
    lam.resize(m);
    const bool ok = world->tree_lcp_mode != dTREE_LCP_REFUSE && cpgwalk_tree::SolveIsland(memarena, cc->m_islandBodiesStart, cc->m_islandBodiesCount,
        lc->m_invI, lc->m_jointinfos, lc->m_nj, lc->m_mindex, m, lc->m_J, lc->m_pairsRhsCfm,
        lc->m_pairsLoHi, lc->m_findex, &lam[0]);
    if (ok && lc->m_skipA) {
        for (unsigned r = 0; r < m; ++r) (pairsRhsLambda + (sizeint)r * RLE__RHS_LAMBDA_MAX)[RLE_LAMBDA] = lam[r];
        st.tree++;
        return;
    }
    if (lc->m_skipA)
        cpgwalk_tree::BuildA(lc->m_A, m, cc->m_islandBodiesStart, lc->m_invI, lc->m_jointinfos, lc->m_nj,
                             lc->m_mindex, lc->m_J, lc->m_pairsRhsCfm);
    dxSolveLCP(memarena, m, lc->m_A, pairsRhsLambda, NULL, lc->m_nub, lc->m_pairsLoHi, lc->m_findex);
    if (!ok) {
        st.fallbacks++;
        return;
    }
    // dTREE_LCP_CHECK: compare, then go on with the tree's lambda
    dReal dmax = 0, lmax = 0;
    for (unsigned r = 0; r < m; ++r) {
        dReal *x = pairsRhsLambda + (sizeint)r * RLE__RHS_LAMBDA_MAX + RLE_LAMBDA;
        dReal d = dFabs(lam[r] - *x);
        if (d > dmax) dmax = d;
        if (dFabs(*x) > lmax) lmax = dFabs(*x);
        *x = lam[r];
    }
    st.checks++;
    st.tree++;
    if (dmax > st.max_abs_diff) st.max_abs_diff = dmax;
    if (lmax > 0 && dmax / lmax > st.max_rel_diff) st.max_rel_diff = dmax / lmax;
}

void dWorldSetTreeLCP(dWorldID w, int mode)
{
    dAASSERT(w);
    dUASSERT(mode >= dTREE_LCP_DANTZIG && mode <= dTREE_LCP_REFUSE, "bad tree LCP mode");
    w->tree_lcp_mode = mode;
}

int dWorldGetTreeLCP(dWorldID w)
{
    dAASSERT(w);
    return w->tree_lcp_mode;
}

void dWorldGetTreeLCPStats(dWorldID w, dTreeLCPStats *out)
{
    dAASSERT(w && out);
    *out = w->tree_lcp_stats;
}

void dWorldResetTreeLCPStats(dWorldID w)
{
    dAASSERT(w);
    memset(&w->tree_lcp_stats, 0, sizeof w->tree_lcp_stats);
}
