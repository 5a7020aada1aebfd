/*
 * libFuzzer target: schedule reassembly and validation (sched_buf_offer / _expire / _forces).
 *
 * Input: bytes 0-2 = configuration (bit 0 vehicle 6dof/3dof, bits 1-4 hold_periods - 1, then the
 * failed-thruster bits), then operations (op byte, op & 3):
 *   0, 1  a new TFR_SCHEDULE part: id, channels, layout, vehicle, steps, step periods, part index,
 *         k_start relative to the commit point, 48 values from a palette (0, +-u_max, just over
 *         u_max, NaN, inf, ...) or raw floats; op & 0x10 breaks the part arithmetic on purpose;
 *   2     the next part of the last schedule (same metadata; op & 0x10 changes one field);
 *   3     time passes: commit_end += 0..7, sched_buf_expire; op & 0x40 sets new failed bits.
 * Oracles after every operation:
 *   - an outcome's code, id and k_start are the part's; return code = -result (0 accepted);
 *   - rejected_total = sum of the non-ACCEPTED counts; the counts cover every outcome;
 *   - ACCEPTED only for a new largest id, k_start after the last committed period, this vehicle
 *     and layout, every value finite, in range and not firing a known-failed thruster; its
 *     stored values are those sent in the parts of that id (step s from part s / per);
 *   - the kept schedules are sorted by k_start, at most SCHED_MAX_ACCEPTED, ids distinct;
 *   - sched_buf_forces for the periods around the commit point: finite, in [0, u_max], zero when
 *     no schedule covers the period, else the step values of the covering schedule with the
 *     largest k_start <= j (thruster layout: max(u, 0); pairs: split by sign).
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "fuzz_input.h"
#include "sched_buf.h"

#define MAX_LOG 128

static mavlink_tfr_schedule_t log_parts[MAX_LOG]; /* parts offered in this input */
static int n_log;

static float value(struct fz *in, const struct tfr_vehicle *v)
{
    uint8_t b = fz_u8(in);
    float u = (float)v->u_max_n;
    switch (b % 16) {
    case 0: case 1: case 2: return 0.0f;
    case 3: return u;
    case 4: return -u;
    case 5: return u / 2;
    case 6: return -u / 3;
    case 7: return u * (1.0f + 5e-7f);   /* inside the 1e-6 u_max tolerance */
    case 8: return u * (1.0f + 4e-6f);   /* outside */
    case 9: return NAN;
    case 10: return INFINITY;
    case 11: return -INFINITY;
    case 12: return -0.0f;
    case 13: return 1e-30f;
    case 14: return (float)(b >> 4) * u / 15.0f;
    default: {
        uint32_t raw = fz_u32(in);
        float f;
        memcpy(&f, &raw, sizeof f);
        return f;
    }
    }
}

static void fill_values(struct fz *in, const struct tfr_vehicle *v, mavlink_tfr_schedule_t *m)
{
    for (int i = 0; i < SCHED_VALUES_PER_PART; i++) m->u[i] = value(in, v);
}

static int per_part(int n_ch) { return n_ch > 0 && n_ch <= SCHED_VALUES_PER_PART ? SCHED_VALUES_PER_PART / n_ch : 1; }

static void new_part(struct fz *in, uint8_t op, const struct tfr_vehicle *v, int64_t commit_end, uint32_t *last_id,
                     mavlink_tfr_schedule_t *m)
{
    memset(m, 0, sizeof *m);
    uint8_t ids = fz_u8(in);
    int64_t id = ids & 0x80 ? (int64_t)fz_u32(in) : (int64_t)*last_id + (ids & 0x7f) - 8;
    m->schedule_id = (uint32_t)(id < 0 ? 0 : id);
    *last_id = m->schedule_id;
    static const uint8_t chans[] = {12, 6, 3};
    uint8_t c = fz_u8(in);
    bool native = c & 0x80; /* this vehicle's channel count for the layout */
    m->layout = (uint8_t)(c >> 2 & 1);
    if ((c & 0x60) == 0x60) m->layout = c & 0x1f; /* any value */
    int n_thr = v->n_thrusters;
    m->n_channels = native ? (uint8_t)(m->layout ? n_thr / 2 : n_thr) : (c & 3) == 3 ? fz_u8(in) : chans[c & 3];
    uint8_t w = fz_u8(in);
    m->vehicle = (w & 3) == 3 ? (uint8_t)(w >> 2) : (w & 1) ? (uint8_t)v->wire_vehicle : (uint8_t)(1 + (w >> 1 & 1));
    uint8_t s = fz_u8(in);
    m->n_steps = (s & 0xe0) == 0xe0 ? s : (uint8_t)(s % (SCHED_MAX_STEPS + 2));
    m->step_periods = (uint8_t)(fz_u8(in) % 6);
    int per = per_part(m->n_channels);
    int parts = (m->n_steps + per - 1) / per;
    uint8_t pi = fz_u8(in);
    m->part_count = (uint8_t)parts;
    m->part_index = (uint8_t)(parts > 0 ? pi % parts : 0);
    if (op & 0x10) { /* break the part arithmetic */
        m->part_count = (uint8_t)(pi & 7);
        m->part_index = (uint8_t)(pi >> 3 & 7);
    }
    m->first_step = (uint8_t)(m->part_index * per);
    int8_t dk = (int8_t)fz_u8(in);
    int64_t ks = commit_end + dk;
    m->k_start = (uint32_t)(ks < 0 ? 0 : ks);
    m->request_k = m->k_start - 2;
    m->time_us = (uint64_t)m->request_k * 1000000u;
    m->cost = fz_u8(in) & 1 ? NAN : 3.5f;
    m->solve_ms = 12.5f;
    m->iterations = 7;
    fill_values(in, v, m);
}

static void next_part(struct fz *in, uint8_t op, const struct tfr_vehicle *v, mavlink_tfr_schedule_t *m)
{
    int per = per_part(m->n_channels);
    if (m->part_count > 0) m->part_index = (uint8_t)((m->part_index + 1) % m->part_count);
    m->first_step = (uint8_t)(m->part_index * per);
    if (op & 0x10) { /* one metadata field differs from the first part */
        switch (fz_u8(in) % 4) {
        case 0: m->time_us++; break;
        case 1: m->k_start++; break;
        case 2: m->cost = 1.0f; break;
        default: m->iterations++; break;
        }
    }
    fill_values(in, v, m);
}

/* The value step s, channel ch of schedule id as some offered part carried it (bitwise), or false. */
static bool offered(uint32_t id, int per, int n_ch, int s, int ch, float got)
{
    for (int i = 0; i < n_log; i++) {
        const mavlink_tfr_schedule_t *p = &log_parts[i];
        if (p->schedule_id != id || p->part_index != s / per || p->n_channels != n_ch) continue;
        float want = p->u[(s - p->part_index * per) * n_ch + ch];
        if (memcmp(&want, &got, sizeof got) == 0) return true;
    }
    return false;
}

static void check_accepted(const struct sched_buf *b, const mavlink_tfr_schedule_t *m, int64_t commit_end,
                           uint32_t max_id_before)
{
    const struct tfr_vehicle *v = b->v;
    FUZZ_CHECK(m->schedule_id > max_id_before);
    FUZZ_CHECK((int64_t)m->k_start >= commit_end);
    FUZZ_CHECK(m->vehicle == v->wire_vehicle && m->layout <= 1);
    FUZZ_CHECK(m->n_channels == (m->layout == TFR_CONTROL_LAYOUT_THRUSTERS ? v->n_thrusters : v->n_pairs));
    for (int i = 0; i < b->n_accepted; i++) {
        const struct sched *s = &b->accepted[i];
        if (s->id != m->schedule_id) continue;
        double lo = s->layout == TFR_CONTROL_LAYOUT_THRUSTERS ? 0.0 : -v->u_max_n, tol = 1e-6 * v->u_max_n;
        int per = per_part(s->n_channels);
        for (int st = 0; st < s->n_steps; st++)
            for (int ch = 0; ch < s->n_channels; ch++) {
                float u = s->u[st * s->n_channels + ch];
                FUZZ_CHECK(isfinite(u) && u >= lo - tol && u <= v->u_max_n + tol);
                FUZZ_CHECK(offered(s->id, per, s->n_channels, st, ch, u));
                /* a known-failed thruster is never commanded */
                int t = s->layout == TFR_CONTROL_LAYOUT_THRUSTERS ? ch : (u > 0 ? v->pair_pos[ch] : v->pair_neg[ch]);
                if (u != 0.0f && (s->layout == TFR_CONTROL_LAYOUT_PAIRS || u > 0)) FUZZ_CHECK(!(b->failed_bits >> t & 1u));
            }
    }
}

static void check_buffer(const struct sched_buf *b, int64_t commit_end)
{
    const struct tfr_vehicle *v = b->v;
    uint32_t rej = 0;
    for (int r = 1; r < TFR_SCHED_N_RESULTS; r++) rej += b->counts[r];
    FUZZ_CHECK(rej == b->rejected_total);
    FUZZ_CHECK(b->n_accepted >= 0 && b->n_accepted <= SCHED_MAX_ACCEPTED);
    for (int i = 0; i < b->n_accepted; i++) {
        if (i > 0) FUZZ_CHECK(b->accepted[i - 1].k_start <= b->accepted[i].k_start);
        for (int j = 0; j < i; j++) FUZZ_CHECK(b->accepted[j].id != b->accepted[i].id);
    }
    for (int64_t j = commit_end - 3; j < commit_end + 10; j++) {
        double f[TFR_MAX_THRUSTERS];
        int rc = sched_buf_forces(b, j, f);
        FUZZ_CHECK(rc == 0 || rc == -TFR_ENOENT);
        for (int i = 0; i < v->n_thrusters; i++)
            FUZZ_CHECK(isfinite(f[i]) && f[i] >= 0.0 && f[i] <= v->u_max_n * (1 + 1e-6) && (rc == 0 || f[i] == 0.0));
        /* reference: the kept schedule with the largest k_start <= j (the later one among equals) */
        const struct sched *s = NULL;
        for (int i = 0; i < b->n_accepted; i++)
            if ((int64_t)b->accepted[i].k_start <= j && (s == NULL || b->accepted[i].k_start >= s->k_start))
                s = &b->accepted[i];
        int64_t off = s ? j - (int64_t)s->k_start : 0;
        int64_t span = s ? (int64_t)s->n_steps * s->step_periods : 0;
        bool covered = s != NULL && off < span && off < b->hold_periods;
        FUZZ_CHECK(covered == (rc == 0));
        if (!covered) continue;
        const float *u = &s->u[(off / s->step_periods) * s->n_channels];
        double want[TFR_MAX_THRUSTERS] = {0};
        if (s->layout == TFR_CONTROL_LAYOUT_THRUSTERS) {
            for (int i = 0; i < v->n_thrusters; i++) want[i] = u[i] > 0 ? u[i] : 0.0;
        } else {
            for (int k = 0; k < v->n_pairs; k++) {
                want[v->pair_pos[k]] = u[k] > 0 ? u[k] : 0.0;
                want[v->pair_neg[k]] = u[k] < 0 ? -(double)u[k] : 0.0;
            }
        }
        for (int i = 0; i < v->n_thrusters; i++) FUZZ_CHECK(f[i] == want[i]);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct fz in = {data, size};
    uint8_t cfg = fz_u8(&in);
    const struct tfr_vehicle *v = vehicle_find(cfg & 1 ? "3dof" : "6dof");
    FUZZ_CHECK(v != NULL);
    static struct sched_buf b;
    FUZZ_CHECK(sched_buf_init(&b, v, 1 + (cfg >> 1 & 15)) == 0);
    sched_buf_set_failed(&b, fz_u16(&in));
    int64_t commit_end = 10;
    uint32_t last_id = 100, max_accepted = 0, outcomes = 0;
    mavlink_tfr_schedule_t m;
    bool have_m = false;
    n_log = 0;
    while (!fz_empty(&in)) {
        uint8_t op = fz_u8(&in);
        if ((op & 3) == 3) {
            commit_end += fz_u8(&in) % 8;
            if (op & 0x40) sched_buf_set_failed(&b, fz_u16(&in));
            struct sched_outcome out[SCHED_MAX_PENDING];
            int n = sched_buf_expire(&b, commit_end, out, (op >> 2) % (SCHED_MAX_PENDING + 1));
            FUZZ_CHECK(n >= 0 && n <= SCHED_MAX_PENDING);
            for (int i = 0; i < n; i++) FUZZ_CHECK(out[i].result == TFR_ESCHED_INCOMPLETE);
            outcomes += (uint32_t)n;
        } else {
            if ((op & 3) == 2 && have_m) next_part(&in, op, v, &m);
            else new_part(&in, op, v, commit_end, &last_id, &m);
            have_m = true;
            if (n_log < MAX_LOG) log_parts[n_log++] = m;
            struct sched_outcome o;
            uint32_t max_before = max_accepted;
            int rc = sched_buf_offer(&b, &m, commit_end, &o);
            if (rc != -TFR_EAGAIN) {
                outcomes++;
                FUZZ_CHECK(o.result >= 0 && o.result < TFR_SCHED_N_RESULTS);
                FUZZ_CHECK(o.result != TFR_ESCHED_UNSIGNED && o.result != TFR_ESCHED_BAD_SIGNATURE &&
                           o.result != TFR_ESCHED_REPLAY);
                FUZZ_CHECK(rc == -o.result && o.schedule_id == m.schedule_id && o.k_start == m.k_start);
                if (o.result == TFR_SCHED_ACCEPTED) {
                    check_accepted(&b, &m, commit_end, max_before);
                    max_accepted = m.schedule_id;
                }
            }
        }
        uint32_t total = 0;
        for (int r = 0; r < TFR_SCHED_N_RESULTS; r++) total += b.counts[r];
        FUZZ_CHECK(total >= outcomes); /* evicted partial schedules are counted without an outcome */
        check_buffer(&b, commit_end);
    }
    return 0;
}
