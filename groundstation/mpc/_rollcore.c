/* Compiled kernels of the MPC rollout (groundstation/mpc/sensitivities.py).
 *
 * rollout3: the 3DOF horizon rollout with forward sensitivities, the arithmetic of the
 * plan matrices of sensitivities._plan3 / _trans_plan (theta and w affine in the
 * controls, r and v linear in the RK4 stage accelerations):
 *     th_s   = a0_s th_0 + b0_s w_0 + T_s . u                       (4 ns stages)
 *     acc_s  = (R(th_s) F_s + f_ext) / m,   F_s = sigma_s D u_j(s)
 *     r_j    = r_0 + TN_j v_0 + Cr_j . acc,   v_j = v_0 + Cv_j . acc
 *     th_j   = e0_j th_0 + e1_j w_0 + Te_j . u,   w_j = w0_j th_0 + w1_j w_0 + Tw_j . u
 * and with sensitivities d acc_s / du = dth_s T_s^T + [block j(s)] du_s,
 *     dth_s = R'(th_s) F_s / m,  du_s = R(th_s) D sigma_s / m,
 *     dr_j / du = Cr_j . d acc / du,  dv_j / du = Cv_j . d acc / du.
 * One Python call per rollout on plain float64 buffers (no numpy C API).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

static int need(Py_buffer *b, Py_ssize_t n, Py_ssize_t item, const char *name)
{
    if (b->len != n * item) {
        PyErr_Format(PyExc_ValueError, "_rollcore: %s has %zd bytes, expected %zd", name, b->len, n * item);
        return 0;
    }
    return 1;
}

/* rollout3(x0 (6), u (N), T (S x N), a0 (S), b0 (S), Cr (P x S), Cv (P x S), TN (P), Te (P x N),
 *          Tw (P x N), e0 (P), e1 (P), w0 (P), w1 (P), j4 (int64 S), sc4 (S), D (2 x m),
 *          f_ext (2), mass, P, m, sens, X out ((P+1) x 6), S out ((P+1) x 6 x N), dth out (S x 2),
 *          du out (S x 2 x m)) with S = 4 ns stages; S, dth, du are written only if sens. */
static PyObject *rollout3(PyObject *self, PyObject *args)
{
    Py_buffer b[24];
    double mass;
    int P, m, sens;
    (void)self;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*y*y*y*y*y*y*y*y*y*diiiw*w*w*w*", &b[0], &b[1], &b[2], &b[3],
                          &b[4], &b[5], &b[6], &b[7], &b[8], &b[9], &b[10], &b[11], &b[12], &b[13], &b[14], &b[15],
                          &b[16], &b[17], &mass, &P, &m, &sens, &b[18], &b[19], &b[20], &b[21]))
        return NULL;
    PyObject *ret = NULL;
    double *acc = NULL;
    const Py_ssize_t N = (Py_ssize_t)P * m, S = b[3].len / 8;
    if (!(need(&b[0], 6, 8, "x0") && need(&b[1], N, 8, "u") && need(&b[2], S * N, 8, "T") && need(&b[4], S, 8, "b0") &&
          need(&b[5], P * S, 8, "Cr") && need(&b[6], P * S, 8, "Cv") && need(&b[7], P, 8, "TN") &&
          need(&b[8], P * N, 8, "Te") && need(&b[9], P * N, 8, "Tw") && need(&b[10], P, 8, "e0") &&
          need(&b[11], P, 8, "e1") && need(&b[12], P, 8, "w0") && need(&b[13], P, 8, "w1") &&
          need(&b[14], S, 8, "j4") && need(&b[15], S, 8, "sc4") && need(&b[16], 2 * m, 8, "D") &&
          need(&b[17], 2, 8, "f_ext") && need(&b[18], (P + 1) * 6, 8, "X") &&
          (!sens || (need(&b[19], (P + 1) * 6 * N, 8, "S") && need(&b[20], S * 2, 8, "dth") &&
                     need(&b[21], S * 2 * m, 8, "du")))))
        goto done;
    const double *x0 = b[0].buf, *u = b[1].buf, *T = b[2].buf, *a0 = b[3].buf, *b0 = b[4].buf;
    const double *Cr = b[5].buf, *Cv = b[6].buf, *TN = b[7].buf, *Te = b[8].buf, *Tw = b[9].buf;
    const double *e0 = b[10].buf, *e1 = b[11].buf, *w0 = b[12].buf, *w1 = b[13].buf, *sc4 = b[15].buf;
    const int64_t *j4 = b[14].buf;
    const double *D = b[16].buf, *fx = b[17].buf;
    double *X = b[18].buf;
    acc = malloc(sizeof(double) * (size_t)(4 * S + 2 * S * N + 2 * m * (P > 0 ? P : 1)));
    if (!acc) {
        PyErr_NoMemory();
        goto done;
    }
    double *cs = acc + 2 * S;              /* cos, sin per stage (2 S) */
    double *dacc = cs + 2 * S;             /* (S, 2, N) */
    double *F = dacc + 2 * S * N;          /* body force per step (P, 2) */
    Py_ssize_t s, i, j;
    int k;
    for (j = 0; j < P; j++)
        for (k = 0; k < 2; k++) {
            double f = 0.0;
            for (i = 0; i < m; i++)
                f += D[k * m + i] * u[j * m + i];
            F[j * 2 + k] = f;
        }
    for (s = 0; s < S; s++) {
        const double *ts = T + s * N;
        double th = a0[s] * x0[4] + b0[s] * x0[5];
        for (i = 0; i < N; i++)
            th += ts[i] * u[i];
        double c = cos(th), sn = sin(th), sc = sc4[s];
        double F0 = F[j4[s] * 2] * sc, F1 = F[j4[s] * 2 + 1] * sc;
        cs[2 * s] = c;
        cs[2 * s + 1] = sn;
        acc[2 * s] = (c * F0 - sn * F1 + fx[0]) / mass;
        acc[2 * s + 1] = (sn * F0 + c * F1 + fx[1]) / mass;
    }
    memcpy(X, x0, 6 * sizeof(double));
    for (j = 0; j < P; j++) {
        double r0 = 0.0, r1 = 0.0, v0 = 0.0, v1 = 0.0, th = e0[j] * x0[4] + e1[j] * x0[5];
        double w = w0[j] * x0[4] + w1[j] * x0[5];
        for (s = 0; s < S; s++) {
            r0 += Cr[j * S + s] * acc[2 * s];
            r1 += Cr[j * S + s] * acc[2 * s + 1];
            v0 += Cv[j * S + s] * acc[2 * s];
            v1 += Cv[j * S + s] * acc[2 * s + 1];
        }
        for (i = 0; i < N; i++) {
            th += Te[j * N + i] * u[i];
            w += Tw[j * N + i] * u[i];
        }
        double *xj = X + (j + 1) * 6;
        xj[0] = x0[0] + TN[j] * x0[2] + r0;
        xj[1] = x0[1] + TN[j] * x0[3] + r1;
        xj[2] = x0[2] + v0;
        xj[3] = x0[3] + v1;
        xj[4] = th;
        xj[5] = w;
    }
    if (sens) {
        double *Sx = b[19].buf, *dth = b[20].buf, *du = b[21].buf;
        for (s = 0; s < S; s++) {
            double c = cs[2 * s], sn = cs[2 * s + 1], sc = sc4[s];
            double F0 = F[j4[s] * 2] * sc, F1 = F[j4[s] * 2 + 1] * sc;
            dth[2 * s] = (-sn * F0 - c * F1) / mass;
            dth[2 * s + 1] = (c * F0 - sn * F1) / mass;
            for (i = 0; i < m; i++) {
                double Dx = D[i], Dy = D[m + i], scm = sc / mass;
                du[(s * 2) * m + i] = (c * Dx - sn * Dy) * scm;
                du[(s * 2 + 1) * m + i] = (sn * Dx + c * Dy) * scm;
            }
            /* theta_s depends on the controls of the steps up to j(s) only: columns past
               (j(s) + 1) m of T_s and of d acc_s / du are zero (nz[s]) */
            const double *ts = T + s * N;
            double *d0 = dacc + (s * 2) * N, *d1 = dacc + (s * 2 + 1) * N;
            Py_ssize_t nzs = (j4[s] + 1) * m;
            for (i = 0; i < nzs; i++) {
                d0[i] = dth[2 * s] * ts[i];
                d1[i] = dth[2 * s + 1] * ts[i];
            }
            Py_ssize_t off = j4[s] * m;
            for (i = 0; i < m; i++) {
                d0[off + i] += du[(s * 2) * m + i];
                d1[off + i] += du[(s * 2 + 1) * m + i];
            }
        }
        memset(Sx, 0, sizeof(double) * 6 * N);
        for (j = 0; j < P; j++) {
            double *Sj = Sx + (j + 1) * 6 * N;
            memset(Sj, 0, sizeof(double) * 4 * N);
            for (s = 0; s < S; s++) {
                double cr = Cr[j * S + s], cv = Cv[j * S + s];
                const double *d0 = dacc + (s * 2) * N, *d1 = dacc + (s * 2 + 1) * N;
                Py_ssize_t nzs = (j4[s] + 1) * m;
                if (cr != 0.0)
                    for (i = 0; i < nzs; i++) {
                        Sj[i] += cr * d0[i];
                        Sj[N + i] += cr * d1[i];
                    }
                if (cv != 0.0)
                    for (i = 0; i < nzs; i++) {
                        Sj[2 * N + i] += cv * d0[i];
                        Sj[3 * N + i] += cv * d1[i];
                    }
            }
            memcpy(Sj + 4 * N, Te + j * N, sizeof(double) * N);
            memcpy(Sj + 5 * N, Tw + j * N, sizeof(double) * N);
        }
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(acc);
    for (k = 0; k < 22; k++)
        if (b[k].obj)
            PyBuffer_Release(&b[k]);
    return ret;
}


/* hessian3(Cr (P x S), Cv (P x S), Wr (P x 2), Wv (P x 2), T (S x N), dth (S x 2), du (S x 2 x m),
 *          j4 (int64 S), P, m, H out (N x N)): the 3DOF weighted Hessian of
 * sensitivities.weighted_hessian3,
 *     mu_s = sum_j Wr_j Cr[j, s] + Wv_j Cv[j, s],
 *     H = sum_s alpha_s t_s t_s^T + t_s b_s^T + b_s t_s^T  (b_s in the block of step j(s)),
 *     alpha_s = mu_s1 dth_s0 - mu_s0 dth_s1,   b_s = mu_s1 du_s0 - mu_s0 du_s1.
 * t_s is zero past column (j(s) + 1) m (theta_s depends on the steps up to j(s)). */
static PyObject *hessian3(PyObject *self, PyObject *args)
{
    Py_buffer b[9];
    int P, m;
    (void)self;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*iiw*", &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &b[6], &b[7], &P,
                          &m, &b[8]))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t N = (Py_ssize_t)P * m, S = b[5].len / 16;
    if (!(need(&b[0], P * S, 8, "Cr") && need(&b[1], P * S, 8, "Cv") && need(&b[2], 2 * P, 8, "Wr") &&
          need(&b[3], 2 * P, 8, "Wv") && need(&b[4], S * N, 8, "T") && need(&b[6], S * 2 * m, 8, "du") &&
          need(&b[7], S, 8, "j4") && need(&b[8], N * N, 8, "H")))
        goto done;
    const double *Cr = b[0].buf, *Cv = b[1].buf, *Wr = b[2].buf, *Wv = b[3].buf, *T = b[4].buf;
    const double *dth = b[5].buf, *du = b[6].buf;
    const int64_t *j4 = b[7].buf;
    double *H = b[8].buf;
    Py_ssize_t s, j, a, c, i;
    memset(H, 0, sizeof(double) * N * N);
    for (s = 0; s < S; s++) {
        double mu0 = 0.0, mu1 = 0.0;
        for (j = 0; j < P; j++) {
            mu0 += Cr[j * S + s] * Wr[2 * j] + Cv[j * S + s] * Wv[2 * j];
            mu1 += Cr[j * S + s] * Wr[2 * j + 1] + Cv[j * S + s] * Wv[2 * j + 1];
        }
        double alpha = mu1 * dth[2 * s] - mu0 * dth[2 * s + 1];
        const double *t = T + s * N;
        Py_ssize_t nz = (j4[s] + 1) * m, off = j4[s] * m;
        for (a = 0; a < nz; a++) {
            double ta = alpha * t[a];
            double *Ha = H + a * N;
            if (ta != 0.0)
                for (c = 0; c < nz; c++)
                    Ha[c] += ta * t[c];
            /* t_s b_s^T + b_s t_s^T */
            for (i = 0; i < m; i++) {
                double bi = mu1 * du[(s * 2) * m + i] - mu0 * du[(s * 2 + 1) * m + i];
                double v = t[a] * bi;
                Ha[off + i] += v;
                H[(off + i) * N + a] += v;
            }
        }
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int k = 0; k < 9; k++)
        if (b[k].obj)
            PyBuffer_Release(&b[k]);
    return ret;
}


/* att_sweep6(q0 (4), w0 (3), tau (P x 3), J (3), h (n_sub), sc (n_sub), normalize, P, n_sub,
 *            Z out (P n_sub 4 x 7), ends out (P x 7), norms out (P)): RK4 of the 6DOF attitude
 * (q, w) with the torque tau_j held over step j and scaled by sc_i in sub-step i,
 *     qdot = 0.5 Omega(w) q,   wdot = sc tau / J - (c_x w2 w3, c_y w3 w1, c_z w1 w2),
 *     c_x = (J_z - J_y) / J_x (cyclic);
 * Z holds the four RK4 stage points of every sub-step, ends the step ends (q renormalised
 * at each step end when ``normalize``; norms the norms before). The same stage points as
 * sensitivities._att_sweep6's Phi / M formulation (q's RK4 is linear given the rates). */
static void att_rhs(const double *z, const double *a, const double *cc, double *k)
{
    double q1 = z[0], q2 = z[1], q3 = z[2], q4 = z[3], w1 = z[4], w2 = z[5], w3 = z[6];
    k[0] = 0.5 * (w3 * q2 - w2 * q3 + w1 * q4);
    k[1] = 0.5 * (-w3 * q1 + w1 * q3 + w2 * q4);
    k[2] = 0.5 * (w2 * q1 - w1 * q2 + w3 * q4);
    k[3] = 0.5 * (-w1 * q1 - w2 * q2 - w3 * q3);
    k[4] = a[0] - cc[0] * w2 * w3;
    k[5] = a[1] - cc[1] * w3 * w1;
    k[6] = a[2] - cc[2] * w1 * w2;
}

static PyObject *att_sweep6(PyObject *self, PyObject *args)
{
    Py_buffer b[9];
    int normalize, P, n_sub;
    (void)self;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*iiiw*w*w*", &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &normalize, &P,
                          &n_sub, &b[6], &b[7], &b[8]))
        return NULL;
    PyObject *ret = NULL;
    if (!(need(&b[0], 4, 8, "q0") && need(&b[1], 3, 8, "w0") && need(&b[2], 3 * P, 8, "tau") &&
          need(&b[3], 3, 8, "J") && need(&b[4], n_sub, 8, "h") && need(&b[5], n_sub, 8, "sc") &&
          need(&b[6], (Py_ssize_t)P * n_sub * 28, 8, "Z") && need(&b[7], 7 * P, 8, "ends") &&
          need(&b[8], P, 8, "norms")))
        goto done;
    const double *q0 = b[0].buf, *w0 = b[1].buf, *tau = b[2].buf, *J = b[3].buf, *hs = b[4].buf, *scs = b[5].buf;
    double *Z = b[6].buf, *ends = b[7].buf, *norms = b[8].buf;
    double cc[3] = {(J[2] - J[1]) / J[0], (J[0] - J[2]) / J[1], (J[1] - J[0]) / J[2]};
    double x[7] = {q0[0], q0[1], q0[2], q0[3], w0[0], w0[1], w0[2]};
    static const double cst[3] = {0.5, 0.5, 1.0}; /* stage i+1 = x + cst[i] h k_i */
    int j, n, i, c;
    for (j = 0; j < P; j++) {
        for (n = 0; n < n_sub; n++) {
            double h = hs[n], a[3], k[4][7];
            for (c = 0; c < 3; c++)
                a[c] = tau[3 * j + c] / J[c] * scs[n];
            double *zs = Z + ((size_t)(j * n_sub + n) * 4) * 7;
            memcpy(zs, x, sizeof(x));
            att_rhs(zs, a, cc, k[0]);
            for (i = 1; i < 4; i++) {
                double *zi = zs + 7 * i;
                for (c = 0; c < 7; c++)
                    zi[c] = x[c] + cst[i - 1] * h * k[i - 1][c];
                att_rhs(zi, a, cc, k[i]);
            }
            for (c = 0; c < 7; c++)
                x[c] += h / 6.0 * (k[0][c] + 2.0 * k[1][c] + 2.0 * k[2][c] + k[3][c]);
        }
        norms[j] = 1.0;
        if (normalize) {
            double nq = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]);
            norms[j] = nq;
            for (c = 0; c < 4; c++)
                x[c] /= nq;
        }
        memcpy(ends + 7 * j, x, sizeof(x));
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int k2 = 0; k2 < 9; k2++)
        if (b[k2].obj)
            PyBuffer_Release(&b[k2]);
    return ret;
}


/* sens6_att(Z (ns x 4 x 7), hs (ns), sc (ns), J (3), L (3 x m), ends (P x 7), norms (P), normalize,
 *           P, n_sub, m, rows, A out (ns x 4 x 7 x 7), Phi out (ns x 7 x 7),
 *           Za out (ns x 4 x rows x N), Sst out ((P+1) x 7 x N), Spre out (P x 4 x N)):
 * forward sensitivities of the 6DOF attitude a = (q, w) through the RK4 stages of
 * att_sweep6 (sensitivities._sens6, attitude part). Per sub-step n of step j with
 * S = d a_n / dU and stage Jacobians A_i = d g / d a (z_i), B = d g / du = [0; sc L / J]:
 *     dz_1 = S,  dk_i = A_i dz_i + B E_j,  dz_{i+1} = S + c_i h dk_i  (c = 1/2, 1/2, 1),
 *     S <- S + h/6 (dk_1 + 2 dk_2 + 2 dk_3 + dk_4);
 * Phi_n = d a_{n+1} / d a_n the same recursion from I without B (the adjoint sweep of
 * weighted_hessian6); at a step end Spre = S_q, then S_q <- (S_q - q q^T S_q) / |q|.
 * Za keeps the first ``rows`` rows (4: q, 7: q and w) of every stage's dz_i. */
static void att_jac(const double *z, const double *cc, double *A)
{
    double hq1 = 0.5 * z[0], hq2 = 0.5 * z[1], hq3 = 0.5 * z[2], hq4 = 0.5 * z[3];
    double w1 = z[4], w2 = z[5], w3 = z[6], hw1 = 0.5 * w1, hw2 = 0.5 * w2, hw3 = 0.5 * w3;
    const double r[49] = {0.0, hw3, -hw2, hw1, hq4, -hq3, hq2,
                          -hw3, 0.0, hw1, hw2, hq3, hq4, -hq1,
                          hw2, -hw1, 0.0, hw3, -hq2, hq1, hq4,
                          -hw1, -hw2, -hw3, 0.0, -hq1, -hq2, -hq3,
                          0.0, 0.0, 0.0, 0.0, 0.0, -cc[0] * w3, -cc[0] * w2,
                          0.0, 0.0, 0.0, 0.0, -cc[1] * w3, 0.0, -cc[1] * w1,
                          0.0, 0.0, 0.0, 0.0, -cc[2] * w2, -cc[2] * w1, 0.0};
    memcpy(A, r, sizeof(r));
}

/* out (7 x ncol) = A (7 x 7) X (7 x ncol) */
static void mul7(const double *A, const double *X, double *out, Py_ssize_t ncol)
{
    for (int r = 0; r < 7; r++) {
        double *o = out + r * ncol;
        for (Py_ssize_t c = 0; c < ncol; c++)
            o[c] = 0.0;
        for (int k = 0; k < 7; k++) {
            double a = A[r * 7 + k];
            if (a == 0.0)
                continue;
            const double *x = X + k * ncol;
            for (Py_ssize_t c = 0; c < ncol; c++)
                o[c] += a * x[c];
        }
    }
}

static PyObject *sens6_att(PyObject *self, PyObject *args)
{
    Py_buffer b[12];
    int normalize, P, n_sub, m, rows;
    (void)self;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*iiiiiw*w*w*w*w*", &b[0], &b[1], &b[2], &b[3], &b[4], &b[5], &b[6],
                          &normalize, &P, &n_sub, &m, &rows, &b[7], &b[8], &b[9], &b[10], &b[11]))
        return NULL;
    PyObject *ret = NULL;
    double *work = NULL;
    const Py_ssize_t N = (Py_ssize_t)P * m, ns = (Py_ssize_t)P * n_sub;
    if (rows != 4 && rows != 7) {
        PyErr_SetString(PyExc_ValueError, "_rollcore.sens6_att: rows must be 4 or 7");
        goto done;
    }
    if (!(need(&b[0], ns * 28, 8, "Z") && need(&b[1], ns, 8, "hs") && need(&b[2], ns, 8, "sc") &&
          need(&b[3], 3, 8, "J") && need(&b[4], 3 * m, 8, "L") && need(&b[5], 7 * P, 8, "ends") &&
          need(&b[6], P, 8, "norms") && need(&b[7], ns * 4 * 49, 8, "A") && need(&b[8], ns * 49, 8, "Phi") &&
          need(&b[9], ns * 4 * rows * N, 8, "Za") && need(&b[10], (P + 1) * 7 * N, 8, "Sst") &&
          need(&b[11], P * 4 * N, 8, "Spre")))
        goto done;
    const double *Z = b[0].buf, *hs = b[1].buf, *scs = b[2].buf, *J = b[3].buf, *L = b[4].buf;
    const double *ends = b[5].buf, *norms = b[6].buf;
    double *Aout = b[7].buf, *Phi = b[8].buf, *Za = b[9].buf, *Sst = b[10].buf, *Spre = b[11].buf;
    double cc[3] = {(J[2] - J[1]) / J[0], (J[0] - J[2]) / J[1], (J[1] - J[0]) / J[2]};
    static const double cst[3] = {0.5, 0.5, 1.0}, bw[4] = {1.0, 2.0, 2.0, 1.0};
    work = malloc(sizeof(double) * (size_t)(4 * 7 * N + 4 * 49 + 16));
    if (!work) {
        PyErr_NoMemory();
        goto done;
    }
    double *S = work, *dz = S + 7 * N, *dk = dz + 7 * N, *acc = dk + 7 * N;
    double *P7 = acc + 7 * N, *Q7 = P7 + 49, *Pacc = Q7 + 49;
    Py_ssize_t c;
    int j, k, i, r;
    memset(S, 0, sizeof(double) * 7 * N);
    memset(Sst, 0, sizeof(double) * 7 * N);
    for (j = 0; j < P; j++) {
        for (k = 0; k < n_sub; k++) {
            Py_ssize_t n = (Py_ssize_t)j * n_sub + k;
            double h = hs[n], sc = scs[n];
            memset(acc, 0, sizeof(double) * 7 * N);
            memset(Pacc, 0, sizeof(double) * 49);
            for (i = 0; i < 4; i++) {
                double *Ai = Aout + (n * 4 + i) * 49;
                att_jac(Z + (n * 4 + i) * 7, cc, Ai);
                /* dz_i = S + c_{i-1} h dk_{i-1} (dz_1 = S); Phi's recursion from I */
                if (i == 0) {
                    memcpy(dz, S, sizeof(double) * 7 * N);
                    for (r = 0; r < 49; r++)
                        P7[r] = (r % 8 == 0) ? 1.0 : 0.0;
                } else {
                    double f = cst[i - 1] * h;
                    for (c = 0; c < 7 * N; c++)
                        dz[c] = S[c] + f * dk[c];
                    for (r = 0; r < 49; r++)
                        P7[r] = ((r % 8 == 0) ? 1.0 : 0.0) + f * Q7[r];
                }
                double *zo = Za + (n * 4 + i) * rows * N;
                memcpy(zo, dz, sizeof(double) * rows * N);
                mul7(Ai, dz, dk, N);
                for (r = 4; r < 7; r++)
                    for (c = 0; c < m; c++)
                        dk[r * N + j * m + c] += sc * L[(r - 4) * m + c] / J[r - 4];
                mul7(Ai, P7, Q7, 7);
                for (c = 0; c < 7 * N; c++)
                    acc[c] += bw[i] * dk[c];
                for (r = 0; r < 49; r++)
                    Pacc[r] += bw[i] * Q7[r];
            }
            for (c = 0; c < 7 * N; c++)
                S[c] += h / 6.0 * acc[c];
            for (r = 0; r < 49; r++)
                Phi[n * 49 + r] = ((r % 8 == 0) ? 1.0 : 0.0) + h / 6.0 * Pacc[r];
        }
        memcpy(Spre + (Py_ssize_t)j * 4 * N, S, sizeof(double) * 4 * N);
        if (normalize) {
            const double *qn = ends + 7 * j;
            for (c = 0; c < N; c++) {
                double d = qn[0] * S[c] + qn[1] * S[N + c] + qn[2] * S[2 * N + c] + qn[3] * S[3 * N + c];
                for (r = 0; r < 4; r++)
                    S[r * N + c] = (S[r * N + c] - qn[r] * d) / norms[j];
            }
        }
        memcpy(Sst + (Py_ssize_t)(j + 1) * 7 * N, S, sizeof(double) * 7 * N);
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(work);
    for (int k2 = 0; k2 < 12; k2++)
        if (b[k2].obj)
            PyBuffer_Release(&b[k2]);
    return ret;
}

static PyMethodDef methods[] = {
    {"rollout3", rollout3, METH_VARARGS, "3DOF rollout with sensitivities (see groundstation/mpc/sensitivities.py)."},
    {"att_sweep6", att_sweep6, METH_VARARGS, "6DOF attitude RK4 stage points (see sensitivities._att_sweep6)."},
    {"sens6_att", sens6_att, METH_VARARGS, "6DOF attitude forward sensitivities (see sensitivities._sens6)."},
    {"hessian3", hessian3, METH_VARARGS, "3DOF weighted Hessian (see sensitivities.weighted_hessian3)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_rollcore",
                                    "Compiled MPC rollout kernels of groundstation.mpc.sensitivities.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__rollcore(void) { return PyModule_Create(&module); }
