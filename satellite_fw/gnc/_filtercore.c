/* Compiled MEKF propagation (satellite_fw/gnc/attitude_filter.py: MEKF.propagate), run over all
 * the gyro samples of a period in one call, operation for operation as the numpy code so that
 * the estimate is the same to the last bit:
 *     w^ = 0.5 (w_prev + w_m) - b^,   phi = w^ dt,   a = sqrt(phi . phi)
 *     dq = [sin(a/2)/a phi, cos(a/2)]  (a = 0: the identity),   q^ <- dq (x) q^ / |dq (x) q^|
 *     Phi = [[C(dq), -dt I], [0, I]],   P <- (Phi P) Phi^T + Qd,   w_prev <- w_m
 * with dq (x) q = [dq4 qv + q4 dqv - dqv x qv ; dq4 q4 - dqv . qv] (sim_plant.dynamics.qmul).
 * Dot and matrix products are the chains numpy's BLAS forms (acc = 0, acc + a_k b_k in k order),
 * fused multiply-adds when the BLAS fuses them (``fused``: the bits of
 * sim_plant.dynamics.blas_fused). Built with -ffp-contract=off. Not the firmware's estimator.c
 * (that one is the satellite's own port); this is the simulation's speed path of the Python model.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

static double madd(double a, double b, double acc, int fused) { return fused ? fma(a, b, acc) : acc + a * b; }

static int need(Py_buffer *b, Py_ssize_t n, const char *name)
{
    if (b->len != n * 8) {
        PyErr_Format(PyExc_ValueError, "_filtercore: %s has %zd bytes, expected %zd", name, b->len, n * 8);
        return 0;
    }
    return 1;
}

/* mekf_propagate(q (4, in/out), P (6 x 6, in/out), w_prev (3, in/out), W (N x 3), b (3), dt,
 *                Qd (6 x 6), fused) */
static PyObject *mekf_propagate(PyObject *self, PyObject *args)
{
    Py_buffer bq, bP, bw, bW, bb, bQ;
    double dt;
    int fused;
    (void)self;
    memset(&bq, 0, sizeof(bq));
    memset(&bP, 0, sizeof(bP));
    memset(&bw, 0, sizeof(bw));
    memset(&bW, 0, sizeof(bW));
    memset(&bb, 0, sizeof(bb));
    memset(&bQ, 0, sizeof(bQ));
    if (!PyArg_ParseTuple(args, "w*w*w*y*y*dy*i", &bq, &bP, &bw, &bW, &bb, &dt, &bQ, &fused))
        return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t N = bW.len / 24;
    if (!(need(&bq, 4, "q") && need(&bP, 36, "P") && need(&bw, 3, "w_prev") && need(&bW, N * 3, "W") &&
          need(&bb, 3, "b") && need(&bQ, 36, "Qd")))
        goto done;
    const int f_dot = (fused >> 1) & 1, f_nn = (fused >> 2) & 1, f_nt = (fused >> 3) & 1;
    double *q = bq.buf, *P = bP.buf, *wp = bw.buf;
    const double *W = bW.buf, *b = bb.buf, *Qd = bQ.buf;
    double Phi[36], T[36];
    int i, j, k;
    for (Py_ssize_t s = 0; s < N; s++) {
        const double *wm = W + 3 * s;
        double phi[3], dq[4], r[4];
        for (i = 0; i < 3; i++)
            phi[i] = (0.5 * (wp[i] + wm[i]) - b[i]) * dt;
        double a = 0.0;
        for (i = 0; i < 3; i++)
            a = madd(phi[i], phi[i], a, f_dot);
        a = sqrt(a);
        if (a == 0.0) {
            dq[0] = dq[1] = dq[2] = 0.0;
            dq[3] = 1.0;
        } else {
            const double sc = sin(a / 2) / a;
            for (i = 0; i < 3; i++)
                dq[i] = sc * phi[i];
            dq[3] = cos(a / 2);
        }
        /* qmul(dq, q) */
        const double cx[3] = {dq[1] * q[2] - dq[2] * q[1], dq[2] * q[0] - dq[0] * q[2], dq[0] * q[1] - dq[1] * q[0]};
        for (i = 0; i < 3; i++)
            r[i] = dq[3] * q[i] + q[3] * dq[i] - cx[i];
        double d = 0.0;
        for (i = 0; i < 3; i++)
            d = madd(dq[i], q[i], d, f_dot);
        r[3] = dq[3] * q[3] - d;
        double nn = 0.0;
        for (i = 0; i < 4; i++)
            nn = madd(r[i], r[i], nn, f_dot);
        nn = sqrt(nn);
        for (i = 0; i < 4; i++)
            q[i] = r[i] / nn;
        /* Phi: eye(6), dcm(dq) in the top-left block, -dt * eye(3) top-right (its zeros are -0.0) */
        const double q1 = dq[0], q2 = dq[1], q3 = dq[2], q4 = dq[3];
        for (i = 0; i < 36; i++)
            Phi[i] = (i % 7 == 0) ? 1.0 : 0.0;
        Phi[0] = q4 * q4 + q1 * q1 - q2 * q2 - q3 * q3;
        Phi[1] = 2 * (q1 * q2 + q4 * q3);
        Phi[2] = 2 * (q1 * q3 - q4 * q2);
        Phi[6] = 2 * (q1 * q2 - q4 * q3);
        Phi[7] = q4 * q4 - q1 * q1 + q2 * q2 - q3 * q3;
        Phi[8] = 2 * (q2 * q3 + q4 * q1);
        Phi[12] = 2 * (q1 * q3 + q4 * q2);
        Phi[13] = 2 * (q2 * q3 - q4 * q1);
        Phi[14] = q4 * q4 - q1 * q1 - q2 * q2 + q3 * q3;
        for (i = 0; i < 3; i++)
            for (j = 0; j < 3; j++)
                Phi[i * 6 + 3 + j] = -dt * (i == j ? 1.0 : 0.0);
        /* T = Phi P,  P = T Phi^T + Qd */
        for (i = 0; i < 6; i++)
            for (j = 0; j < 6; j++) {
                double acc = 0.0;
                for (k = 0; k < 6; k++)
                    acc = madd(Phi[i * 6 + k], P[k * 6 + j], acc, f_nn);
                T[i * 6 + j] = acc;
            }
        for (i = 0; i < 6; i++)
            for (j = 0; j < 6; j++) {
                double acc = 0.0;
                for (k = 0; k < 6; k++)
                    acc = madd(T[i * 6 + k], Phi[j * 6 + k], acc, f_nt);
                P[i * 6 + j] = acc + Qd[i * 6 + j];
            }
        for (i = 0; i < 3; i++)
            wp[i] = wm[i];
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&bq);
    PyBuffer_Release(&bP);
    PyBuffer_Release(&bw);
    PyBuffer_Release(&bW);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&bQ);
    return ret;
}

static PyMethodDef methods[] = {
    {"mekf_propagate", mekf_propagate, METH_VARARGS,
     "MEKF propagation over a period's gyro samples (see satellite_fw/gnc/attitude_filter.py)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_filtercore",
                                    "Compiled MEKF propagation of satellite_fw.gnc.attitude_filter.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__filtercore(void) { return PyModule_Create(&module); }
