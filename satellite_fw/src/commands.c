/* Ground commands: validation and application at the period boundary (commands.h). */
#include "commands.h"

#include <math.h>
#include <string.h>

#define SAME(a, b) ((int)(a) == (int)(b))
_Static_assert(SAME(ONBOARD_MPC, TFR_CONTROLLER_MPC) && SAME(ONBOARD_PD_MIX, TFR_CONTROLLER_PD_MIX) &&
                   SAME(ONBOARD_PD_PINV, TFR_CONTROLLER_PD_PINV) &&
                   SAME(ONBOARD_PD_ACTIVE_SET, TFR_CONTROLLER_PD_ACTIVE_SET) &&
                   SAME(ONBOARD_PD_ACTIVE_SET_WEIGHTED, TFR_CONTROLLER_PD_ACTIVE_SET_WEIGHTED) &&
                   SAME(ONBOARD_PIECEWISE, TFR_CONTROLLER_PIECEWISE) && SAME(ONBOARD_SAFE, TFR_CONTROLLER_SAFE) &&
                   SAME(ONBOARD_N_KINDS, TFR_CONTROLLER_ENUM_END),
               "onboard.h numbering must equal TFR_CONTROLLER (protocol/tfr.xml)");

#define LIMIT_POS_M 10.0
#define LIMIT_VEL_M_S 1.0
#define LIMIT_RATE_RAD_S 1.0
#define QUAT_TOL 1e-6
#define TFR_PI 3.14159265358979323846

static const char *const result_names[] = {"ACCEPTED", "DUPLICATE", "STALE", "WRONG_VEHICLE", "UNKNOWN_CONTROLLER",
                                           "NO_TARGET", "NOT_PLANNABLE", "BAD_MASK", "NAN", "BAD_QUATERNION",
                                           "OUT_OF_RANGE"};
_Static_assert(sizeof result_names / sizeof result_names[0] == TFR_COMMAND_RESULT_ENUM_END,
               "one name per TFR_COMMAND_RESULT");

const char *cmd_result_name(int r)
{
    return r >= 0 && r < TFR_COMMAND_RESULT_ENUM_END ? result_names[r] : "?";
}

const char *cmd_msg_name(uint32_t msgid)
{
    switch (msgid) {
    case MAVLINK_MSG_ID_TFR_TARGET_STATE: return "TFR_TARGET_STATE";
    case MAVLINK_MSG_ID_TFR_CONTROLLER_SELECT: return "TFR_CONTROLLER_SELECT";
    case MAVLINK_MSG_ID_TFR_FAILURE_MASK: return "TFR_FAILURE_MASK";
    default: return "?";
    }
}

void cmd_init(struct cmd_state *c, const struct tfr_vehicle *v)
{
    memset(c, 0, sizeof *c);
    c->v = v;
    c->controller = TFR_CONTROLLER_MPC;
}

uint32_t cmd_id(const struct loop_cmd *m)
{
    switch (m->msgid) {
    case MAVLINK_MSG_ID_TFR_TARGET_STATE: return m->u.target.command_id;
    case MAVLINK_MSG_ID_TFR_CONTROLLER_SELECT: return m->u.select.command_id;
    default: return m->u.mask.command_id;
    }
}

static uint8_t cmd_vehicle(const struct loop_cmd *m)
{
    switch (m->msgid) {
    case MAVLINK_MSG_ID_TFR_TARGET_STATE: return m->u.target.vehicle;
    case MAVLINK_MSG_ID_TFR_CONTROLLER_SELECT: return m->u.select.vehicle;
    default: return m->u.mask.vehicle;
    }
}

/* NAN / OUT_OF_RANGE with detail offset + index + 1, or ACCEPTED for a usable state. */
static int check_state(const struct tfr_vehicle *v, const double *x, int offset, int *detail)
{
    int nf = v->n_axes;
    for (int i = 0; i < v->state_len; i++)
        if (!isfinite(x[i])) {
            *detail = offset + i + 1;
            return TFR_COMMAND_NAN;
        }
    for (int i = 0; i < v->state_len; i++) {
        bool rate = v->dof == 6 ? i >= 10 : i == 5;
        double lim = i < nf ? LIMIT_POS_M : i < 2 * nf ? LIMIT_VEL_M_S : rate ? LIMIT_RATE_RAD_S
                   : (v->dof == 3 ? TFR_PI : INFINITY);
        if (fabs(x[i]) > lim) {
            *detail = offset + i + 1;
            return TFR_COMMAND_OUT_OF_RANGE;
        }
    }
    return TFR_COMMAND_ACCEPTED;
}

static int check_target(const struct tfr_vehicle *v, const mavlink_tfr_target_state_t *t, int *detail)
{
    const double *xs[2] = {t->x_goal, t->x_start};
    for (int j = 0; j < 2; j++) {
        int r = check_state(v, xs[j], 13 * j, detail);
        if (r != TFR_COMMAND_ACCEPTED) return r;
        if (v->dof == 6) {
            const double *q = &xs[j][6];
            if (fabs(sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) - 1.0) > QUAT_TOL) {
                *detail = j + 1;
                return TFR_COMMAND_BAD_QUATERNION;
            }
        }
    }
    return TFR_COMMAND_ACCEPTED;
}

/* The candidate controller into *ob; false if it cannot be built (not plannable). */
static bool build(const struct cmd_state *c, int controller, uint16_t mask, const double *x_start,
                  const double *x_goal, struct onboard *ob)
{
    if (controller == TFR_CONTROLLER_MPC || controller == TFR_CONTROLLER_SAFE) return true;
    return onboard_init(ob, c->v, controller, mask, x_start, x_goal) == 0;
}

bool cmd_rebuild(struct cmd_state *c, uint16_t detected)
{
    if (build(c, c->controller, cmd_known(c, detected), c->x_start, c->x_goal, &c->ob)) return true;
    c->controller = TFR_CONTROLLER_MPC;
    return false;
}

int cmd_handle(struct cmd_state *c, const struct loop_cmd *m, uint16_t detected, int *detail)
{
    const struct tfr_vehicle *v = c->v;
    *detail = 0;
    if (cmd_vehicle(m) != v->wire_vehicle) return TFR_COMMAND_WRONG_VEHICLE;
    uint32_t id = cmd_id(m);
    if (id == c->last_id) return TFR_COMMAND_DUPLICATE;
    if (id < c->last_id) return TFR_COMMAND_STALE;
    int controller = c->controller;
    uint16_t mask = c->op_mask;
    const double *xs = c->x_start, *xg = c->x_goal;
    bool have_target = c->have_target;
    if (m->msgid == MAVLINK_MSG_ID_TFR_TARGET_STATE) {
        int r = check_target(v, &m->u.target, detail);
        if (r != TFR_COMMAND_ACCEPTED) return r;
        xs = m->u.target.x_start;
        xg = m->u.target.x_goal;
        have_target = true;
    } else if (m->msgid == MAVLINK_MSG_ID_TFR_CONTROLLER_SELECT) {
        controller = m->u.select.controller;
        if (controller >= TFR_CONTROLLER_ENUM_END) {
            *detail = controller;
            return TFR_COMMAND_UNKNOWN_CONTROLLER;
        }
        if (onboard_kind_flies(controller) && !have_target) return TFR_COMMAND_NO_TARGET;
    } else {
        uint32_t high = (uint32_t)m->u.mask.failure_mask >> v->n_thrusters;
        if (high) {
            int b = 0;
            while (!(high >> b & 1u)) b++;
            *detail = v->n_thrusters + b + 1;
            return TFR_COMMAND_BAD_MASK;
        }
        mask = m->u.mask.failure_mask;
    }
    static struct onboard cand; /* ~3 kB: static, not on the stack (single-threaded loop) */
    if (!build(c, controller, (uint16_t)(detected | mask), xs, xg, &cand)) return TFR_COMMAND_NOT_PLANNABLE;
    if (xg != c->x_goal) {
        memcpy(c->x_goal, xg, sizeof c->x_goal);
        memcpy(c->x_start, xs, sizeof c->x_start);
    }
    c->have_target = have_target;
    c->controller = controller;
    c->op_mask = mask;
    if (onboard_kind_flies(controller)) c->ob = cand;
    c->last_id = id;
    return TFR_COMMAND_ACCEPTED;
}
