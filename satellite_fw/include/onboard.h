/**
 * @file onboard.h
 * @brief The on-board flight controllers behind one interface (port of satellite_fw/gnc/registry.py's
 *        ONBOARD): PD + mixing matrix, PD + redistributed pseudoinverse, PD + active set (W = I or the
 *        thesis's 0.95 torque / 0.05 force weights), and the piecewise planner (PD + active set).
 *
 * Numbers equal the dialect's TFR_CONTROLLER enum (protocol/tfr.xml; 0 = the ground MPC, no on-board
 * controller). onboard_init plans / builds for a known failure mask, a start state (the piecewise plan's
 * origin) and a goal state; onboard_step gives per-thruster forces [N] for one period. Pure, no heap.
 */
#ifndef TFR_ONBOARD_H
#define TFR_ONBOARD_H

#include <stddef.h>
#include <stdint.h>

#include "alloc.h"
#include "pd.h"
#include "piecewise.h"

enum onboard_kind {
    ONBOARD_MPC = 0,
    ONBOARD_PD_MIX = 1,
    ONBOARD_PD_PINV = 2,
    ONBOARD_PD_ACTIVE_SET = 3,
    ONBOARD_PD_ACTIVE_SET_WEIGHTED = 4,
    ONBOARD_PIECEWISE = 5,
    ONBOARD_SAFE = 6, /**< commanded safe mode: flown by the loop's safe mode, not built here */
    ONBOARD_N_KINDS = 7
};

struct onboard {
    const struct tfr_vehicle *v;
    enum onboard_kind kind;
    uint16_t mask;
    struct pd pd;
    struct alloc alloc;
    struct piecewise pw;
};

/** Kind is an on-board flight controller built by onboard_init (PD laws or piecewise). */
static inline bool onboard_kind_flies(int kind) { return kind > ONBOARD_MPC && kind < ONBOARD_SAFE; }
/** CLI name ("mpc", "pd-mix", ..., "piecewise", "safe"); "?" if out of range. */
const char *onboard_name(int kind);
/**
 * Build controller kind (1..5) for mask, start x0 and goal x_goal [state_len]. -TFR_EINVAL for kind 0 or
 * out of range, or a failure set the piecewise planner cannot plan for; -TFR_ERANGE on a non-finite state.
 */
int onboard_init(struct onboard *o, const struct tfr_vehicle *v, int kind, uint16_t mask, const double *x0,
                 const double *x_goal);
/** Forces f[n_thrusters] [N] in [0, u_max] (0 for masked thrusters) for period k, time t, estimate x. */
int onboard_step(struct onboard *o, int64_t k, double t, const double *x, double *f);
/** The allocator's last forces before masking [N] (alloc.h last_raw). */
const double *onboard_raw(const struct onboard *o);
/** Current leg index of the piecewise planner; -1 for the PD controllers. */
int onboard_leg(const struct onboard *o);
/** sizeof(struct onboard), for the ctypes conformance test. */
size_t onboard_sizeof(void);

#endif
