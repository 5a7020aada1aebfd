/**
 * @file piecewise.h
 * @brief Piecewise trajectory planner and its leg logic (port of satellite_fw/gnc/piecewise.py,
 *        thesis 4.3.1 / 6.1.3): rotate, rotate, translate, rotate, rotate (3DOF: rotate, translate, rotate).
 *
 * Capability: a body wrench axis is available when the thrusters outside the mask produce a pure
 * wrench along it both ways (cone test with bls.h). The plan needs two torque axes and one force axis
 * (3DOF: one and one); the angles (alpha, beta) solve R_a1(alpha) R_a2(beta) e_f = C0 d over every
 * ordered torque pair, force axis, sign and root, smallest |alpha| + |beta| first. Each leg is tracked
 * by the PD laws (pd.h) with the active-set allocator (thesis 6.1.2 weights), every torque commanded,
 * the body forces restricted to their pure-force directions (a one-way axis only brakes) and clipped to
 * force_fraction of the capacity; the translation leg tilts its attitude reference toward the position
 * loop's force (thrust vectoring) and gates the force on the attitude error. A non-final leg ends (one
 * per period) when its errors are inside the LegTolerances (tfr_gnc). Pure, fixed memory.
 */
#ifndef TFR_PIECEWISE_H
#define TFR_PIECEWISE_H

#include <stdbool.h>
#include <stdint.h>

#include "alloc.h"
#include "pd.h"
#include "vehicle.h"

#define PW_MAX_LEGS 6 /* up to 3 outgoing rotations (a re-plan), the translation, 2 return rotations */

enum pw_leg_kind { PW_ROTATE = 0, PW_TRANSLATE = 1 };

struct pw_capability {
    int n_force, force_axes[3];    /**< body force axes available both ways (0 = x) */
    int n_torque, torque_axes[3];  /**< body torque axes available both ways (3DOF: [0] = z) */
};

struct pw_leg {
    enum pw_leg_kind kind;
    int axis;                      /**< body axis, 0-based (3DOF rotations: 2 = z) */
    double angle;                  /**< rotation [rad] (0 for the translation) */
    double x_ref[TFR_STATE_MAX];   /**< absolute reference state of the leg */
};

struct pw_plan {
    struct pw_capability cap;
    int force_axis, force_sign;
    int n_legs;
    struct pw_leg legs[PW_MAX_LEGS];
    bool rows[PD_MAX_WRENCH];      /**< wrench rows the tracker may command */
};

struct piecewise {
    const struct tfr_vehicle *v;
    struct pw_plan plan;
    double f_lim[3];               /**< [N] per bidirectional body force axis (0 otherwise) */
    double f_hi[3], f_lo[3];       /**< [N] allowed +f / -f per body force axis (pure-force capacity) */
    double s_one[3];               /**< one-way force axes: the sign their pure force pushes (0 elsewhere) */
    double ref[TFR_STATE_MAX];     /**< the current leg's reference (translation: tilted) */
    bool tq_pd[3];                 /**< torque rows driven by the full PD (else: rate brake only) */
    double t_hi[3], t_lo[3];       /**< [N m] pure torque capacity per sign */
    uint16_t mask;
    double x0[TFR_STATE_MAX];      /**< the plan's start state */
    double goal[TFR_STATE_MAX];    /**< the hold point (the goal moved off one-way force axes) */
    bool started, nulling;         /**< first step seen; nulling the rates before a re-plan */
    struct pd pd;
    struct alloc alloc;
    int leg;                       /**< current leg index */
    double leg_start_s[PW_MAX_LEGS];
};

/** Available pure-wrench axes for a failure mask. */
void pw_capability(const struct tfr_vehicle *v, uint16_t mask, struct pw_capability *cap);
/** Largest pure body force [N] along +axis and -axis (the smaller), by 40 bisection steps. */
double pw_pure_force_capacity(const struct tfr_vehicle *v, uint16_t mask, int axis);
/** Largest pure body force [N] along +axis (*pos) and along -axis (*neg), 0 where none. */
void pw_pure_force_capacities(const struct tfr_vehicle *v, uint16_t mask, int axis, double *pos, double *neg);
/**
 * Plan from rest state x0 to rest state x_goal. -TFR_EINVAL if the mask leaves too few axes (not
 * plannable) or (6DOF) the goal attitude differs from the start attitude; -TFR_ERANGE on a non-finite state.
 */
int pw_plan(const struct tfr_vehicle *v, uint16_t mask, const double *x0, const double *x_goal, struct pw_plan *plan);
/**
 * Plan from the rest state x at any attitude (a re-plan in flight): as pw_plan from x's position at the goal
 * attitude, but when x's attitude differs from the goal's each candidate's outgoing rotations are the Euler
 * sequence a-b-a from x's attitude to its translation attitude (counted in its cost); the return is the two
 * rotations of a plan from rest, the last about a one-way force axis (s_one[u] != 0; NULL: none) when a
 * candidate allows it.
 */
int pw_replan(const struct tfr_vehicle *v, uint16_t mask, const double *x, const double *x_goal, const double *s_one,
              struct pw_plan *plan);
/** Plan and set up the tracker (force_fraction from tfr_gnc); errors as pw_plan. */
int piecewise_init(struct piecewise *pw, const struct tfr_vehicle *v, uint16_t mask, const double *x0,
                   const double *x_goal);
/** Forces f[n_thrusters] [N] for period k (time t [s]) at state estimate x. */
int piecewise_step(struct piecewise *pw, int64_t k, double t, const double *x, double *f);
/** "rotate -45.0 deg about body x" | "translate along body z" into buf. */
int pw_leg_label(const struct pw_leg *leg, char *buf, int cap);

#endif
