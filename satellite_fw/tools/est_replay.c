/* est_replay: run the firmware estimator (src/estimator.c) on recorded inputs, print each state.
 *
 * stdin: first line the vehicle name ("6dof" | "3dof"); then one line per period:
 *   has_on on[n_thrusters] failed_bits n_gyro gyro[n_gyro*3] no_fix pos[3] att[4] rate[3]
 * stdout: per period the state x[state_len], then the disturbance estimate d[n_axes], %.17g. Used by tests/test_estimator_filters.py to hold
 * the C port to the Python reference (satellite_fw/gnc/estimator.py). Exit 2 on bad input. */
#include <stdio.h>
#include <string.h>

#include "estimator.h"

static int rd(double *d) { return scanf("%lf", d) == 1; }

int main(void)
{
    char name[16];
    if (scanf("%15s", name) != 1) return 2;
    const struct tfr_vehicle *v = vehicle_find(name);
    if (v == NULL) {
        fprintf(stderr, "est_replay: unknown vehicle %s\n", name);
        return 2;
    }
    struct estimator e;
    estimator_init(&e, v);
    for (;;) {
        double has_on, on[TFR_MAX_THRUSTERS], failed, ng, nf, x[TFR_STATE_MAX];
        struct est_sample s;
        memset(&s, 0, sizeof s);
        if (!rd(&has_on)) break;
        for (int i = 0; i < v->n_thrusters; i++)
            if (!rd(&on[i])) return 2;
        if (!rd(&failed) || !rd(&ng) || ng < 0 || ng > TFR_MAX_GYRO) return 2;
        s.n_gyro = (int)ng;
        for (int j = 0; j < s.n_gyro; j++)
            for (int c = 0; c < 3; c++)
                if (!rd(&s.gyro[j][c])) return 2;
        if (!rd(&nf)) return 2;
        s.no_fix = nf != 0.0;
        for (int i = 0; i < 3; i++)
            if (!rd(&s.pos[i])) return 2;
        for (int i = 0; i < 4; i++)
            if (!rd(&s.att[i])) return 2;
        for (int i = 0; i < 3; i++)
            if (!rd(&s.rate[i])) return 2;
        estimator_step(&e, has_on != 0.0 ? on : NULL, (uint16_t)failed, &s, x);
        double d[3];
        estimator_disturbance(&e, d);
        for (int i = 0; i < v->state_len; i++) printf("%.17g ", x[i]);
        for (int i = 0; i < v->n_axes; i++) printf("%.17g%c", d[i], i + 1 < v->n_axes ? ' ' : '\n');
    }
    return 0;
}
