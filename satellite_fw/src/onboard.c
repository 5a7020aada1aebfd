/* On-board flight controllers behind one interface (onboard.h). */
#include "onboard.h"

#include <math.h>
#include <string.h>

#include "tfr_err.h"

static const char *const names[] = {"mpc", "pd-mix", "pd-pinv", "pd-active-set", "pd-active-set-weighted",
                                    "piecewise", "safe"};

const char *onboard_name(int kind) { return kind >= 0 && kind < ONBOARD_N_KINDS ? names[kind] : "?"; }

size_t onboard_sizeof(void) { return sizeof(struct onboard); }

const double *onboard_raw(const struct onboard *o)
{
    return o->kind == ONBOARD_PIECEWISE ? o->pw.alloc.last_raw : o->alloc.last_raw;
}

int onboard_leg(const struct onboard *o) { return o->kind == ONBOARD_PIECEWISE ? o->pw.leg : -1; }

int onboard_init(struct onboard *o, const struct tfr_vehicle *v, int kind, uint16_t mask, const double *x0,
                 const double *x_goal)
{
    if (kind <= ONBOARD_MPC || kind >= ONBOARD_SAFE) return -TFR_EINVAL;
    for (int i = 0; i < v->state_len; i++)
        if (!isfinite(x_goal[i]) || !isfinite(x0[i])) return -TFR_ERANGE;
    memset(o, 0, sizeof *o);
    o->v = v;
    o->kind = (enum onboard_kind)kind;
    o->mask = mask;
    if (kind == ONBOARD_PIECEWISE) return piecewise_init(&o->pw, v, mask, x0, x_goal);
    static const enum alloc_kind ak[] = {ALLOC_MIX, ALLOC_MIX, ALLOC_PINV, ALLOC_ACTIVE_SET, ALLOC_ACTIVE_SET};
    int rc = alloc_init(&o->alloc, v, ak[kind], mask, kind == ONBOARD_PD_ACTIVE_SET_WEIGHTED ? v->tuned_weights : NULL);
    if (rc != 0) return rc;
    pd_init(&o->pd, v, NULL, x_goal);
    return 0;
}

int onboard_step(struct onboard *o, int64_t k, double t, const double *x, double *f)
{
    if (o->kind == ONBOARD_PIECEWISE) return piecewise_step(&o->pw, k, t, x, f);
    double w[PD_MAX_WRENCH];
    pd_wrench(&o->pd, k, x, w);
    return alloc_solve(&o->alloc, w, f);
}
