/* Compiled kernel of the 6DOF plant's period integration (sim_plant/plant.py: Plant.step).
 *
 * period6 integrates one control period segment by segment, exactly as the numpy code path
 * (sim_plant.dynamics.f and rk4 with the plant's wrench input) does, operation for operation,
 * so that the trajectory is the same to the last bit:
 *     segment [a, b] of the sorted edges: u = [sum F ; sum tau] of the pieces open on it
 *         (p.start < b - 1e-12 and p.end > a + 1e-12, summed in piece order from 0.0),
 *     n = max(1, ceil((b - a) / max_step - 1e-9)) RK4 sub-steps of h = (b - a) / n,
 *     the quaternion renormalised at the end of the segment;
 *     f: rdot = v,  vdot = C(q)^T (D u) / m + f_ext / m,
 *        qdot = 0.5 [w3 q2 - w2 q3 + w1 q4, -w3 q1 + w1 q3 + w2 q4, w2 q1 - w1 q2 + w3 q4,
 *                    -w1 q1 - w2 q2 - w3 q3],
 *        wdot = (L u - w x (J w)) / J.
 * The matrix-vector products and the norm's dot product are the sums numpy's BLAS forms: a
 * chain acc = 0, acc = acc + a_j b_j in index order, with the multiply-add fused when the BLAS
 * fuses it (``fused``: bit 0 matrix-vector, bit 1 dot; probed once by sim_plant.plant). The
 * plant's D = [I 0] and L = [0 I] have one nonzero per row, so D u and L u are exact in any order. Built with -ffp-contract=off so that the
 * compiler fuses nothing else. One Python call per period on plain float64 buffers.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    double mass, J[3], fext[3], D[18], L[18];
    int fused;
} Params;

static double madd(double a, double b, double acc, int fused) { return fused ? fma(a, b, acc) : acc + a * b; }

/* f of sim_plant.dynamics for the 6DOF state x (13) and wrench-basis input u (6). */
static void rhs(const double *x, const double *u, const Params *p, double *dx)
{
    const double q1 = x[6], q2 = x[7], q3 = x[8], q4 = x[9], w1 = x[10], w2 = x[11], w3 = x[12];
    double Fb[3], Lu[3], C[9];
    int i, j;
    for (i = 0; i < 3; i++) {
        double a = 0.0, c = 0.0;
        for (j = 0; j < 6; j++) {
            a = madd(p->D[i * 6 + j], u[j], a, p->fused & 1);
            c = madd(p->L[i * 6 + j], u[j], c, p->fused & 1);
        }
        Fb[i] = a;
        Lu[i] = c;
    }
    /* dcm(q), row-major, the expressions of sim_plant.dynamics.dcm in their order */
    C[0] = q4 * q4 + q1 * q1 - q2 * q2 - q3 * q3;
    C[1] = 2 * (q1 * q2 + q4 * q3);
    C[2] = 2 * (q1 * q3 - q4 * q2);
    C[3] = 2 * (q1 * q2 - q4 * q3);
    C[4] = q4 * q4 - q1 * q1 + q2 * q2 - q3 * q3;
    C[5] = 2 * (q2 * q3 + q4 * q1);
    C[6] = 2 * (q1 * q3 + q4 * q2);
    C[7] = 2 * (q2 * q3 - q4 * q1);
    C[8] = q4 * q4 - q1 * q1 - q2 * q2 + q3 * q3;
    for (i = 0; i < 3; i++) {
        double t = 0.0;
        for (j = 0; j < 3; j++)
            t = madd(C[j * 3 + i], Fb[j], t, p->fused & 1);
        dx[i] = x[3 + i];
        dx[3 + i] = t / p->mass + p->fext[i] / p->mass;
    }
    dx[6] = 0.5 * (w3 * q2 - w2 * q3 + w1 * q4);
    dx[7] = 0.5 * (-w3 * q1 + w1 * q3 + w2 * q4);
    dx[8] = 0.5 * (w2 * q1 - w1 * q2 + w3 * q4);
    dx[9] = 0.5 * (-w1 * q1 - w2 * q2 - w3 * q3);
    const double b1 = p->J[0] * w1, b2 = p->J[1] * w2, b3 = p->J[2] * w3;
    const double cr[3] = {w2 * b3 - w3 * b2, w3 * b1 - w1 * b3, w1 * b2 - w2 * b1};
    for (i = 0; i < 3; i++)
        dx[10 + i] = (Lu[i] - cr[i]) / p->J[i];
}

/* rk4 of sim_plant.dynamics: n sub-steps of h with constant u, then the quaternion normalised. */
static void rk4(double *x, const double *u, const Params *p, double h, long n)
{
    double k1[13], k2[13], k3[13], k4[13], y[13];
    const double h2 = h / 2, h6 = h / 6;
    int i;
    for (long s = 0; s < n; s++) {
        rhs(x, u, p, k1);
        for (i = 0; i < 13; i++)
            y[i] = x[i] + h2 * k1[i];
        rhs(y, u, p, k2);
        for (i = 0; i < 13; i++)
            y[i] = x[i] + h2 * k2[i];
        rhs(y, u, p, k3);
        for (i = 0; i < 13; i++)
            y[i] = x[i] + h * k3[i];
        rhs(y, u, p, k4);
        for (i = 0; i < 13; i++)
            x[i] = x[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    double nn = 0.0;
    for (i = 6; i < 10; i++)
        nn = madd(x[i], x[i], nn, (p->fused >> 1) & 1);
    nn = sqrt(nn);
    for (i = 6; i < 10; i++)
        x[i] /= nn;
}

static int need(Py_buffer *b, Py_ssize_t n, const char *name)
{
    if (b->len != n * 8) {
        PyErr_Format(PyExc_ValueError, "_plantcore: %s has %zd bytes, expected %zd", name, b->len, n * 8);
        return 0;
    }
    return 1;
}

/* period6(x (13, in/out), edges (K+1), starts (P), ends (P), wrench (P x 6: force, torque),
 *         mass, J (3), f_ext (3), D (3 x 6), L (3 x 6), max_step, fused, X out (K x 13)):
 * integrates the K segments; X[k] is the state at the end of segment k, x the final state. */
static PyObject *period6(PyObject *self, PyObject *args)
{
    Py_buffer b[10];
    Params p;
    double max_step;
    (void)self;
    memset(b, 0, sizeof(b));
    if (!PyArg_ParseTuple(args, "w*y*y*y*y*dy*y*y*y*diw*", &b[0], &b[1], &b[2], &b[3], &b[4], &p.mass, &b[5],
                          &b[6], &b[7], &b[8], &max_step, &p.fused, &b[9]))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t K = b[1].len / 8 - 1, P = b[2].len / 8;
    if (K < 1) {
        PyErr_SetString(PyExc_ValueError, "_plantcore: edges needs at least 2 values");
        goto done;
    }
    if (!(need(&b[0], 13, "x") && need(&b[3], P, "ends") && need(&b[4], P * 6, "wrench") &&
          need(&b[5], 3, "J") && need(&b[6], 3, "f_ext") && need(&b[7], 18, "D") && need(&b[8], 18, "L") &&
          need(&b[9], K * 13, "X")))
        goto done;
    memcpy(p.J, b[5].buf, sizeof(p.J));
    memcpy(p.fext, b[6].buf, sizeof(p.fext));
    memcpy(p.D, b[7].buf, sizeof(p.D));
    memcpy(p.L, b[8].buf, sizeof(p.L));
    double *x = b[0].buf, *X = b[9].buf;
    const double *edges = b[1].buf, *st = b[2].buf, *en = b[3].buf, *wr = b[4].buf;
    for (Py_ssize_t k = 0; k < K; k++) {
        const double a = edges[k], e = edges[k + 1];
        double u[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
        for (Py_ssize_t i = 0; i < P; i++)
            if (st[i] < e - 1e-12 && en[i] > a + 1e-12)
                for (int j = 0; j < 6; j++)
                    u[j] = u[j] + wr[i * 6 + j];
        long n = (long)ceil((e - a) / max_step - 1e-9);
        if (n < 1)
            n = 1;
        rk4(x, u, &p, (e - a) / (double)n, n);
        memcpy(X + k * 13, x, 13 * sizeof(double));
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int i = 0; i < 10; i++)
        PyBuffer_Release(&b[i]);
    return ret;
}

static PyMethodDef methods[] = {
    {"period6", period6, METH_VARARGS, "Integrate one 6DOF plant period (see sim_plant/plant.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_plantcore",
                                    "Compiled 6DOF plant integration of sim_plant.plant.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__plantcore(void) { return PyModule_Create(&module); }
