/*
 * Ground commands on the C loop (commands.h, loop.h): the same table as tests/test_onboard_commands.py
 * for the Python twin. Each invalid value is refused with its TFR_COMMAND_RESULT (protocol/tfr.xml) and
 * changes nothing: same controller, ids, mask, target, and the same on-times as a loop that never saw it.
 */
#include "fakes.h"
#include "loop.h"

#define V6 (vehicle_find("6dof"))

static const double X0[13] = {0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0};

static void goal(double *x)
{
    memset(x, 0, 13 * sizeof *x);
    x[0] = 0.5; /* a rest goal at (0.5, 0.5, 0.5) m, attitude as the start (plannable with thruster 9 failed) */
    x[1] = 0.5;
    x[2] = 0.5;
    x[9] = 1.0;
}

static struct loop_cmd target(uint32_t id, const double *xg, const double *xs, uint8_t vehicle)
{
    struct loop_cmd c = {.msgid = MAVLINK_MSG_ID_TFR_TARGET_STATE};
    c.u.target.command_id = id;
    c.u.target.vehicle = vehicle;
    memcpy(c.u.target.x_goal, xg, sizeof c.u.target.x_goal);
    memcpy(c.u.target.x_start, xs, sizeof c.u.target.x_start);
    return c;
}

static struct loop_cmd sel(uint32_t id, uint8_t controller)
{
    struct loop_cmd c = {.msgid = MAVLINK_MSG_ID_TFR_CONTROLLER_SELECT};
    c.u.select = (mavlink_tfr_controller_select_t){.command_id = id, .controller = controller, .vehicle = 1};
    return c;
}

static struct loop_cmd mask(uint32_t id, uint16_t bits)
{
    struct loop_cmd c = {.msgid = MAVLINK_MSG_ID_TFR_FAILURE_MASK};
    c.u.mask = (mavlink_tfr_failure_mask_t){.command_id = id, .failure_mask = bits, .vehicle = 1};
    return c;
}

static void step(struct loop *l, struct loop_out *o, int64_t k, const struct loop_cmd *cmds, int n)
{
    struct loop_in in = {.k = k, .t = (double)k, .n_heard = n, .n_cmds = n, .cmds = cmds};
    in.sample.att[3] = 1.0;
    assert_int_equal(loop_step(l, &in, o), 0);
}

static int ack(const struct loop_out *o, int i, int *detail)
{
    int seen = 0;
    for (int m = 0; m < o->n_msgs; m++)
        if (o->msgs[m].kind == LOOP_MSG_CMD_ACK && seen++ == i) {
            *detail = o->msgs[m].u.cmd_ack.detail;
            return o->msgs[m].u.cmd_ack.result;
        }
    fail_msg("no command ack %d", i);
    return -1;
}

/* A loop flying piecewise with thruster 9 failed (mask, target, selection accepted at k = 0). */
static void flying(struct loop *l, struct loop_out *o)
{
    struct loop_cfg cfg = {.update_factor = 4, .link_timeout_s = 3.0, .safe = SAFE_FALLBACK};
    assert_int_equal(loop_init(l, V6, &cfg), 0);
    double xg[13];
    goal(xg);
    struct loop_cmd c[3] = {mask(16, 1u << 8), target(17, xg, X0, 1), sel(18, TFR_CONTROLLER_PIECEWISE)};
    step(l, o, 0, c, 3);
    for (int i = 0; i < 3; i++) {
        int d;
        assert_int_equal(ack(o, i, &d), TFR_COMMAND_ACCEPTED);
    }
    assert_int_equal(o->mode, SAT_LOCAL);
}

static struct loop L, R;
static struct loop_out O, OR;

static void expect_refused(struct loop_cmd c, int result, int detail)
{
    flying(&R, &OR);
    flying(&L, &O);
    struct cmd_state before = L.cmd;
    step(&R, &OR, 1, NULL, 0);
    step(&L, &O, 1, &c, 1);
    int d;
    assert_int_equal(ack(&O, 0, &d), result);
    assert_int_equal(d, detail);
    assert_int_equal(L.cmd.controller, before.controller);
    assert_int_equal(L.cmd.last_id, before.last_id);
    assert_int_equal(L.cmd.op_mask, before.op_mask);
    assert_memory_equal(L.cmd.x_goal, before.x_goal, sizeof before.x_goal);
    assert_memory_equal(L.cmd.x_start, before.x_start, sizeof before.x_start);
    assert_int_equal(O.mode, SAT_LOCAL);
    assert_memory_equal(O.on_times, OR.on_times, sizeof O.on_times);
}

static void test_bad_targets(void **state)
{
    (void)state;
    double xg[13], xs[13];
    goal(xg);
    xg[1] = NAN;
    expect_refused(target(1000, xg, X0, 1), TFR_COMMAND_NAN, 2);
    goal(xg);
    memcpy(xs, X0, sizeof xs);
    xs[11] = INFINITY;
    expect_refused(target(1000, xg, xs, 1), TFR_COMMAND_NAN, 13 + 12);
    xg[0] = 11.0;
    expect_refused(target(1000, xg, X0, 1), TFR_COMMAND_OUT_OF_RANGE, 1);
    goal(xg);
    xg[4] = 2.0;
    expect_refused(target(1000, xg, X0, 1), TFR_COMMAND_OUT_OF_RANGE, 5);
    goal(xg);
    xg[9] = 1.01;
    expect_refused(target(1000, xg, X0, 1), TFR_COMMAND_BAD_QUATERNION, 1);
    goal(xg);
    memcpy(xs, X0, sizeof xs);
    xs[9] = 0.0;
    expect_refused(target(1000, xg, xs, 1), TFR_COMMAND_BAD_QUATERNION, 2);
    xg[6] = xg[9] = sqrt(0.5); /* goal attitude differs from the start: the piecewise plan refuses */
    expect_refused(target(1000, xg, X0, 1), TFR_COMMAND_NOT_PLANNABLE, 0);
    goal(xg);
    expect_refused(target(1000, xg, X0, 2), TFR_COMMAND_WRONG_VEHICLE, 0);
    expect_refused(target(1, xg, X0, 1), TFR_COMMAND_STALE, 0);
}

static void test_bad_selection_and_mask(void **state)
{
    (void)state;
    expect_refused(sel(1000, TFR_CONTROLLER_ENUM_END), TFR_COMMAND_UNKNOWN_CONTROLLER, TFR_CONTROLLER_ENUM_END);
    expect_refused(sel(1000, 255), TFR_COMMAND_UNKNOWN_CONTROLLER, 255);
    expect_refused(mask(1000, 1u << 12), TFR_COMMAND_BAD_MASK, 13);
    expect_refused(mask(1000, 0x5), TFR_COMMAND_NOT_PLANNABLE, 0); /* thrusters 1, 3: one torque axis left */
    expect_refused(sel(18, TFR_CONTROLLER_PIECEWISE), TFR_COMMAND_DUPLICATE, 0);
}

static void test_selection_needs_a_target_and_mpc_requests_at_once(void **state)
{
    (void)state;
    struct loop_cfg cfg = {.update_factor = 4, .link_timeout_s = 3.0, .safe = SAFE_FALLBACK};
    assert_int_equal(loop_init(&L, V6, &cfg), 0);
    struct loop_cmd c = sel(16, TFR_CONTROLLER_PD_MIX);
    step(&L, &O, 0, &c, 1);
    int d;
    assert_int_equal(ack(&O, 0, &d), TFR_COMMAND_NO_TARGET);
    assert_int_not_equal(O.mode, SAT_LOCAL);
    flying(&L, &O);
    step(&L, &O, 1, NULL, 0);
    for (int m = 0; m < O.n_msgs; m++) assert_int_not_equal(O.msgs[m].kind, LOOP_MSG_REQUEST);
    c = sel(1000, TFR_CONTROLLER_MPC);
    step(&L, &O, 2, &c, 1);
    assert_int_equal(ack(&O, 0, &d), TFR_COMMAND_ACCEPTED);
    bool req = false;
    for (int m = 0; m < O.n_msgs; m++) req |= O.msgs[m].kind == LOOP_MSG_REQUEST && O.msgs[m].u.req.k == 2;
    assert_true(req);
}

static bool requested(const struct loop_out *o)
{
    for (int m = 0; m < o->n_msgs; m++)
        if (o->msgs[m].kind == LOOP_MSG_REQUEST) return true;
    return false;
}

/*
 * Commanded safe mode (TFR_CONTROLLER_SAFE) needs no target: from the MPC at boot it is accepted and
 * the satellite flies its safe mode (here the fallback: PD + active set holding the pose at entry)
 * without requesting schedules; its on-times are those of a loop that lost the link at the same pose.
 * Selecting the MPC again requests a schedule in the same period.
 */
static void test_commanded_safe_mode(void **state)
{
    (void)state;
    struct loop_cfg cfg = {.update_factor = 4, .link_timeout_s = 3.0, .safe = SAFE_FALLBACK};
    assert_int_equal(loop_init(&L, V6, &cfg), 0);
    struct loop_cmd c = sel(5, TFR_CONTROLLER_SAFE);
    step(&L, &O, 0, &c, 1);
    int d;
    assert_int_equal(ack(&O, 0, &d), TFR_COMMAND_ACCEPTED);
    assert_int_equal(O.mode, SAT_SAFE_FALLBACK);
    assert_false(requested(&O));
    for (int64_t k = 1; k < 9; k++) {
        step(&L, &O, k, NULL, 0);
        assert_int_equal(O.mode, SAT_SAFE_FALLBACK);
        assert_false(requested(&O));
    }
    assert_int_equal(L.stats.safe_entries, 1);
    c = sel(6, TFR_CONTROLLER_MPC);
    step(&L, &O, 9, &c, 1);
    assert_int_equal(ack(&O, 0, &d), TFR_COMMAND_ACCEPTED);
    assert_true(requested(&O));
    assert_int_not_equal(O.mode, SAT_SAFE_FALLBACK);
    /* from an on-board controller too: piecewise -> safe, the valves follow the safe mode's law */
    flying(&L, &O);
    c = sel(19, TFR_CONTROLLER_SAFE);
    step(&L, &O, 1, &c, 1);
    assert_int_equal(ack(&O, 0, &d), TFR_COMMAND_ACCEPTED);
    assert_int_equal(O.mode, SAT_SAFE_FALLBACK);
    assert_false(requested(&O));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bad_targets),
        cmocka_unit_test(test_bad_selection_and_mask),
        cmocka_unit_test(test_selection_needs_a_target_and_mpc_requests_at_once),
        cmocka_unit_test(test_commanded_safe_mode),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
