/**
 * @file safe_mode.h
 * @brief Safe mode after link loss (mirrors satellite_fw/gnc/safe_mode.py).
 *
 * Entry (decided by loop.c): link lost AND schedule run out. Kinds:
 * - SAFE_FALLBACK: on-board multi-rate PD (pd.h, thesis eqs 4.9-4.14) holding the pose estimated at
 *   entry, at rest, with the failure-aware active-set allocator (alloc.h, W = I); then forces ->
 *   on-times. The PD state is reset at entry and whenever the failure mask changes (as the Python
 *   twin rebuilds its controller).
 * - SAFE_NULL: all valves closed.
 * Pure, fixed memory.
 */
#ifndef TFR_SAFE_MODE_H
#define TFR_SAFE_MODE_H

#include <stdbool.h>
#include <stdint.h>

#include "alloc.h"
#include "pd.h"
#include "vehicle.h"

enum safe_kind { SAFE_FALLBACK = 0, SAFE_NULL = 1 };

struct safe_mode {
    const struct tfr_vehicle *v;
    enum safe_kind kind;
    bool active;
    double hold[TFR_STATE_MAX];   /**< reference: pose at entry, velocities and rates zero */
    uint16_t mask;                /**< failure mask the PD/allocator were built for */
    struct pd pd;
    struct alloc alloc;
    int last_iterations;          /**< allocator iterations of the last step */
};

/** kind: SAFE_FALLBACK or SAFE_NULL. */
void safe_mode_init(struct safe_mode *s, const struct tfr_vehicle *v, enum safe_kind kind);
/** Start holding the estimated pose x[state_len] (velocities and rates zeroed). */
void safe_mode_enter(struct safe_mode *s, const double *x, uint16_t failed_bits);
void safe_mode_exit(struct safe_mode *s);
/** On-times on[n_thrusters] [s] for period k with state estimate x. */
void safe_mode_on_times(struct safe_mode *s, int64_t k, const double *x, uint16_t failed_bits, double *on);
/** "fallback" | "null". */
const char *safe_mode_kind_name(enum safe_kind kind);

#endif
