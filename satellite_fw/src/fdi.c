/* Thruster FDI over the estimator's rate (fdi.h); mirrors satellite_fw/gnc/fdi.py operation by operation. */
#include "fdi.h"

#include <math.h>
#include <string.h>

#include "mat3.h"

unsigned long fdi_sizeof(void) { return (unsigned long)sizeof(struct fdi); }

void fdi_init(struct fdi *f, const struct tfr_vehicle *v)
{
    memset(f, 0, sizeof *f);
    f->v = v;
    f->m = v->dof == 6 ? 3 : 1;
    /* a_i = F_peak l_i / J: the rate acceleration of an open valve, per axis */
    for (int i = 0; i < v->n_thrusters; i++)
        for (int j = 0; j < f->m; j++) f->a[i][j] = v->peak_thrust_n * v->torque_per_n_m[i][j] / v->inertia_kg_m2[j];
    f->last_alarm_t = NAN;
    f->D = NAN;
    for (int i = 0; i < TFR_MAX_THRUSTERS; i++) f->iso_t[i] = f->iso_onset[i] = f->iso_margin[i] = NAN;
    /* excitation: the balanced partner (opposite direction and torque) and the pulse on-time
     * tau_x = sqrt(pulse_d2) s0 / |a_i| rounded up to the quantum, at most pulse_max_s */
    const struct tfr_fdi_consts *c = &v->fdi;
    double s0 = c->sigma_gyro * sqrt(2.0 / c->n_gyro), q = v->on_time_quantum_s;
    for (int i = 0; i < v->n_thrusters; i++) {
        f->partner[i] = -1;
        for (int j = 0; j < v->n_thrusters && f->partner[i] < 0; j++) {
            bool opp = true;
            for (int k = 0; k < 3; k++)
                opp = opp && fabs(v->direction[j][k] + v->direction[i][k]) < 1e-9 &&
                      fabs(v->torque_per_n_m[j][k] + v->torque_per_n_m[i][k]) < 1e-9;
            if (opp) f->partner[i] = j;
        }
        double an = 0.0;
        for (int j = 0; j < f->m; j++) an += f->a[i][j] * f->a[i][j];
        an = sqrt(an);
        double raw = an > 0 ? sqrt(c->pulse_d2) * s0 / an : c->pulse_max_s;
        double tau = ceil(raw / q - 1e-9) * q;
        f->pulse_s[i] = tau < c->pulse_max_s ? tau : c->pulse_max_s;
        f->judged[i] = -INFINITY;
        f->pair_pulse_t[i] = -INFINITY;
    }
    f->want = -1;
    f->last_pulse_t = -INFINITY;
}

static void coast(const struct fdi *f, const double *on, uint16_t mask, int *n_c, double *m_c);
static double quad(int m, const double *d, double Si[3][3]);

/* The idle test's on-time [s] (fdi.py FDI._idle_tau): the shortest pulse_s[i] + j q whose stuck-off
 * energy g_i^T S^-1 g_i in the coming period reaches idle_d2, g = a (on-times with the pulse),
 * S = s_g^2 (1/n_k + 1/n_{k+1}) I + s_t^2 g^T g; pulse_max_s if none up to it does. */
static double idle_tau(const struct fdi *f, int i, int p, const double *on, uint16_t mask, bool alone)
{
    const struct tfr_vehicle *v = f->v;
    const struct tfr_fdi_consts *c = &v->fdi;
    int n = v->n_thrusters, m = f->m;
    double q = v->on_time_quantum_s, base = f->pulse_s[i];
    for (int j = 0; base + j * q <= c->pulse_max_s + 1e-12; j++) {
        double tau = base + j * q, o[TFR_MAX_THRUSTERS] = {0}, g[TFR_MAX_THRUSTERS][3] = {{0}};
        for (int k = 0; k < n; k++) o[k] = on[k];
        o[i] += tau;
        if (!alone) o[p] += tau;
        int n_c;
        double m_c;
        coast(f, o, mask, &n_c, &m_c);
        for (int k = 0; k < n; k++) {
            if (f->health[k] == FDI_STUCK_OFF) o[k] = 0.0;
            for (int l = 0; l < m; l++) g[k][l] = f->a[k][l] * o[k];
        }
        double S[3][3] = {{0}}, Si[3][3] = {{0}}, sg = c->sigma_gyro * c->sigma_gyro * (1.0 / n_c + 1.0 / f->prev_n);
        double st2 = c->impulse_sigma * c->impulse_sigma;
        for (int a = 0; a < m; a++)
            for (int b = 0; b < m; b++) {
                double gg = 0.0;
                for (int k = 0; k < n; k++) gg += g[k][a] * g[k][b];
                S[a][b] = (a == b ? sg : 0.0) + st2 * gg;
            }
        if (m == 3) mat3_inv(S, Si);
        else Si[0][0] = 1.0 / S[0][0];
        if (quad(m, g[i], Si) >= c->idle_d2) return tau;
    }
    return c->pulse_max_s;
}

int fdi_excite(struct fdi *f, double t, double *on, uint16_t mask, const double *vel)
{
    const struct tfr_vehicle *v = f->v;
    const struct tfr_fdi_consts *c = &v->fdi;
    int i = f->want;
    if (i < 0 || !f->have_prev) return 0;
    int p = f->partner[i];
    bool idle = f->want_idle;
    double tau = f->pulse_s[i], win = v->window_s, mx = 0.0, nw = 0.0;
    for (int j = 0; j < v->n_thrusters; j++)
        if (on[j] > mx) mx = on[j];
    for (int j = 0; j < f->m; j++) nw += f->prev_w[j] * f->prev_w[j];
    /* quiet (settled or holding): estimated speed and rate inside the band's; then a pair at most
     * once per quiet_pulse_periods (fdi.py FDI.excite) */
    bool quiet = false, near = false;
    if (vel != NULL) {
        double nv = 0.0;
        for (int j = 0; j < v->n_axes; j++) nv += vel[j] * vel[j];
        quiet = sqrt(nv) <= c->quiet_speed && sqrt(nw) <= c->quiet_rate;
        /* idle tests only clearly in motion: not within twice the quiet limits (arriving, settling) */
        near = sqrt(nv) <= 2 * c->quiet_speed && sqrt(nw) <= 2 * c->quiet_rate;
    }
    /* the budget is for judging brief firings; a pair the likelihood already points at is tested */
    bool quiet_ok = idle ? !near
                         : (!quiet || f->want_lead || t - f->pair_pulse_t[i] >= c->quiet_pulse_periods * v->period_s - 1e-9);
    /* an idle thruster whose partner is known failed is tested alone (no balanced pair is left) */
    /* an idle thruster whose partner the FDI isolated is tested alone (no balanced pair is left; a
     * partner only in the told mask, e.g. announced: no test) */
    bool alone = idle && p >= 0 && f->health[p] != FDI_NOMINAL && !(mask >> i & 1u);
    if (idle && p >= 0) tau = idle_tau(f, i, p, on, mask, alone);
    bool ok = p >= 0 && f->health[i] == FDI_NOMINAL && !(mask >> i & 1u) &&
              (alone || (f->health[p] == FDI_NOMINAL && !(mask >> p & 1u))) &&
              t - f->last_pulse_t >= c->pulse_gap * v->period_s - 1e-9 && mx < win - 1e-12 &&
              on[i] + tau <= win + 1e-12 && (alone || on[p] + tau <= win + 1e-12) && sqrt(nw) < c->rate_limit / 2 &&
              quiet_ok;
    if (!ok) return 0;
    if (quiet) f->pair_pulse_t[i] = f->pair_pulse_t[p] = t; /* the quiet budget counts quiet pulses */
    on[i] += tau;
    if (!alone) on[p] += tau;
    f->last_pulse_t = t;
    f->n_pulses++;
    if (idle) { /* tested: the next idle test of these valves after idle_periods */
        f->judged[i] = t;
        if (!alone) f->judged[p] = t;
    }
    if (alone) f->alone_done[i] = true;
    f->want = -1;
    return 1;
}

uint16_t fdi_bits(const struct fdi *f, enum fdi_health h)
{
    uint16_t b = 0;
    for (int i = 0; i < f->v->n_thrusters; i++)
        if (f->health[i] == h) b = (uint16_t)(b | (1u << i));
    return b;
}

/* Coast samples the estimator averaged (its rule, estimator.h): after the last valve closed,
 * j0 = min(N-1, max(0, ceil(t_last / dt) - 1)); n = N - j0 samples with mean time dt (j0 + 1 + N) / 2. */
static void coast(const struct fdi *f, const double *on, uint16_t mask, int *n_c, double *m_c)
{
    const struct tfr_vehicle *v = f->v;
    int n = v->fdi.n_gyro;
    double dt = v->period_s / n, t_last = 0.0;
    if (on != NULL)
        for (int i = 0; i < v->n_thrusters; i++) {
            double x = (mask >> i & 1u) ? 0.0 : on[i];
            if (x > t_last) t_last = x;
        }
    int j0 = (int)ceil(t_last / dt - 1e-9) - 1;
    if (j0 < 0) j0 = 0;
    if (j0 > n - 1) j0 = n - 1;
    *n_c = n - j0;
    *m_c = dt * (j0 + 1 + n) / 2;
}

static double quad(int m, const double *d, double Si[3][3]) /* d^T Si d */
{
    double s = 0.0;
    for (int i = 0; i < m; i++) {
        double row = 0.0;
        for (int j = 0; j < m; j++) row += Si[i][j] * d[j];
        s += d[i] * row;
    }
    return s;
}

/* -e2 (d^T Si s)^2 / (1 + e2 s^T Si s) + log(1 + e2 s^T Si s), d = r - s */
static double on_correction(int m, const double *r, const double *s, double Si[3][3], double e2)
{
    double Ss[3] = {0, 0, 0}, ss = 0.0, ds = 0.0;
    for (int i = 0; i < m; i++)
        for (int j = 0; j < m; j++) Ss[i] += Si[i][j] * s[j];
    for (int i = 0; i < m; i++) {
        ss += s[i] * Ss[i];
        ds += (r[i] - s[i]) * Ss[i];
    }
    return -e2 * ds * ds / (1.0 + e2 * ss) + log1p(e2 * ss);
}

static void cross(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* The translation filter's transition F (with the disturbance state; K_d = 0 without it): e F^T */
static void prop_F(double T, double e[3])
{
    double r = e[0] * 1.0 + e[1] * T + e[2] * (T * T / 2), vv = e[0] * 0.0 + e[1] * 1.0 + e[2] * T;
    double d = e[0] * 0.0 + e[1] * 0.0 + e[2] * 1.0;
    e[0] = r;
    e[1] = vv;
    e[2] = d;
}

/* Translation terms of onset o over periods o..K-1 of the window b: the filter state error of each
 * hypothesis e- = F e+ + dz, mu = e-[0] in the fix innovation, e+ = e- - K mu (e = 0 before o); each
 * fix adds sum over axes of (nu - mu)^2 / S_r (stuck-on: / (S_r + s_t^2 mu^2), + log1p(s_t^2 mu^2 / S_r))
 * to Q[mode][thruster]; e ends as the state error after period K-1. Cx (NULL: not wanted) gets the
 * stuck-off pair cross term, each fix adding 2 sum over axes of mu_i mu_j / S_r (fdi.py _translation). */
static void translation_onset(const struct fdi *f, const struct fdi_period *b, int K, int o,
                              double Q[2][TFR_MAX_THRUSTERS], double e[2][TFR_MAX_THRUSTERS][3][3],
                              double Cx[TFR_MAX_THRUSTERS][TFR_MAX_THRUSTERS])
{
    const struct tfr_vehicle *v = f->v;
    int n = v->n_thrusters, nax = v->n_axes;
    double e2 = v->fdi.impulse_sigma * v->fdi.impulse_sigma, T = v->period_s;
    memset(e, 0, sizeof(double) * 2 * TFR_MAX_THRUSTERS * 9);
    for (int a = 0; a < 2; a++)
        for (int i = 0; i < n; i++) Q[a][i] = 0.0;
    if (Cx != NULL)
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) Cx[i][j] = 0.0;
    for (int k = o; k < K; k++) {
        double mu0[TFR_MAX_THRUSTERS][3] = {{0}};
        for (int a = 0; a < 2; a++)
            for (int i = 0; i < n; i++) {
                double q = 0.0;
                for (int ax = 0; ax < nax; ax++) {
                    double *x = e[a][i][ax];
                    prop_F(T, x);
                    for (int j = 0; j < 3; j++) x[j] = x[j] + b[k].dz[a][i][ax][j];
                    if (!b[k].fresh) continue;
                    double mu = x[0], dd = b[k].nu[ax] - mu;
                    if (a == 0) mu0[i][ax] = mu;
                    if (a == 1) q += dd * dd / (b[k].Sr + e2 * mu * mu) + log1p(e2 * mu * mu / b[k].Sr);
                    else q += dd * dd / b[k].Sr;
                    for (int j = 0; j < 3; j++) x[j] = x[j] - mu * b[k].K[j];
                }
                if (b[k].fresh) Q[a][i] += q;
            }
        if (Cx != NULL && b[k].fresh)
            for (int i = 0; i < n; i++)
                for (int j = 0; j < n; j++) {
                    double d = 0.0;
                    for (int ax = 0; ax < nax; ax++) d += mu0[i][ax] * mu0[j][ax];
                    Cx[i][j] += 2.0 * d / b[k].Sr;
                }
    }
}

/* What isolate computed that the pair test (isolate_pair) reuses. */
struct pair_terms {
    const struct fdi_period *b;
    int K;
    const double *q0r, *q0t;                          /**< nominal's rate / translation term per period */
    const double (*qo)[TFR_MAX_THRUSTERS];            /**< [period][thruster] stuck-off rate term */
    const double *c0;                                 /**< prefix sums of nominal's terms */
    const double (*Qt)[2][TFR_MAX_THRUSTERS];         /**< [onset][mode][thruster] translation sums */
    const double (*Ct)[TFR_MAX_THRUSTERS][TFR_MAX_THRUSTERS]; /**< [onset] pair cross terms */
    double L_nom, L_single;                           /**< nominal's and the best single's log-likelihood */
    int dof;                                          /**< the window's residual components */
};

/* Two valves failed off at one onset (fdi.py FDI._isolate_pair): per period (r - s_i - s_j)^T Si
 * (r - s_i - s_j) = q_i + q_j - q0 + 2 s_i^T Si s_j, per fix the same with mu_i + mu_j (Ct); the best
 * pair of nominal valves is declared when it leads nominal, every single and every other pair by llr
 * and its -2 L is within fit_threshold[dof]. Returns the lower 1-based thruster declared, or 0. */
/* Running best and second best of a scan: true when L is the new best (strictly greater, so the
 * first maximum in scan order wins, as numpy's argmax). */
static bool top_two(double L, double *first, double *second)
{
    if (L > *first) {
        *second = *first;
        *first = L;
        return true;
    }
    if (L > *second) *second = L;
    return false;
}

static int isolate_pair(struct fdi *f, double t, double llr, const struct pair_terms *p)
{
    const struct tfr_vehicle *v = f->v;
    int n = v->n_thrusters, m = f->m, K = p->K;
    const struct fdi_period *b = p->b;
    double Lp[FDI_MAX_BUF][TFR_MAX_THRUSTERS][TFR_MAX_THRUSTERS];
    double suf[TFR_MAX_THRUSTERS][TFR_MAX_THRUSTERS] = {{0}}, t0[FDI_MAX_BUF + 1];
    t0[K] = 0.0;
    for (int k = K - 1; k >= 0; k--) t0[k] = (k == K - 1 ? 0.0 : t0[k + 1]) + p->q0t[k];
    for (int k = K - 1; k >= 0; k--) { /* suffix sums of the per-period rate terms, from the end */
        double Sg[TFR_MAX_THRUSTERS][3] = {{0}};
        for (int j = 0; j < n; j++)
            for (int a = 0; a < m; a++)
                for (int c = 0; c < m; c++) Sg[j][a] += b[k].Si[a][c] * b[k].sig[0][j][c];
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double x = 0.0;
                for (int a = 0; a < m; a++) x += b[k].sig[0][i][a] * Sg[j][a];
                double per = p->qo[k][i] + p->qo[k][j] - p->q0r[k] + 2.0 * x;
                suf[i][j] = (k == K - 1 ? 0.0 : suf[i][j]) + per;
                Lp[k][i][j] = -0.5 * (p->c0[k] + suf[i][j] + p->Qt[k][0][i] + p->Qt[k][0][j] - t0[k] + p->Ct[k][i][j]);
            }
    }
    /* periods in which both members were commanded (a stuck-off signature: rate or velocity) */
    int both[TFR_MAX_THRUSTERS][TFR_MAX_THRUSTERS] = {{0}};
    for (int k = 0; k < K; k++) {
        bool fired[TFR_MAX_THRUSTERS] = {false};
        for (int i = 0; i < n; i++) {
            for (int a = 0; a < m; a++) fired[i] = fired[i] || b[k].sig[0][i][a] != 0.0;
            for (int ax = 0; ax < v->n_axes; ax++) fired[i] = fired[i] || b[k].dz[0][i][ax][1] != 0.0;
        }
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) both[i][j] += fired[i] && fired[j];
    }
    double first = -INFINITY, second = -INFINITY;
    int bi = 0, bj = 0;
    for (int i = 0; i < n; i++) /* row-major, the first maximum wins (numpy argmax) */
        for (int j = 0; j < n; j++) {
            double L = -INFINITY;
            if (j > i && f->health[i] == FDI_NOMINAL && f->health[j] == FDI_NOMINAL &&
                both[i][j] >= v->fdi.pair_min_periods)
                for (int o = 0; o < K; o++)
                    if (Lp[o][i][j] > L) L = Lp[o][i][j];
            if (top_two(L, &first, &second)) {
                bi = i;
                bj = j;
            }
        }
    double rival = p->L_nom > p->L_single ? p->L_nom : p->L_single;
    if (second > rival) rival = second;
    double margin = first - rival;
    if (!(margin > llr) || -2.0 * first > v->fdi.fit_threshold[p->dof]) return 0;
    int o = 0;
    for (int k = K - 1; k >= 0; k--)
        if (Lp[k][bi][bj] >= first - v->fdi.onset_tie_nats) {
            o = k;
            break;
        }
    double Q[2][TFR_MAX_THRUSTERS], e[2][TFR_MAX_THRUSTERS][3][3];
    translation_onset(f, b, K, o, Q, e, NULL); /* both members' filter errors join e_known */
    for (int ax = 0; ax < v->n_axes; ax++)
        for (int j = 0; j < 3; j++) f->e_known[ax][j] = f->e_known[ax][j] + e[0][bi][ax][j] + e[0][bj][ax][j];
    int ids[2] = {bi, bj};
    for (int q = 0; q < 2; q++) {
        f->health[ids[q]] = FDI_STUCK_OFF;
        f->iso_t[ids[q]] = t;
        f->iso_onset[ids[q]] = b[o].t0;
        f->iso_margin[ids[q]] = margin;
        f->new_bits |= (uint16_t)(1u << ids[q]);
    }
    f->n_iso += 2;
    f->n_pair_iso++;
    f->n_buf = 0;
    f->alarm = false;
    f->want = -1;
    return bi + 1;
}

/* Likelihood over (thruster, mode, onset) in the isolation window: with q0_j = r^T Si r and
 * q_h,j = (r - s)^T Si (r - s) (q1: the onset-period signature), onset o gives
 *   L = -1/2 (sum_{j<o} q0_j + q1_o + sum_{j>o} q_h,j);
 * the best (mode, thruster) over o is declared when it leads nominal (-1/2 sum q0) and every other
 * (mode, thruster) by llr nats. Returns the 1-based thruster declared, or 0. */
static int isolate(struct fdi *f, double t, double llr)
{
    const struct tfr_vehicle *v = f->v;
    int n = v->n_thrusters, m = f->m, W = v->fdi.W_iso;
    int K = f->n_buf < W ? f->n_buf : W;
    double e2 = v->fdi.impulse_sigma * v->fdi.impulse_sigma;
    const struct fdi_period *b = &f->buf[f->n_buf - K];
    double c0[FDI_MAX_BUF + 1], q1[FDI_MAX_BUF][2][TFR_MAX_THRUSTERS], ch[FDI_MAX_BUF + 1][2][TFR_MAX_THRUSTERS];
    double q0r[FDI_MAX_BUF], q0t[FDI_MAX_BUF], qo[FDI_MAX_BUF][TFR_MAX_THRUSTERS];
    /* nominal per period: rate r^T Si r plus translation |nu|^2 / S_r */
    c0[0] = 0.0;
    for (int k = 0; k < K; k++) {
        double qt = 0.0;
        if (b[k].fresh) {
            for (int ax = 0; ax < v->n_axes; ax++) qt += b[k].nu[ax] * b[k].nu[ax];
            qt = qt / b[k].Sr;
        }
        q0r[k] = quad(m, b[k].r, (double(*)[3])b[k].Si);
        q0t[k] = qt;
        c0[k + 1] = c0[k] + (q0r[k] + qt);
    }
    for (int a = 0; a < 2; a++)
        for (int i = 0; i < n; i++) ch[K][a][i] = 0.0;
    for (int k = K - 1; k >= 0; k--) /* suffix sums, accumulated from the end */
        for (int a = 0; a < 2; a++)
            for (int i = 0; i < n; i++) {
                double d[3], d1[3];
                for (int j = 0; j < m; j++) {
                    d[j] = b[k].r[j] - b[k].sig[a][i][j];
                    d1[j] = b[k].r[j] - b[k].sig_first[a][i][j];
                }
                double qd = quad(m, d, (double(*)[3])b[k].Si), qd1 = quad(m, d1, (double(*)[3])b[k].Si);
                if (a == 1) { /* stuck-on: covariance S + s_t^2 s s^T (Sherman-Morrison, log det) */
                    qd += on_correction(m, b[k].r, b[k].sig[1][i], (double(*)[3])b[k].Si, e2);
                    qd1 += on_correction(m, b[k].r, b[k].sig_first[1][i], (double(*)[3])b[k].Si, e2);
                }
                if (a == 0) qo[k][i] = qd;
                ch[k][a][i] = (k == K - 1 ? 0.0 : ch[k + 1][a][i]) + qd;
                q1[k][a][i] = qd1;
            }
    double Lb[2][TFR_MAX_THRUSTERS], Qt[FDI_MAX_BUF][2][TFR_MAX_THRUSTERS], e[2][TFR_MAX_THRUSTERS][3][3];
    double Ct[FDI_MAX_BUF][TFR_MAX_THRUSTERS][TFR_MAX_THRUSTERS];
    int best_o[2][TFR_MAX_THRUSTERS];
    for (int o = 0; o < K; o++) translation_onset(f, b, K, o, Qt[o], e, Ct[o]);
    for (int a = 0; a < 2; a++)
        for (int i = 0; i < n; i++) {
            best_o[a][i] = 0;
            Lb[a][i] = -INFINITY;
            double L[FDI_MAX_BUF];
            for (int o = 0; o < K; o++) {
                L[o] = -0.5 * (c0[o] + q1[o][a][i] + ch[o + 1][a][i] + Qt[o][a][i]);
                if (L[o] > Lb[a][i]) Lb[a][i] = L[o];
            }
            /* onsets before the first informative period tie up to rounding: the latest one within
             * onset_tie_nats of the best */
            for (int o = K - 1; o >= 0; o--)
                if (L[o] >= Lb[a][i] - v->fdi.onset_tie_nats) {
                    best_o[a][i] = o;
                    break;
                }
            if (f->health[i] != FDI_NOMINAL) Lb[a][i] = -INFINITY; /* already isolated */
        }
    double L_nom = -0.5 * c0[K], first = -INFINITY, second = -INFINITY;
    int ba = 0, bi = 0;
    for (int a = 0; a < 2; a++) /* row-major order: the first maximum wins, as numpy's argmax */
        for (int i = 0; i < n; i++) {
            double L = Lb[a][i];
            if (top_two(L, &first, &second)) {
                ba = a;
                bi = i;
            }
        }
    double margin = first - (L_nom > second ? L_nom : second);
    int dof = 0;
    for (int k = 0; k < K; k++) dof += (b[k].Si[0][0] > 0 ? m : 0) + (b[k].fresh ? v->n_axes : 0);
    struct pair_terms pt = {b, K, q0r, q0t, qo, c0, Qt, Ct, L_nom, first, dof};
    if (!(margin > llr)) {
        /* ambiguous: the leader explains the data but not better than the runner-up: test it */
        if (first - L_nom > llr && ba == 0 && f->partner[bi] >= 0) {
            f->want = bi;
            f->want_lead = true;
            f->want_idle = false;
        }
        return v->fdi.pairs ? isolate_pair(f, t, llr, &pt) : 0;
    }
    /* a stuck-on winner must fit by itself (fdi.py): -2 L against chi2_{1-p_fit}(residual components) */
    if (ba == 1 && -2.0 * first > v->fdi.fit_threshold[dof]) {
        f->n_unfit++;
        return v->fdi.pairs ? isolate_pair(f, t, llr, &pt) : 0;
    }
    translation_onset(f, b, K, best_o[ba][bi], Qt[0], e, NULL); /* the winner's filter error joins e_known */
    for (int ax = 0; ax < v->n_axes; ax++)
        for (int j = 0; j < 3; j++) f->e_known[ax][j] = f->e_known[ax][j] + e[ba][bi][ax][j];
    f->health[bi] = (uint8_t)(1 + ba);
    f->new_bits |= (uint16_t)(1u << bi);
    f->iso_t[bi] = t;
    f->iso_onset[bi] = b[best_o[ba][bi]].t0;
    f->iso_margin[bi] = margin;
    f->n_iso++;
    f->n_buf = 0;
    f->alarm = false;
    f->want = -1;
    return bi + 1;
}

int fdi_update(struct fdi *f, double t, const double *on_times, uint16_t mask, const double *omega,
               const double *att, const double *pos_inn, double pos_S, const double *pos_K)
{
    const struct tfr_vehicle *v = f->v;
    const struct tfr_fdi_consts *c = &v->fdi;
    int n = v->n_thrusters, m = f->m, n_c;
    double m_c, T = v->period_s, w[3] = {0.0, 0.0, 0.0};
    for (int j = 0; j < m; j++) w[j] = omega[j];
    coast(f, on_times, mask, &n_c, &m_c);
    bool had_att = f->have_att;
    double att_start[4] = {f->prev_att[0], f->prev_att[1], f->prev_att[2], f->prev_att[3]};
    f->have_att = att != NULL;
    if (att != NULL)
        for (int j = 0; j < (v->dof == 6 ? 4 : 1); j++) f->prev_att[j] = att[j];
    bool had = f->have_prev;
    double pw[3] = {f->prev_w[0], f->prev_w[1], f->prev_w[2]}, pm = f->prev_m;
    int pn = f->prev_n;
    f->have_prev = true;
    f->prev_t = t;
    f->new_bits = 0;
    memcpy(f->prev_w, w, sizeof w);
    f->prev_n = n_c;
    f->prev_m = m_c;
    if (!had || on_times == NULL) return 0;

    /* predicted rate change: nominal valves g_i = a_i tau_i, stuck-on ones open all period */
    struct fdi_period p;
    memset(&p, 0, sizeof p);
    double g[TFR_MAX_THRUSTERS][3] = {{0}}, alpha_on[TFR_MAX_THRUSTERS][3] = {{0}}, pred[3] = {0, 0, 0};
    double span = T + m_c - pm;
    for (int i = 0; i < n; i++) {
        double tau = f->health[i] == FDI_STUCK_OFF ? 0.0 : on_times[i];
        for (int j = 0; j < m; j++) {
            g[i][j] = f->a[i][j] * tau;
            alpha_on[i][j] = f->a[i][j] * span;
        }
    }
    double pg[3] = {0, 0, 0}, pa[3] = {0, 0, 0};
    for (int i = 0; i < n; i++)
        for (int j = 0; j < m; j++) {
            if (f->health[i] == FDI_STUCK_ON) pa[j] += alpha_on[i][j];
            else pg[j] += g[i][j];
        }
    for (int j = 0; j < m; j++) pred[j] = pg[j] + pa[j];
    /* S = s_g^2 (1/n_k + 1/n_{k+1}) I + s_t^2 g^T g */
    double S[3][3] = {{0}}, sg = c->sigma_gyro * c->sigma_gyro * (1.0 / n_c + 1.0 / pn), st2 = c->impulse_sigma * c->impulse_sigma;
    for (int j = 0; j < m; j++)
        for (int l = 0; l < m; l++) {
            double gg = 0.0;
            for (int i = 0; i < n; i++) gg += g[i][j] * g[i][l];
            S[j][l] = (j == l ? sg : 0.0) + st2 * gg;
        }
    if (v->dof == 6) {
        /* gyroscopic term at the midpoint rate w_m = w_k + pred/2; half of it as model uncertainty */
        const double *J = v->inertia_kg_m2;
        double wm[3], Jw[3], cr[3], gyro[3], Jp[3], cp[3];
        for (int j = 0; j < 3; j++) {
            wm[j] = pw[j] + pred[j] / 2;
            Jw[j] = J[j] * wm[j];
        }
        cross(wm, Jw, cr);
        for (int j = 0; j < 3; j++) {
            gyro[j] = cr[j] / J[j] * T;
            pred[j] = pred[j] - gyro[j];
        }
        for (int j = 0; j < 3; j++) Jp[j] = J[j] * pred[j];
        cross(pred, Jp, cp);
        /* the inertia error bound s_J through (J_k - J_j) w_j w_k / J_i T:
         * var_i = (s_J T w_j w_k / J_i)^2 (J_j^2 + J_k^2) */
        for (int j = 0; j < 3; j++) {
            int a = (j + 1) % 3, b = (j + 2) % 3;
            double e1 = c->impulse_sigma * gyro[j], e2 = 0.5 * cp[j] / J[j] * T;
            double e3 = c->inertia_sigma * T * (wm[a] * wm[b]) / J[j];
            S[j][j] = S[j][j] + (e1 * e1 + e2 * e2 + e3 * e3 * (J[a] * J[a] + J[b] * J[b]));
        }
    }
    for (int j = 0; j < m; j++) p.r[j] = (w[j] - pw[j]) - pred[j];
    memcpy(f->r_last, p.r, sizeof p.r);
    /* translation: per hypothesis the impulse the filter did not model (filter on-times te: the mask
     * it used), stuck-off -A R d_i [te (T - te/2), te], stuck-on A R d_i [T^2/2 - te (T - te/2), T - te] */
    int nax = v->n_axes;
    memset(p.dz, 0, sizeof p.dz);
    if (had_att) {
        double R[3][3], A = v->peak_thrust_n / v->mass_kg;
        double Re[3][3];
        vehicle_body_to_inertial(v, att_start, R);
        /* a valve open all period turns with the body: its mean direction, the chord of the start and
         * end directions (the start's where the end attitude is missing) */
        vehicle_body_to_inertial(v, att != NULL ? f->prev_att : att_start, Re);
        for (int i = 0; i < n; i++) {
            double te = (mask >> i & 1u) ? 0.0 : on_times[i];
            for (int ax = 0; ax < nax; ax++) {
                double d = 0.0, de = 0.0;
                for (int c2 = 0; c2 < nax; c2++) d += R[ax][c2] * v->direction[i][c2];
                for (int c2 = 0; c2 < nax; c2++) de += Re[ax][c2] * v->direction[i][c2];
                double dm = 0.5 * (d + de);
                p.dz[0][i][ax][0] = -A * d * (te * (T - te / 2));
                p.dz[0][i][ax][1] = -A * d * te;
                p.dz[1][i][ax][0] = A * (dm * (T * T / 2) - d * (te * (T - te / 2)));
                p.dz[1][i][ax][1] = A * (dm * T - d * te);
            }
        }
    }
    /* the faults already isolated, propagated through the filter and taken out of the innovation */
    for (int ax = 0; ax < nax; ax++) {
        double so[3] = {0, 0, 0}, sn[3] = {0, 0, 0};
        for (int i = 0; i < n; i++)
            for (int j = 0; j < 3; j++) {
                if (f->health[i] == FDI_STUCK_OFF) so[j] += p.dz[0][i][ax][j];
                if (f->health[i] == FDI_STUCK_ON) sn[j] += p.dz[1][i][ax][j];
            }
        prop_F(T, f->e_known[ax]);
        for (int j = 0; j < 3; j++) f->e_known[ax][j] = (f->e_known[ax][j] + so[j]) + sn[j];
    }
    p.fresh = pos_inn != NULL && pos_K != NULL && pos_S > 0;
    p.Sr = p.fresh ? pos_S : 1.0;
    if (p.fresh)
        for (int ax = 0; ax < nax; ax++) {
            double mu = f->e_known[ax][0];
            p.nu[ax] = pos_inn[ax] - mu;
            for (int j = 0; j < 3; j++) {
                p.K[j] = pos_K[j];
                f->e_known[ax][j] = f->e_known[ax][j] - mu * p.K[j];
            }
        }
    double nw = 0.0, np = 0.0;
    for (int j = 0; j < m; j++) {
        nw += w[j] * w[j];
        np += pw[j] * pw[j];
    }
    bool held = (sqrt(nw) > sqrt(np) ? sqrt(nw) : sqrt(np)) > c->rate_limit;
    if (held) {
        f->held++;
        f->D = NAN;
        bool known = false;
        for (int i = 0; i < n; i++) known = known || f->health[i] != FDI_NOMINAL;
        if (known) { /* a known fault spinning the vehicle: hold */
            f->n_buf = 0;
            f->alarm = false;
            return 0;
        }
        /* the rate channel is not trusted (Si = 0, memset above); the translation channel goes on */
    } else if (m == 3) {
        mat3_inv(S, p.Si);
    } else {
        p.Si[0][0] = 1.0 / S[0][0];
    }
    /* signatures: stuck-off s = -g_i; stuck-on s = a_i (T + m_{k+1} - m_k) - g_i, at the onset
     * period a_i m_{k+1} - g_i (open from the period start) */
    for (int i = 0; i < n; i++)
        for (int j = 0; j < m; j++) {
            p.sig[0][i][j] = p.sig_first[0][i][j] = -g[i][j];
            p.sig[1][i][j] = alpha_on[i][j] - g[i][j];
            p.sig_first[1][i][j] = f->a[i][j] * m_c - g[i][j];
        }
    p.t = t;
    p.t0 = t - T;
    int keep = c->W > c->W_iso ? c->W : c->W_iso;
    if (f->n_buf == keep) {
        memmove(&f->buf[0], &f->buf[1], (size_t)(keep - 1) * sizeof f->buf[0]);
        f->n_buf--;
    }
    f->buf[f->n_buf++] = p;
    if (held) {
        f->want = -1;
        f->want_lead = false;
        f->want_idle = false;
        if (f->alarm) return isolate(f, t, c->llr);
        int got = isolate(f, t, c->llr_quiet);
        if (got) {
            f->n_alarms++;
            f->last_alarm_t = t;
        }
        return got;
    }
    double D = 0.0;
    for (int k = f->n_buf > c->W ? f->n_buf - c->W : 0; k < f->n_buf; k++)
        D += quad(m, f->buf[k].r, f->buf[k].Si);
    f->D = D;
    /* excitation bookkeeping: this period's stuck-off signature energy g_i^T Si g_i per thruster */
    f->want = -1;
    f->want_lead = false;
    double best = INFINITY;
    for (int i = 0; i < n; i++) {
        double en = quad(m, g[i], p.Si);
        if (en >= c->judge_d2) f->judged[i] = t;
        bool cand = f->health[i] == FDI_NOMINAL && on_times[i] > 0 && en < c->judge_d2 &&
                    t - f->judged[i] > c->judge_periods * T - 1e-9 && f->partner[i] >= 0;
        if (cand && f->judged[i] < best) {
            best = f->judged[i];
            f->want = i;
        }
    }
    f->want_idle = false;
    if (f->want < 0 && c->idle_periods > 0) {
        /* idle test (fdi.py): the longest-untested idle thruster, if no brief firing waits */
        best = INFINITY;
        for (int i = 0; i < n; i++) {
            /* a valve whose partner is known failed only once: its healthy pulse is a kick the
             * others cannot take back without rotating; none for a valve in the told mask or with
             * its partner only there */
            int q = f->partner[i];
            bool p_failed = q >= 0 && f->health[q] != FDI_NOMINAL, p_told = q >= 0 && (mask >> q & 1u);
            bool idle = f->health[i] == FDI_NOMINAL && q >= 0 && on_times[i] <= 0 &&
                        t - f->judged[i] > c->idle_periods * T - 1e-9 && !(p_failed && f->alone_done[i]) &&
                        !(p_told && !p_failed) && !(mask >> i & 1u);
            if (idle && f->judged[i] < best) {
                best = f->judged[i];
                f->want = i;
                f->want_idle = true;
            }
        }
    }
    bool was = f->alarm;
    f->alarm = D > c->threshold;
    if (f->alarm && !was) {
        f->n_alarms++;
        f->last_alarm_t = t;
    }
    if (f->alarm) return isolate(f, t, c->llr);
    int got = isolate(f, t, c->llr_quiet);
    if (got) { /* small firings accumulated: the isolation is the detection */
        f->n_alarms++;
        f->last_alarm_t = t;
    }
    return got;
}
