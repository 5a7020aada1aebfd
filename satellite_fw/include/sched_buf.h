/**
 * @file sched_buf.h
 * @brief Schedule buffer: reassembly of multi-part TFR_SCHEDULE, validation, the k + c switch.
 *
 * Mirrors satellite_fw/emulated/schedule.py on top of protocol.messages.ScheduleAssembler:
 * - parts are checked as they arrive (OVERSIZE, MALFORMED), kept per schedule id (at most
 *   SCHED_MAX_PENDING partial schedules; a new id beyond that evicts the oldest as INCOMPLETE),
 *   a duplicated part is ignored, parts whose metadata differ are MALFORMED;
 * - a complete schedule is validated in this order: NAN, WRONG_VEHICLE, OUT_OF_RANGE
 *   (thruster layout [0, u_max], pair layout [-u_max, u_max], tolerance 1e-6 u_max),
 *   FAILED_THRUSTER, DUPLICATE / STALE (ids strictly increase), LATE (k_start < commit_end:
 *   the controls of commit_end-1 and earlier were already committed and reported);
 * - period j is flown with step (j - k_start) / step_periods of the newest accepted schedule
 *   (by k_start) with k_start <= j, while j - k_start < min(n_steps * step_periods, hold_periods);
 *   otherwise the schedule has run out.
 * Memory: fixed (the struct holds everything); no allocation. Times: period indices only.
 */
#ifndef TFR_SCHED_BUF_H
#define TFR_SCHED_BUF_H

#include <stdbool.h>
#include <stdint.h>

#include "tfr/mavlink.h"
#include "tfr_err.h"
#include "vehicle.h"

/* Sizes from protocol/tfr.xml (TFR_SCHEDULE_LIMITS), generated into tfr/mavlink.h at build time. */
#define SCHED_VALUES_PER_PART TFR_SCHEDULE_VALUES_PER_PART
#define SCHED_MAX_STEPS TFR_SCHEDULE_MAX_STEPS
#define SCHED_MAX_PARTS TFR_SCHEDULE_MAX_PARTS
#define SCHED_MAX_PENDING TFR_SCHEDULE_MAX_PENDING
#define SCHED_MAX_ACCEPTED 4
#define SCHED_MAX_VALUES (SCHED_MAX_STEPS * TFR_MAX_THRUSTERS)

/** An accepted schedule: u[s * n_channels + j] = control of step s, channel j [N]. */
struct sched {
    uint32_t id, k_start, request_k;
    uint8_t step_periods, n_steps, n_channels, layout;
    float u[SCHED_MAX_VALUES];
};

struct sched_pending {
    bool used;
    uint8_t parts_rx;                  /**< parts received so far */
    uint8_t have;                      /**< bit p = part p received */
    mavlink_tfr_schedule_t first;      /**< first part received (metadata reference) */
    float u[SCHED_MAX_VALUES];
};

/** Verdict on one schedule (what TFR_SCHEDULE_ACK carries). result: 0 or TFR_ESCHED_*. */
struct sched_outcome {
    int result;
    uint32_t schedule_id, k_start;
    uint8_t detail, parts_received;
};

struct sched_buf {
    const struct tfr_vehicle *v;
    int hold_periods;                  /**< longest a schedule is flown after its k_start [periods] */
    uint16_t failed_bits;              /**< thrusters known failed (FAILED_THRUSTER check) */
    uint32_t newest_id;
    struct sched_pending pending[SCHED_MAX_PENDING];
    struct sched accepted[SCHED_MAX_ACCEPTED]; /**< sorted by k_start (stable), newest kept */
    int n_accepted;
    uint32_t counts[TFR_SCHED_N_RESULTS];      /**< verdicts by code, accepted included */
    uint32_t rejected_total;                   /**< all non-accepted verdicts */
};

/** Initialise for vehicle v; hold_periods >= 1. Returns 0 or -TFR_EINVAL. */
int sched_buf_init(struct sched_buf *b, const struct tfr_vehicle *v, int hold_periods);

/** Thrusters known failed from now on (bit i = thruster i+1). */
void sched_buf_set_failed(struct sched_buf *b, uint16_t failed_bits);

/**
 * Offer one verified (signed) TFR_SCHEDULE part. commit_end: first period not yet committed.
 * Returns -TFR_EAGAIN while parts are missing (no outcome), else fills *out and returns
 * 0 (accepted: flown from k_start) or -TFR_ESCHED_* (rejected; counted). O(values).
 */
int sched_buf_offer(struct sched_buf *b, const mavlink_tfr_schedule_t *part, int64_t commit_end,
                    struct sched_outcome *out);

/**
 * Drop partial schedules whose k_start < commit_end (their parts can no longer be in time).
 * Writes up to max_out INCOMPLETE outcomes to out (all are counted); returns how many were written.
 */
int sched_buf_expire(struct sched_buf *b, int64_t commit_end, struct sched_outcome *out, int max_out);

/** Count a verdict reached elsewhere (e.g. a schedule frame refused by signing). */
void sched_buf_count(struct sched_buf *b, int result);

/**
 * Per-thruster average forces f[n_thrusters] [N] for period j from the buffer.
 * Returns 0 when a schedule covers j, -TFR_ENOENT when none does (run out) (f zeroed).
 */
int sched_buf_forces(const struct sched_buf *b, int64_t j, double *f);

#endif
