/* Piecewise trajectory planner and leg logic (piecewise.h; port of satellite_fw/gnc/piecewise.py). */
#include "piecewise.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "bls.h"
#include "tfr_err.h"

#define TFR_PI 3.14159265358979323846
#define DEG (180.0 / TFR_PI) /* numpy.degrees: x * (180 / pi) */

static double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static double norm3(const double *a) { return sqrt(dot3(a, a)); }
static void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* Scalar-last product a (x) b = [a4 bv + b4 av - av x bv; a4 b4 - av . bv] (sim_plant.dynamics.qmul). */
static void qmul(const double *a, const double *b, double *out)
{
    double c[3], r[4];
    cross3(a, b, c);
    for (int i = 0; i < 3; i++) r[i] = a[3] * b[i] + b[3] * a[i] - c[i];
    r[3] = a[3] * b[3] - dot3(a, b);
    memcpy(out, r, sizeof r);
}

/* Rotation angle between two attitudes [deg] in [0, 180] (sim_plant.dynamics.attitude_error_deg). */
static double attitude_error_deg(const struct tfr_vehicle *v, const double *x, const double *r)
{
    if (v->dof == 6) {
        const double *a = &x[6], *q = &r[6];
        double ac[4] = {-a[0], -a[1], -a[2], a[3]}, qe[4];
        qmul(q, ac, qe);
        double s = sqrt(dot3(a, a) + a[3] * a[3]) * sqrt(dot3(q, q) + q[3] * q[3]);
        for (int i = 0; i < 4; i++) qe[i] /= s;
        return 2.0 * atan2(norm3(qe), fabs(qe[3])) * DEG;
    }
    double d = pd_pymod(r[4] - x[4] + TFR_PI, 2 * TFR_PI) - TFR_PI;
    return fabs(d * DEG);
}

/* Cone-membership test: min |B u - target|, 0 <= u <= hi, is at most tol (a.A = B_t: W = I). */
static bool attainable(const struct alloc *a, const double *target, const double *hi, double tol)
{
    double u[BLS_MAX_COLS], lo[BLS_MAX_COLS] = {0};
    bls_solve(a->A, a->rows, a->n, target, lo, hi, u, NULL);
    double res = 0.0;
    for (int r = 0; r < a->rows; r++) {
        double s = 0.0;
        for (int i = 0; i < a->n; i++) s += a->A[r * a->n + i] * u[i];
        res += (s - target[r]) * (s - target[r]);
    }
    return sqrt(res) <= tol;
}

void pw_capability(const struct tfr_vehicle *v, uint16_t mask, struct pw_capability *cap)
{
    struct alloc a; /* W = I: a.A = B_t, a.hi = u_max outside the mask */
    alloc_init(&a, v, ALLOC_ACTIVE_SET, mask, NULL);
    double c = 1e-3 * v->u_max_n * 0.01; /* well inside the bounds */
    int nf = v->n_axes;
    memset(cap, 0, sizeof *cap);
    for (int row = 0; row < a.rows; row++) {
        bool ok = true;
        for (int sg = 0; sg < 2 && ok; sg++) {
            double target[BLS_MAX_ROWS] = {0};
            target[row] = sg == 0 ? c : -c;
            ok = attainable(&a, target, a.hi, 1e-9 * c);
        }
        if (!ok) continue;
        if (row < nf)
            cap->force_axes[cap->n_force++] = row;
        else
            cap->torque_axes[cap->n_torque++] = row - nf;
    }
}

void pw_pure_force_capacities(const struct tfr_vehicle *v, uint16_t mask, int axis, double *pos, double *neg)
{
    struct alloc a;
    alloc_init(&a, v, ALLOC_ACTIVE_SET, mask, NULL);
    double hi_sum = 0.0, caps[2];
    for (int i = 0; i < a.n; i++) hi_sum += a.hi[i];
    for (int sg = 0; sg < 2; sg++) {
        double lo_s = 0.0, hi_s = hi_sum;
        for (int it = 0; it < 40; it++) {
            double mid = 0.5 * (lo_s + hi_s), target[BLS_MAX_ROWS] = {0};
            target[axis] = sg == 0 ? mid : -mid;
            if (attainable(&a, target, a.hi, 1e-9 * (mid > 1e-12 ? mid : 1e-12)))
                lo_s = mid;
            else
                hi_s = mid;
        }
        caps[sg] = lo_s;
    }
    *pos = caps[0];
    *neg = caps[1];
}

double pw_pure_force_capacity(const struct tfr_vehicle *v, uint16_t mask, int axis)
{
    double pos, neg;
    pw_pure_force_capacities(v, mask, axis, &pos, &neg);
    return pos < neg ? pos : neg;
}

/*
 * All (alpha, beta) with R_a1(alpha) R_a2(beta) e = d (unit vectors): with v = R_a2(beta) e,
 * a1 . v(beta) = a1 . d gives A cos(beta) + B sin(beta) = c, A = a1.e - (a1.a2)(a2.e),
 * B = a1.(a2 x e), c = a1.d - (a1.a2)(a2.e); alpha = angle from v to d about a1 (projections).
 * Roots in the order phi + dev, phi - dev (one if equal). Returns the number of roots (0..2).
 */
static int align(const double *a1, const double *a2, const double *e, const double *d, double out[2][2])
{
    double a2e[3];
    cross3(a2, e, a2e);
    double A = dot3(a1, e) - dot3(a1, a2) * dot3(a2, e), B = dot3(a1, a2e);
    double c = dot3(a1, d) - dot3(a1, a2) * dot3(a2, e), R = hypot(A, B);
    if (R < 1e-12 || fabs(c) > R * (1 + 1e-12)) return 0;
    double cr = c / R;
    cr = cr < -1.0 ? -1.0 : (cr > 1.0 ? 1.0 : cr);
    double phi = atan2(B, A), dev = acos(cr);
    double roots[2] = {phi + dev, phi - dev};
    int n = dev == 0.0 ? 1 : 2;
    for (int k = 0; k < n; k++) {
        double beta = pd_pymod(roots[k] + TFR_PI, 2 * TFR_PI) - TFR_PI;
        double cb = cos(beta), sb = sin(beta), ae = dot3(a2, e), vv[3], vp[3], dp[3], cx[3];
        for (int i = 0; i < 3; i++) vv[i] = e[i] * cb + a2e[i] * sb + a2[i] * ae * (1 - cb);
        double a1v = dot3(a1, vv), a1d = dot3(a1, d);
        for (int i = 0; i < 3; i++) {
            vp[i] = vv[i] - a1[i] * a1v;
            dp[i] = d[i] - a1[i] * a1d;
        }
        cross3(vp, dp, cx);
        out[k][0] = norm3(vp) > 1e-12 ? atan2(dot3(a1, cx), dot3(vp, dp)) : 0.0;
        out[k][1] = beta;
    }
    return n;
}

static void leg_set(struct pw_plan *p, enum pw_leg_kind kind, int axis, double angle, const double *x_goal,
                    int state_len, const double *r, int nr, const double *att, int natt, int att_at)
{
    if (kind == PW_ROTATE && !(fabs(angle) > 1e-9)) return; /* zero rotations are dropped */
    struct pw_leg *l = &p->legs[p->n_legs++];
    l->kind = kind;
    l->axis = axis;
    l->angle = angle;
    memcpy(l->x_ref, x_goal, (size_t)state_len * sizeof(double));
    memcpy(l->x_ref, r, (size_t)nr * sizeof(double));
    memcpy(&l->x_ref[att_at], att, (size_t)natt * sizeof(double));
}

static void quat_axis(int axis, double angle, double *q)
{
    q[0] = q[1] = q[2] = 0.0;
    q[axis] = sin(angle / 2);
    q[3] = cos(angle / 2);
}

/* A proper Euler sequence a-b-a: its axes, angles [rad], total angle and the attitudes after each rotation. */
struct euler3 {
    double cost;
    int a, b;
    double g[3];
    double qa[4], qb[4];
};

/*
 * Rotations from q_from to q_to about body axes a, b, a ((a, b) = (i2, i1) or (i1, i2)): the first two put
 * the body a axis on q_to's (align), the third about a closes the rest; least total angle
 * (piecewise.py _return_legs).
 */
static void euler_pair(const struct tfr_vehicle *v, int i1, int i2, const double *q_from, const double *q_to,
                       struct euler3 *e)
{
    static const double I3[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    double Rg[3][3], R2[3][3];
    vehicle_body_to_inertial(v, q_to, Rg);
    vehicle_body_to_inertial(v, q_from, R2);
    const int order[2][2] = {{i2, i1}, {i1, i2}};
    bool found = false;
    for (int o = 0; o < 2; o++) {
        int a = order[o][0], b = order[o][1];
        double ga[3] = {Rg[0][a], Rg[1][a], Rg[2][a]}, d[3], roots[2][2];
        for (int i = 0; i < 3; i++) d[i] = R2[0][i] * ga[0] + R2[1][i] * ga[1] + R2[2][i] * ga[2];
        int nr = align(I3[a], I3[b], I3[a], d, roots);
        for (int r = 0; r < nr; r++) {
            double qx[4], qa[4], qb[4], qc[4], qr[4];
            quat_axis(a, roots[r][0], qx);
            qmul(qx, q_from, qa);
            quat_axis(b, roots[r][1], qx);
            qmul(qx, qa, qb);
            qc[0] = -qb[0];
            qc[1] = -qb[1];
            qc[2] = -qb[2];
            qc[3] = qb[3];
            qmul(q_to, qc, qr);
            double g3 = pd_pymod(2.0 * atan2(qr[a], qr[3]) + TFR_PI, 2 * TFR_PI) - TFR_PI;
            double cost = fabs(roots[r][0]) + fabs(roots[r][1]) + fabs(g3);
            if (!found || cost < e->cost - 1e-9) {
                found = true;
                e->cost = cost;
                e->a = a;
                e->b = b;
                e->g[0] = roots[r][0];
                e->g[1] = roots[r][1];
                e->g[2] = g3;
                memcpy(e->qa, qa, sizeof qa);
                memcpy(e->qb, qb, sizeof qb);
            }
        }
    }
}

/* The least-angle euler_pair from q_from to q_to over the pairs of available torque axes (piecewise.py _euler_legs). */
static void euler_legs(const struct tfr_vehicle *v, const struct pw_capability *c, const double *q_from,
                       const double *q_to, struct euler3 *best)
{
    bool found = false;
    for (int i = 0; i < c->n_torque; i++)
        for (int j = i + 1; j < c->n_torque; j++) {
            struct euler3 e;
            euler_pair(v, c->torque_axes[i], c->torque_axes[j], q_from, q_to, &e);
            if (!found || e.cost < best->cost - 1e-9) {
                found = true;
                *best = e;
            }
        }
}

/* The legs of an Euler sequence ending at q_to, at position r (zero rotations dropped). */
static void euler_set(struct pw_plan *p, const struct euler3 *e, const double *q_to, const double *xg, const double *r)
{
    leg_set(p, PW_ROTATE, e->a, e->g[0], xg, 13, r, 3, e->qa, 4, 6);
    leg_set(p, PW_ROTATE, e->b, e->g[1], xg, 13, r, 3, e->qb, 4, 6);
    leg_set(p, PW_ROTATE, e->a, e->g[2], xg, 13, r, 3, q_to, 4, 6);
}

/*
 * The 6DOF plan from x0 (at the goal attitude) to xg (piecewise.py _plan_6dof). q_start (NULL: x0's attitude):
 * the body's attitude in a re-plan; each candidate's outgoing rotations are then the Euler sequence from
 * q_start to its translation attitude, counted in its cost, and (s_one not NULL, some one-way axis) candidates
 * whose last return rotation is about a one-way force axis rank first.
 */
static void plan_6dof(const struct tfr_vehicle *v, struct pw_plan *p, const double *x0, const double *xg,
                      const double *delta, double dist, const double *q_start, const double *s_one)
{
    static const double I3[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    double qn = sqrt(x0[6] * x0[6] + x0[7] * x0[7] + x0[8] * x0[8] + x0[9] * x0[9]), q0[4];
    for (int i = 0; i < 4; i++) q0[i] = x0[6 + i] / qn;
    bool any_last = false;
    for (int u = 0; s_one != NULL && u < 3; u++) any_last |= s_one[u] != 0.0;
    bool found = false;
    int best_rank = 0;
    double best[7] = {0}; /* cost, i1, i2, fa, sgn, alpha, beta */
    struct euler3 best_pre = {0};
    if (dist > 0) {
        double R[3][3], db[3], u[3];
        vehicle_body_to_inertial(v, q0, R); /* dcm(q0) = R^T */
        for (int i = 0; i < 3; i++) u[i] = delta[i] / dist;
        for (int i = 0; i < 3; i++) db[i] = R[0][i] * u[0] + R[1][i] * u[1] + R[2][i] * u[2];
        const struct pw_capability *c = &p->cap;
        for (int a = 0; a < c->n_torque; a++)
            for (int b = 0; b < c->n_torque; b++) {
                int i1 = c->torque_axes[a], i2 = c->torque_axes[b];
                if (i1 == i2) continue;
                for (int f = 0; f < c->n_force; f++)
                    for (int sg = 1; sg >= -1; sg -= 2) {
                        int fa = c->force_axes[f];
                        double e[3] = {0}, roots[2][2];
                        e[fa] = sg;
                        int nr = align(I3[i1], I3[i2], e, db, roots);
                        for (int r = 0; r < nr; r++) {
                            double cost = fabs(roots[r][0]) + fabs(roots[r][1]);
                            struct euler3 pre = {0};
                            if (q_start != NULL) {
                                double qa[4], qb[4], q1[4], q2[4];
                                quat_axis(i1, roots[r][0], qa);
                                qmul(qa, q0, q1);
                                quat_axis(i2, roots[r][1], qb);
                                qmul(qb, q1, q2);
                                euler_legs(v, c, q_start, q2, &pre);
                                cost += pre.cost;
                            }
                            int rank = !any_last || s_one[i1] != 0.0 ? 0 : 1;
                            if (!found || rank < best_rank || (rank == best_rank && cost < best[0] - 1e-9)) {
                                found = true;
                                best_rank = rank;
                                double b7[7] = {cost, i1, i2, fa, sg, roots[r][0], roots[r][1]};
                                memcpy(best, b7, sizeof b7);
                                best_pre = pre;
                            }
                        }
                    }
            }
    }
    p->n_legs = 0;
    if (!found) { /* no translation needed (or degenerate): hold the goal (after turning to its attitude) */
        p->force_axis = p->cap.force_axes[0];
        p->force_sign = 1;
        if (q_start != NULL) {
            struct euler3 pre;
            euler_legs(v, &p->cap, q_start, q0, &pre);
            euler_set(p, &pre, q0, xg, xg);
        }
        leg_set(p, PW_TRANSLATE, p->force_axis, 0.0, xg, 13, xg, 3, &xg[6], 4, 6);
        return;
    }
    int i1 = (int)best[1], i2 = (int)best[2];
    double alpha = best[5], beta = best[6], qa[4], qb[4], q1[4], q2[4];
    quat_axis(i1, alpha, qa);
    qmul(qa, q0, q1);
    quat_axis(i2, beta, qb);
    qmul(qb, q1, q2);
    p->force_axis = (int)best[3];
    p->force_sign = (int)best[4];
    const double *r0 = x0, *rg = xg;
    if (q_start != NULL) {
        euler_set(p, &best_pre, q2, xg, r0);
    } else {
        leg_set(p, PW_ROTATE, i1, alpha, xg, 13, r0, 3, q1, 4, 6);
        leg_set(p, PW_ROTATE, i2, beta, xg, 13, r0, 3, q2, 4, 6);
    }
    leg_set(p, PW_TRANSLATE, p->force_axis, 0.0, xg, 13, rg, 3, q2, 4, 6);
    leg_set(p, PW_ROTATE, i2, -beta, xg, 13, rg, 3, q1, 4, 6);
    leg_set(p, PW_ROTATE, i1, -alpha, xg, 13, rg, 3, &xg[6], 4, 6);
}

static void plan_3dof(struct pw_plan *p, const double *x0, const double *xg, const double *delta, double dist)
{
    double th0 = x0[4], best_a = 0.0;
    int best_fa = -1, best_sg = 1;
    for (int f = 0; f < p->cap.n_force; f++)
        for (int sg = 1; sg >= -1; sg -= 2) {
            int fa = p->cap.force_axes[f];
            double e_ang = fa * TFR_PI / 2 + (sg > 0 ? 0.0 : TFR_PI);
            double a = dist > 0 ? atan2(delta[1], delta[0]) - th0 - e_ang : 0.0;
            a = pd_pymod(a + TFR_PI, 2 * TFR_PI) - TFR_PI;
            if (best_fa < 0 || fabs(a) < fabs(best_a) - 1e-9) {
                best_fa = fa;
                best_sg = sg;
                best_a = a;
            }
        }
    p->force_axis = best_fa;
    p->force_sign = best_sg;
    p->n_legs = 0;
    double th1 = th0 + best_a;
    leg_set(p, PW_ROTATE, 2, best_a, xg, 6, x0, 2, &th1, 1, 4);
    leg_set(p, PW_TRANSLATE, best_fa, 0.0, xg, 6, xg, 2, &th1, 1, 4);
    leg_set(p, PW_ROTATE, 2, -best_a, xg, 6, xg, 2, &xg[4], 1, 4);
}

int pw_plan(const struct tfr_vehicle *v, uint16_t mask, const double *x0, const double *x_goal, struct pw_plan *plan)
{
    for (int i = 0; i < v->state_len; i++)
        if (!isfinite(x0[i]) || !isfinite(x_goal[i])) return -TFR_ERANGE;
    memset(plan, 0, sizeof *plan);
    pw_capability(v, mask, &plan->cap);
    int nf = v->n_axes;
    if (plan->cap.n_force < 1 || plan->cap.n_torque < (v->dof == 6 ? 2 : 1)) return -TFR_EINVAL;
    for (int i = 0; i < plan->cap.n_force; i++) plan->rows[plan->cap.force_axes[i]] = true;
    for (int i = 0; i < plan->cap.n_torque; i++) plan->rows[nf + plan->cap.torque_axes[i]] = true;
    double delta[3] = {0}, d2 = 0.0;
    for (int i = 0; i < nf; i++) {
        delta[i] = x_goal[i] - x0[i];
        d2 += delta[i] * delta[i];
    }
    double dist = sqrt(d2);
    if (v->dof == 6) {
        double qq = 0.0;
        for (int i = 6; i < 10; i++) qq += x0[i] * x_goal[i];
        if (!(fabs(fabs(qq) - 1.0) <= 1e-9 + 1e-5)) return -TFR_EINVAL; /* numpy.allclose(atol 1e-9) */
        plan_6dof(v, plan, x0, x_goal, delta, dist, NULL, NULL);
    } else {
        plan_3dof(plan, x0, x_goal, delta, dist);
    }
    return 0;
}

int pw_replan(const struct tfr_vehicle *v, uint16_t mask, const double *x, const double *x_goal, const double *s_one,
              struct pw_plan *plan)
{
    if (v->dof != 6) return pw_plan(v, mask, x, x_goal, plan);
    double xs[TFR_STATE_MAX];
    memcpy(xs, x, (size_t)v->state_len * sizeof(double));
    memcpy(&xs[6], &x_goal[6], 4 * sizeof(double));
    int rc = pw_plan(v, mask, xs, x_goal, plan); /* the capability check */
    if (rc != 0) return rc;
    double qq = 0.0;
    for (int i = 6; i < 10; i++) qq += x[i] * x_goal[i];
    if (fabs(fabs(qq) - 1.0) <= 1e-9 + 1e-5) return pw_plan(v, mask, x, x_goal, plan);
    double delta[3], d2 = 0.0, n = sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9]), qs[4];
    for (int i = 0; i < 3; i++) {
        delta[i] = x_goal[i] - x[i];
        d2 += delta[i] * delta[i];
    }
    for (int i = 0; i < 4; i++) qs[i] = x[6 + i] / n;
    plan_6dof(v, plan, xs, x_goal, delta, sqrt(d2), qs, s_one);
    return 0;
}

int piecewise_init(struct piecewise *pw, const struct tfr_vehicle *v, uint16_t mask, const double *x0,
                   const double *x_goal)
{
    memset(pw, 0, sizeof *pw);
    pw->v = v;
    for (int i = 0; i < v->state_len; i++)
        if (!isfinite(x_goal[i])) return -TFR_ERANGE;
    int nf = v->n_axes;
    for (int i = 0; i < nf; i++) {
        double pos, neg;
        pw_pure_force_capacities(v, mask, i, &pos, &neg);
        pw->f_hi[i] = tfr_gnc.force_fraction * pos;
        pw->f_lo[i] = tfr_gnc.force_fraction * neg;
        pw->s_one[i] = pw->f_hi[i] > 0.0 && pw->f_lo[i] > 0.0 ? 0.0 : (pw->f_hi[i] > 0.0 ? 1.0 : (pw->f_lo[i] > 0.0 ? -1.0 : 0.0));
    }
    /* hold point: the goal moved by hold_offset_m against each one-way force axis of the goal attitude */
    double xh[TFR_STATE_MAX], d_body[3] = {0}, R[3][3];
    memcpy(xh, x_goal, (size_t)v->state_len * sizeof(double));
    for (int i = 0; i < nf; i++) {
        double s_one = pw->f_hi[i] > 0.0 ? 1.0 : (pw->f_lo[i] > 0.0 ? -1.0 : 0.0);
        d_body[i] = pw->f_hi[i] > 0.0 && pw->f_lo[i] > 0.0 ? 0.0 : -s_one * tfr_gnc.hold_offset_m;
    }
    vehicle_body_to_inertial(v, nf == 3 ? &x_goal[6] : &x_goal[4], R);
    for (int i = 0; i < nf; i++) {
        double acc = 0.0;
        for (int j = 0; j < nf; j++) acc += R[i][j] * d_body[j];
        xh[i] = x_goal[i] + acc;
    }
    int rc = pw_plan(v, mask, x0, xh, &pw->plan);
    if (rc != 0) return rc;
    pw->mask = mask;
    memcpy(pw->x0, x0, (size_t)v->state_len * sizeof(double));
    memcpy(pw->goal, xh, (size_t)v->state_len * sizeof(double));
    for (int i = 0; i < nf; i++)
        pw->f_lim[i] = pw->plan.rows[i] ? (pw->f_hi[i] < pw->f_lo[i] ? pw->f_hi[i] : pw->f_lo[i]) : 0.0;
    pd_init(&pw->pd, v, NULL, pw->plan.legs[0].x_ref);
    alloc_init(&pw->alloc, v, ALLOC_ACTIVE_SET, mask, v->tuned_weights);
    /* torque rows the PD drives in full: some working thruster gives each sign (purely or not) */
    int nt = v->dof == 6 ? 3 : 1;
    for (int i = 0; i < nt; i++) {
        bool pos = false, neg = false;
        for (int j = 0; j < pw->alloc.n; j++) {
            if (mask >> j & 1u) continue;
            double b = pw->alloc.Bt[v->n_axes + i][j];
            pos |= b > 0.0;
            neg |= b < 0.0;
        }
        pw->tq_pd[i] = pos && neg;
        pw_pure_force_capacities(v, mask, v->n_axes + i, &pw->t_hi[i], &pw->t_lo[i]);
    }
    memcpy(pw->ref, pw->plan.legs[0].x_ref, sizeof pw->ref);
    pw->leg = 0;
    return 0;
}

/* Errors of x to the reference r: position [m], speed [m/s], rate [deg/s], attitude [deg] (goal.errors). */
static void leg_errors(const struct tfr_vehicle *v, const double *x, const double *r, double *pe, double *sp,
                       double *rt, double *ae)
{
    int n = v->n_axes;
    double p2 = 0.0, s2 = 0.0;
    for (int i = 0; i < n; i++) {
        p2 += (x[i] - r[i]) * (x[i] - r[i]);
        s2 += (x[n + i] - r[n + i]) * (x[n + i] - r[n + i]);
    }
    *pe = sqrt(p2);
    *sp = sqrt(s2);
    *rt = (v->dof == 6 ? norm3(&x[10]) : fabs(x[5])) * DEG;
    *ae = attitude_error_deg(v, x, r);
}

/* The current non-final leg is done when its errors to the leg's (tilted) reference are inside the tolerances. */
static bool leg_done(const struct piecewise *pw, const double *x)
{
    const struct pw_leg *leg = &pw->plan.legs[pw->leg];
    const struct tfr_vehicle *v = pw->v;
    double pe, sp, rt, ae;
    leg_errors(v, x, pw->ref, &pe, &sp, &rt, &ae);
    bool att_ok = ae <= tfr_gnc.leg_attitude_deg && rt <= tfr_gnc.leg_rate_deg_s;
    if (leg->kind == PW_ROTATE) return att_ok;
    /* position: only along the body axes with a force both ways (the leg reference's frame) */
    int nf = v->n_axes;
    double R[3][3], p2 = 0.0;
    vehicle_body_to_inertial(v, nf == 3 ? &pw->ref[6] : &pw->ref[4], R);
    for (int i = 0; i < nf; i++) {
        double e = 0.0;
        for (int j = 0; j < nf; j++) e += R[j][i] * (x[j] - pw->ref[j]);
        if (pw->plan.rows[i]) p2 += e * e;
    }
    pe = sqrt(p2);
    /* speed likewise, plus a one-way axis's component on the side its force brakes (piecewise.py) */
    double s2 = 0.0;
    for (int i = 0; i < nf; i++) {
        double e = 0.0;
        for (int j = 0; j < nf; j++) e += R[j][i] * (x[nf + j] - pw->ref[nf + j]);
        if (pw->plan.rows[i] || pw->s_one[i] * e < 0.0) s2 += e * e;
    }
    sp = sqrt(s2);
    return pe <= tfr_gnc.leg_position_m && sp <= tfr_gnc.leg_speed_m_s && att_ok;
}

static double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/*
 * Translation leg: pw->ref = the leg reference tilted so that the force axis e_f points along the
 * position loop's inertial force f (piecewise.py, PiecewiseController): for each body force axis u
 * with no pure force both ways, rotate about e_f x e_u = s e_a (if a is an available torque axis) by
 * theta = atan(f_u' sat(f_f) / f_lim^2), |theta| <= tilt_max, f in the reference's body frame,
 * f_u' = f_u - s_u kd v_bias on a one-way axis (s_u: the direction its pure force pushes).
 */
static void tilt_reference(struct piecewise *pw, int64_t k, const double *x)
{
    const struct tfr_vehicle *v = pw->v;
    const struct pw_leg *leg = &pw->plan.legs[pw->leg];
    int nf = v->n_axes, fa = pw->plan.force_axis;
    memcpy(pw->ref, leg->x_ref, sizeof pw->ref);
    /* carrot: the position reference at most L = (2 zeta / wn) v_cruise ahead */
    const struct pd_gains *gp = &pw->pd.g;
    double d[3] = {0}, dn2 = 0.0, L = 2 * gp->zeta_pos / gp->wn_pos * tfr_gnc.v_cruise_m_s;
    for (int i = 0; i < nf; i++) {
        d[i] = pw->ref[i] - x[i];
        dn2 += d[i] * d[i];
    }
    double dn = sqrt(dn2);
    if (dn > L)
        for (int i = 0; i < nf; i++) pw->ref[i] = x[i] + d[i] * (L / dn);
    pd_set_reference(&pw->pd, pw->ref, false);
    const double *f_in = pd_sample_force(&pw->pd, k, x);
    double R[3][3], f[3] = {0};
    vehicle_body_to_inertial(v, nf == 3 ? &leg->x_ref[6] : &leg->x_ref[4], R);
    for (int i = 0; i < nf; i++)
        for (int j = 0; j < nf; j++) f[i] += R[j][i] * f_in[j]; /* C = R^T */
    const struct pd_gains *g = &pw->pd.g;
    double kd = 2 * g->zeta_pos * g->wn_pos * v->mass_kg, tmax = tfr_gnc.tilt_max_deg / DEG;
    for (int u = 0; u < nf; u++) {
        if (pw->plan.rows[u]) continue;
        int a = nf == 3 ? 3 - fa - u : 0;
        double s = nf == 3 ? (((u - fa) % 3 + 3) % 3 == 1 ? 1.0 : -1.0) : (fa == 0 ? 1.0 : -1.0);
        bool avail = false;
        for (int j = 0; j < pw->plan.cap.n_torque; j++) avail |= pw->plan.cap.torque_axes[j] == a;
        if (!avail) continue;
        double lim = pw->f_lim[fa];
        double s_u = pw->f_hi[u] > 0.0 ? 1.0 : (pw->f_lo[u] > 0.0 ? -1.0 : 0.0);
        double fu = f[u] - s_u * kd * tfr_gnc.v_bias_m_s;
        double theta = clampd(atan(fu * clampd(f[fa], -lim, lim) / (lim * lim)), -tmax, tmax);
        if (nf == 3) {
            double qa[4];
            quat_axis(a, s * theta, qa);
            qmul(qa, &pw->ref[6], &pw->ref[6]);
        } else {
            pw->ref[4] = pw->ref[4] + s * theta;
        }
    }
}

/*
 * Rate nulling before a re-plan: brake every rate and velocity (damping terms only); once the rate and the
 * brakable speed are inside the leg tolerances, re-plan from the state at rest (pw_replan) and return 1
 * (f not written).
 */
static int null_step(struct piecewise *pw, double t, const double *x, double *f)
{
    const struct tfr_vehicle *v = pw->v;
    int nf = v->n_axes, nt = v->dof == 6 ? 3 : 1, nx = v->state_len;
    /* the rate test counts the axes whose braking torque has a pure sign (piecewise.py _null_step) */
    double r2 = 0.0;
    for (int i = 0; i < nt; i++) {
        double wb = x[nx - nt + i];
        bool pure = wb < 0.0 ? pw->t_hi[i] > 0.0 : (wb > 0.0 ? pw->t_lo[i] > 0.0 : true);
        if (pure) r2 += wb * wb;
    }
    double rt = sqrt(r2) * DEG;
    /* likewise the speed test counts the body velocity components the clipped brake acts on (piecewise.py) */
    double Rn[3][3], s2 = 0.0;
    vehicle_body_to_inertial(v, nf == 3 ? &x[6] : &x[4], Rn);
    for (int i = 0; i < nf; i++) {
        double vb = 0.0;
        for (int j = 0; j < nf; j++) vb += Rn[j][i] * x[nf + j];
        bool brakable = (pw->f_hi[i] > 0.0 && pw->f_lo[i] > 0.0) || pw->s_one[i] * vb < 0.0;
        if (brakable) s2 += vb * vb;
    }
    if (rt <= tfr_gnc.leg_rate_deg_s && sqrt(s2) <= tfr_gnc.leg_speed_m_s) {
        double xr[TFR_STATE_MAX];
        memcpy(xr, x, (size_t)nx * sizeof(double));
        for (int i = 0; i < nf; i++) xr[nf + i] = 0.0;
        for (int i = 0; i < nt; i++) xr[nx - nt + i] = 0.0;
        struct pw_plan np;
        if (pw_replan(v, pw->mask, xr, pw->goal, pw->s_one, &np) == 0) pw->plan = np;
        pw->leg = 0;
        pw->nulling = false;
        memcpy(pw->ref, pw->plan.legs[0].x_ref, sizeof pw->ref);
        pd_set_reference(&pw->pd, pw->ref, true);
        pw->leg_start_s[0] = t;
        return 1;
    }
    const struct pd_gains *g = &pw->pd.g;
    double kd = 2 * g->zeta_pos * g->wn_pos * v->mass_kg, R[3][3], w[PD_MAX_WRENCH];
    vehicle_body_to_inertial(v, nf == 3 ? &x[6] : &x[4], R);
    for (int i = 0; i < nf; i++) {
        double vb = 0.0;
        for (int j = 0; j < nf; j++) vb += R[j][i] * x[nf + j];
        w[i] = clampd(-kd * vb, -pw->f_lo[i], pw->f_hi[i]);
    }
    for (int i = 0; i < nt; i++) w[nf + i] = -(2 * g->zeta_att * g->wn_att) * v->inertia_kg_m2[i] * x[nx - nt + i];
    alloc_solve(&pw->alloc, w, f);
    return 0;
}

/* The current leg comes after the plan's translation (a return rotation or the hold). */
static bool after_translation(const struct piecewise *pw)
{
    for (int i = 0; i < pw->leg; i++)
        if (pw->plan.legs[i].kind == PW_TRANSLATE) return true;
    return false;
}

/*
 * The rotation leg's reference with its attitude at most return_carrot_deg from the current one (along the
 * shortest rotation), so that a return rotation turns slowly (piecewise.py _att_carrot).
 */
static void att_carrot(const struct piecewise *pw, const double *x, double *ref)
{
    const struct tfr_vehicle *v = pw->v;
    memcpy(ref, pw->ref, (size_t)v->state_len * sizeof(double));
    double lim = tfr_gnc.return_carrot_deg * (TFR_PI / 180.0); /* numpy.radians */
    if (v->dof == 6) {
        double n = sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9]), qn[4], qc[4], qe[4];
        for (int i = 0; i < 4; i++) qn[i] = x[6 + i] / n;
        qc[0] = -qn[0];
        qc[1] = -qn[1];
        qc[2] = -qn[2];
        qc[3] = qn[3];
        qmul(&ref[6], qc, qe);
        if (qe[3] < 0.0)
            for (int i = 0; i < 4; i++) qe[i] = -qe[i];
        double vn = norm3(qe);
        if (2.0 * atan2(vn, qe[3]) > lim) {
            double ax[3] = {qe[0] / vn, qe[1] / vn, qe[2] / vn}, an = norm3(ax), qa[4];
            for (int i = 0; i < 3; i++) qa[i] = sin(lim / 2) * (ax[i] / an); /* quat_from_axis_angle */
            qa[3] = cos(lim / 2);
            qmul(qa, qn, &ref[6]);
        }
    } else {
        double d = pd_pymod(ref[4] - x[4] + TFR_PI, 2 * TFR_PI) - TFR_PI;
        if (fabs(d) > lim) ref[4] = x[4] + (d > 0.0 ? 1.0 : (d < 0.0 ? -1.0 : 0.0)) * lim;
    }
}

/*
 * The brake's velocity aim v_ref [m/s, inertial] (piecewise.py _v_ref): the reference's, except in a return
 * rotation, where along each one-way axis e_u of the goal attitude s_u (e_u . v_ref) = min(s_u (e_u . v), -v_margin)
 * while s_u e_u . (r - r_hold) > 0, else 0 (beyond the hold point a motion either way is braked).
 */
static void brake_v_ref(const struct piecewise *pw, const double *x, double *v_ref)
{
    const struct tfr_vehicle *v = pw->v;
    int nf = v->n_axes;
    for (int i = 0; i < nf; i++) v_ref[i] = pw->ref[nf + i];
    if (tfr_gnc.v_margin_m_s <= 0.0 || pw->leg == pw->plan.n_legs - 1 || !after_translation(pw)) return;
    double R[3][3];
    vehicle_body_to_inertial(v, nf == 3 ? &pw->goal[6] : &pw->goal[4], R);
    for (int u = 0; u < nf; u++) {
        if (pw->s_one[u] == 0.0) continue;
        double s = pw->s_one[u], ev = 0.0, ep = 0.0;
        for (int j = 0; j < nf; j++) {
            ev += R[j][u] * x[nf + j];
            ep += R[j][u] * (x[j] - pw->goal[j]);
        }
        /* on the unbraked side of the hold point: at least v_margin on the braked side; beyond it: 0 */
        double a = s * ep > 0.0 ? (s * ev < -tfr_gnc.v_margin_m_s ? s * ev : -tfr_gnc.v_margin_m_s) : 0.0;
        for (int j = 0; j < nf; j++) v_ref[j] = v_ref[j] + R[j][u] * (s * a);
    }
}

int piecewise_step(struct piecewise *pw, int64_t k, double t, const double *x, double *f)
{
    const struct tfr_vehicle *v = pw->v;
    /* Re-planning rule: flown from a state outside the SPEC 5 band around the plan's start (a switch or
     * a rebuild mid-flight), null the rates first, then plan from there. */
    if (!pw->started) {
        pw->started = true;
        double pe, sp, rt, ae;
        leg_errors(v, x, pw->x0, &pe, &sp, &rt, &ae);
        pw->nulling = !(pe <= tfr_gnc.band_position_m && ae <= tfr_gnc.band_attitude_deg &&
                        sp <= tfr_gnc.band_speed_m_s && rt <= tfr_gnc.band_rate_deg_s);
    }
    /* ... and when a translation ends farther than the band from its target, re-plan from there */
    const struct pw_leg *cur = &pw->plan.legs[pw->leg];
    if (!pw->nulling && cur->kind == PW_TRANSLATE && pw->leg < pw->plan.n_legs - 1 && leg_done(pw, x)) {
        double e2 = 0.0;
        for (int i = 0; i < v->n_axes; i++) e2 += (x[i] - cur->x_ref[i]) * (x[i] - cur->x_ref[i]);
        if (sqrt(e2) > tfr_gnc.band_position_m) pw->nulling = true;
    }
    if (pw->nulling && null_step(pw, t, x, f) == 0) return 0;
    /* Leg logic: advance one leg per period; the PD loops resample against the new reference. */
    if (pw->leg < pw->plan.n_legs - 1 && leg_done(pw, x)) {
        pw->leg++;
        memcpy(pw->ref, pw->plan.legs[pw->leg].x_ref, sizeof pw->ref);
        pd_set_reference(&pw->pd, pw->ref, true);
        pw->leg_start_s[pw->leg] = t;
    }
    double gate = 1.0;
    if (pw->plan.legs[pw->leg].kind == PW_TRANSLATE) {
        tilt_reference(pw, k, x);
        pd_set_reference(&pw->pd, pw->ref, false);
        double ae = attitude_error_deg(v, x, pw->ref);
        if (ae > 0.0) gate = tfr_gnc.gate_deg / ae < 1.0 ? tfr_gnc.gate_deg / ae : 1.0;
    }
    double w[PD_MAX_WRENCH];
    bool rot_carrot = pw->plan.legs[pw->leg].kind == PW_ROTATE && tfr_gnc.return_carrot_deg > 0.0 &&
                      after_translation(pw);
    if (rot_carrot) { /* a return rotation turns slowly (att_carrot) */
        double carrot[TFR_STATE_MAX];
        att_carrot(pw, x, carrot);
        pd_set_reference(&pw->pd, carrot, false);
    }
    pd_wrench(&pw->pd, k, x, w);
    if (rot_carrot) pd_set_reference(&pw->pd, pw->ref, false);
    /* forces: pure-force directions only; a one-way axis only brakes (velocity term) */
    int nf = v->n_axes;
    const struct pd_gains *g = &pw->pd.g;
    double kd = 2 * g->zeta_pos * g->wn_pos * v->mass_kg, R[3][3], dv[3] = {0}, v_ref[3] = {0};
    vehicle_body_to_inertial(v, nf == 3 ? &x[6] : &x[4], R);
    brake_v_ref(pw, x, v_ref);
    for (int i = 0; i < nf; i++) dv[i] = x[nf + i] - v_ref[i];
    /* while a rotation leg turns the body (attitude error above tolerance) the position loop only brakes */
    bool turning = pw->plan.legs[pw->leg].kind == PW_ROTATE && attitude_error_deg(v, x, pw->ref) > tfr_gnc.leg_attitude_deg;
    for (int i = 0; i < nf; i++) {
        if (!pw->plan.rows[i] || turning) {
            double vb = 0.0;
            for (int j = 0; j < nf; j++) vb += R[j][i] * dv[j];
            w[i] = -kd * vb;
        }
        w[i] = clampd(w[i], -pw->f_lo[i], pw->f_hi[i]) * gate;
    }
    /* torques: an axis without a pure torque both ways only brakes its rate (damping term) */
    int nt = v->dof == 6 ? 3 : 1, r0 = v->state_len - nt;
    for (int i = 0; i < nt; i++)
        if (!pw->tq_pd[i])
            w[nf + i] = -(2 * g->zeta_att * g->wn_att) * v->inertia_kg_m2[i] * (x[r0 + i] - pw->ref[r0 + i]);
    /* holding the goal: a torque of a sign no thruster set gives purely only above the PD torque of
     * hold_deadband_deg, the other torques above hold_deadband_pure_deg, the bidirectional forces above the
     * PD force of hold_deadband_m, each by its excess (piecewise.py: the estimate's noise is not chased) */
    if (pw->leg == pw->plan.n_legs - 1 && !turning) {
        for (int i = 0; i < nt; i++) {
            double t = w[nf + i];
            bool impure = (t > 0.0 && pw->t_hi[i] <= 0.0) || (t < 0.0 && pw->t_lo[i] <= 0.0);
            double deg = impure ? tfr_gnc.hold_deadband_deg : tfr_gnc.hold_deadband_pure_deg;
            double db = g->wn_att * g->wn_att * v->inertia_kg_m2[i] * (deg / DEG);
            w[nf + i] = (t > 0.0 ? 1.0 : -1.0) * (fabs(t) - db > 0.0 ? fabs(t) - db : 0.0);
        }
        double f_db = v->mass_kg * (g->wn_pos * g->wn_pos) * tfr_gnc.hold_deadband_m;
        for (int i = 0; i < nf; i++)
            if (pw->plan.rows[i]) w[i] = (w[i] > 0.0 ? 1.0 : -1.0) * (fabs(w[i]) - f_db > 0.0 ? fabs(w[i]) - f_db : 0.0);
    }
    return alloc_solve(&pw->alloc, w, f);
}

int pw_leg_label(const struct pw_leg *leg, char *buf, int cap)
{
    static const char axes[] = "xyz";
    if (leg->kind == PW_ROTATE) return snprintf(buf, (size_t)cap, "rotate %+.1f deg about body %c", leg->angle * DEG,
                                                axes[leg->axis]);
    return snprintf(buf, (size_t)cap, "translate along body %c", axes[leg->axis]);
}
