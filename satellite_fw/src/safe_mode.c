/* Safe mode: PD + failure-aware active-set allocation holding the entry pose, or null thrust (safe_mode.h). */
#include "safe_mode.h"

#include <math.h>
#include <string.h>

#include "ontime.h"

const char *safe_mode_kind_name(enum safe_kind kind) { return kind == SAFE_NULL ? "null" : "fallback"; }

/* (Re)build the controller for a failure mask: PD on the hold pose, active set with W = I. */
static void rebuild(struct safe_mode *s, uint16_t failed)
{
    s->mask = failed;
    pd_init(&s->pd, s->v, NULL, s->hold);
    alloc_init(&s->alloc, s->v, ALLOC_ACTIVE_SET, failed, NULL);
}

void safe_mode_init(struct safe_mode *s, const struct tfr_vehicle *v, enum safe_kind kind)
{
    memset(s, 0, sizeof *s);
    s->v = v;
    s->kind = kind;
    rebuild(s, 0);
}

void safe_mode_enter(struct safe_mode *s, const double *x, uint16_t failed_bits)
{
    const struct tfr_vehicle *v = s->v;
    s->active = true;
    memcpy(s->hold, x, (size_t)v->state_len * sizeof(double));
    if (v->dof == 6) {
        for (int i = 3; i < 6; i++) s->hold[i] = 0.0;
        for (int i = 10; i < 13; i++) s->hold[i] = 0.0;
    } else {
        s->hold[2] = s->hold[3] = s->hold[5] = 0.0;
    }
    rebuild(s, failed_bits);
}

void safe_mode_exit(struct safe_mode *s) { s->active = false; }

void safe_mode_on_times(struct safe_mode *s, int64_t k, const double *x, uint16_t failed_bits, double *on)
{
    const struct tfr_vehicle *v = s->v;
    for (int i = 0; i < v->n_thrusters; i++) on[i] = 0.0;
    if (s->kind == SAFE_NULL) return;
    if (failed_bits != s->mask) rebuild(s, failed_bits);
    double w[PD_MAX_WRENCH], f[TFR_MAX_THRUSTERS];
    pd_wrench(&s->pd, k, x, w);
    if (alloc_solve(&s->alloc, w, f) < 0) return; /* an unusable estimate: valves stay closed */
    s->last_iterations = s->alloc.last_iterations;
    ontime_from_forces(v, f, failed_bits, on);
}
