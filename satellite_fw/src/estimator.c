/* Translation KF per axis, attitude MEKF (6DOF) / planar KF (3DOF) on gyro samples (estimator.h). */
#include "estimator.h"

#include <math.h>
#include <string.h>

#include "mat3.h"

#define TFR_PI 3.141592653589793 /* == Python math.pi */

void estimator_init(struct estimator *e, const struct tfr_vehicle *v)
{
    memset(e, 0, sizeof *e);
    e->v = v;
    double T = v->period_s, s = v->est_accel_psd;
    e->Q[0][0] = s * (T * T * T / 3.0);
    e->Q[0][1] = e->Q[1][0] = s * (T * T / 2.0);
    e->Q[1][1] = s * T;
    e->dist = v->est_dist0_sigma_m_s2 > 0.0;
    e->Q[2][2] = e->dist ? v->est_dist_walk * v->est_dist_walk * T : 0.0;
    e->R = v->est_sigma_r_m * v->est_sigma_r_m;
    e->q[3] = v->dof == 6 ? 1.0 : 0.0;
}

/* ------------------------------------------------------------------ quaternion algebra (scalar last) */
/* a (x) b = [a4 bv + b4 av - av x bv ; a4 b4 - av . bv]  (C(a (x) b) = C(a) C(b)) */
static void qmul(const double *a, const double *b, double *out)
{
    double r[4];
    r[0] = a[3] * b[0] + b[3] * a[0] - (a[1] * b[2] - a[2] * b[1]);
    r[1] = a[3] * b[1] + b[3] * a[1] - (a[2] * b[0] - a[0] * b[2]);
    r[2] = a[3] * b[2] + b[3] * a[2] - (a[0] * b[1] - a[1] * b[0]);
    r[3] = a[3] * b[3] - (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]);
    memcpy(out, r, sizeof r);
}

static void qnormalize(double *q)
{
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    for (int i = 0; i < 4; i++) q[i] /= n;
}

/* e(phi) = [sin(|phi|/2) phi / |phi|, cos(|phi|/2)] */
static void rotvec_quat(const double *phi, double *q)
{
    double a = sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]);
    if (a == 0.0) {
        q[0] = q[1] = q[2] = 0.0;
        q[3] = 1.0;
        return;
    }
    double s = sin(a / 2.0) / a;
    for (int i = 0; i < 3; i++) q[i] = s * phi[i];
    q[3] = cos(a / 2.0);
}

/* ------------------------------------------------------------------ small dense matrices */
static void mat6_sandwich(double A[6][6], double P[6][6], double out[6][6]) /* out = A P A^T */
{
    double AP[6][6] = {{0}};
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++)
            for (int k = 0; k < 6; k++) AP[i][j] += A[i][k] * P[k][j];
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++) {
            double s = 0.0;
            for (int k = 0; k < 6; k++) s += AP[i][k] * A[j][k];
            out[i][j] = s;
        }
}

/* ------------------------------------------------------------------ 6DOF MEKF */
static void mekf_start(struct estimator *e, const double *q_m, const double *w0)
{
    const struct tfr_vehicle *v = e->v;
    memcpy(e->q, q_m, sizeof e->q);
    qnormalize(e->q);
    memset(e->b, 0, sizeof e->b);
    memset(e->Pa, 0, sizeof e->Pa);
    for (int i = 0; i < 3; i++) {
        e->Pa[i][i] = v->est_sigma_att_rad * v->est_sigma_att_rad;
        e->Pa[3 + i][3 + i] = v->est_bias0_sigma_rad_s * v->est_bias0_sigma_rad_s;
        e->w_prev[i] = w0[i];
    }
}

static void mekf_propagate(struct estimator *e, const double *w, double dt)
{
    const struct tfr_vehicle *v = e->v;
    double phi[3], dq[4];
    for (int i = 0; i < 3; i++) phi[i] = (0.5 * (e->w_prev[i] + w[i]) - e->b[i]) * dt;
    rotvec_quat(phi, dq);
    qmul(dq, e->q, e->q);
    qnormalize(e->q);
    double Phi[6][6] = {{0}}, Rb[3][3];
    vehicle_body_to_inertial(v, dq, Rb); /* C(dq)^T */
    for (int i = 0; i < 6; i++) Phi[i][i] = 1.0;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) Phi[i][j] = Rb[j][i];
        Phi[i][3 + i] = -dt;
    }
    mat6_sandwich(Phi, e->Pa, e->Pa);
    double qa = v->est_sigma_gyro_rad_s * dt, qb = v->est_bias_walk * v->est_bias_walk * dt;
    for (int i = 0; i < 3; i++) {
        e->Pa[i][i] += qa * qa;
        e->Pa[3 + i][3 + i] += qb;
    }
    memcpy(e->w_prev, w, sizeof e->w_prev);
}

static void mekf_update(struct estimator *e, const double *q_meas)
{
    double r2 = e->v->est_sigma_att_rad * e->v->est_sigma_att_rad;
    double qm[4], qc[4] = {-e->q[0], -e->q[1], -e->q[2], e->q[3]}, qe[4];
    memcpy(qm, q_meas, sizeof qm);
    qnormalize(qm);
    qmul(qm, qc, qe);
    double sg = qe[3] < 0 ? -2.0 : 2.0;
    double S[3][3], Si[3][3], K[6][3], dx[6];
    for (int i = 0; i < 3; i++) {
        e->att_y[i] = sg * qe[i];
        for (int j = 0; j < 3; j++) S[i][j] = e->Pa[i][j] + (i == j ? r2 : 0.0);
    }
    mat3_inv(S, Si);
    for (int i = 0; i < 6; i++) {
        dx[i] = 0.0;
        for (int j = 0; j < 3; j++) {
            K[i][j] = e->Pa[i][0] * Si[0][j] + e->Pa[i][1] * Si[1][j] + e->Pa[i][2] * Si[2][j];
        }
        for (int j = 0; j < 3; j++) dx[i] += K[i][j] * e->att_y[j];
    }
    double dq[4];
    rotvec_quat(dx, dq);
    qmul(dq, e->q, e->q);
    qnormalize(e->q);
    for (int i = 0; i < 3; i++) e->b[i] += dx[3 + i];
    double IKH[6][6] = {{0}}, P[6][6];
    for (int i = 0; i < 6; i++) {
        IKH[i][i] = 1.0;
        for (int j = 0; j < 3; j++) IKH[i][j] -= K[i][j];
    }
    mat6_sandwich(IKH, e->Pa, P);
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 6; j++)
            e->Pa[i][j] = P[i][j] + r2 * (K[i][0] * K[j][0] + K[i][1] * K[j][1] + K[i][2] * K[j][2]);
    memcpy(e->att_S, S, sizeof S);
}

/* ------------------------------------------------------------------ 3DOF planar filter, x = [theta, b] */
static void planar_start(struct estimator *e, double th, double w0)
{
    const struct tfr_vehicle *v = e->v;
    e->q[0] = th;
    e->b[0] = 0.0;
    memset(e->Pa, 0, sizeof e->Pa);
    e->Pa[0][0] = v->est_sigma_att_rad * v->est_sigma_att_rad;
    e->Pa[1][1] = v->est_bias0_sigma_rad_s * v->est_bias0_sigma_rad_s;
    e->w_prev[0] = w0;
}

static void planar_propagate(struct estimator *e, double w, double dt)
{
    const struct tfr_vehicle *v = e->v;
    e->q[0] += (0.5 * (e->w_prev[0] + w) - e->b[0]) * dt;
    /* P <- Phi P Phi^T + Qd, Phi = [[1, -dt], [0, 1]] */
    double p00 = e->Pa[0][0], p01 = e->Pa[0][1], p10 = e->Pa[1][0], p11 = e->Pa[1][1];
    double a00 = p00 - dt * p10, a01 = p01 - dt * p11; /* Phi P, first row */
    double qa = v->est_sigma_gyro_rad_s * dt;
    e->Pa[0][0] = a00 - dt * a01 + qa * qa;
    e->Pa[0][1] = a01;
    e->Pa[1][0] = p10 - dt * p11;
    e->Pa[1][1] = p11 + v->est_bias_walk * v->est_bias_walk * dt;
    e->w_prev[0] = w;
}

static void planar_update(struct estimator *e, double th_m)
{
    double r2 = e->v->est_sigma_att_rad * e->v->est_sigma_att_rad;
    double y = th_m - e->q[0] + TFR_PI;
    y = y - 2.0 * TFR_PI * floor(y / (2.0 * TFR_PI)) - TFR_PI; /* Python's % (2 pi): result in [0, 2 pi) */
    double S = e->Pa[0][0] + r2, K0 = e->Pa[0][0] / S, K1 = e->Pa[1][0] / S;
    e->q[0] += K0 * y;
    e->b[0] += K1 * y;
    /* P <- (I - K H) P (I - K H)^T + r2 K K^T, I - K H = [[1 - K0, 0], [-K1, 1]] */
    double p00 = e->Pa[0][0], p01 = e->Pa[0][1], p10 = e->Pa[1][0], p11 = e->Pa[1][1];
    double m00 = (1 - K0) * p00, m01 = (1 - K0) * p01, m10 = -K1 * p00 + p10, m11 = -K1 * p01 + p11;
    e->Pa[0][0] = m00 * (1 - K0) + r2 * K0 * K0;
    e->Pa[0][1] = -m00 * K1 + m01 + r2 * K0 * K1;
    e->Pa[1][0] = m10 * (1 - K0) + r2 * K1 * K0;
    e->Pa[1][1] = -m10 * K1 + m11 + r2 * K1 * K1;
    e->att_y[0] = y;
    e->att_S[0][0] = S;
}

/* ------------------------------------------------------------------ translation */
static void predict(struct estimator *e, const double *on, uint16_t failed)
{
    const struct tfr_vehicle *v = e->v;
    double T = v->period_s, R[3][3];
    vehicle_body_to_inertial(v, e->q, R);
    double g = v->peak_thrust_n / v->mass_kg;
    double hh = 0.0, hg = 0.0, gg = 0.0;
    for (int i = 0; i < v->n_thrusters; i++) {
        double tau = (failed >> i & 1u) ? 0.0 : on[i];
        double gi = g * tau, hi = gi * (T - tau / 2.0);
        hh += hi * hi;
        hg += hi * gi;
        gg += gi * gi;
    }
    for (int ax = 0; ax < v->n_axes; ax++) {
        double dv = 0.0, dr = 0.0;
        for (int i = 0; i < v->n_thrusters; i++) {
            double tau = (failed >> i & 1u) ? 0.0 : on[i];
            double a = 0.0;
            for (int c = 0; c < 3; c++) a += R[ax][c] * v->direction[i][c];
            a *= g;
            dv += a * tau;
            dr += a * (tau * (T - tau / 2.0));
        }
        double r = e->z[ax][0], vel = e->z[ax][1];
        if (e->dist) {
            double d = e->z[ax][2]; /* r+ = r + T v + T^2/2 d + dr, v+ = v + T d + dv, d+ = d */
            e->z[ax][0] = r + T * vel + (T * T / 2.0) * d + dr;
            e->z[ax][1] = vel + T * d + dv;
        } else {
            e->z[ax][0] = r + T * vel + dr;
            e->z[ax][1] = vel + dv;
        }
    }
    double st2 = v->est_thrust_sigma * v->est_thrust_sigma;
    if (e->dist) {
        /* P = F P F^T + Q, F = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]]; then Qt on the (r, v) block */
        double F[3][3] = {{1.0, T, T * T / 2.0}, {0.0, 1.0, T}, {0.0, 0.0, 1.0}}, FP[3][3], P[3][3];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) FP[i][j] = F[i][0] * e->P[0][j] + F[i][1] * e->P[1][j] + F[i][2] * e->P[2][j];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) P[i][j] = FP[i][0] * F[j][0] + FP[i][1] * F[j][1] + FP[i][2] * F[j][2] + e->Q[i][j];
        P[0][0] += st2 * hh;
        P[0][1] += st2 * hg;
        P[1][0] += st2 * hg;
        P[1][1] += st2 * gg;
        memcpy(e->P, P, sizeof P);
        return;
    }
    /* P = F P F^T + Q + Qt, F = [[1, T], [0, 1]] */
    double p00 = e->P[0][0], p01 = e->P[0][1], p10 = e->P[1][0], p11 = e->P[1][1];
    double a00 = p00 + T * p10, a01 = p01 + T * p11; /* F P */
    e->P[0][0] = a00 + a01 * T + e->Q[0][0] + st2 * hh;
    e->P[0][1] = a01 + e->Q[0][1] + st2 * hg;
    e->P[1][0] = p10 + T * p11 + e->Q[1][0] + st2 * hg;
    e->P[1][1] = p11 + e->Q[1][1] + st2 * gg;
}

static void update(struct estimator *e, const double *r_meas)
{
    const struct tfr_vehicle *v = e->v;
    if (!e->init) {
        for (int ax = 0; ax < v->n_axes; ax++) {
            e->z[ax][0] = r_meas[ax];
            e->z[ax][1] = 0.0;
            e->z[ax][2] = 0.0;
        }
        memset(e->P, 0, sizeof e->P);
        e->P[0][0] = e->R;
        e->P[1][1] = v->est_v0_sigma_m_s * v->est_v0_sigma_m_s;
        if (e->dist) e->P[2][2] = v->est_dist0_sigma_m_s2 * v->est_dist0_sigma_m_s2;
        e->init = true;
        return;
    }
    double S = e->P[0][0] + e->R;
    double K0 = e->P[0][0] / S, K1 = e->P[1][0] / S, K2 = e->P[2][0] / S;
    for (int ax = 0; ax < v->n_axes; ax++) {
        double inn = r_meas[ax] - e->z[ax][0];
        e->pos_inn[ax] = inn;
        e->z[ax][0] += inn * K0;
        e->z[ax][1] += inn * K1;
        if (e->dist) e->z[ax][2] += inn * K2;
    }
    e->pos_S = S;
    e->pos_K[0] = K0;
    e->pos_K[1] = K1;
    e->pos_K[2] = e->dist ? K2 : 0.0;
    if (e->dist) {
        /* P = (I - K H) P, H = [1, 0, 0]: row i -= K_i P[0][.] */
        double K[3] = {K0, K1, K2}, P0[3] = {e->P[0][0], e->P[0][1], e->P[0][2]};
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) e->P[i][j] = (i == 0 ? 1.0 - K0 : 1.0) * e->P[i][j] - (i == 0 ? 0.0 : K[i] * P0[j]);
        return;
    }
    /* P = (I - K H) P, H = [1, 0] */
    double p00 = e->P[0][0], p01 = e->P[0][1], p10 = e->P[1][0], p11 = e->P[1][1];
    e->P[0][0] = (1.0 - K0) * p00;
    e->P[0][1] = (1.0 - K0) * p01;
    e->P[1][0] = p10 - K1 * p00;
    e->P[1][1] = p11 - K1 * p01;
}

int estimator_step(struct estimator *e, const double *on_prev, uint16_t failed_bits, const struct est_sample *s,
                   double *x)
{
    const struct tfr_vehicle *v = e->v;
    bool six = v->dof == 6, fix = !s->no_fix;
    int n = s->n_gyro > 0 ? s->n_gyro : 1;
    if (n > TFR_MAX_GYRO) n = TFR_MAX_GYRO;
    const double(*g)[3] = s->n_gyro > 0 ? (const double(*)[3])s->gyro : (const double(*)[3])s->rate;
    if (six && sqrt(s->att[0] * s->att[0] + s->att[1] * s->att[1] + s->att[2] * s->att[2] +
                    s->att[3] * s->att[3]) <= 0.5)
        fix = false; /* an all-zero attitude frame is invalid */
    e->pos_fresh = false;
    if (!e->init) {
        update(e, s->pos);
        static const double q_id[4] = {0.0, 0.0, 0.0, 1.0};
        if (six) mekf_start(e, fix ? s->att : q_id, g[n - 1]);
        else planar_start(e, s->att[0], g[n - 1][0]);
    } else {
        if (on_prev != NULL) predict(e, on_prev, failed_bits);
        double dt = v->period_s / n;
        for (int j = 0; j < n; j++) {
            if (six) mekf_propagate(e, g[j], dt);
            else planar_propagate(e, g[j][0], dt);
        }
        if (fix) {
            update(e, s->pos);
            e->pos_fresh = true; /* pos_inn / pos_S are this period's */
            if (six) mekf_update(e, s->att);
            else planar_update(e, s->att[0]);
        }
    }
    /* rate: mean of the samples after the last valve closed, minus the bias estimate */
    double t_last = 0.0;
    if (on_prev != NULL)
        for (int i = 0; i < v->n_thrusters; i++)
            if (!(failed_bits >> i & 1u) && on_prev[i] > t_last) t_last = on_prev[i];
    int j0 = (int)ceil(t_last / (v->period_s / n) - 1e-9) - 1;
    if (j0 < 0) j0 = 0;
    if (j0 > n - 1) j0 = n - 1;
    int nw = six ? 3 : 1;
    for (int c = 0; c < nw; c++) {
        double sum = 0.0;
        for (int j = j0; j < n; j++) sum += g[j][c];
        e->rate[c] = sum / (n - j0) - e->b[c];
    }
    e->samples++;
    estimator_state(e, x);
    return 0;
}

void estimator_disturbance(const struct estimator *e, double *d)
{
    for (int ax = 0; ax < e->v->n_axes; ax++) d[ax] = e->dist ? e->z[ax][2] : 0.0;
}

void estimator_state(const struct estimator *e, double *x)
{
    if (e->v->dof == 6) {
        for (int i = 0; i < 3; i++) {
            x[i] = e->z[i][0];
            x[3 + i] = e->z[i][1];
            x[10 + i] = e->rate[i];
        }
        for (int i = 0; i < 4; i++) x[6 + i] = e->q[i];
    } else {
        x[0] = e->z[0][0];
        x[1] = e->z[1][0];
        x[2] = e->z[0][1];
        x[3] = e->z[1][1];
        x[4] = e->q[0];
        x[5] = e->rate[0];
    }
}
