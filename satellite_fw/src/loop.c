/* The per-period control cycle of the satellite (loop.h); mirrors satellite_fw/emulated/loop.py. */
#include "loop.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ontime.h"

/* TFR_SCHEDULE_REQUEST.on_time unit [s]: 1 / TFR_ON_TIME_UNITS_PER_S (tfr.xml), the same double as 1e-4. */
#define ON_TIME_UNIT_S (1.0 / TFR_ON_TIME_UNITS_PER_S)

static const char *const mode_names[] = {"BOOT", "IDLE", "MPC", "SAFE_NULL", "SAFE_FALLBACK", "LOCAL"};

const char *loop_mode_name(int mode) { return mode >= 0 && mode <= 5 ? mode_names[mode] : "?"; }

int loop_init(struct loop *l, const struct tfr_vehicle *v, const struct loop_cfg *cfg)
{
    if (l == NULL || v == NULL || cfg == NULL) return -TFR_EINVAL;
    int c = cfg->update_factor;
    if (c < 1 || c > LOOP_MAX_C || c * v->n_thrusters > TFR_REQUEST_ON_TIME_SLOTS || !(cfg->link_timeout_s >= 0) ||
        cfg->hold_periods < 0 || cfg->health_every < 0)
        return -TFR_EINVAL;
    memset(l, 0, sizeof *l);
    l->v = v;
    l->cfg = *cfg;
    if (l->cfg.health_every == 0) l->cfg.health_every = 10;
    l->c = c;
    int rc = sched_buf_init(&l->buf, v, cfg->hold_periods ? cfg->hold_periods : 2 * c);
    if (rc != 0) return rc;
    estimator_init(&l->est, v);
    fdi_init(&l->fdi, v);
    safe_mode_init(&l->safe, v, cfg->safe);
    link_mon_init(&l->link, cfg->link_timeout_s);
    cmd_init(&l->cmd, v);
    l->mode = SAT_BOOT;
    l->health_dirty = true;
    return 0;
}

static uint64_t time_us(double t) { return (uint64_t)llround(t * 1e6); }

static struct loop_msg *msg_add(struct loop_out *out, enum loop_msg_kind kind)
{
    if (out->n_msgs >= LOOP_MAX_MSGS) {
        out->dropped++;
        return NULL;
    }
    struct loop_msg *m = &out->msgs[out->n_msgs++];
    memset(m, 0, sizeof *m);
    m->kind = kind;
    return m;
}

static void event_add(struct loop_out *out, enum loop_event_type type, uint32_t a, uint32_t b, uint32_t c, int result,
                      int detail)
{
    if (out->n_events >= LOOP_MAX_EVENTS) {
        out->dropped++;
        return;
    }
    out->events[out->n_events++] = (struct loop_event){type, a, b, c, result, detail};
}

static void ack_add(struct loop *l, struct loop_out *out, const struct loop_in *in, const struct sched_outcome *o)
{
    struct loop_msg *m = msg_add(out, LOOP_MSG_ACK);
    if (m == NULL) return;
    m->u.ack = (mavlink_tfr_schedule_ack_t){.time_us = time_us(in->t), .schedule_id = o->schedule_id,
                                            .k_start = o->k_start, .k_now = (uint32_t)in->k,
                                            .rejected_total = l->buf.rejected_total, .result = (uint8_t)o->result,
                                            .parts_received = o->parts_received, .detail = o->detail};
}

static void pad_state(const struct tfr_vehicle *v, const double *x, float *dst)
{
    for (int i = 0; i < TFR_STATE_MAX; i++) dst[i] = i < v->state_len ? (float)x[i] : NAN;
}

static void health_add(struct loop *l, struct loop_out *out, const struct loop_in *in)
{
    struct loop_msg *m = msg_add(out, LOOP_MSG_HEALTH);
    if (m == NULL) return;
    mavlink_tfr_thruster_health_t *h = &m->u.health;
    const struct tfr_vehicle *v = l->v;
    h->time_us = time_us(in->t);
    h->k = (uint32_t)in->k;
    for (int i = 0; i < TFR_MAX_THRUSTERS; i++) {
        bool used = i < v->n_thrusters, failed = used && (l->failed >> i & 1u);
        bool on = used && l->fdi.health[i] == FDI_STUCK_ON;
        h->thrust_factor[i] = used ? (failed ? 0.0f : 1.0f) : NAN;
        h->on_time_total[i] = used ? (float)l->on_total[i] : NAN;
        h->fire_count[i] = used ? l->fires[i] : 0;
        h->state[i] = used ? (failed ? TFR_THRUSTER_FAILED_OFF : on ? TFR_THRUSTER_FAILED_ON : TFR_THRUSTER_OK)
                           : TFR_THRUSTER_UNKNOWN;
        h->confidence[i] = 0;
        h->isolated_ms[i] = UINT32_MAX;
        if (used && !isnan(l->fdi.iso_t[i])) { /* the FDI's margin [nats], 1..255, and its time */
            long c = lround(l->fdi.iso_margin[i]);
            h->confidence[i] = (uint8_t)(c < 1 ? 1 : c > 255 ? 255 : c);
            h->isolated_ms[i] = (uint32_t)llround(l->fdi.iso_t[i] * 1e3);
        }
    }
    h->failed_mask = (uint16_t)(l->failed | fdi_bits(&l->fdi, FDI_STUCK_ON));
    h->valve_open_mask = 0;
    h->n_thrusters = (uint8_t)v->n_thrusters;
}

static void set_failed(struct loop *l, uint16_t failed)
{
    if (failed != l->failed) {
        l->failed = failed;
        l->health_dirty = true;
    }
    sched_buf_set_failed(&l->buf, l->failed);
}

static void controller_changed(struct loop *l, const struct loop_in *in, struct loop_out *out)
{
    event_add(out, LOOP_EV_CONTROLLER, (uint32_t)l->cmd.controller, 0, 0, 0, 0);
    if (cmd_mpc(&l->cmd)) l->commit_end = in->k; /* back to the ground: commit and request at once */
}

/* 1. health: the plant's fault bits join the detected mask; the on-board controller is rebuilt for it. */
static void join_detected(struct loop *l, const struct loop_in *in, struct loop_out *out, uint16_t bits)
{
    uint16_t all = (uint16_t)((1u << l->v->n_thrusters) - 1u);
    uint16_t detected = (uint16_t)(l->detected | (bits & all));
    if (detected != l->detected) {
        l->detected = detected;
        event_add(out, LOOP_EV_HEALTH, cmd_known(&l->cmd, detected), 0, 0, 0, 0);
        if (cmd_onboard(&l->cmd) && !cmd_rebuild(&l->cmd, detected)) controller_changed(l, in, out);
        if (!cmd_onboard(&l->cmd)) l->commit_end = in->k; /* re-plan now, with the new mask */
    }
    set_failed(l, cmd_known(&l->cmd, l->detected));
}

static void step_health(struct loop *l, const struct loop_in *in, struct loop_out *out)
{
    join_detected(l, in, out, in->fault_bits);
}

/* 2b. one ground command: judged, applied at this boundary, acked. */
static void step_command(struct loop *l, const struct loop_in *in, struct loop_out *out, const struct loop_cmd *c)
{
    int was = l->cmd.controller, detail = 0;
    int res = cmd_handle(&l->cmd, c, l->detected, &detail);
    l->stats.commands++;
    l->stats.commands_refused += res != TFR_COMMAND_ACCEPTED;
    set_failed(l, cmd_known(&l->cmd, l->detected));
    struct loop_msg *m = msg_add(out, LOOP_MSG_CMD_ACK);
    if (m != NULL)
        m->u.cmd_ack = (mavlink_tfr_command_ack_t){.time_us = time_us(in->t), .command_id = cmd_id(c),
                                                   .command = c->msgid, .k_apply = (uint32_t)in->k,
                                                   .failure_mask = l->failed, .result = (uint8_t)res,
                                                   .detail = (uint8_t)detail, .controller = (uint8_t)l->cmd.controller};
    event_add(out, LOOP_EV_COMMAND, c->msgid, cmd_id(c), 0, res, detail);
    if (l->cmd.controller != was) controller_changed(l, in, out);
}

/* 2. inbound: the link is proven; schedule parts, refused schedule frames, then commands; expiry. */
static void step_inbound(struct loop *l, const struct loop_in *in, struct loop_out *out)
{
    if (in->n_heard > 0) link_mon_heard(&l->link, in->t);
    for (int i = 0; i < in->n_parts; i++) {
        struct sched_outcome o;
        int rc = sched_buf_offer(&l->buf, &in->parts[i], l->commit_end, &o);
        if (rc == -TFR_EAGAIN) continue;
        ack_add(l, out, in, &o);
        event_add(out, LOOP_EV_SCHEDULE, o.schedule_id, o.k_start, 1, o.result, o.detail);
    }
    for (int i = 0; i < in->n_bad; i++) {
        const struct loop_bad *bad = &in->bad[i];
        if (bad->msgid != MAVLINK_MSG_ID_TFR_SCHEDULE || bad->sched_result == 0) continue;
        sched_buf_count(&l->buf, bad->sched_result);
        struct sched_outcome o = {.result = bad->sched_result};
        ack_add(l, out, in, &o);
        event_add(out, LOOP_EV_SCHEDULE, 0, 0, 0, bad->sched_result, 0);
    }
    for (int i = 0; i < in->n_cmds; i++) step_command(l, in, out, &in->cmds[i]);
    struct sched_outcome exp[SCHED_MAX_PENDING];
    int n_exp = sched_buf_expire(&l->buf, l->commit_end, exp, SCHED_MAX_PENDING);
    for (int i = 0; i < n_exp; i++) ack_add(l, out, in, &exp[i]);
}

/* 3. estimate and link monitor; returns whether the link is up. */
static bool step_estimate(struct loop *l, const struct loop_in *in, struct loop_out *out, double *x)
{
    estimator_step(&l->est, l->have_last_on ? l->last_on : NULL, l->failed, &in->sample, x);
    /* 3b. FDI on this estimate: stuck-off joins the detected mask and a request goes up at once */
    uint32_t n_alarms = l->fdi.n_alarms;
    int got = fdi_update(&l->fdi, in->t, l->have_last_on ? l->last_on : NULL, l->failed, l->est.rate, l->est.q,
                         l->est.pos_fresh ? l->est.pos_inn : NULL, l->est.pos_S, l->est.pos_fresh ? l->est.pos_K : NULL);
    if (l->fdi.n_alarms != n_alarms) event_add(out, LOOP_EV_FDI_ALARM, 0, 0, 0, 0, 0);
    if (got) { /* one thruster, or two valves declared together (a pair failed off at one onset) */
        uint16_t off = 0;
        for (int i = 0; i < l->v->n_thrusters; i++)
            if (l->fdi.new_bits >> i & 1u) {
                event_add(out, LOOP_EV_FDI, (uint32_t)(i + 1), l->fdi.health[i], 0, 0, 0);
                if (l->fdi.health[i] == FDI_STUCK_OFF) off = (uint16_t)(off | 1u << i);
            }
        l->health_dirty = true;
        if (off) join_detected(l, in, out, off);
    }
    enum link_event lev = link_mon_update(&l->link, in->t, in->k);
    if (lev == LINK_EVENT_LOST) {
        l->stats.link_lost_events++;
        event_add(out, LOOP_EV_LINK_LOST, 0, 0, 0, 0, 0);
    } else if (lev == LINK_EVENT_UP) {
        event_add(out, LOOP_EV_LINK_UP, 0, 0, 0, 0, 0);
    }
    return link_mon_ok(&l->link, in->t);
}

/* 4. commit the on-times of k..k+c-1 and request the next schedule. */
static void step_commit(struct loop *l, const struct loop_in *in, struct loop_out *out, const double *x, bool link)
{
    const struct tfr_vehicle *v = l->v;
    const int n = v->n_thrusters;
    const int64_t k = in->k;
    for (int j = 0; j < l->c; j++) {
        double f[TFR_MAX_THRUSTERS];
        l->committed_safe[j] = false;
        if (sched_buf_forces(&l->buf, k + j, f) == 0) {
            ontime_from_forces(v, f, l->failed, l->committed[j]);
        } else {
            memset(l->committed[j], 0, sizeof l->committed[j]);
            l->committed_safe[j] = !(link || !l->link.heard); /* safe mode, computed on board */
        }
    }
    l->commit_end = k + l->c;
    struct loop_msg *m = msg_add(out, LOOP_MSG_REQUEST);
    if (m != NULL) {
        mavlink_tfr_schedule_request_t *r = &m->u.req;
        r->time_us = time_us(in->t);
        r->k = (uint32_t)k;
        float xs[TFR_STATE_MAX]; /* packed struct: no pointer to its members */
        pad_state(v, x, xs);
        memcpy(r->x, xs, sizeof xs);
        for (int s = 0; s < TFR_REQUEST_ON_TIME_SLOTS; s++) r->on_time[s] = UINT16_MAX;
        for (int j = 0; j < l->c; j++)
            for (int i = 0; i < n; i++) r->on_time[j * n + i] = (uint16_t)nearbyint(l->committed[j][i] / ON_TIME_UNIT_S);
        r->failure_mask = l->failed;
        r->vehicle = (uint8_t)v->wire_vehicle;
        r->update_factor = (uint8_t)l->c;
        r->n_thrusters = (uint8_t)n;
        r->mode = l->mode;
        double d[3] = {0.0, 0.0, 0.0};
        estimator_disturbance(&l->est, d);
        for (int i = 0; i < 3; i++) r->disturbance[i] = (float)d[i];
        r->disturbance_sigma = (float)(l->est.dist ? sqrt(l->est.P[2][2]) : 0.0);
    }
    l->stats.requests++;
}

/* 5a. the on-board controller's on-times; its raw forces on a known-failed thruster are counted. */
static void onboard_on_times(struct loop *l, const struct loop_in *in, const double *x, double *on)
{
    const struct tfr_vehicle *v = l->v;
    double f[TFR_MAX_THRUSTERS] = {0};
    for (int i = 0; i < v->n_thrusters; i++) on[i] = 0.0;
    for (int i = 0; i < v->state_len; i++)
        if (!isfinite(x[i])) return; /* an unusable estimate: valves stay closed */
    int rc = onboard_step(&l->cmd.ob, in->k, in->t, x, f);
    const double *raw = onboard_raw(&l->cmd.ob); /* the allocator's own output before any masking */
    bool raw_failed = false;
    for (int i = 0; i < v->n_thrusters; i++) raw_failed |= (l->failed >> i & 1u) && ((rc == 0 && raw[i] > 0.0) || f[i] > 0.0);
    l->stats.failed_commanded += raw_failed;
    ontime_from_forces(v, f, l->failed, on);
}

static void safe_exit(struct loop *l, struct loop_out *out)
{
    if (!l->safe.active) return;
    safe_mode_exit(&l->safe);
    event_add(out, LOOP_EV_SAFE_EXIT, 0, 0, 0, 0, 0);
}

/* 5. this period's on-times and mode: on-board controller, committed ones, or safe mode. */
static uint8_t step_this_period(struct loop *l, const struct loop_in *in, struct loop_out *out, const double *x)
{
    const int64_t k = in->k;
    if (cmd_onboard(&l->cmd)) {
        safe_exit(l, out);
        l->stats.local_periods++;
        onboard_on_times(l, in, x, out->on_times);
        return SAT_LOCAL;
    }
    int64_t slot = k - (l->commit_end - l->c);
    if (cmd_safe(&l->cmd) || slot < 0 || slot >= l->c || l->committed_safe[slot]) {
        if (!l->safe.active) {
            safe_mode_enter(&l->safe, x, l->failed);
            l->stats.safe_entries++;
            event_add(out, LOOP_EV_SAFE_MODE, (uint32_t)l->safe.kind, 0, 0, 0, 0);
        }
        safe_mode_on_times(&l->safe, k, x, l->failed, out->on_times);
        l->stats.safe_periods++;
        return l->safe.kind == SAFE_FALLBACK ? SAT_SAFE_FALLBACK : SAT_SAFE_NULL;
    }
    safe_exit(l, out);
    memcpy(out->on_times, l->committed[slot], sizeof out->on_times);
    double f[TFR_MAX_THRUSTERS];
    bool covered = sched_buf_forces(&l->buf, k, f) == 0;
    if (covered)
        l->stats.mpc_periods++;
    else
        l->stats.idle_periods++;
    return covered ? SAT_MPC : SAT_IDLE;
}

/* 6. masking, bookkeeping, telemetry (estimate every period, health on change and every N). */
static void step_telemetry(struct loop *l, const struct loop_in *in, struct loop_out *out, const double *x,
                           uint8_t mode)
{
    const struct tfr_vehicle *v = l->v;
    for (int i = 0; i < v->n_thrusters; i++)
        if (l->failed >> i & 1u) out->on_times[i] = 0.0;
    for (int i = v->n_thrusters; i < TFR_MAX_THRUSTERS; i++) out->on_times[i] = 0.0;
    /* the FDI's test pulse (balanced pair; fdi_excite), outside the safe modes */
    if (mode != SAT_SAFE_FALLBACK && mode != SAT_SAFE_NULL)
        fdi_excite(&l->fdi, in->t, out->on_times, l->failed, x + v->n_axes); /* quiet: x's velocity */
    if (mode != l->mode) event_add(out, LOOP_EV_MODE, mode, 0, 0, 0, 0);
    l->mode = out->mode = mode;
    memcpy(l->last_on, out->on_times, sizeof l->last_on);
    l->have_last_on = true;
    for (int i = 0; i < v->n_thrusters; i++) {
        l->on_total[i] += out->on_times[i];
        l->fires[i] += out->on_times[i] > 0.0;
    }
    struct loop_msg *m = msg_add(out, LOOP_MSG_ESTIMATE);
    if (m != NULL) {
        mavlink_tfr_state_estimate_t *e = &m->u.est;
        e->time_us = time_us(in->t);
        e->k = (uint32_t)in->k;
        pad_state(v, x, e->x);
        e->propellant = NAN;
        e->failure_mask = l->failed;
        e->vehicle = (uint8_t)v->wire_vehicle;
        e->mode = mode;
    }
    if (l->health_dirty || in->k % l->cfg.health_every == 0) {
        health_add(l, out, in);
        l->health_dirty = false;
    }
}

int loop_step(struct loop *l, const struct loop_in *in, struct loop_out *out)
{
    out->n_msgs = out->n_events = 0;
    out->dropped = 0;
    step_health(l, in, out);
    step_inbound(l, in, out);
    double x[TFR_STATE_MAX];
    bool link = step_estimate(l, in, out, x);
    if (cmd_mpc(&l->cmd) && in->k >= l->commit_end) step_commit(l, in, out, x, link);
    uint8_t mode = step_this_period(l, in, out, x);
    step_telemetry(l, in, out, x, mode);
    return 0;
}

int loop_event_format_json(const struct loop *l, const struct loop_event *ev, int64_t k, double t, char *buf,
                           size_t cap)
{
    int n = snprintf(buf, cap, "{\"k\": %lld, \"t\": %.17g, ", (long long)k, t);
    if (n < 0 || (size_t)n >= cap) return -TFR_ENOSPC;
    int m = 0;
    char *p = buf + n;
    size_t left = cap - (size_t)n;
    switch (ev->type) {
    case LOOP_EV_HEALTH: {
        m = snprintf(p, left, "\"type\": \"health\", \"failed\": [");
        for (int i = 0; i < l->v->n_thrusters && m >= 0 && (size_t)m < left; i++)
            if (ev->a >> i & 1u) {
                int w = snprintf(p + m, left - (size_t)m, "%s%d", p[m - 1] == '[' ? "" : ", ", i + 1);
                m = w < 0 ? -1 : m + w;
            }
        if (m >= 0 && (size_t)m < left) {
            int w = snprintf(p + m, left - (size_t)m, "]}");
            m = w < 0 ? -1 : m + w;
        }
        break;
    }
    case LOOP_EV_SCHEDULE:
        if (ev->c)
            m = snprintf(p, left, "\"type\": \"schedule\", \"id\": %u, \"k_start\": %u, \"result\": \"%s\", \"detail\": %d}",
                         ev->a, ev->b, tfr_sched_result_name(ev->result), ev->detail);
        else
            m = snprintf(p, left, "\"type\": \"schedule\", \"id\": 0, \"result\": \"%s\", \"detail\": 0}",
                         tfr_sched_result_name(ev->result));
        break;
    case LOOP_EV_LINK_LOST: m = snprintf(p, left, "\"type\": \"link-lost\"}"); break;
    case LOOP_EV_LINK_UP: m = snprintf(p, left, "\"type\": \"link-up\"}"); break;
    case LOOP_EV_SAFE_MODE:
        m = snprintf(p, left, "\"type\": \"safe-mode\", \"kind\": \"%s\"}", safe_mode_kind_name((enum safe_kind)ev->a));
        break;
    case LOOP_EV_SAFE_EXIT: m = snprintf(p, left, "\"type\": \"safe-exit\"}"); break;
    case LOOP_EV_MODE: m = snprintf(p, left, "\"type\": \"mode\", \"mode\": \"%s\"}", loop_mode_name((int)ev->a)); break;
    case LOOP_EV_COMMAND:
        m = snprintf(p, left, "\"type\": \"command\", \"command\": \"%s\", \"id\": %u, \"result\": \"%s\", "
                              "\"detail\": %d}", cmd_msg_name(ev->a), ev->b, cmd_result_name(ev->result), ev->detail);
        break;
    case LOOP_EV_CONTROLLER:
        m = snprintf(p, left, "\"type\": \"controller\", \"controller\": \"%s\"}", onboard_name((int)ev->a));
        break;
    case LOOP_EV_FDI_ALARM: m = snprintf(p, left, "\"type\": \"fdi-alarm\"}"); break;
    case LOOP_EV_FDI: {
        int i = (int)ev->a - 1;
        m = snprintf(p, left, "\"type\": \"fdi\", \"thruster\": %u, \"mode\": \"%s\", \"onset_s\": %.17g, "
                              "\"margin\": %.3f}", ev->a, ev->b == FDI_STUCK_ON ? "stuck-on" : "stuck-off",
                     l->fdi.iso_onset[i], l->fdi.iso_margin[i]);
        break;
    }
    }
    if (m < 0 || (size_t)m >= left) return -TFR_ENOSPC;
    return n + m;
}
