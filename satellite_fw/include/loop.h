/**
 * @file loop.h
 * @brief The satellite's control loop, one call per control period (mirrors
 *        satellite_fw/emulated/loop.py step by step; time and frames come in as arguments).
 *
 * loop_step(k, t, sample, fault bits, verified ground frames, refused schedule frames):
 *  1. health: the plant's fault bits join the known-failed mask (a change is reported, and a
 *     request goes up in this period so the MPC re-plans for it at once);
 *  2. inbound: any verified frame proves the link; schedule parts go to the buffer (verdict ->
 *     TFR_SCHEDULE_ACK); schedule frames refused by signing are nacked and counted too; then the
 *     ground commands are judged and applied in arrival order (commands.h, TFR_COMMAND_ACK);
 *     partial schedules that can no longer be in time are nacked INCOMPLETE;
 *  3. estimation (estimator.h), fault detection and isolation on its rate (fdi.h: a thruster
 *     isolated stuck-off joins the detected mask, is reported at once and a request goes up at
 *     once; stuck-on ones are reported), link monitor (link_mon.h);
 *  4. at a request period (k >= commit_end), unless an on-board controller flies: commit the
 *     on-times of k..k+c-1 (from the buffer;
 *     null thrust where none is scheduled while the link is up; safe mode while it is down),
 *     send TFR_SCHEDULE_REQUEST with them;
 *  5. this period's on-times: the on-board controller's (mode LOCAL), the committed ones, or the
 *     safe mode's (entered here).
 * Outputs (on-times, mode, MAVLink message structs, events) are returned in struct loop_out,
 * never sent from here. Fixed capacities; overflow is counted in loop_out.dropped.
 */
#ifndef TFR_LOOP_H
#define TFR_LOOP_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "commands.h"
#include "estimator.h"
#include "fdi.h"
#include "link_mon.h"
#include "safe_mode.h"
#include "sched_buf.h"
#include "tfr/mavlink.h"

/** Largest c: c * n_thrusters <= TFR_REQUEST_ON_TIME_SLOTS (tfr.xml) for the 6-thruster 3DOF vehicle. */
#define LOOP_MAX_C (TFR_REQUEST_ON_TIME_SLOTS / 6)
#define LOOP_MAX_RX 64        /**< schedule parts handed in per period */
#define LOOP_MAX_BAD 64       /**< refused frames handed in per period */
#define LOOP_MAX_CMDS 16      /**< ground commands handed in per period */
#define LOOP_MAX_MSGS 48
#define LOOP_MAX_EVENTS 48

/** TFR_SAT_MODE values. */
enum sat_mode { SAT_BOOT = 0, SAT_IDLE = 1, SAT_MPC = 2, SAT_SAFE_NULL = 3, SAT_SAFE_FALLBACK = 4, SAT_LOCAL = 5 };

/** Why a frame was refused by the MAVLink layer (mav_link.h MAV_REJ_*). */
struct loop_bad {
    uint32_t msgid;
    int sched_result;  /**< TFR_ESCHED_UNSIGNED / _BAD_SIGNATURE / _REPLAY, or 0 = not a signing refusal */
};

struct loop_in {
    int64_t k;                 /**< period index (PLANT_SYNC.k) */
    double t;                  /**< sim time of the period start [s] */
    struct est_sample sample;
    uint16_t fault_bits;       /**< THR_STATUS.fault_mask */
    int n_heard;               /**< verified ground frames since the last period (any message) */
    int n_parts;
    const mavlink_tfr_schedule_t *parts;   /**< verified TFR_SCHEDULE parts, in arrival order */
    int n_bad;
    const struct loop_bad *bad;
    int n_cmds;
    const struct loop_cmd *cmds;           /**< verified commands (commands.h), in arrival order */
};

enum loop_msg_kind { LOOP_MSG_ACK, LOOP_MSG_REQUEST, LOOP_MSG_ESTIMATE, LOOP_MSG_HEALTH, LOOP_MSG_CMD_ACK };

struct loop_msg {
    enum loop_msg_kind kind;
    union {
        mavlink_tfr_schedule_ack_t ack;
        mavlink_tfr_schedule_request_t req;
        mavlink_tfr_state_estimate_t est;
        mavlink_tfr_thruster_health_t health;
        mavlink_tfr_command_ack_t cmd_ack;
    } u;
};

enum loop_event_type {
    LOOP_EV_HEALTH,      /**< a: failed bits */
    LOOP_EV_SCHEDULE,    /**< a: id, b: k_start (c: 1 if known), result, detail */
    LOOP_EV_LINK_LOST,
    LOOP_EV_LINK_UP,
    LOOP_EV_SAFE_MODE,   /**< a: safe kind */
    LOOP_EV_SAFE_EXIT,
    LOOP_EV_MODE,        /**< a: new mode */
    LOOP_EV_COMMAND,     /**< a: msgid, b: command id, result, detail */
    LOOP_EV_CONTROLLER,  /**< a: controller now flying (TFR_CONTROLLER) */
    LOOP_EV_FDI,         /**< a: thruster isolated (1-based), b: enum fdi_health */
    LOOP_EV_FDI_ALARM    /**< rising edge of the FDI's detection test */
};

struct loop_event {
    enum loop_event_type type;
    uint32_t a, b, c;
    int result, detail;
};

struct loop_out {
    double on_times[TFR_MAX_THRUSTERS];  /**< [s], for this period */
    uint8_t mode;                        /**< enum sat_mode */
    int n_msgs;
    struct loop_msg msgs[LOOP_MAX_MSGS];
    int n_events;
    struct loop_event events[LOOP_MAX_EVENTS];
    uint32_t dropped;                    /**< messages/events beyond capacity */
};

struct loop_cfg {
    int update_factor;        /**< c [periods] between requests (1 .. TFR_REQUEST_ON_TIME_SLOTS / n_thrusters) */
    double link_timeout_s;    /**< [s sim] */
    int hold_periods;         /**< 0: 2 c */
    enum safe_kind safe;
    int health_every;         /**< TFR_THRUSTER_HEALTH period [periods] (0: 10) */
};

struct loop_stats {
    uint32_t requests, safe_periods, mpc_periods, idle_periods, safe_entries, link_lost_events;
    uint32_t local_periods, commands, commands_refused;
    uint32_t failed_commanded;   /**< periods in which the on-board allocator's RAW output (before its own and
                                      the loop's masking) on a known-failed thruster was > 0 */
};

struct loop {
    const struct tfr_vehicle *v;
    struct loop_cfg cfg;
    int c;
    struct sched_buf buf;
    struct estimator est;
    struct fdi fdi;
    struct safe_mode safe;
    struct link_mon link;
    uint16_t failed;             /**< known mask: detected | operator's (commands.h) */
    uint16_t detected;           /**< failures the plant's fault bits reported or the FDI isolated stuck-off */
    struct cmd_state cmd;
    int64_t commit_end;
    double committed[LOOP_MAX_C][TFR_MAX_THRUSTERS];
    bool committed_safe[LOOP_MAX_C];
    bool have_last_on;
    double last_on[TFR_MAX_THRUSTERS];
    uint8_t mode;
    double on_total[TFR_MAX_THRUSTERS];
    uint32_t fires[TFR_MAX_THRUSTERS];
    bool health_dirty;
    struct loop_stats stats;
};

/** Initialise; -TFR_EINVAL if update_factor is outside 1..TFR_REQUEST_ON_TIME_SLOTS/n_thrusters or LOOP_MAX_C. */
int loop_init(struct loop *l, const struct tfr_vehicle *v, const struct loop_cfg *cfg);

/** One period (see file comment). Returns 0 (out is always filled). */
int loop_step(struct loop *l, const struct loop_in *in, struct loop_out *out);

/** Name of a mode ("BOOT", "IDLE", "MPC", "SAFE_NULL", "SAFE_FALLBACK", "LOCAL"). */
const char *loop_mode_name(int mode);

/**
 * One JSON line (no newline) for an event of period k at time t, as the Python twin writes to
 * satellite_events.jsonl. Returns the length, or -TFR_ENOSPC if cap is too small.
 */
int loop_event_format_json(const struct loop *l, const struct loop_event *ev, int64_t k, double t, char *buf,
                           size_t cap);

#endif
