/* Control allocation: mixing matrix, redistributed pseudoinverse, active set (alloc.h). */
#include "alloc.h"

#include <math.h>
#include <stdbool.h>
#include <string.h>

#include "tfr_err.h"

int alloc_init(struct alloc *a, const struct tfr_vehicle *v, enum alloc_kind kind, uint16_t mask,
               const double *weights)
{
    if (kind != ALLOC_MIX && kind != ALLOC_PINV && kind != ALLOC_ACTIVE_SET) return -TFR_EINVAL;
    memset(a, 0, sizeof *a);
    a->v = v;
    a->kind = kind;
    a->mask = mask;
    a->umax = v->u_max_n;
    a->n = v->n_thrusters;
    a->rows = v->dof == 6 ? 6 : 3;
    int nf = v->n_axes;
    for (int r = 0; r < a->rows; r++) {
        double w = weights ? weights[r] : 1.0;
        if (!(isfinite(w) && w > 0)) return -TFR_EINVAL;
        a->sqrtw[r] = sqrt(w);
    }
    for (int i = 0; i < a->n; i++) {
        for (int r = 0; r < nf; r++) a->Bt[r][i] = v->direction[i][r];
        for (int r = 0; r < a->rows - nf; r++) a->Bt[nf + r][i] = v->torque_per_n_m[i][r];
        a->hi[i] = (mask >> i & 1u) ? 0.0 : a->umax;
    }
    for (int r = 0; r < a->rows; r++)
        for (int i = 0; i < a->n; i++) a->A[r * a->n + i] = a->sqrtw[r] * a->Bt[r][i];
    return 0;
}

/* Mixing: u_p = M w (M = pinv([D; L]), generated), split into per-thruster forces by sign. */
static void solve_mix(const struct alloc *a, const double *w, double *u)
{
    const struct tfr_vehicle *v = a->v;
    double up[TFR_MAX_PAIRS];
    for (int p = 0; p < v->n_pairs; p++) {
        up[p] = 0.0;
        for (int r = 0; r < a->rows; r++) up[p] += v->mix[p][r] * w[r];
    }
    vehicle_pairs_to_thrusters(v, up, u);
}

/*
 * Minimum-norm least squares u = pinv(B_c) w_c over the free columns F (the others are 0), by a
 * one-sided Jacobi SVD of G = B_c[:, F]^T (|F| x rows): rotate column pairs (i, j) of G until they are
 * orthogonal, accumulating V, so G = U S V^T with g_j = s_j U_j. Then
 *   pinv(G^T) = U S^-1 V^T  ->  u_F = sum_j (v_j . w_c) / s_j^2 g_j   over s_j > rcond s_max.
 */
static void pinv_solve(const struct alloc *a, const bool *fixed, const double *wc, double *u)
{
    int F[BLS_MAX_COLS], nf = 0, p = a->rows;
    for (int i = 0; i < a->n; i++) {
        u[i] = 0.0;
        if (!fixed[i]) F[nf++] = i;
    }
    if (nf == 0) return;
    double G[BLS_MAX_COLS][BLS_MAX_ROWS], V[BLS_MAX_ROWS][BLS_MAX_ROWS];
    for (int q = 0; q < nf; q++)
        for (int r = 0; r < p; r++) G[q][r] = a->Bt[r][F[q]];
    for (int r = 0; r < p; r++)
        for (int c = 0; c < p; c++) V[r][c] = r == c;
    for (int sweep = 0; sweep < 60; sweep++) {
        bool rotated = false;
        for (int i = 0; i < p - 1; i++)
            for (int j = i + 1; j < p; j++) {
                double al = 0.0, be = 0.0, ga = 0.0;
                for (int q = 0; q < nf; q++) {
                    al += G[q][i] * G[q][i];
                    be += G[q][j] * G[q][j];
                    ga += G[q][i] * G[q][j];
                }
                if (ga == 0.0 || fabs(ga) <= 1e-15 * sqrt(al * be)) continue;
                rotated = true;
                double zeta = (be - al) / (2.0 * ga);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
                for (int q = 0; q < nf; q++) {
                    double gi = G[q][i], gj = G[q][j];
                    G[q][i] = c * gi - s * gj;
                    G[q][j] = s * gi + c * gj;
                }
                for (int r = 0; r < p; r++) {
                    double vi = V[r][i], vj = V[r][j];
                    V[r][i] = c * vi - s * vj;
                    V[r][j] = s * vi + c * vj;
                }
            }
        if (!rotated) break;
    }
    double s2[BLS_MAX_ROWS], smax2 = 0.0;
    for (int j = 0; j < p; j++) {
        s2[j] = 0.0;
        for (int q = 0; q < nf; q++) s2[j] += G[q][j] * G[q][j];
        if (s2[j] > smax2) smax2 = s2[j];
    }
    double cut = tfr_gnc.pinv_rcond * sqrt(smax2);
    for (int j = 0; j < p; j++) {
        if (!(sqrt(s2[j]) > cut)) continue;
        double vw = 0.0;
        for (int r = 0; r < p; r++) vw += V[r][j] * wc[r];
        double coef = vw / s2[j];
        for (int q = 0; q < nf; q++) u[F[q]] += coef * G[q][j];
    }
}

/* Redistributed pseudoinverse (allocation.RedistributedPinvAllocator), <= n + 1 passes. */
static int solve_pinv(const struct alloc *a, const double *w, double *u)
{
    int n = a->n;
    bool fixed[BLS_MAX_COLS];
    double u_sat[BLS_MAX_COLS], wc[BLS_MAX_ROWS], tol = 1e-12 * a->umax;
    for (int i = 0; i < n; i++) {
        fixed[i] = a->mask >> i & 1u;
        u_sat[i] = 0.0;
    }
    memcpy(wc, w, (size_t)a->rows * sizeof(double));
    int npass;
    for (npass = 1; npass <= n + 1; npass++) {
        pinv_solve(a, fixed, wc, u);
        bool any = false, viol[BLS_MAX_COLS];
        for (int i = 0; i < n; i++) {
            viol[i] = !fixed[i] && (u[i] < 0.0 - tol || u[i] > a->umax + tol);
            any |= viol[i];
        }
        if (!any) {
            for (int i = 0; i < n; i++) u[i] = (fixed[i] ? 0.0 : u[i]) + u_sat[i];
            return npass;
        }
        for (int i = 0; i < n; i++)
            if (viol[i]) {
                u_sat[i] = u[i] < 0.0 ? 0.0 : (u[i] > a->umax ? a->umax : u[i]);
                fixed[i] = true;
            }
        for (int r = 0; r < a->rows; r++) {
            double s = 0.0;
            for (int i = 0; i < n; i++) s += a->Bt[r][i] * u_sat[i];
            wc[r] = w[r] - s;
        }
    }
    for (int i = 0; i < n; i++) u[i] = u_sat[i];
    return npass - 1;
}

int alloc_solve(struct alloc *a, const double *w, double *f)
{
    int n = a->n;
    for (int i = 0; i < n; i++) f[i] = 0.0;
    for (int r = 0; r < a->rows; r++)
        if (!isfinite(w[r])) return -TFR_EINVAL;
    if (a->kind == ALLOC_MIX) {
        solve_mix(a, w, f);
        a->last_iterations = 0;
    } else if (a->kind == ALLOC_PINV) {
        a->last_iterations = solve_pinv(a, w, f);
    } else {
        double b[BLS_MAX_ROWS], lo[BLS_MAX_COLS] = {0};
        for (int r = 0; r < a->rows; r++) b[r] = a->sqrtw[r] * w[r];
        a->last_status = bls_solve(a->A, a->rows, n, b, lo, a->hi, f, &a->last_iterations);
        if (a->last_status < 0) {
            for (int i = 0; i < n; i++) f[i] = 0.0;
            return a->last_status;
        }
    }
    for (int i = 0; i < n; i++) {
        if (f[i] < 0.0) f[i] = 0.0;
        if (f[i] > a->umax) f[i] = a->umax;
        a->last_raw[i] = f[i];
        if (a->mask >> i & 1u) f[i] = 0.0;
    }
    return 0;
}
