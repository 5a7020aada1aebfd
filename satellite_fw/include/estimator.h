/**
 * @file estimator.h
 * @brief State estimate from the CAN sensor frames (mirrors satellite_fw/gnc/estimator.py and
 *        satellite_fw/gnc/attitude_filter.py step by step; a test holds the two to 1e-9).
 *
 * Translation: one Kalman filter per inertial axis, z = [r, v]; all axes share F, Q, R and P.
 *   predict (period T, with the on-times tau_i the satellite commanded at the period start, failed
 *   thrusters excluded, a_i = F_peak / m * R(att) d_i with the attitude estimate of the period start):
 *     r+ = r + v T + sum_i a_i tau_i (T - tau_i / 2),   v+ = v + sum_i a_i tau_i
 *     P+ = F P F^T + Q + Qt,  F = [[1, T], [0, 1]],  Q = s_a [[T^3/3, T^2/2], [T^2/2, T]],
 *     Qt = s_t^2 sum_i [[h_i^2, h_i g_i], [h_i g_i, g_i^2]],  g_i = F_peak / m tau_i,  h_i = g_i (T - tau_i/2)
 *   update with y = r_meas (periods with a fix): K = P[:,0] / (P00 + sigma_r^2), z += K (y - r), P = (I - K H) P.
 *   First sample: z = [y, 0], P = diag(sigma_r^2, v0_sigma^2).
 *   With a disturbance state (est_dist0_sigma_m_s2 > 0, the 3DOF table slope): z = [r, v, d],
 *   F = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]], Q_dd = s_d^2 T, first P_dd = d0^2, H = [1, 0, 0].
 * Rotation, 6DOF: multiplicative EKF, q^ and gyro bias b^, error state [dtheta (body), db], P 6x6:
 *   per gyro interval dt = T / N (trapezoid of consecutive samples): w^ = (w_a + w_b)/2 - b^,
 *   q^ <- e(w^ dt) (x) q^, Phi = [[C(e(w^ dt)), -dt I], [0, I]], P <- Phi P Phi^T + diag(s_w^2 dt^2, s_u^2 dt);
 *   fix q_m: y = 2 vec(q_m (x) q^-1) (q_e4 >= 0), S = P_aa + s_att^2 I, K = P[:, 0:3] S^-1, dx = K y,
 *   q^ <- e(dtheta) (x) q^, b^ += db, P <- (I - K H) P (I - K H)^T + s_att^2 K K^T.
 * 3DOF: the same in the plane, x = [theta, b], innovation wrapped to (-pi, pi].
 * Rate output: mean of the gyro samples after the last valve closed, minus b^.
 * The last innovations (attitude y, S; position inn, S) stay in the struct for fault detection.
 * Tuning is generated from satellite_fw.gnc.estimator.estimator_config (vehicle TOML).
 * Pure, fixed memory, O(N + n_axes * n_thrusters) per step.
 */
#ifndef TFR_ESTIMATOR_H
#define TFR_ESTIMATOR_H

#include <stdbool.h>
#include <stdint.h>

#include "vehicle.h"

#define TFR_MAX_GYRO 32 /**< gyro samples per period (CAN SENS_RATE.sub is 5 bits) */

/** One period's metrology: global fix position [m] (n_axes used) and attitude (6DOF quaternion
 *  scalar last, 3DOF att[0] = theta [rad]) unless no_fix; gyro[n_gyro] body-rate samples [rad/s]
 *  (6DOF 3 values, 3DOF gyro[j][0] = omega); n_gyro = 0: rate[] is the one sample. */
struct est_sample {
    double pos[3];
    double att[4];
    double rate[3];
    double gyro[TFR_MAX_GYRO][3];
    int n_gyro;
    bool no_fix;
};

struct estimator {
    const struct tfr_vehicle *v;
    bool init;
    bool dist;           /**< disturbance state on (est_dist0_sigma_m_s2 > 0) */
    double z[3][3];      /**< per axis [r, v] or [r, v, d] */
    double P[3][3];      /**< shared by the axes; the top-left 2x2 without the disturbance state */
    double Q[3][3];
    double R;
    double q[4];         /**< attitude estimate (3DOF: q[0] = theta) */
    double b[3];         /**< gyro bias estimate [rad/s] (3DOF: b[0]) */
    double Pa[6][6];     /**< attitude error covariance (3DOF: top-left 2x2) */
    double w_prev[3];    /**< last gyro sample [rad/s] */
    double rate[3];
    double att_y[3], att_S[3][3]; /**< last attitude innovation and its covariance */
    double pos_inn[3], pos_S;     /**< last position innovation and its variance */
    double pos_K[3];              /**< that update's gain [r, v, d] (d: 0 without the disturbance state) */
    bool pos_fresh;               /**< the last step's fix updated the translation filter */
    uint32_t samples;
};

void estimator_init(struct estimator *e, const struct tfr_vehicle *v);

/**
 * One period: predict with last period's on-times on_prev[n_thrusters] [s] (NULL: no prediction,
 * e.g. the first period), propagate through the gyro samples, update with the fix. Writes the
 * state x[state_len] (layout as TFR_STATE_ESTIMATE.x). Returns 0.
 */
int estimator_step(struct estimator *e, const double *on_prev, uint16_t failed_bits,
                   const struct est_sample *s, double *x);

/** Constant inertial disturbance acceleration estimate d[n_axes] [m/s^2] (0 without the state). */
void estimator_disturbance(const struct estimator *e, double *d);

/** Current state x[state_len] (valid after the first step). */
void estimator_state(const struct estimator *e, double *x);

#endif
