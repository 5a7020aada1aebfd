/**
 * @file commands.h
 * @brief Ground commands of the satellite (mirrors satellite_fw/emulated/commands.py).
 *
 * TFR_TARGET_STATE, TFR_CONTROLLER_SELECT and TFR_FAILURE_MASK are judged at the period boundary in
 * arrival order. Checks, in this order: vehicle (WRONG_VEHICLE); command id against the last applied
 * one (DUPLICATE if equal, STALE if older); content: target entries finite (NAN), inside the workspace
 * (OUT_OF_RANGE: |r| <= 10 m, |v| <= 1 m/s, |w| <= 1 rad/s, 3DOF |theta| <= pi), 6DOF quaternions of
 * unit norm within 1e-6 (BAD_QUATERNION); controller a TFR_CONTROLLER value (UNKNOWN_CONTROLLER),
 * on-board ones only after a target (NO_TARGET); mask bits below n_thrusters (BAD_MASK); the controller
 * must build for the resulting controller / mask / target (NOT_PLANNABLE). A refused command changes
 * nothing; an accepted one rebuilds the on-board controller (onboard.h) from scratch.
 * Known failure mask = operator mask (last accepted TFR_FAILURE_MASK) | detected failures.
 */
#ifndef TFR_COMMANDS_H
#define TFR_COMMANDS_H

#include <stdbool.h>
#include <stdint.h>

#include "onboard.h"
#include "tfr/mavlink.h"
#include "vehicle.h"

/** One verified command frame, decoded (msgid says which member is valid). */
struct loop_cmd {
    uint32_t msgid;
    union {
        mavlink_tfr_target_state_t target;
        mavlink_tfr_controller_select_t select;
        mavlink_tfr_failure_mask_t mask;
    } u;
};

struct cmd_state {
    const struct tfr_vehicle *v;
    uint32_t last_id;
    uint16_t op_mask;
    bool have_target;
    double x_goal[TFR_STATE_MAX], x_start[TFR_STATE_MAX];
    int controller;           /**< TFR_CONTROLLER */
    struct onboard ob;        /**< the on-board controller (valid when controller != MPC) */
};

void cmd_init(struct cmd_state *c, const struct tfr_vehicle *v);
/** An on-board flight controller (PD or piecewise) flies. */
static inline bool cmd_onboard(const struct cmd_state *c) { return onboard_kind_flies(c->controller); }
/** The ground MPC flies: the satellite commits schedules and requests new ones. */
static inline bool cmd_mpc(const struct cmd_state *c) { return c->controller == TFR_CONTROLLER_MPC; }
/** Commanded safe mode (TFR_CONTROLLER_SAFE). */
static inline bool cmd_safe(const struct cmd_state *c) { return c->controller == TFR_CONTROLLER_SAFE; }
static inline uint16_t cmd_known(const struct cmd_state *c, uint16_t detected) { return detected | c->op_mask; }
/** Command id of a decoded command. */
uint32_t cmd_id(const struct loop_cmd *m);
/** Judge and (if valid) apply one command; returns TFR_COMMAND_RESULT, *detail its detail. */
int cmd_handle(struct cmd_state *c, const struct loop_cmd *m, uint16_t detected, int *detail);
/** Rebuild the on-board controller after a detected failure; false (controller back to MPC) if impossible. */
bool cmd_rebuild(struct cmd_state *c, uint16_t detected);
/** Python CommandResult name ("ACCEPTED", "DUPLICATE", ...); "?" if unknown. */
const char *cmd_result_name(int result);
/** "TFR_TARGET_STATE" | "TFR_CONTROLLER_SELECT" | "TFR_FAILURE_MASK" | "?". */
const char *cmd_msg_name(uint32_t msgid);

#endif
