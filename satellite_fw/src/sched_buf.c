/* Schedule buffer: reassembly, validation, the k + c switch (sched_buf.h). */
#include "sched_buf.h"

#include <math.h>
#include <string.h>

_Static_assert((int)TFR_ESCHED_LATE == (int)TFR_SCHEDULE_LATE && (int)TFR_ESCHED_INCOMPLETE == (int)TFR_SCHEDULE_INCOMPLETE &&
                   (int)TFR_ESCHED_MALFORMED == (int)TFR_SCHEDULE_MALFORMED && (int)TFR_ESCHED_NAN == (int)TFR_SCHEDULE_NAN &&
                   (int)TFR_ESCHED_OVERSIZE == (int)TFR_SCHEDULE_OVERSIZE &&
                   (int)TFR_ESCHED_FAILED_THRUSTER == (int)TFR_SCHEDULE_FAILED_THRUSTER &&
                   (int)TFR_ESCHED_UNSIGNED == (int)TFR_SCHEDULE_UNSIGNED &&
                   (int)TFR_ESCHED_BAD_SIGNATURE == (int)TFR_SCHEDULE_BAD_SIGNATURE && (int)TFR_ESCHED_REPLAY == (int)TFR_SCHEDULE_REPLAY &&
                   (int)TFR_ESCHED_WRONG_VEHICLE == (int)TFR_SCHEDULE_WRONG_VEHICLE &&
                   (int)TFR_ESCHED_OUT_OF_RANGE == (int)TFR_SCHEDULE_OUT_OF_RANGE &&
                   (int)TFR_ESCHED_DUPLICATE == (int)TFR_SCHEDULE_DUPLICATE && (int)TFR_ESCHED_STALE == (int)TFR_SCHEDULE_STALE,
               "verdict codes must equal TFR_SCHEDULE_RESULT of protocol/tfr.xml");
_Static_assert(SCHED_VALUES_PER_PART == sizeof(((mavlink_tfr_schedule_t *)0)->u) / sizeof(float),
               "TFR_SCHEDULE.u holds TFR_SCHEDULE_VALUES_PER_PART values (tfr.xml)");
_Static_assert(TFR_REQUEST_ON_TIME_SLOTS == sizeof(((mavlink_tfr_schedule_request_t *)0)->on_time) / sizeof(uint16_t),
               "TFR_SCHEDULE_REQUEST.on_time holds TFR_REQUEST_ON_TIME_SLOTS values (tfr.xml)");

static const char *const result_names[TFR_SCHED_N_RESULTS] = {
    "ACCEPTED", "LATE", "INCOMPLETE", "MALFORMED", "NAN", "OVERSIZE", "FAILED_THRUSTER",
    "UNSIGNED", "BAD_SIGNATURE", "REPLAY", "WRONG_VEHICLE", "OUT_OF_RANGE", "DUPLICATE", "STALE"};

const char *tfr_sched_result_name(int r)
{
    return r >= 0 && r < TFR_SCHED_N_RESULTS ? result_names[r] : "?";
}

int sched_buf_init(struct sched_buf *b, const struct tfr_vehicle *v, int hold_periods)
{
    if (b == NULL || v == NULL || hold_periods < 1) return -TFR_EINVAL;
    memset(b, 0, sizeof *b);
    b->v = v;
    b->hold_periods = hold_periods;
    return 0;
}

void sched_buf_set_failed(struct sched_buf *b, uint16_t failed_bits) { b->failed_bits = failed_bits; }

void sched_buf_count(struct sched_buf *b, int result)
{
    if (result < 0 || result >= TFR_SCHED_N_RESULTS) return;
    b->counts[result]++;
    if (result != TFR_SCHED_ACCEPTED) b->rejected_total++;
}

/* Channels per step: thrusters (12/6) or pairs (6/3) of either vehicle. */
static int n_channels_for(int wire_vehicle, int layout)
{
    int n = wire_vehicle == 1 ? 12 : wire_vehicle == 2 ? 6 : 0;
    return layout == TFR_CONTROL_LAYOUT_THRUSTERS ? n : n / 2;
}

static int verdict(struct sched_buf *b, int result, const mavlink_tfr_schedule_t *m, int detail, int parts,
                   struct sched_outcome *out)
{
    sched_buf_count(b, result);
    out->result = result;
    out->schedule_id = m->schedule_id;
    out->k_start = m->k_start;
    out->detail = (uint8_t)(detail > 255 ? 255 : detail);
    out->parts_received = (uint8_t)parts;
    return result == TFR_SCHED_ACCEPTED ? 0 : -result;
}

static bool same_meta(const mavlink_tfr_schedule_t *a, const mavlink_tfr_schedule_t *b)
{
    return a->time_us == b->time_us && a->schedule_id == b->schedule_id && a->k_start == b->k_start &&
           a->request_k == b->request_k && a->step_periods == b->step_periods && a->n_steps == b->n_steps &&
           a->part_count == b->part_count && a->n_channels == b->n_channels && a->layout == b->layout &&
           a->vehicle == b->vehicle && a->solver_status == b->solver_status && a->iterations == b->iterations &&
           memcmp(&a->cost, &b->cost, sizeof a->cost) == 0 && /* bitwise: NaN == NaN */
           memcmp(&a->solve_ms, &b->solve_ms, sizeof a->solve_ms) == 0;
}

static struct sched_pending *find_pending(struct sched_buf *b, uint32_t id)
{
    for (int i = 0; i < SCHED_MAX_PENDING; i++)
        if (b->pending[i].used && b->pending[i].first.schedule_id == id) return &b->pending[i];
    return NULL;
}

/* Content validation of a complete schedule, in ScheduleAssembler._validate's order. */
static int validate(struct sched_buf *b, const mavlink_tfr_schedule_t *m, const float *u, int64_t k_now,
                    struct sched_outcome *out)
{
    const struct tfr_vehicle *v = b->v;
    int n_ch = m->n_channels, n_steps = m->n_steps, pc = m->part_count;
    for (int i = 0; i < n_steps * n_ch; i++)
        if (!isfinite(u[i])) return verdict(b, TFR_ESCHED_NAN, m, i / n_ch + 1, pc, out);
    if (m->vehicle != v->wire_vehicle || n_ch != n_channels_for(v->wire_vehicle, m->layout))
        return verdict(b, TFR_ESCHED_WRONG_VEHICLE, m, 0, pc, out);
    double umax = v->u_max_n, tol = 1e-6 * umax;
    double lo = m->layout == TFR_CONTROL_LAYOUT_THRUSTERS ? 0.0 : -umax;
    for (int i = 0; i < n_steps * n_ch; i++)
        if ((double)u[i] < lo - tol || (double)u[i] > umax + tol)
            return verdict(b, TFR_ESCHED_OUT_OF_RANGE, m, i / n_ch + 1, pc, out);
    int n = v->n_thrusters;
    for (int t = 1; t <= n; t++) {
        if (!(b->failed_bits >> (t - 1) & 1u)) continue;
        bool used = false;
        if (m->layout == TFR_CONTROL_LAYOUT_THRUSTERS) {
            for (int s = 0; s < n_steps && !used; s++) used = u[s * n_ch + t - 1] > 0.0f;
        } else { /* pair j fires thruster j+1 when positive, j+1+n/2 when negative */
            int j = t <= n / 2 ? t - 1 : t - 1 - n / 2;
            float sign = t <= n / 2 ? 1.0f : -1.0f;
            for (int s = 0; s < n_steps && !used; s++) used = sign * u[s * n_ch + j] > 0.0f;
        }
        if (used) return verdict(b, TFR_ESCHED_FAILED_THRUSTER, m, t, pc, out);
    }
    if (m->schedule_id == b->newest_id) return verdict(b, TFR_ESCHED_DUPLICATE, m, 0, pc, out);
    if (m->schedule_id < b->newest_id) return verdict(b, TFR_ESCHED_STALE, m, 0, pc, out);
    if (k_now >= (int64_t)m->k_start) return verdict(b, TFR_ESCHED_LATE, m, 0, pc, out);
    b->newest_id = m->schedule_id;
    /* insert sorted by k_start, stable (after equal ones); keep the newest SCHED_MAX_ACCEPTED */
    int pos = b->n_accepted;
    while (pos > 0 && b->accepted[pos - 1].k_start > m->k_start) pos--;
    if (b->n_accepted == SCHED_MAX_ACCEPTED) {
        if (pos == 0) return verdict(b, TFR_SCHED_ACCEPTED, m, 0, pc, out); /* older than all kept: dropped */
        memmove(&b->accepted[0], &b->accepted[1], (size_t)(pos - 1) * sizeof b->accepted[0]);
        pos--;
    } else {
        memmove(&b->accepted[pos + 1], &b->accepted[pos], (size_t)(b->n_accepted - pos) * sizeof b->accepted[0]);
        b->n_accepted++;
    }
    struct sched *s = &b->accepted[pos];
    s->id = m->schedule_id;
    s->k_start = m->k_start;
    s->request_k = m->request_k;
    s->step_periods = m->step_periods;
    s->n_steps = m->n_steps;
    s->n_channels = m->n_channels;
    s->layout = m->layout;
    memcpy(s->u, u, (size_t)(n_steps * n_ch) * sizeof(float));
    return verdict(b, TFR_SCHED_ACCEPTED, m, 0, pc, out);
}

int sched_buf_offer(struct sched_buf *b, const mavlink_tfr_schedule_t *m, int64_t commit_end,
                    struct sched_outcome *out)
{
    int64_t k_now = commit_end - 1;
    int n_ch = m->n_channels;
    if (!(m->part_count >= 1 && m->part_count <= SCHED_MAX_PARTS && m->n_steps <= SCHED_MAX_STEPS))
        return verdict(b, TFR_ESCHED_OVERSIZE, m, 0, 0, out);
    if (!(n_ch == 12 || n_ch == 6 || n_ch == 3) || m->layout > 1 || m->n_steps == 0 || m->step_periods == 0 ||
        m->schedule_id == 0)
        return verdict(b, TFR_ESCHED_MALFORMED, m, 0, 0, out);
    int per = SCHED_VALUES_PER_PART / n_ch;
    if ((m->n_steps + per - 1) / per != m->part_count || m->part_index >= m->part_count ||
        m->first_step != m->part_index * per)
        return verdict(b, TFR_ESCHED_MALFORMED, m, 0, 0, out);
    struct sched_pending *p = find_pending(b, m->schedule_id);
    if (p == NULL) {
        for (int i = 0; i < SCHED_MAX_PENDING && p == NULL; i++)
            if (!b->pending[i].used) p = &b->pending[i];
        if (p == NULL) { /* bounded memory: the oldest partial schedule gives way (counted INCOMPLETE) */
            p = &b->pending[0];
            for (int i = 1; i < SCHED_MAX_PENDING; i++)
                if (b->pending[i].first.schedule_id < p->first.schedule_id) p = &b->pending[i];
            sched_buf_count(b, TFR_ESCHED_INCOMPLETE);
        }
        memset(p, 0, sizeof *p);
        p->used = true;
        p->first = *m;
    } else if (!same_meta(&p->first, m)) {
        int parts = p->parts_rx;
        p->used = false;
        return verdict(b, TFR_ESCHED_MALFORMED, m, 0, parts, out);
    }
    if (!(p->have >> m->part_index & 1u)) { /* a duplicated part is ignored (first one kept) */
        int steps = m->n_steps - m->part_index * per;
        if (steps > per) steps = per;
        memcpy(&p->u[m->part_index * per * n_ch], m->u, (size_t)(steps * n_ch) * sizeof(float));
        p->have |= (uint8_t)(1u << m->part_index);
        p->parts_rx++;
    }
    if (p->parts_rx < m->part_count) return -TFR_EAGAIN;
    p->used = false;
    return validate(b, m, p->u, k_now, out);
}

int sched_buf_expire(struct sched_buf *b, int64_t commit_end, struct sched_outcome *out, int max_out)
{
    int n = 0;
    for (int i = 0; i < SCHED_MAX_PENDING; i++) {
        struct sched_pending *p = &b->pending[i];
        if (!p->used || (int64_t)p->first.k_start > commit_end - 1) continue;
        p->used = false;
        struct sched_outcome tmp;
        verdict(b, TFR_ESCHED_INCOMPLETE, &p->first, 0, p->parts_rx, n < max_out ? &out[n] : &tmp);
        if (n < max_out) n++;
    }
    return n;
}

int sched_buf_forces(const struct sched_buf *b, int64_t j, double *f)
{
    const struct tfr_vehicle *v = b->v;
    for (int i = 0; i < v->n_thrusters; i++) f[i] = 0.0;
    for (int i = b->n_accepted - 1; i >= 0; i--) {
        const struct sched *s = &b->accepted[i];
        if ((int64_t)s->k_start > j) continue;
        int64_t off = j - (int64_t)s->k_start;
        int64_t span = (int64_t)s->n_steps * s->step_periods;
        if (off >= (span < b->hold_periods ? span : b->hold_periods)) return -TFR_ENOENT;
        const float *u = &s->u[(off / s->step_periods) * s->n_channels];
        if (s->layout == TFR_CONTROL_LAYOUT_PAIRS) {
            double up[TFR_MAX_PAIRS];
            for (int k = 0; k < v->n_pairs; k++) up[k] = u[k];
            vehicle_pairs_to_thrusters(v, up, f);
        } else {
            for (int k = 0; k < v->n_thrusters; k++) f[k] = u[k] > 0.0f ? u[k] : 0.0;
        }
        return 0;
    }
    return -TFR_ENOENT;
}
