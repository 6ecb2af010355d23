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
    std::vector<dReal> r;
    std::vector<int> i;
    std::vector<dReal> lambda;
};
static thread_local Scratch tl_scratch;

// ---------------------------------------------------------------- small dense blocks (stride NMAX)

// Cholesky factor l (lower) of the leading n x n of a symmetric a; false unless positive definite.
static bool Chol(const dReal *a, dReal *l, int n)
{
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j <= i; ++j) {
            dReal s = a[i * NMAX + j];
            for (int k = 0; k < j; ++k) s -= l[i * NMAX + k] * l[j * NMAX + k];
            if (i == j) {
                if (!(s > 0)) return false;   // also a NaN
                l[i * NMAX + i] = dSqrt(s);
            }
            else {
                l[i * NMAX + j] = s / l[j * NMAX + j];
            }
        }
    }
    return true;
}

// inv = sign * (l l')^-1, full symmetric n x n.
static void CholInverse(const dReal *l, dReal *inv, int n, dReal sign)
{
    dReal w[NMAX * NMAX];   // w = l^-1, lower
    for (int j = 0; j < n; ++j) {
        for (int i = j; i < n; ++i) {
            dReal s = (i == j) ? REAL(1.0) : REAL(0.0);
            for (int k = j; k < i; ++k) s -= l[i * NMAX + k] * w[k * NMAX + j];
            w[i * NMAX + j] = s / l[i * NMAX + i];
        }
    }
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j <= i; ++j) {
            dReal s = 0;
            for (int k = i; k < n; ++k) s += w[k * NMAX + i] * w[k * NMAX + j];
            inv[i * NMAX + j] = inv[j * NMAX + i] = sign * s;
        }
    }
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
    // sizes
    unsigned nb, nj, m, nU, nB, N, nv;
    // rows
    int *rowJoint;    // m: the joint of each row
    int *rowB;        // m: index in B, or -1 for a row of U
    int *Brow;        // nB: the row of each index of B
    int *Urow;        // nU: the row of each index of U (grouped by joint)
    int *jU0, *jNU;   // nj: first index in U and count of a joint's U rows
    int *jb0, *jb1;   // nj: body tags (jb1 = -1: the environment)
    // nodes: id < nb is body id, id >= nb is joint id - nb (only joints with U rows)
    int *ord;         // N: breadth-first order from the roots
    int *par;         // nb + nj: parent node id, -1 for a root
    int *dim, *voff;  // nb + nj: block size, offset in a node vector
    // blocks (per node id, NMAX x NMAX each)
    dReal *D, *Dinv, *G;
    dReal *JU0, *JU1; // nU x 6: a U row's Jacobian for body 0 and body 1 (0 if none)
    dReal *v, *z0, *rB, *S, *bx, *lh;
    int *fB;
    unsigned sskip;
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

// v <- K^-1 v through the factorisation (K = L D L', L_px = K_px D_x^-1, G_x = D_x^-1 K_xp).
static void Solve(const Tree &t, dReal *v)
{
    for (int q = (int)t.N - 1; q >= 0; --q) {      // forward, leaves first: v_p -= G_x' v_x
        int x = t.ord[q], p = t.par[x];
        if (p < 0) continue;
        const dReal *G = t.G + (sizeint)x * NMAX * NMAX, *vx = v + t.voff[x];
        dReal *vp = v + t.voff[p];
        int n = t.dim[x], np = t.dim[p];
        for (int a = 0; a < np; ++a) {
            dReal s = 0;
            for (int i = 0; i < n; ++i) s += G[i * NMAX + a] * vx[i];
            vp[a] -= s;
        }
    }
    for (unsigned q = 0; q < t.N; ++q) {           // diagonal: v_x = D_x^-1 v_x
        int x = t.ord[q], n = t.dim[x];
        const dReal *Di = t.Dinv + (sizeint)x * NMAX * NMAX;
        dReal *vx = v + t.voff[x], tmp[NMAX];
        for (int i = 0; i < n; ++i) {
            dReal s = 0;
            for (int k = 0; k < n; ++k) s += Di[i * NMAX + k] * vx[k];
            tmp[i] = s;
        }
        for (int i = 0; i < n; ++i) vx[i] = tmp[i];
    }
    for (unsigned q = 0; q < t.N; ++q) {           // backward, roots first: v_x -= G_x v_p
        int x = t.ord[q], p = t.par[x];
        if (p < 0) continue;
        const dReal *G = t.G + (sizeint)x * NMAX * NMAX, *vp = v + t.voff[p];
        dReal *vx = v + t.voff[x];
        int n = t.dim[x], np = t.dim[p];
        for (int i = 0; i < n; ++i) {
            dReal s = 0;
            for (int a = 0; a < np; ++a) s += G[i * NMAX + a] * vp[a];
            vx[i] -= s;
        }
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

    // ---- integers
    sc.i.resize((sizeint)4 * m + 4 * nj + 5 * NN + nb + 1 + 2 * nj + 8);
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
    t.par = ip; ip += NN;
    t.dim = ip; ip += NN;
    t.voff = ip; ip += NN;
    int *seen = ip; ip += NN;
    int *adj0 = ip; ip += nb + 1;
    int *adj = ip; ip += 2 * nj;
    t.fB = t.Brow;   // reassigned below (room for nB ints is taken from Urow's tail: see fB)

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
    for (unsigned x = 0; x < NN; ++x) seen[x] = 0;
    unsigned N = 0;
    for (unsigned root = 0; root < nb; ++root) {
        if (seen[root]) continue;
        seen[root] = 1;
        t.par[root] = -1;
        unsigned head = N;
        t.ord[N++] = (int)root;
        while (head < N) {
            int x = t.ord[head++];
            if (x < (int)nb) {
                for (int a = adj0[x]; a < adj0[x + 1]; ++a) {
                    int y = (int)nb + adj[a];
                    if (y == t.par[x]) continue;
                    if (seen[y]) return false;   // a loop
                    seen[y] = 1;
                    t.par[y] = x;
                    t.ord[N++] = y;
                }
            }
            else {
                int ji = x - (int)nb, bs[2] = {t.jb0[ji], t.jb1[ji]};
                for (int k = 0; k < 2; ++k) {
                    int y = bs[k];
                    if (y < 0 || y == t.par[x]) continue;
                    if (seen[y]) return false;
                    seen[y] = 1;
                    t.par[y] = x;
                    t.ord[N++] = y;
                }
            }
        }
    }
    t.N = N;
    unsigned nv = 0;
    for (unsigned b = 0; b < nb; ++b) { t.dim[b] = 6; t.voff[b] = (int)nv; nv += 6; }
    for (unsigned ji = 0; ji < nj; ++ji) { t.dim[nb + ji] = t.jNU[ji]; t.voff[nb + ji] = (int)nv; nv += (unsigned)t.jNU[ji]; }
    t.nv = nv;

    // ---- doubles
    const unsigned sskip = dPAD(nB);
    t.sskip = sskip;
    sc.r.resize((sizeint)3 * NN * NMAX * NMAX + (sizeint)12 * nU + 2 * nv + 2 * nB + (sizeint)nB * sskip
                + (sizeint)PBX__MAX * nB + (sizeint)PLH__MAX * nB + (nB + 1) / 2 + 8);
    dReal *rp = &sc.r[0];
    t.D = rp; rp += (sizeint)NN * NMAX * NMAX;
    t.Dinv = rp; rp += (sizeint)NN * NMAX * NMAX;
    t.G = rp; rp += (sizeint)NN * NMAX * NMAX;
    t.JU0 = rp; rp += (sizeint)6 * nU;
    t.JU1 = rp; rp += (sizeint)6 * nU;
    t.v = rp; rp += nv;
    t.z0 = rp; rp += nv;
    t.rB = rp; rp += nB;
    t.S = rp; rp += (sizeint)nB * sskip;
    t.bx = rp; rp += (sizeint)PBX__MAX * nB;
    t.lh = rp; rp += (sizeint)PLH__MAX * nB;
    t.fB = (int *)(void *)rp;   // nB ints in the tail (room for them reserved above)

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
            dReal a[NMAX * NMAX], l[NMAX * NMAX], inertia[NMAX * NMAX];
            const dReal *ii = invI + (sizeint)x * dM3E__MAX;
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) a[r * NMAX + c] = ii[r * dV3E__MAX + c];
            if (!Chol(a, l, 3)) return false;
            CholInverse(l, inertia, 3, REAL(1.0));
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
        dReal *D = t.D + (sizeint)x * NMAX * NMAX, *Di = t.Dinv + (sizeint)x * NMAX * NMAX;
        dReal l[NMAX * NMAX];
        if (x < (int)nb) {
            if (!Chol(D, l, n)) return false;
            CholInverse(l, Di, n, REAL(1.0));
        }
        else {   // a joint's pivot is negative definite: factor -D
            dReal a[NMAX * NMAX];
            for (int k = 0; k < NMAX * NMAX; ++k) a[k] = -D[k];
            if (!Chol(a, l, n)) return false;
            CholInverse(l, Di, n, REAL(-1.0));
        }
        if (p < 0) continue;
        int np = t.dim[p];
        dReal K[NMAX * NMAX];
        Coupling(t, x, p, K);
        dReal *G = t.G + (sizeint)x * NMAX * NMAX, *Dp = t.D + (sizeint)p * NMAX * NMAX;
        for (int i = 0; i < n; ++i)            // G = D_x^-1 K_xp
            for (int a = 0; a < np; ++a) {
                dReal s = 0;
                for (int k = 0; k < n; ++k) s += Di[i * NMAX + k] * K[k * NMAX + a];
                G[i * NMAX + a] = s;
            }
        for (int a = 0; a < np; ++a)           // D_p -= K_xp' G
            for (int c = 0; c <= a; ++c) {
                dReal s = 0;
                for (int k = 0; k < n; ++k) s += K[k * NMAX + a] * G[k * NMAX + c];
                Dp[a * NMAX + c] -= s;
                if (c != a) Dp[c * NMAX + a] -= s;
            }
    }

    // ---- rhs_B' = rhs_B - A_BU A_UU^-1 rhs_U: K [z; x] = [0; -rhs_U] gives rhs_B + J_B z
    for (unsigned k = 0; k < nv; ++k) t.z0[k] = 0;
    for (unsigned u = 0; u < nU; ++u)
        t.z0[t.voff[nb + t.rowJoint[t.Urow[u]]] + (int)u - t.jU0[t.rowJoint[t.Urow[u]]]] =
            -(pairsRhsCfm + (sizeint)t.Urow[u] * RCE__RHS_CFM_MAX)[RCE_RHS];
    Solve(t, t.z0);
    for (unsigned k = 0; k < nB; ++k) {
        const dReal *j0, *j1;
        int b0, b1, r = t.Brow[k];
        RowJ(t, mindex, J, r, &j0, &j1, &b0, &b1);
        dReal s = (pairsRhsCfm + (sizeint)r * RCE__RHS_CFM_MAX)[RCE_RHS];
        for (int c = 0; c < 6; ++c) s += j0[c] * t.z0[t.voff[b0] + c];
        if (j1 != NULL) for (int c = 0; c < 6; ++c) s += j1[c] * t.z0[t.voff[b1] + c];
        t.rB[k] = s;
    }

    // ---- S = J_B P J_B' + C_B, one column per solve of K [z; x] = [J_B' e_k; 0]
    for (unsigned k = 0; k < nB; ++k) {
        const dReal *j0, *j1;
        int b0, b1;
        RowJ(t, mindex, J, t.Brow[k], &j0, &j1, &b0, &b1);
        for (unsigned q = 0; q < nv; ++q) t.v[q] = 0;
        for (int c = 0; c < 6; ++c) t.v[t.voff[b0] + c] += j0[c];
        if (j1 != NULL) for (int c = 0; c < 6; ++c) t.v[t.voff[b1] + c] += j1[c];
        Solve(t, t.v);
        for (unsigned i = k; i < nB; ++i) {
            const dReal *i0, *i1;
            int c0, c1;
            RowJ(t, mindex, J, t.Brow[i], &i0, &i1, &c0, &c1);
            dReal s = 0;
            for (int c = 0; c < 6; ++c) s += i0[c] * t.v[t.voff[c0] + c];
            if (i1 != NULL) for (int c = 0; c < 6; ++c) s += i1[c] * t.v[t.voff[c1] + c];
            t.S[(sizeint)i * sskip + k] = s;
            t.S[(sizeint)k * sskip + i] = s;
        }
        t.S[(sizeint)k * sskip + k] += (pairsRhsCfm + (sizeint)t.Brow[k] * RCE__RHS_CFM_MAX)[RCE_CFM];
    }

    // ---- the bounded rows' LCP by ODE's Dantzig solver
    bool any_findex = false;
    for (unsigned k = 0; k < nB; ++k) {
        int r = t.Brow[k];
        t.bx[k * PBX__MAX + PBX_B] = t.rB[k];
        t.bx[k * PBX__MAX + PBX_X] = 0;
        t.lh[k * PLH__MAX + PLH_LO] = (pairsLoHi + (sizeint)r * LHE__LO_HI_MAX)[LHE_LO];
        t.lh[k * PLH__MAX + PLH_HI] = (pairsLoHi + (sizeint)r * LHE__LO_HI_MAX)[LHE_HI];
        t.fB[k] = findex[r] >= 0 ? t.rowB[findex[r]] : -1;
        if (t.fB[k] >= 0) any_findex = true;
    }
    if (nB > 0) {
        BEGIN_STATE_SAVE(memarena, reducedstate) {
            dxSolveLCP(memarena, nB, t.S, t.bx, NULL, 0, t.lh, any_findex ? t.fB : NULL);
        } END_STATE_SAVE(memarena, reducedstate);
    }

    // ---- lambda_U: K [z; lambda_U] = [-J_B' lambda_B; -rhs_U]
    for (unsigned q = 0; q < nv; ++q) t.v[q] = 0;
    for (unsigned u = 0; u < nU; ++u)
        t.v[t.voff[nb + t.rowJoint[t.Urow[u]]] + (int)u - t.jU0[t.rowJoint[t.Urow[u]]]] =
            -(pairsRhsCfm + (sizeint)t.Urow[u] * RCE__RHS_CFM_MAX)[RCE_RHS];
    for (unsigned k = 0; k < nB; ++k) {
        const dReal *j0, *j1;
        int b0, b1;
        const dReal lk = t.bx[k * PBX__MAX + PBX_X];
        RowJ(t, mindex, J, t.Brow[k], &j0, &j1, &b0, &b1);
        for (int c = 0; c < 6; ++c) t.v[t.voff[b0] + c] -= lk * j0[c];
        if (j1 != NULL) for (int c = 0; c < 6; ++c) t.v[t.voff[b1] + c] -= lk * j1[c];
    }
    Solve(t, t.v);
    for (unsigned k = 0; k < nB; ++k) lambda[t.Brow[k]] = t.bx[k * PBX__MAX + PBX_X];
    for (unsigned u = 0; u < nU; ++u) {
        int r = t.Urow[u], ji = t.rowJoint[r];
        lambda[r] = t.v[t.voff[nb + ji] + (int)u - t.jU0[ji]];
    }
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
    lc->m_skipA = (mode == dTREE_LCP_TREE) ? 1 : 0;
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
    const bool ok = cpgwalk_tree::SolveIsland(memarena, cc->m_islandBodiesStart, cc->m_islandBodiesCount,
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
    dUASSERT(mode >= dTREE_LCP_DANTZIG && mode <= dTREE_LCP_CHECK, "bad tree LCP mode");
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
