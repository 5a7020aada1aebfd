/* Multi-rate PD laws (pd.h; port of satellite_fw/gnc/pd.py, same operation order). */
#include "pd.h"

#include <math.h>
#include <string.h>

#define TFR_PI 3.14159265358979323846

double pd_pymod(double a, double b)
{
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

void pd_init(struct pd *p, const struct tfr_vehicle *v, const struct pd_gains *g, const double *x_ref)
{
    memset(p, 0, sizeof *p);
    p->v = v;
    p->g = g ? *g : tfr_pd_gains;
    int np = (int)nearbyint(p->g.period_pos_s / v->period_s); /* Python round(): ties to even */
    int na = (int)nearbyint(p->g.period_att_s / v->period_s);
    p->n_pos = np > 1 ? np : 1;
    p->n_att = na > 1 ? na : 1;
    pd_set_reference(p, x_ref, true);
}

void pd_set_reference(struct pd *p, const double *x_ref, bool resample)
{
    memcpy(p->x_ref, x_ref, (size_t)p->v->state_len * sizeof(double));
    if (resample) p->have_f = p->have_tau = false;
}

/* Eq. 4.9: inertial force f = -(wn^2 m) (r - r_ref) - (2 zeta wn m) (v - v_ref). */
static void force_inertial(const struct pd *p, const double *x, double *f)
{
    const struct pd_gains *g = &p->g;
    int n = p->v->n_axes;
    double m = p->v->mass_kg, kp = g->wn_pos * g->wn_pos * m, kd = 2 * g->zeta_pos * g->wn_pos * m;
    const double *r = p->x_ref;
    for (int i = 0; i < 3; i++) f[i] = 0.0;
    for (int i = 0; i < n; i++) f[i] = -kp * (x[i] - r[i]) - kd * (x[n + i] - r[n + i]);
}

/*
 * Eq. 4.12: 6DOF tau = -(2 wn^2 J) e_q - (2 zeta wn J) (w - w_ref), e_q = -vec(q_ref (x) q^-1),
 * vec(q_ref (x) q^-1) = q4 qr_v - qr4 q_v + qr_v x q_v (sim_plant.dynamics.q_error_vec).
 * 3DOF tau = -(wn^2 J) dth - (2 zeta wn J) (w - w_ref), dth = (th - th_ref + pi) mod 2 pi - pi.
 */
static void torque(const struct pd *p, const double *x, double *tau)
{
    const struct pd_gains *g = &p->g;
    const struct tfr_vehicle *v = p->v;
    const double *r = p->x_ref;
    for (int i = 0; i < 3; i++) tau[i] = 0.0;
    if (v->dof == 6) {
        const double *q = &x[6], *qr = &r[6];
        double cr[3] = {qr[1] * q[2] - qr[2] * q[1], qr[2] * q[0] - qr[0] * q[2], qr[0] * q[1] - qr[1] * q[0]};
        for (int i = 0; i < 3; i++) {
            double eq = -(q[3] * qr[i] - qr[3] * q[i] + cr[i]);
            double J = v->inertia_kg_m2[i];
            tau[i] = -(2 * g->wn_att * g->wn_att * J) * eq - (2 * g->zeta_att * g->wn_att * J) * (x[10 + i] - r[10 + i]);
        }
    } else {
        double dth = pd_pymod(x[4] - r[4] + TFR_PI, 2 * TFR_PI) - TFR_PI;
        double J = v->inertia_kg_m2[0];
        tau[0] = -(g->wn_att * g->wn_att * J) * dth - (2 * g->zeta_att * g->wn_att * J) * (x[5] - r[5]);
    }
}

const double *pd_sample_force(struct pd *p, int64_t k, const double *x)
{
    if (!p->have_f || k % p->n_pos == 0) {
        force_inertial(p, x, p->f_inertial);
        p->have_f = true;
    }
    return p->f_inertial;
}

int pd_wrench(struct pd *p, int64_t k, const double *x, double *w)
{
    const struct tfr_vehicle *v = p->v;
    pd_sample_force(p, k, x);
    if (!p->have_tau || k % p->n_att == 0) {
        torque(p, x, p->tau);
        p->have_tau = true;
    }
    /* w_f = C f_inertial (C = inertial -> body = R^T with R body -> inertial) */
    double R[3][3];
    vehicle_body_to_inertial(v, v->dof == 6 ? &x[6] : &x[4], R);
    int nf = v->n_axes, nw = v->dof == 6 ? 6 : 3;
    for (int i = 0; i < nf; i++) {
        w[i] = 0.0;
        for (int j = 0; j < nf; j++) w[i] += R[j][i] * p->f_inertial[j];
    }
    for (int i = 0; i < nw - nf; i++) w[nf + i] = p->tau[i];
    return nw;
}
