/* Phase-2 loop of the primal active-set QP (groundstation/mpc/qp.py), compiled.
 *
 * The algorithm is the one documented in qp.py: per iteration, the equality-constrained
 * QP on the free variables F with the working rows W,
 *     [ H_FF   A_WF^T ] [ p_F ]   [ -(H x + g)_F ]
 *     [ A_WF   0      ] [ lam ] = [  0           ]
 * solved by LU with partial pivoting (the first largest |entry| of the column, as LAPACK
 * dgetrf); a pivot below m eps max|K| or a non-finite solution (a rank-deficient working set,
 * e.g. linearly dependent terminal-constraint rows on the free variables) falls back to
 * the minimum-norm solution (``solve_min_norm``: rank-revealing LU with complete
 * pivoting, numpy lstsq's relative cut-off m eps). p = 0: multiplier signs
 * (drop the most negative bound or inequality multiplier); else the ratio test and a
 * blocking bound or row joins the working set.
 *
 * One Python call per QP (no numpy C API: plain buffers of float64 / int8 / int64),
 * so that the per-iteration cost is the arithmetic, not numpy's per-call overhead.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* Minimum-norm solution of the rank-deficient system K y = b (K m x m row-major, not
 * changed): LU with complete pivoting P K Q = L U, numerical rank r = the pivots above
 * m eps |u_00| (numpy lstsq's cut-off, on the pivots instead of singular values); the
 * basic solution y_b = Q [U11^-1 c_1; 0] (c = L^-1 P b); the null space of K is
 * Q [-U11^-1 U12; I]; y = y_b minus its projection on that null space (the minimum-norm
 * solution of a consistent system lies in null(K)^perp). work: 2 m^2 + 3 m doubles. */
static void solve_min_norm(int m, const double *K0, const double *b0, double *y, double *work)
{
    double *U = work, *N = work + m * m, *c = N + m * m, *t = c + m;
    int *perm = (int *)(t + m);     /* column permutation Q (m ints fit in m doubles) */
    int i, j, k, r;
    memcpy(U, K0, sizeof(double) * m * m);
    memcpy(c, b0, sizeof(double) * m);
    for (j = 0; j < m; j++)
        perm[j] = j;
    double u00 = 0.0;
    for (k = 0; k < m; k++) {
        int pi = k, pj = k;
        double amax = -1.0;
        for (i = k; i < m; i++)
            for (j = k; j < m; j++)
                if (fabs(U[i * m + j]) > amax) {
                    amax = fabs(U[i * m + j]);
                    pi = i;
                    pj = j;
                }
        if (k == 0)
            u00 = amax;
        if (!(amax > m * DBL_EPSILON * u00))
            break;
        if (pi != k) {
            for (j = 0; j < m; j++) {
                double tt = U[k * m + j];
                U[k * m + j] = U[pi * m + j];
                U[pi * m + j] = tt;
            }
            double tt = c[k];
            c[k] = c[pi];
            c[pi] = tt;
        }
        if (pj != k) {
            for (i = 0; i < m; i++) {
                double tt = U[i * m + k];
                U[i * m + k] = U[i * m + pj];
                U[i * m + pj] = tt;
            }
            int ti = perm[k];
            perm[k] = perm[pj];
            perm[pj] = ti;
        }
        double inv = 1.0 / U[k * m + k];
        for (i = k + 1; i < m; i++) {
            double l = U[i * m + k] * inv;
            for (j = k + 1; j < m; j++)
                U[i * m + j] -= l * U[k * m + j];
            c[i] -= l * c[k];
        }
    }
    r = k;
    /* basic solution */
    for (i = m - 1; i >= 0; i--) {
        double s = 0.0;
        if (i < r) {
            s = c[i];
            for (j = i + 1; j < r; j++)
                s -= U[i * m + j] * t[j];
            s /= U[i * m + i];
        }
        t[i] = s;
    }
    for (i = 0; i < m; i++)
        y[perm[i]] = t[i];
    /* null vectors n_q = Q [w; e_q], U11 w = -U12[:, q], orthonormalised (modified
       Gram-Schmidt), and their components removed from y */
    int nn = m - r;
    for (int q = 0; q < nn; q++) {
        for (i = m - 1; i >= 0; i--) {
            double s;
            if (i >= r)
                s = (i == r + q) ? 1.0 : 0.0;
            else {
                s = -U[i * m + r + q];
                for (j = i + 1; j < r; j++)
                    s -= U[i * m + j] * t[j];
                s /= U[i * m + i];
            }
            t[i] = s;
        }
        double *nq = N + q * m;
        for (i = 0; i < m; i++)
            nq[perm[i]] = t[i];
        for (int o = 0; o < q; o++) {
            double d = 0.0;
            for (i = 0; i < m; i++)
                d += N[o * m + i] * nq[i];
            for (i = 0; i < m; i++)
                nq[i] -= d * N[o * m + i];
        }
        double nrm = 0.0;
        for (i = 0; i < m; i++)
            nrm += nq[i] * nq[i];
        nrm = sqrt(nrm);
        for (i = 0; i < m; i++)
            nq[i] /= nrm;
        double d = 0.0;
        for (i = 0; i < m; i++)
            d += nq[i] * y[i];
        for (i = 0; i < m; i++)
            y[i] -= d * nq[i];
    }
}

/* Solve K y = b (K m x m row-major). K and b are destroyed; y gets the solution. */
static void kkt_solve(int m, double *K, double *b, double *y, const double *K0, const double *b0,
                      double *work)
{
    int k, i, j, singular = 0;
    double kmax = 0.0;
    for (i = 0; i < m * m; i++)
        if (fabs(K[i]) > kmax)
            kmax = fabs(K[i]);
    /* numerically singular: a pivot at most m eps max|K| (the relative size below which
       numpy's lstsq drops singular values). Measured over the bench solves (numpy LU):
       the singular working sets give pivots <= 2.4e-18 max|K|, all others >= 6.9e-7. */
    double pmin = m * DBL_EPSILON * kmax;
    for (k = 0; k < m; k++) {
        int piv = k;
        double amax = fabs(K[k * m + k]);
        for (i = k + 1; i < m; i++)
            if (fabs(K[i * m + k]) > amax) {
                amax = fabs(K[i * m + k]);
                piv = i;
            }
        if (!(amax > pmin)) {
            singular = 1;
            break;
        }
        if (piv != k) {
            for (j = 0; j < m; j++) {
                double t = K[k * m + j];
                K[k * m + j] = K[piv * m + j];
                K[piv * m + j] = t;
            }
            double t = b[k];
            b[k] = b[piv];
            b[piv] = t;
        }
        double inv = 1.0 / K[k * m + k];
        for (i = k + 1; i < m; i++) {
            double l = K[i * m + k] * inv;
            if (l == 0.0)
                continue;
            double *ri = K + i * m, *rk = K + k * m;
            for (j = k + 1; j < m; j++)
                ri[j] -= l * rk[j];
            b[i] -= l * b[k];
        }
    }
    if (!singular) {
        for (i = m - 1; i >= 0; i--) {
            double s = b[i];
            for (j = i + 1; j < m; j++)
                s -= K[i * m + j] * y[j];
            y[i] = s / K[i * m + i];
        }
        for (i = 0; i < m; i++)
            if (!isfinite(y[i])) {
                singular = 1;
                break;
            }
    }
    if (singular)
        solve_min_norm(m, K0, b0, y, work);
}

static int check_len(Py_buffer *b, Py_ssize_t n, Py_ssize_t item, const char *name)
{
    if (b->len != n * item) {
        PyErr_Format(PyExc_ValueError, "_qpcore.active_set: %s has %zd bytes, expected %zd", name, b->len,
                     n * item);
        return 0;
    }
    return 1;
}

/* The phase-2 loop (see the top of this file) on caller-owned arrays: x, side, W, lam are
 * updated in place, *nW_io is the working-set size. Returns -1 if out of memory, else 0
 * with the iteration count, whether it converged, and how many multipliers lam holds. */
static int run_loop(const double *H, const double *g, const double *Ae, const double *Ai, const double *bi,
                    const double *lo, const double *hi, double *x, int8_t *side, int64_t *W, double *lam, int n,
                    int ne, int ni, int max_iter, double tol, int *nW_io, int *it_out, int *ok_out, int *nlam_out)
{
    int nW = *nW_io;
    double *work = NULL;
    int M = n + ne + ni; /* largest KKT dimension */
    size_t nwork = (size_t)4 * M * M + (size_t)14 * M + 16;
    work = malloc(nwork * sizeof(double));
    if (!work)
        return -1;
    double *K = work, *K0 = K + M * M, *svd = K0 + M * M; /* solve_min_norm: 2 M^2 + 3 M */
    double *rhs = svd + 2 * M * M + 3 * M, *rhs0 = rhs + M, *sol = rhs0 + M, *grad = sol + M, *p = grad + M;
    double *nu = p + M;
    int *idx = (int *)(nu + M); /* M ints fit in M doubles */
    char *inW = (char *)(nu + 2 * M);
    int it = 0, ok = 0, nlam = ne + nW, i, j, r;
    double gscale = 1.0;
    for (i = 0; i < n; i++)
        if (fabs(g[i]) + 1.0 > gscale)
            gscale = 1.0 + fabs(g[i]);
    while (it < max_iter) {
        it++;
        int nF = 0;
        for (i = 0; i < n; i++)
            if (side[i] == 0)
                idx[nF++] = i;
        int nWr = ne + nW, m = nF + nWr;
        for (i = 0; i < n; i++) {
            const double *hr = H + (size_t)i * n;
            double s = g[i];
            for (j = 0; j < n; j++)
                s += hr[j] * x[j];
            grad[i] = s;
        }
        for (int a = 0; a < nF; a++) {
            const double *hr = H + (size_t)idx[a] * n;
            double *kr = K + (size_t)a * m;
            for (int bb = 0; bb < nF; bb++)
                kr[bb] = hr[idx[bb]];
            rhs[a] = -grad[idx[a]];
        }
        for (r = 0; r < nWr; r++) {
            const double *ar = r < ne ? Ae + (size_t)r * n : Ai + (size_t)W[r - ne] * n;
            double *kr = K + (size_t)(nF + r) * m;
            for (int a = 0; a < nF; a++) {
                kr[a] = ar[idx[a]];
                K[(size_t)a * m + nF + r] = ar[idx[a]];
            }
            for (int c = 0; c < nWr; c++)
                kr[nF + c] = 0.0;
            rhs[nF + r] = 0.0;
        }
        memcpy(K0, K, sizeof(double) * m * m);
        memcpy(rhs0, rhs, sizeof(double) * m);
        kkt_solve(m, K, rhs, sol, K0, rhs0, svd);
        double pnorm = 0.0, xnorm = 0.0;
        for (i = 0; i < n; i++) {
            p[i] = 0.0;
            if (fabs(x[i]) > xnorm)
                xnorm = fabs(x[i]);
        }
        for (int a = 0; a < nF; a++) {
            p[idx[a]] = sol[a];
            if (fabs(sol[a]) > pnorm)
                pnorm = fabs(sol[a]);
        }
        for (r = 0; r < nWr; r++)
            lam[r] = sol[nF + r];
        nlam = nWr;
        if (pnorm <= tol * (1.0 + xnorm)) {
            /* multipliers at x: bounds nu_i = -side_i (grad + A_W^T lam)_i, inequality rows */
            for (i = 0; i < n; i++)
                nu[i] = grad[i];
            for (r = 0; r < nWr; r++) {
                const double *ar = r < ne ? Ae + (size_t)r * n : Ai + (size_t)W[r - ne] * n;
                for (i = 0; i < n; i++)
                    nu[i] += ar[i] * lam[r];
            }
            int jb = 0, ji = -1;
            double nub = 0.0, lmi = 0.0;
            for (i = 0; i < n; i++) {
                nu[i] = -(double)side[i] * nu[i];
                if (i == 0 || nu[i] < nub) {
                    nub = nu[i];
                    jb = i;
                }
            }
            for (r = 0; r < nW; r++)
                if (ji < 0 || lam[ne + r] < lmi) {
                    lmi = lam[ne + r];
                    ji = r;
                }
            double thr = -tol * gscale;
            if (nub >= thr && lmi >= thr) {
                ok = 1;
                break;
            }
            if (nub <= lmi)
                side[jb] = 0;
            else {
                for (r = ji; r < nW - 1; r++)
                    W[r] = W[r + 1];
                nW--;
            }
            continue;
        }
        /* ratio test over the moving free variables and the inactive inequality rows */
        double alpha = 1.0;
        int bkind = 0, bj = -1, bside = 0;
        double rmin = INFINITY;
        int km = -1;
        for (int a = 0; a < nF; a++) {
            double pm = sol[a];
            if (pm == 0.0)
                continue;
            int ii = idx[a];
            double ra = ((pm > 0 ? hi[ii] : lo[ii]) - x[ii]) / pm;
            if (km < 0 || ra < rmin) {
                rmin = ra;
                km = a;
            }
        }
        if (km >= 0 && rmin < alpha) {
            alpha = rmin > 0.0 ? rmin : 0.0;
            bkind = 1;
            bj = idx[km];
            bside = sol[km] > 0 ? 1 : -1;
        }
        if (ni) {
            memset(inW, 0, (size_t)ni);
            for (r = 0; r < nW; r++)
                inW[W[r]] = 1;
            double imin = INFINITY;
            int ki = -1;
            for (r = 0; r < ni; r++) {
                const double *ar = Ai + (size_t)r * n;
                double s = 0.0;
                for (i = 0; i < n; i++)
                    s += ar[i] * p[i];
                if (inW[r] || !(s > 1e-14 * pnorm))
                    continue;
                double ax = 0.0;
                for (i = 0; i < n; i++)
                    ax += ar[i] * x[i];
                double ra = (bi[r] - ax) / s;
                if (ki < 0 || ra < imin) {
                    imin = ra;
                    ki = r;
                }
            }
            if (ki >= 0 && imin < alpha) {
                alpha = imin > 0.0 ? imin : 0.0;
                bkind = 2;
                bj = ki;
            }
        }
        for (i = 0; i < n; i++)
            x[i] += alpha * p[i];
        if (bkind == 1) {
            side[bj] = (int8_t)bside;
            x[bj] = bside > 0 ? hi[bj] : lo[bj];
        } else if (bkind == 2) {
            W[nW++] = bj;
        }
    }
    free(work);
    *nW_io = nW;
    *it_out = it;
    *ok_out = ok;
    *nlam_out = nlam;
    return 0;
}

/* active_set(H, g, A_eq, A_in, b_in, lo, hi, x, side, W, lam, n, ne, ni, nW, max_iter, tol)
 * -> (iterations, converged, nW, n_lam). x (n), side (int8, n), W (int64, ni), lam
 * (ne + ni) are updated in place; lam[:n_lam] are the multipliers of the last solve. */
static PyObject *active_set(PyObject *self, PyObject *args)
{
    Py_buffer bH, bg, bAe, bAi, bbi, blo, bhi, bx, bs, bW, bl;
    int n, ne, ni, nW, max_iter;
    double tol;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*w*w*w*w*iiiiid", &bH, &bg, &bAe, &bAi, &bbi, &blo, &bhi, &bx, &bs,
                          &bW, &bl, &n, &ne, &ni, &nW, &max_iter, &tol))
        return NULL;
    PyObject *ret = NULL;
    if (!(check_len(&bH, (Py_ssize_t)n * n, 8, "H") && check_len(&bg, n, 8, "g") &&
          check_len(&bAe, (Py_ssize_t)ne * n, 8, "A_eq") && check_len(&bAi, (Py_ssize_t)ni * n, 8, "A_in") &&
          check_len(&bbi, ni, 8, "b_in") && check_len(&blo, n, 8, "lo") && check_len(&bhi, n, 8, "hi") &&
          check_len(&bx, n, 8, "x") && check_len(&bs, n, 1, "side") && check_len(&bW, ni, 8, "W") &&
          check_len(&bl, ne + ni, 8, "lam")))
        goto done;
    if (nW < 0 || nW > ni) {
        PyErr_SetString(PyExc_ValueError, "_qpcore.active_set: nW out of range");
        goto done;
    }
    const double *H = bH.buf, *g = bg.buf, *Ae = bAe.buf, *Ai = bAi.buf, *bi = bbi.buf;
    const double *lo = blo.buf, *hi = bhi.buf;
    double *x = bx.buf, *lam = bl.buf;
    int8_t *side = bs.buf;
    int64_t *W = bW.buf;
    int it = 0, ok = 0, nlam = 0, rc;
    Py_BEGIN_ALLOW_THREADS
    rc = run_loop(H, g, Ae, Ai, bi, lo, hi, x, side, W, lam, n, ne, ni, max_iter, tol, &nW, &it, &ok, &nlam);
    Py_END_ALLOW_THREADS
    if (rc < 0) {
        PyErr_NoMemory();
        goto done;
    }
    ret = Py_BuildValue("(iiii)", it, ok, nW, nlam);
done:
    PyBuffer_Release(&bH);
    PyBuffer_Release(&bg);
    PyBuffer_Release(&bAe);
    PyBuffer_Release(&bAi);
    PyBuffer_Release(&bbi);
    PyBuffer_Release(&blo);
    PyBuffer_Release(&bhi);
    PyBuffer_Release(&bx);
    PyBuffer_Release(&bs);
    PyBuffer_Release(&bW);
    PyBuffer_Release(&bl);
    return ret;
}


/* elastic_qp(H (n x n), g (n), J (ne x n), c (ne), nu, eps, lox (n), hix (n), z (n + 2 ne), lam (ne),
 *            n, ne, max_iter, tol, feas_tol) -> (iterations, status): the SQP's elastic QP
 *     min 1/2 p^T H p + g^T p + nu 1^T (s+ + s-) + eps/2 |s|^2
 *     s.t. J p - s+ + s- = -c,   lox <= p <= hix,   s >= 0
 * assembled here (variables z = [p, s+, s-]) and solved by the same loop from the start z
 * (updated in place to the solution; lam the multipliers of the equality rows), as
 * solve_qp would from that start. status: 0 optimal, 1 iteration cap, 2 the start is not
 * feasible (nothing solved: the caller runs solve_qp, whose phase 1 handles it). */
static PyObject *elastic_qp(PyObject *self, PyObject *args)
{
    Py_buffer b[10];
    double nu, eps, tol, feas_tol;
    int n, ne, max_iter;
    (void)self;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*ddy*y*w*w*iiidd", &b[0], &b[1], &b[2], &b[3], &nu, &eps, &b[4], &b[5],
                          &b[6], &b[7], &n, &ne, &max_iter, &tol, &feas_tol))
        return NULL;
    PyObject *ret = NULL;
    double *A = NULL;
    const int m = n + 2 * ne;
    if (!(check_len(&b[0], (Py_ssize_t)n * n, 8, "H") && check_len(&b[1], n, 8, "g") &&
          check_len(&b[2], (Py_ssize_t)ne * n, 8, "J") && check_len(&b[3], ne, 8, "c") &&
          check_len(&b[4], n, 8, "lox") && check_len(&b[5], n, 8, "hix") && check_len(&b[6], m, 8, "z") &&
          check_len(&b[7], ne, 8, "lam")))
        goto done;
    const double *H = b[0].buf, *g = b[1].buf, *J = b[2].buf, *c = b[3].buf, *lox = b[4].buf, *hix = b[5].buf;
    double *z = b[6].buf, *lam = b[7].buf;
    /* Hq (m x m), gq, Aeq (ne x m), lo, hi (m), side (m) in one block */
    size_t sz = (size_t)m * m + 3 * (size_t)m + (size_t)ne * m + (size_t)m + 1;
    A = calloc(sz, sizeof(double));
    if (!A) {
        PyErr_NoMemory();
        goto done;
    }
    double *Hq = A, *gq = Hq + (size_t)m * m, *lo = gq + m, *hi = lo + m, *Aeq = hi + m;
    int8_t *side = (int8_t *)(Aeq + (size_t)ne * m);
    int i, j;
    for (i = 0; i < n; i++)
        memcpy(Hq + (size_t)i * m, H + (size_t)i * n, sizeof(double) * n);
    for (i = n; i < m; i++)
        Hq[(size_t)i * m + i] = eps;
    for (i = 0; i < m; i++) {
        gq[i] = i < n ? g[i] : nu;
        lo[i] = i < n ? lox[i] : 0.0;
        hi[i] = i < n ? hix[i] : INFINITY;
    }
    for (i = 0; i < ne; i++) {
        memcpy(Aeq + (size_t)i * m, J + (size_t)i * n, sizeof(double) * n);
        Aeq[(size_t)i * m + n + i] = -1.0;
        Aeq[(size_t)i * m + n + ne + i] = 1.0;
    }
    /* feasibility of the start (solve_qp's test: max violation <= feas_tol) */
    double v = 0.0;
    for (i = 0; i < ne; i++) {
        double r = c[i];
        for (j = 0; j < m; j++)
            r += Aeq[(size_t)i * m + j] * z[j];
        if (fabs(r) > v)
            v = fabs(r);
    }
    for (i = 0; i < m; i++) {
        if (lo[i] - z[i] > v)
            v = lo[i] - z[i];
        if (z[i] - hi[i] > v)
            v = z[i] - hi[i];
    }
    if (!(v <= feas_tol)) {
        ret = Py_BuildValue("(ii)", 0, 2);
        goto done;
    }
    for (i = 0; i < m; i++)
        side[i] = z[i] <= lo[i] ? -1 : (z[i] >= hi[i] ? 1 : 0);
    int it = 0, ok = 0, nlam = 0, nW = 0, rc;
    int64_t Wd[1] = {0};
    double *lamb = malloc(sizeof(double) * (size_t)(ne > 0 ? ne : 1));
    if (!lamb) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    rc = run_loop(Hq, gq, Aeq, NULL, NULL, lo, hi, z, side, Wd, lamb, m, ne, 0, max_iter, tol, &nW, &it, &ok, &nlam);
    Py_END_ALLOW_THREADS
    if (rc < 0) {
        free(lamb);
        PyErr_NoMemory();
        goto done;
    }
    for (i = 0; i < ne; i++)
        lam[i] = nlam >= ne ? lamb[i] : 0.0;
    free(lamb);
    ret = Py_BuildValue("(ii)", it, ok ? 0 : 1);
done:
    free(A);
    for (int k = 0; k < 10; k++)
        if (b[k].obj)
            PyBuffer_Release(&b[k]);
    return ret;
}

static PyMethodDef methods[] = {
    {"active_set", active_set, METH_VARARGS, "Phase-2 active-set loop (see groundstation/mpc/qp.py)."},
    {"elastic_qp", elastic_qp, METH_VARARGS, "The SQP's elastic QP, assembled and solved (see sqp.qp_step)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_qpcore",
                                    "Compiled active-set QP loop of groundstation.mpc.qp.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__qpcore(void) { return PyModule_Create(&module); }
