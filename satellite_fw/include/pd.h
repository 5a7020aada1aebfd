/**
 * @file pd.h
 * @brief Multi-rate PD laws of thesis eqs 4.9-4.14 (port of satellite_fw/gnc/pd.py).
 *
 * Translation (inertial):  f = -wn^2 m (r - r_ref) - 2 zeta wn m (v - v_ref)          [N]
 * Attitude (body), 6DOF:   tau = -2 wn^2 J e_q - 2 zeta wn J (w - w_ref),
 *                          e_q = -vec(q_ref (x) q^-1)                                  [N m]
 *                  3DOF:   tau = -wn^2 J dth - 2 zeta wn J (w - w_ref), dth wrapped to [-pi, pi)
 * Each loop samples at its own period (held in between, zero-order hold); the held inertial force
 * is rotated into the body frame with the current attitude every control period.
 * Pure, fixed memory; gains generated from PDGains (tools/gen_vehicle.py).
 */
#ifndef TFR_PD_H
#define TFR_PD_H

#include <stdbool.h>
#include <stdint.h>

#include "vehicle.h"

#define PD_MAX_WRENCH 6

/** Natural frequency [rad/s], damping [-], loop period [s] of each loop (PDGains). */
struct pd_gains {
    double wn_pos, zeta_pos, period_pos_s, wn_att, zeta_att, period_att_s;
};
extern const struct pd_gains tfr_pd_gains;

struct pd {
    const struct tfr_vehicle *v;
    struct pd_gains g;
    int n_pos, n_att;                 /**< loop periods in control periods (>= 1) */
    double x_ref[TFR_STATE_MAX];
    bool have_f, have_tau;
    double f_inertial[3], tau[3];     /**< held loop outputs [N], [N m] */
};

/** Python's float modulo (floor semantics, as numpy's %): a - b floor(a / b), computed exactly via fmod. */
double pd_pymod(double a, double b);

/** Initialise with gains g (NULL: tfr_pd_gains) and reference x_ref[state_len]. */
void pd_init(struct pd *p, const struct tfr_vehicle *v, const struct pd_gains *g, const double *x_ref);
/** New reference; resample makes both loops recompute at the next call. */
void pd_set_reference(struct pd *p, const double *x_ref, bool resample);
/** The position loop's held inertial force [N] for period k (resampled on its own rate). */
const double *pd_sample_force(struct pd *p, int64_t k, const double *x);
/** Body wrench w[6 or 3] = [f_body; tau] for period k at state x; returns its length (6 or 3). */
int pd_wrench(struct pd *p, int64_t k, const double *x, double *w);

#endif
