/**
 * @file vehicle.h
 * @brief Vehicle constants (GENERATED from sim_plant/vehicles/ TOML files by tools/gen_vehicle.py into
 *        build/gen/vehicle_gen.c) and the small geometry helpers every module shares.
 *
 * Conventions (as sim_plant/vehicle.py): thrusters 0-based in arrays (id - 1); a failure mask is a
 * uint16 bit field, bit i = thruster i+1; pair k fires pair_pos[k] when its control is positive and
 * pair_neg[k] when negative. Units: SI ([kg], [s], [N], [m]).
 * Ownership: the table is constant, static storage; pointers into it stay valid for the process.
 */
#ifndef TFR_VEHICLE_H
#define TFR_VEHICLE_H

#include <stddef.h>
#include <stdint.h>

#define TFR_MAX_THRUSTERS 12
#define TFR_MAX_PAIRS 6
#define TFR_STATE_MAX 13 /**< x[13] on the wire; 6DOF uses 13, 3DOF 6 */
#define TFR_FDI_FIT_DOF 96 /**< most residual components of an isolation window: 16 periods x (3 + 3) */

/** On-board FDI tuning (satellite_fw.gnc.fdi.fdi_config of the vehicle; fdi.h). */
struct tfr_fdi_consts {
    double sigma_gyro;           /**< gyro white noise per sample [rad/s] */
    int n_gyro;                  /**< gyro samples per period */
    double impulse_sigma;        /**< relative 1-sigma of a commanded rate impulse */
    double inertia_sigma;        /**< relative per-axis inertia error bound (gyroscopic term) */
    int W, W_iso;                /**< detection / isolation windows [periods] */
    double threshold;            /**< chi2_{1-p}(W m): detection threshold */
    double llr, llr_quiet;       /**< isolation margins after an alarm / without one [nats] */
    double rate_limit;           /**< [rad/s] above this the FDI holds */
    double onset_tie_nats;       /**< onsets this close in log-likelihood tie: the latest is taken */
    double judge_d2;             /**< a period's stuck-off signature energy that judges a thruster */
    int judge_periods;           /**< how long a judgement lasts [periods] */
    double pulse_d2;             /**< test pulse target energy */
    double pulse_max_s;          /**< longest test pulse [s] */
    int pulse_gap;               /**< periods between test pulses */
    double quiet_speed;          /**< a vehicle at or below this estimated speed [m/s] ... */
    double quiet_rate;           /**< ... and body rate [rad/s] (the SPEC 5 band's) is quiet */
    int quiet_pulse_periods;     /**< while quiet, a pair is pulsed at most once per this [periods] */
    int idle_periods;            /**< in motion, an idle thruster untested this long gets a test pulse [periods] */
    double idle_d2;              /**< the energy the idle test pulse is sized for */
    int pairs;                   /**< 1: two valves failed off at one onset are a hypothesis too (fdi.py) */
    int pair_min_periods;        /**< ... once both were commanded in this many periods of the window */
    double fit_threshold[TFR_FDI_FIT_DOF + 1]; /**< chi2_{1-p_fit}(d), d = 0..: a declared fault's fit */
};

struct tfr_vehicle {
    const char *name;            /**< "6dof" | "3dof" */
    int dof;                     /**< 6 or 3 */
    int n_thrusters;             /**< 12 or 6 */
    int n_pairs;                 /**< n_thrusters / 2 */
    int n_axes;                  /**< translational axes: 3 or 2 */
    int state_len;               /**< 13 (r v q w) or 6 (x y vx vy theta omega) */
    int wire_vehicle;            /**< TFR_VEHICLE: 1 6DOF, 2 3DOF */
    double mass_kg;
    double inertia_kg_m2[3];     /**< principal moments (3DOF: [0] about the table normal) */
    double period_s;             /**< control period T */
    double window_s;             /**< thrust window at the start of each period */
    double peak_thrust_n;        /**< force of one open valve */
    double on_time_quantum_s;
    double min_on_time_s;
    double u_max_n;              /**< largest average force per thruster: F_peak * window / T */
    int update_factor;           /**< c: periods between MPC requests (mpc_update_factor of the TOML) */
    double direction[TFR_MAX_THRUSTERS][3];      /**< unit body force direction (3DOF: [x, y, 0]) */
    double torque_per_n_m[TFR_MAX_THRUSTERS][3]; /**< torque per newton (3DOF: [tau_z, 0, 0]) */
    int pair_pos[TFR_MAX_PAIRS], pair_neg[TFR_MAX_PAIRS];
    double est_sigma_r_m;        /**< estimator position noise 1-sigma (EstimatorConfig) */
    double est_accel_psd;        /**< white-acceleration spectral density [m^2/s^3] */
    double est_v0_sigma_m_s;     /**< initial velocity uncertainty */
    double mix[TFR_MAX_PAIRS][6];/**< mixing matrix pinv([D; L]) (n_pairs x wrench rows), allocation.py */
    double tuned_weights[6];     /**< thesis 6.1.2 allocation weights per wrench row (registry.tuned_weights) */
    double est_thrust_sigma;     /**< relative 1-sigma of a commanded impulse */
    double est_sigma_att_rad;    /**< attitude fix 1-sigma [rad] */
    double est_sigma_gyro_rad_s; /**< gyro white noise per sample [rad/s] */
    double est_bias_walk;        /**< gyro bias random walk [rad/s/sqrt(s)] */
    double est_bias0_sigma_rad_s;/**< initial gyro bias 1-sigma [rad/s] */
    int n_gyro;                  /**< gyro samples (SENS_RATE frames) per period */
    struct tfr_fdi_consts fdi;
    double est_dist0_sigma_m_s2; /**< disturbance acceleration prior 1-sigma [m/s^2] (0: no such state) */
    double est_dist_walk;        /**< its random walk [m/s^2/sqrt(s)] */
};

extern const struct tfr_vehicle tfr_vehicles[];
extern const size_t tfr_vehicle_count;

/** Vehicle by name ("6dof", "3dof"); NULL if unknown. O(vehicles). */
const struct tfr_vehicle *vehicle_find(const char *name);

/** Split pair controls u_pair[n_pairs] [N] into per-thruster forces f[n_thrusters] >= 0 [N]. */
void vehicle_pairs_to_thrusters(const struct tfr_vehicle *v, const double *u_pair, double *f);

/**
 * Rotation body -> inertial of an attitude: 6DOF att = quaternion [q1 q2 q3 q4] (scalar last,
 * inertial -> body), R = C(q)^T; 3DOF att[0] = theta, R = R(theta) in the top-left 2x2 (rest
 * identity). R is row-major 3x3.
 */
void vehicle_body_to_inertial(const struct tfr_vehicle *v, const double *att, double R[3][3]);

#endif
