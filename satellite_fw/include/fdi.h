/**
 * @file fdi.h
 * @brief On-board thruster fault detection and isolation (mirrors satellite_fw/gnc/fdi.py step by
 *        step; tests/test_fdi_conformance.py holds the two to 1e-9 and identical verdicts).
 *
 * Per period, from what the satellite has: the on-times tau_i [s] it commanded, the influence
 * coefficients a_i = F_peak l_i / J [rad/s^2] (vehicle TOML) and the estimator's body rate w [rad/s]
 * (the coast mean after the last valve closed, minus the bias):
 *   rate residual   r_k = (w_{k+1} - w_k) - pred_k,  pred_k = sum_{i nominal} a_i tau_i
 *                   + sum_{i stuck-on} a_i (T + m_{k+1} - m_k) - (w_m x J w_m) / J T  (6DOF)
 *   covariance      S_k = s_g^2 (1/n_k + 1/n_{k+1}) I + s_t^2 sum_i g_i g_i^T (+ gyroscopic terms)
 *   detection       D_k = sum over the last W periods of r^T S^-1 r  >  chi2_{1-p}(W m)
 *   isolation       L_h = -1/2 sum_j (r_j - s_j)^T S_j^-1 (r_j - s_j) over the last W_iso periods,
 *                   h = (thruster, stuck-off | stuck-on, onset); the best (thruster, mode) is
 *                   declared when it leads nominal and every other one by llr (alarm) or
 *                   llr_quiet (no alarm) nats; a stuck-on one only if its own -2 L is within
 *                   chi2_{1-p_fit} of the window's residual components (fit_threshold). A stuck-on
 *                   hypothesis's covariance includes its own thrust uncertainty (S + s_t^2 s s^T).
 *   translation     every hypothesis: the impulse the estimator's translation filter did not model,
 *                   dz = -A R d_i [tau (T - tau/2), tau] (stuck-off), A R d_i [T^2/2 - tau (T -
 *                   tau/2), T - tau] (stuck-on), propagated as the filter's state error
 *                   e- = F e+ + dz, mu = e-[r] in the fix innovation, e+ = e- - K mu; each fix adds
 *                   |nu - mu|^2 / S_r (stuck-on: S_r + s_t^2 mu^2 per axis, with its log-det).
 *                   Faults already isolated are taken out of nu the same way (e_known).
 *   pairs           when no single is declared: two valves failed off at one onset, q_ij = q_i + q_j
 *                   - q0 + 2 s_i^T Si s_j per period (mu_i + mu_j per fix), declared together under
 *                   the same margin and fit tests once both fired in pair_min_periods periods.
 *   excitation      a thruster commanded too briefly to judge (energy < judge_d2, none above it
 *                   for judge_periods) or the leader of an ambiguous set gets a test pulse with
 *                   its balanced partner (opposite force and torque) in the next period
 *                   (fdi_excite; bounds in satellite_fw/gnc/fdi.py's module doc); while the
 *                   estimated speed and rate are both inside the SPEC 5 band's (quiet), a pair
 *                   at most once per quiet_pulse_periods. In motion, a thruster neither commanded
 *                   in the last period nor judged for idle_periods gets a pulse_max_s pulse with its
 *                   partner (alone, once, when the partner is known failed), the longest-untested
 *                   first.
 * Tuning (W, W_iso, thresholds, noise) is generated from satellite_fw.gnc.fdi.fdi_config (vehicle
 * TOML) into struct tfr_vehicle.fdi. Pure, fixed memory (no heap), O(W_iso^2 n n_axes) per period.
 */
#ifndef TFR_FDI_H
#define TFR_FDI_H

#include <stdbool.h>
#include <stdint.h>

#include "vehicle.h"

#define FDI_MAX_BUF 16 /**< periods held: max(W, W_iso) <= FDI_MAX_BUF (gen_vehicle.py checks) */

enum fdi_health { FDI_NOMINAL = 0, FDI_STUCK_OFF = 1, FDI_STUCK_ON = 2 };

/** One period of the isolation window: residual, its inverse covariance, the signatures. */
struct fdi_period {
    double t, t0;                              /**< period end / start [s sim] */
    double r[3];                               /**< rate residual [rad/s] */
    double Si[3][3];                           /**< S^-1 [(rad/s)^-2] */
    double sig[2][TFR_MAX_THRUSTERS][3];       /**< [mode][thruster] signature, fault all period */
    double sig_first[2][TFR_MAX_THRUSTERS][3]; /**< the same as the onset period */
    bool fresh;                                /**< this period had a position fix */
    double nu[3];                              /**< its innovation less the known faults' part [m] */
    double Sr;                                 /**< its variance [m^2] (1 without a fix) */
    double K[3];                               /**< the filter gain [r, v, d] */
    double dz[2][TFR_MAX_THRUSTERS][3][3];     /**< [mode][thruster][axis] unmodelled [dr, dv, 0] */
};

struct fdi {
    const struct tfr_vehicle *v;
    int m;                                /**< rate axes: 3 (6DOF) or 1 (3DOF) */
    double a[TFR_MAX_THRUSTERS][3];       /**< rate acceleration of an open valve [rad/s^2] */
    uint8_t health[TFR_MAX_THRUSTERS];    /**< enum fdi_health */
    struct fdi_period buf[FDI_MAX_BUF];
    int n_buf;
    bool have_prev;
    double prev_t, prev_w[3], prev_m; /**< last period: end time, rate, coast mean time */
    bool have_att;
    double prev_att[4];               /**< the estimator's attitude at the last period end */
    int prev_n;                       /**< last period's coast sample count */
    bool alarm;
    uint32_t n_alarms;                /**< rising edges of the test (and quiet isolations) */
    double last_alarm_t;              /**< [s sim], NAN before the first */
    double D;                         /**< last detection statistic (NAN when held) */
    double r_last[3];                 /**< last residual */
    double iso_t[TFR_MAX_THRUSTERS];       /**< declaration time [s sim]; NAN: not isolated */
    double iso_onset[TFR_MAX_THRUSTERS];   /**< onset estimate [s sim] */
    double iso_margin[TFR_MAX_THRUSTERS];  /**< log-likelihood margin over the runner-up [nats] */
    int n_iso;
    uint32_t held;                    /**< periods held above the rate limit */
    double e_known[3][3];             /**< translation filter error of the isolated faults [axis][r, v, d] */
    int partner[TFR_MAX_THRUSTERS];   /**< balanced partner (opposite force and torque), -1: none */
    double pulse_s[TFR_MAX_THRUSTERS]; /**< test pulse on-time [s] */
    double judged[TFR_MAX_THRUSTERS]; /**< last period end a thruster was judged [s], -INF: never */
    int want;                         /**< thruster (0-based) to pulse next, -1: none */
    double last_pulse_t;              /**< start of the last pulsed period [s], -INF: none */
    uint32_t n_pulses;                /**< test pulses fired */
    double pair_pulse_t[TFR_MAX_THRUSTERS]; /**< last period start its pair was pulsed quiet [s], -INF */
    uint32_t n_unfit;                 /**< stuck-on winners refused for their own fit (fit_threshold) */
    bool want_lead;                   /**< want is the leader of an ambiguous set (quiet budget exempt) */
    bool want_idle;                   /**< want is an idle thruster's test (in motion only; fdi.py) */
    bool alone_done[TFR_MAX_THRUSTERS]; /**< tested alone once (its partner known failed) */
    uint16_t new_bits;                /**< thrusters declared failed in the last fdi_update call */
    uint32_t n_pair_iso;              /**< pairs declared together (two valves failed off at one onset) */
};

void fdi_init(struct fdi *f, const struct tfr_vehicle *v);

/**
 * One period ending at t [s sim]: on_times[n_thrusters] [s] the period's commanded on-times (NULL for
 * the estimator's first step), mask the known-failed bits the estimator used, omega[m] the
 * estimator's rate at the period end [rad/s], att its attitude then (quaternion scalar last, 3DOF
 * att[0] = theta; NULL: none), pos_inn[n_axes] [m] / pos_S [m^2] this period's position-fix
 * innovation and variance, pos_K[3] that update's gain (either NULL: no fix). Returns the 1-based
 * thruster isolated in this call (of a pair declared together: the lower one), or 0; new_bits has
 * every thruster declared in the call.
 */
int fdi_update(struct fdi *f, double t, const double *on_times, uint16_t mask, const double *omega,
               const double *att, const double *pos_inn, double pos_S, const double *pos_K);

/**
 * The period starting at t [s sim]: adds the pending test pulse to on_times[n_thrusters] [s] in place
 * when its bounds allow (fdi.py FDI.excite), never on a valve in mask (known failed); while quiet
 * (vel[n_axes] [m/s], the estimator's velocity, and the last rate at or below quiet_speed /
 * quiet_rate; vel NULL: not quiet) only on a pair not pulsed for quiet_pulse_periods. Returns 1 if a
 * pulse was added, else 0.
 */
int fdi_excite(struct fdi *f, double t, double *on_times, uint16_t mask, const double *vel);

/** Bits of the thrusters isolated in the given health state (bit i = thruster i+1). */
uint16_t fdi_bits(const struct fdi *f, enum fdi_health h);

/** sizeof(struct fdi), for the ctypes conformance test. */
unsigned long fdi_sizeof(void);

#endif
