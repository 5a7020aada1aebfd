"""Analytic Jacobians of ``f`` and the MPC's horizon rollout with forward
sensitivities and second-order terms (issue 5, groundstation/mpc/model.py).

The equations are those of ``sim_plant.dynamics`` (f, RK4), differentiated, not
restated: tests/test_mpc_model.py proves ``f_fused == f`` and ``rollout_sens ==
rk4(f)`` to 1e-12, and every derivative here against finite differences.
"""

from __future__ import annotations

import importlib.util

import numpy as np

from sim_plant.dynamics import RigidBodyParams, dcm, skew

if importlib.util.find_spec("groundstation.mpc._rollcore") is None:   # no fallback: the kernel exists once, in C
    raise ImportError("groundstation.mpc._rollcore is not built: run scripts/setup.sh "
                      "(pip install -e . compiles groundstation/mpc/_rollcore.c)")
from groundstation.mpc import _rollcore  # noqa: E402  (compiled by pip install -e . / scripts/setup.sh)


def f_jacobians(t: float, x: np.ndarray, u: np.ndarray, p: RigidBodyParams):
    """Continuous-time Jacobians of ``f``: (A = df/dx (nx, nx), Bu = df/du (nx, m)).

    6DOF, with F = D u (body force) and C^T F = (q4^2 - qv.qv) F + 2 (qv.F) qv + 2 q4 qv x F:
        d vdot / d qv = (1/m) [ -2 F qv^T + 2 qv F^T + 2 (qv.F) I - 2 q4 [F x] ]
        d vdot / d q4 = (1/m) [ 2 q4 F + 2 qv x F ]
        d qdot / d q  = 0.5 Omega(w),   d qdot / d w = 0.5 Xi(q)
        d wdot / d w  = -J^-1 ( [w x] J - [(J w) x] )
    3DOF: d acc / d theta = R'(theta) F / m.
    """
    _, A, B = f_fused(x, u, p)
    return A, B


def f_fused(x: np.ndarray, u: np.ndarray, p: RigidBodyParams):
    """(f(0, x, u, p), df/dx, df/du) in one pass (same arithmetic as ``f``)."""
    m = p.mass
    nu = p.D.shape[1]
    if x.shape[0] == 13:
        q1, q2, q3, q4 = x[6:10]
        w1, w2, w3 = x[10:13]
        qv = x[6:9]
        F = p.D @ u
        s = qv @ F
        C = dcm(x[6:10])
        Ct = C.T
        J = p.inertia
        Jw = J * x[10:13]
        xd = np.empty(13)
        xd[0:3] = x[3:6]
        xd[3:6] = (Ct @ F + p.f_ext) / m
        Om = np.array([[0.0, w3, -w2, w1], [-w3, 0.0, w1, w2], [w2, -w1, 0.0, w3], [-w1, -w2, -w3, 0.0]])
        xd[6:10] = 0.5 * (Om @ x[6:10])
        xd[10:13] = (p.L @ u - np.cross(x[10:13], Jw)) / J
        A = np.zeros((13, 13))
        A[0, 3] = A[1, 4] = A[2, 5] = 1.0
        qxF = np.cross(qv, F)
        dv = 2.0 * (np.outer(qv, F) - np.outer(F, qv) - q4 * skew(F))
        dv[0, 0] += 2.0 * s
        dv[1, 1] += 2.0 * s
        dv[2, 2] += 2.0 * s
        A[3:6, 6:9] = dv / m
        A[3:6, 9] = (2.0 * q4 * F + 2.0 * qxF) / m
        A[6:10, 6:10] = 0.5 * Om
        A[6:10, 10:13] = 0.5 * np.array([[q4, -q3, q2], [q3, q4, -q1], [-q2, q1, q4], [-q1, -q2, -q3]])
        A[10:13, 10:13] = -(skew(x[10:13]) * J - skew(Jw)) / J[:, None]
        B = np.zeros((13, nu))
        B[3:6] = Ct @ p.D / m
        B[10:13] = p.L / J[:, None]
        return xd, A, B
    th = x[4]
    c, s_ = np.cos(th), np.sin(th)
    F = p.D @ u
    xd = np.array([x[2], x[3], (c * F[0] - s_ * F[1] + p.f_ext[0]) / m,
                   (s_ * F[0] + c * F[1] + p.f_ext[1]) / m, x[5], (p.L @ u)[0] / p.inertia[0]])
    A = np.zeros((6, 6))
    A[0, 2] = A[1, 3] = A[4, 5] = 1.0
    A[2, 4] = (-s_ * F[0] - c * F[1]) / m
    A[3, 4] = (c * F[0] - s_ * F[1]) / m
    B = np.zeros((6, nu))
    B[2] = (c * p.D[0] - s_ * p.D[1]) / m
    B[3] = (s_ * p.D[0] + c * p.D[1]) / m
    B[5] = p.L[0] / p.inertia[0]
    return xd, A, B


# ----------------------------------------------------------------------------
# Horizon rollout with forward sensitivities, split by structure (same RK4).
#
# The attitude subsystem a = (q, w) (6DOF) or (theta, w) (3DOF) does not depend
# on r, v, and the translational part is linear given the attitude:
#     vdot = acc(att, u) = R(att) D u / m + f_ext / m,   rdot = v.
# For one RK4 sub-step of length h with stage accelerations a_1..a_4 (taken
# at the attitude stage points z_i of the attitude RK4), the full-system RK4
# reduces exactly to
#     v+ = v + h/6 (a_1 + 2 a_2 + 2 a_3 + a_4),   r+ = r + h v + h^2/6 (a_1 + a_2 + a_3).
# So only the attitude RK4 is sequential (compiled: _rollcore.att_sweep6); the
# translational states and all sensitivities are then evaluated in batches.
#
# Sensitivities: for sub-step n with stage Jacobians A_i = dg/da(z_i) and
# B_i = dg/du, the local map [Phi | Gam] = d a_{n+1} / d [a_n, u] is
#     M_1 = [I | 0],  K_i = A_i M_i + [0 | B_i],  M_{i+1} = M_1 + c_{i+1} h K_i,
#     [Phi | Gam] = M_1 + h/6 (K_1 + 2 K_2 + 2 K_3 + K_4)       (c = 1/2, 1/2, 1),
# computed for all sub-steps at once; then S_{n+1} = Phi_n S_n + Gam_n E_j(n)
# (20 small products), and the stage sensitivities are M_i [S_n ; E_j].
# ----------------------------------------------------------------------------
def _cross(a, b):
    """Cross product over the last axis (broadcasting), without np.cross overhead."""
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast(a, b).shape)   # filled in place: np.stack's copies cost more here
    out[..., 0] = a2 * b3 - a3 * b2
    out[..., 1] = a3 * b1 - a1 * b3
    out[..., 2] = a1 * b2 - a2 * b1
    return out


_TPLANS: dict = {}


def _trans_plan(sched: tuple, P: int) -> dict:
    """Constant linear maps from the RK4 stage accelerations a (4 P n_sub, d) to the
    step-end positions and velocities (full-system RK4 with the attitude-dependent
    acceleration; per sub-step v+ = v + h/6 (a1 + 2 a2 + 2 a3 + a4),
    r+ = r + h v + h^2/6 (a1 + a2 + a3)):
        v_j = v_0 + Cv_j . a,   r_j = r_0 + T_j v_0 + Cr_j . a,
        Cv[j, (n, i)] = [n < N_j] h_n c_i / 6,
        Cr[j, (n, i)] = [n < N_j] (h_n^2 c'_i / 6 + h_n c_i / 6 (T_{N_j} - T_{n+1})),
    c = (1, 2, 2, 1), c' = (1, 1, 1, 0), T_k the time at sub-step k, N_j = j n_sub."""
    key = (sched, P)
    pl = _TPLANS.get(key)
    if pl is not None:
        return pl
    n_sub = len(sched)
    ns = P * n_sub
    hs = np.tile([a for a, _ in sched], P)
    scs = np.tile([b for _, b in sched], P)
    Tk = np.concatenate([[0.0], np.cumsum(hs)])
    ci = np.array([1.0, 2.0, 2.0, 1.0])
    cp = np.array([1.0, 1.0, 1.0, 0.0])
    Cv = np.zeros((P, ns, 4))
    Cr = np.zeros((P, ns, 4))
    for j in range(P):
        Nj = (j + 1) * n_sub
        hn = hs[:Nj, None]
        Cv[j, :Nj] = hn * ci / 6.0
        Cr[j, :Nj] = hn * hn * cp / 6.0 + hn * ci / 6.0 * (Tk[Nj] - Tk[1:Nj + 1, None])
    Cv, Cr = Cv.reshape(P, 4 * ns), Cr.reshape(P, 4 * ns)
    pl = dict(Cv=Cv, Cr=Cr,
              TN=Tk[np.arange(1, P + 1) * n_sub], hs=hs, sc=scs, sc4=np.repeat(scs, 4),
              j4=np.repeat(np.arange(ns) // n_sub, 4), n_sub=n_sub)
    if len(_TPLANS) > 64:
        _TPLANS.clear()
    _TPLANS[key] = pl
    return pl


def rollout_sens(x0: np.ndarray, U: np.ndarray, p: RigidBodyParams, h: float, n_sub: int,
                 normalize: bool = True, sens: bool = True, schedule=None, aux: dict | None = None,
                 cache: dict | None = None):
    """States at the MPC step ends and their sensitivities to the controls.

    Equivalent to ``x_{j+1} = rk4(f, ., x_j, U[j], p, h, n_sub, normalize)``
    for j = 0..P-1 (tests prove equality to 1e-12); with a ``schedule``, to
    ``for (h_i, s_i) in schedule: x = rk4(f, ., x, s_i U[j], p, h_i, 1, False)``
    and the quaternion renormalised at the step end.

    Parameters
    ----------
    x0 : (nx,) initial state. U : (P, m) piecewise-constant pair controls [N].
    h : RK4 sub-step [s]; n_sub sub-steps per MPC step (used when ``schedule``
    is None, i.e. the schedule n_sub x (h, 1.0)).
    schedule : sequence of (h_i [s], s_i [-]) of one MPC step: RK4 sub-step i
    has length h_i and input s_i * U[j] (e.g. the thrust window, see
    groundstation.mpc.problem.substep_schedule); the step length is sum h_i.

    cache : 6DOF: a dict holding the last forward pass; a call with the same inputs
    reuses it (e.g. the sensitivities at a point just evaluated without them).
    aux : 3DOF with ``sens`` only: a dict filled with the stage data that
    ``weighted_hessian3`` needs (second derivatives of the step-end positions and
    velocities).

    Returns
    -------
    X : (P+1, nx) states x_0..x_P.
    S : (P+1, nx, P*m) d x_j / d vec(U) (row-major U), or None if not ``sens``.
    """
    sched = [(float(h), 1.0)] * int(n_sub) if schedule is None else [(float(a), float(b)) for a, b in schedule]
    if not sched or any(not a > 0.0 for a, _ in sched):
        raise ValueError("schedule needs at least one sub-step, every h_i > 0")
    n_sub = len(sched)
    U = np.asarray(U, dtype=float)
    P, m = U.shape
    if x0.shape[0] == 6:
        return _rollout3(x0, U, p, tuple(sched), sens, aux)
    pl = _trans_plan(tuple(sched), P)
    key = (x0.tobytes(), U.tobytes(), id(p), tuple(sched), normalize)
    if cache is not None and cache.get("key") == key and cache.get("p") is p:
        fw = cache["fw"]
    else:
        fw = _forward6(x0, U, p, sched, normalize, pl)
        if cache is not None:
            cache.update(key=key, p=p, fw=fw)
    X = fw["X"]
    if not sens:
        return X.copy(), None
    return X.copy(), _sens6(x0, U, p, sched, normalize, pl, fw, aux)


def _forward6(x0, U, p, sched, normalize, pl):
    """6DOF forward pass: scalar attitude RK4, batched translational part (``_trans_plan``)."""
    P = U.shape[0]
    n_sub = len(sched)
    ns = P * n_sub
    J = p.inertia
    # attitude RK4 (sequential; compiled): stage points Z (4 ns, 7), step ends, norms
    Z, ends, norms = np.empty((4 * ns, 7)), np.empty((P, 7)), np.empty(P)
    _rollcore.att_sweep6(np.ascontiguousarray(x0[6:10], dtype=float), np.ascontiguousarray(x0[10:13], dtype=float),
                         np.ascontiguousarray(U @ p.L.T), np.ascontiguousarray(J, dtype=float), pl["hs"][:n_sub],
                         pl["sc"][:n_sub], int(normalize), P, n_sub, Z, ends, norms)
    qv, q4 = Z[:, 0:3], Z[:, 3:4]                                        # (4 ns, 3), (4 ns, 1)
    Fs = (U @ p.D.T)[pl["j4"]] * pl["sc4"][:, None]                      # (4 ns, 3) body force
    sq = np.sum(qv * Fs, axis=-1, keepdims=True)
    qxF = _cross(qv, Fs)
    acc = ((q4 * q4 - np.sum(qv * qv, -1, keepdims=True)) * Fs + 2 * sq * qv
           + 2 * q4 * qxF + p.f_ext) / p.mass                           # (4 ns, 3)
    X = np.empty((P + 1, 13))
    X[0] = x0
    X[1:, 0:3] = x0[0:3] + pl["TN"][:, None] * x0[3:6] + pl["Cr"] @ acc
    X[1:, 3:6] = x0[3:6] + pl["Cv"] @ acc
    X[1:, 6:] = ends
    return dict(X=X, Z=Z.reshape(ns, 4, 7), ends=ends, norms=norms, Fs=Fs, sq=sq, qxF=qxF)


def _sens6(x0, U, p, sched, normalize, pl, fw, aux=None):
    """6DOF sensitivities d x_j / dU from the forward pass ``fw``; with ``aux`` also
    the stage data of ``weighted_hessian6``."""
    P, m = U.shape
    N = P * m
    n_sub = len(sched)
    ns = P * n_sub
    hs, sc = pl["hs"], pl["sc"]
    Z, ends, norms = fw["Z"], fw["ends"], fw["norms"]
    J = p.inertia
    # ---- attitude (compiled, _rollcore.sens6_att): stage Jacobians A_i (ns, 4, na, na), the
    # sub-step maps Phi_n = d a_{n+1} / d a_n (ns, na, na), the stage sensitivities
    # dz_i / dU (ns, 4, rows, N; rows: q, plus w for the Hessian), S at the step ends
    # (renormalised) and the step-end q sensitivities before renormalising (Spre)
    na = 7
    rows = na if aux is not None else 4
    A = np.empty((ns, 4, na, na))
    PGa = np.empty((ns, na, na))
    Zq = np.empty((ns, 4, rows, N))
    Sst = np.empty((P + 1, na, N))
    Spre = np.empty((P, 4, N))
    _rollcore.sens6_att(np.ascontiguousarray(Z), hs, sc, np.ascontiguousarray(J, dtype=float),
                        np.ascontiguousarray(p.L, dtype=float), np.ascontiguousarray(ends), norms, int(normalize),
                        P, n_sub, m, rows, A, PGa, Zq, Sst, Spre)
    if aux is not None:
        Za = Zq
        Zq = np.ascontiguousarray(Za[:, :, 0:4])

    # ---- translational stage sensitivities d acc_s / dU = Dq_s Zq_s / m + C^T D sigma_s / m
    # d(C^T F)/dqv = -2 F qv^T + 2 qv F^T + 2 s I - 2 q4 [F x];  d/dq4 = 2 q4 F + 2 qv x F
    Zs = fw["Z"].reshape(4 * ns, 7)
    qv, q4 = Zs[:, 0:3], Zs[:, 3:4]
    Fm, sq, qxF = fw["Fs"], fw["sq"], fw["qxF"]
    Dq = np.empty((4 * ns, 3, 4))
    Dq[:, :, 0:3] = 2 * (qv[:, :, None] * Fm[:, None, :] - Fm[:, :, None] * qv[:, None, :])
    F1, F2, F3 = Fm[:, 0], Fm[:, 1], Fm[:, 2]
    t4 = 2 * q4[:, 0]
    s2 = 2 * sq[:, 0]
    Dq[:, 0, 0] += s2
    Dq[:, 1, 1] += s2
    Dq[:, 2, 2] += s2
    Dq[:, 0, 1] += t4 * F3                                 # - 2 q4 [F x]
    Dq[:, 0, 2] -= t4 * F2
    Dq[:, 1, 0] -= t4 * F3
    Dq[:, 1, 2] += t4 * F1
    Dq[:, 2, 0] += t4 * F2
    Dq[:, 2, 1] -= t4 * F1
    Dq[:, :, 3] = 2 * q4 * Fm + 2 * qxF
    # d acc / du = C^T D / m,  C^T = (q4^2 - |qv|^2) I + 2 qv qv^T + 2 q4 [qv x]
    Ct = 2 * qv[:, :, None] * qv[:, None, :]
    dg = q4[:, 0] ** 2 - np.sum(qv * qv, -1)
    Ct[:, 0, 0] += dg
    Ct[:, 1, 1] += dg
    Ct[:, 2, 2] += dg
    a1, a2, a3 = t4 * qv[:, 0], t4 * qv[:, 1], t4 * qv[:, 2]
    Ct[:, 0, 1] -= a3
    Ct[:, 0, 2] += a2
    Ct[:, 1, 0] += a3
    Ct[:, 1, 2] -= a1
    Ct[:, 2, 0] -= a2
    Ct[:, 2, 1] += a1
    dacc = (Dq / p.mass) @ Zq.reshape(4 * ns, 4, N)                     # (4 ns, 3, N)
    if aux is not None:
        aux.update(A=A, PGa=PGa, Dq=Dq / p.mass, Za=Za.reshape(4 * ns, na, N), Spre=Spre,
                   ends=ends, norms=norms, Zs=Zs, Fs=Fm, plan=pl, P=P, m=m, n_sub=n_sub, D=p.D, mass=p.mass, J=J,
                   normalize=normalize)
    du = (Ct @ p.D) * (pl["sc4"] / p.mass)[:, None, None]             # (4 ns, 3, m)
    dacc.reshape(4 * ns, 3, P, m)[np.arange(4 * ns), :, pl["j4"], :] += du
    dacc = dacc.reshape(4 * ns, 3 * N)
    S = np.zeros((P + 1, 13, N))
    S[1:, 0:3] = (pl["Cr"] @ dacc).reshape(P, 3, N)
    S[1:, 3:6] = (pl["Cv"] @ dacc).reshape(P, 3, N)
    S[1:, 6:] = Sst[1:]
    return S


_PLANS3: dict = {}


def _plan3(p: RigidBodyParams, sched: tuple, P: int, m: int) -> dict:
    """Constants of the 3DOF rollout (they depend on the schedule and p only).

    theta and w are linear: thetadot = w, wdot = alpha_j = L u_j / J (times the
    input scale of the sub-step), and RK4 of this linear system is exact. So the
    stage angles (s = sub-step n, stage i = 1..4, RK4 stage points
    (th, w), (th + h/2 w, w + h/2 a), (th + h/2 (w + h/2 a), w + h/2 a),
    (th + h (w + h/2 a), w + h a)) and the step ends are affine in
    (theta_0, w_0, U): rows [c_th0, c_w0, t (N)]. r and v at the step ends are
    linear in the stage accelerations (``_trans_plan``).
    """
    key = (id(p), sched, P, m)
    pl = _PLANS3.get(key)
    if pl is not None and pl["p"] is p:
        return pl
    N = P * m
    Lj = p.L[0] / p.inertia[0]                        # (m,) alpha per unit u
    nb = 2 + P                                        # basis [theta_0, w_0, alpha_0..alpha_{P-1}]
    th = np.zeros(nb)
    th[0] = 1.0
    w = np.zeros(nb)
    w[1] = 1.0
    st_th, end_th, end_w = [], [], []
    for j in range(P):
        for h, sc in sched:
            hh = 0.5 * h
            a = np.zeros(nb)
            a[2 + j] = sc
            st_th += [th, th + hh * w, th + hh * (w + hh * a), th + h * (w + hh * a)]
            th = th + h * w + 0.5 * h * h * a
            w = w + h * a
        end_th.append(th)
        end_w.append(w)

    def toU(C):
        C = np.asarray(C)
        # contiguous float64 (the compiled kernel takes plain buffers)
        return (np.ascontiguousarray(C[:, 0]), np.ascontiguousarray(C[:, 1]),
                np.ascontiguousarray((C[:, 2:, None] * Lj[None, None, :]).reshape(C.shape[0], N)))

    pl = dict(_trans_plan(sched, P), p=p, st=toU(st_th), end_th=toU(end_th), end_w=toU(end_w), P=P, m=m)
    if len(_PLANS3) > 64:
        _PLANS3.clear()
    _PLANS3[key] = pl
    return pl


def _rollout3(x0, U, p, sched, sens, aux):
    """3DOF rollout_sens with the constants of ``_plan3``: the products with the plan
    matrices run in the compiled kernel ``_rollcore.rollout3`` (same formulas, one call)."""
    P, m = U.shape
    N = P * m
    pl = _plan3(p, sched, P, m)
    a0, b0, T = pl["st"]
    e0, e1, Te = pl["end_th"]
    w0, w1, Tw = pl["end_w"]
    ns4 = T.shape[0]
    X = np.empty((P + 1, 6))
    if sens:
        S, dth, du = np.empty((P + 1, 6, N)), np.empty((ns4, 2)), np.empty((ns4, 2, m))
    else:
        S = dth = du = _EMPTY
    _rollcore.rollout3(np.ascontiguousarray(x0, dtype=float), np.ascontiguousarray(U, dtype=float).ravel(), T, a0,
                       b0, pl["Cr"], pl["Cv"], pl["TN"], Te, Tw, e0, e1, w0, w1, pl["j4"], pl["sc4"],
                       np.ascontiguousarray(p.D, dtype=float), np.ascontiguousarray(p.f_ext, dtype=float),
                       float(p.mass), P, m, int(sens), X, S, dth, du)
    if not sens:
        return X, None
    if aux is not None:
        aux.update(plan=pl, T=T, dth=dth, du=du)
    return X, S


_EMPTY = np.empty(0)


def weighted_hessian3(aux: dict, Wr: np.ndarray, Wv: np.ndarray) -> np.ndarray:
    """3DOF: Hessian d^2/dU^2 of sum_j (Wr_j . r_j + Wv_j . v_j) (N, N), j = 1..P the
    step ends, Wr, Wv (P, 2) fixed weights; ``aux`` from ``rollout_sens(..., aux=)``.

    The stage angles theta_s = theta_0 + t_s^T U are linear in U and r, v at the step
    ends are linear in the stage accelerations a_s = R(theta_s) F_s / m (+ f_ext / m),
    F_s = D u_j(s) sigma_s (see ``_plan3``: r_j = .. + Cr_j . a, v_j = .. + Cv_j . a).
    With mu_s = sum_j (Wr_j Cr[j, s] + Wv_j Cv[j, s]) (2,):
        d^2 (mu_s . a_s) = (mu_s . R'' F_s / m) t_s t_s^T + t_s b_s^T + b_s t_s^T,
    R'' = -R, b_s = (mu_s^T R'(theta_s) D sigma_s / m) in the block of u_j(s).
    """
    pl, T, dth, du = aux["plan"], aux["T"], aux["dth"], aux["du"]
    P, m = pl["P"], pl["m"]
    # dth = R' F / m, R' = [[-s, -c], [c, -s]], R'' = -R  ->  R'' F / m = [-dth_2, dth_1], so
    # alpha_s = mu_s . R'' F_s / m = mu_s1 dth_s0 - mu_s0 dth_s1; R' D = [-(R D)_2 ; (R D)_1]
    # with du = R D sigma / m, so b_s = mu_s1 du_s0 - mu_s0 du_s1 (compiled: _rollcore.hessian3)
    H = np.empty((P * m, P * m))
    _rollcore.hessian3(pl["Cr"], pl["Cv"], np.ascontiguousarray(Wr, dtype=float), np.ascontiguousarray(Wv, dtype=float),
                       T, dth, du, pl["j4"], P, m, H)
    return H


def weighted_hessian6(aux: dict, lam: np.ndarray) -> np.ndarray:
    """6DOF: Hessian d^2/dU^2 of phi = sum_j lam_j . x_j (N, N), j = 1..P the step
    ends, lam (P, 13) fixed weights; ``aux`` from ``rollout_sens(..., aux=)``.

    phi is a composition of linear maps and nonlinear elementary nodes (per RK4 stage
    s: vdot(q_s, u) = C(q_s)^T D u sigma / m, qdot = 0.5 Omega(w_s) q_s,
    wdot = J^-1 (L u - w_s x J w_s); per step end the renormalisation q / |q|), so
        d^2 phi = sum_nodes (d in / dU)^T (out_bar . d^2 node) (d in / dU),
    out_bar = d phi / d(node output) from one adjoint sweep backwards through the RK4
    stages (k_bar_i = h/6 b_i a_bar + c_{i+1} h z_bar_{i+1}, z_bar_i = A_i^T k_bar_i +
    (d acc_i / d q)^T mu_i, a_bar <- a_bar + sum_i z_bar_i), mu_s = d phi / d acc_s =
    Cr^T lam_r + Cv^T lam_v (r, v are linear in the stage accelerations). The inputs'
    Jacobians are the stage sensitivities of the forward pass.
    """
    pl, A, Dq, Za, Spre = aux["plan"], aux["A"], aux["Dq"], aux["Za"], aux["Spre"]
    ends, norms, Zs, Fs = aux["ends"], aux["norms"], aux["Zs"], aux["Fs"]
    P, m, n_sub, mass, J = aux["P"], aux["m"], aux["n_sub"], aux["mass"], aux["J"]
    N = P * m
    ns = P * n_sub
    hs = pl["hs"]
    mu = pl["Cr"].T @ lam[:, 0:3] + pl["Cv"].T @ lam[:, 3:6]          # (4 ns, 3) d phi / d acc_s
    dq_mu = np.einsum("sij,si->sj", Dq, mu)                             # (4 ns, 4) (d acc/d q)^T mu
    d7 = np.zeros((ns, 4, 7))
    d7[..., 0:4] = dq_mu.reshape(ns, 4, 4)
    At = np.swapaxes(A, -1, -2)                                         # (ns, 4, 7, 7)
    h1 = hs[:, None]
    bw = (1.0, 2.0, 2.0, 1.0)
    cn = (0.5, 0.5, 1.0)                  # z_{i+1} = a + c_i h k_i

    def stages(abar_next):
        """k_bar (ns, 4, 7) and sum_i z_bar_i (ns, 7) of every sub-step, for given
        adjoints a_bar_{n+1} (ns, 7), batched over sub-steps."""
        kb = np.empty((ns, 4, 7))
        zsum = np.zeros((ns, 7))
        zb = None
        for i in (3, 2, 1, 0):
            k_i = (h1 / 6.0 * bw[i]) * abar_next
            if zb is not None:
                k_i = k_i + (cn[i] * h1) * zb
            kb[:, i] = k_i
            zb = (At[:, i] @ k_i[..., None])[..., 0] + d7[:, i]
            zsum += zb
        return kb, zsum

    # a_bar_n = PGa_n^T a_bar_{n+1} + b_n (b: the mu-driven part, a_bar = 0 in ``stages``);
    # then the step ends add lam and the renormalisation's adjoint
    _, bn = stages(np.zeros((ns, 7)))
    PGt = np.swapaxes(aux["PGa"], -1, -2)
    abar_next = np.empty((ns, 7))
    abar = np.zeros(7)
    alpha_post = np.zeros((P, 4))
    for n in range(ns - 1, -1, -1):
        if (n + 1) % n_sub == 0:
            j = n // n_sub
            abar = abar + lam[j, 6:13]
            if aux["normalize"]:
                qh = ends[j, 0:4]
                alpha_post[j] = abar[0:4]
                abar[0:4] = (abar[0:4] - qh * (qh @ abar[0:4])) / norms[j]
        abar_next[n] = abar
        abar = PGt[n] @ abar + bn[n]
    kbar, _ = stages(abar_next)
    kb = kbar.reshape(4 * ns, 7)
    # --- node second derivatives in z = (q, w), per stage
    qv, q4 = Zs[:, 0:3], Zs[:, 3]
    F = Fs                                                              # (4 ns, 3) body force
    muF = np.sum(mu * F, -1)
    Fxmu = _cross(F, mu)
    Hzz = np.zeros((4 * ns, 7, 7))
    Hzz[:, 0:3, 0:3] = (2 * (F[:, :, None] * mu[:, None, :] + mu[:, :, None] * F[:, None, :])
                        - 2 * muF[:, None, None] * np.eye(3)) / mass
    Hzz[:, 0:3, 3] = Hzz[:, 3, 0:3] = 2 * Fxmu / mass
    Hzz[:, 3, 3] = 2 * muF / mass
    # qdot node, adjoint kappa: d^2 / dq dw_c = 0.5 Omega_c^T kappa
    # Hqw (4 ns, 4, 3), column c = 0.5 Omega_c^T kappa: [-k3, -k2, k1, k0], [k2, -k3, -k0, k1],
    # [-k1, k0, -k3, k2] (0.5 (-k) = -(0.5 k) exactly), written into Hzz in place
    k0, k1, k2, k3 = (0.5 * kb[:, i] for i in range(4))
    for c, col in enumerate(((-k3, -k2, k1, k0), (k2, -k3, -k0, k1), (-k1, k0, -k3, k2))):
        for i, v in enumerate(col):
            Hzz[:, i, 4 + c] = Hzz[:, 4 + c, i] = v
    # wdot node, adjoint rho: wdot = J^-1 L u - (c_x w2 w3, c_y w3 w1, c_z w1 w2)
    cx, cy, cz = (J[2] - J[1]) / J[0], (J[0] - J[2]) / J[1], (J[1] - J[0]) / J[2]
    r1, r2, r3 = kb[:, 4], kb[:, 5], kb[:, 6]
    Hzz[:, 4, 5] = Hzz[:, 5, 4] = -cz * r3
    Hzz[:, 4, 6] = Hzz[:, 6, 4] = -cy * r2
    Hzz[:, 5, 6] = Hzz[:, 6, 5] = -cx * r1
    Zf = Za.reshape(4 * ns * 7, N)
    H = Zf.T @ (Hzz @ Za).reshape(4 * ns * 7, N)
    # --- q-u cross term of the vdot node: d^2 (mu . C^T F) / dq dF, times D sigma
    HqF = np.empty((4 * ns, 4, 3))
    qmu = np.sum(qv * mu, -1)
    HqF[:, 0:3, :] = 2 * (mu[:, :, None] * qv[:, None, :] - qv[:, :, None] * mu[:, None, :]
                          + qmu[:, None, None] * np.eye(3))
    t4 = 2 * q4
    HqF[:, 0, 1] += t4 * mu[:, 2]                                       # - 2 q4 [mu x]
    HqF[:, 0, 2] -= t4 * mu[:, 1]
    HqF[:, 1, 0] -= t4 * mu[:, 2]
    HqF[:, 1, 2] += t4 * mu[:, 0]
    HqF[:, 2, 0] += t4 * mu[:, 1]
    HqF[:, 2, 1] -= t4 * mu[:, 0]
    HqF[:, 3, :] = 2 * q4[:, None] * mu + 2 * _cross(mu, qv)
    Hqu = (HqF / mass) @ aux["D"] * pl["sc4"][:, None, None]            # (4 ns, 4, m)
    # block j: sum over the stages s of step j of Zq_s^T Hqu_s  (one batched product)
    Zqb = np.swapaxes(Za[:, 0:4].reshape(P, 4 * n_sub * 4, N), 1, 2)     # (P, N, 16 n_sub)
    Hc = Zqb @ Hqu.reshape(P, 4 * n_sub * 4, m)                          # (P, N, m)
    Hc = np.swapaxes(Hc, 0, 1).reshape(N, N)
    H += Hc + Hc.T
    # --- renormalisation nodes: d^2 (alpha . q / |q|) / dq^2 at q = |q| qh
    if aux["normalize"]:
        qh, al = ends[:, 0:4], alpha_post
        aq = np.sum(al * qh, -1)[:, None, None]
        Hn = (-(al[:, :, None] * qh[:, None, :] + qh[:, :, None] * al[:, None, :]) - aq * np.eye(4)
              + 3 * aq * qh[:, :, None] * qh[:, None, :]) / (norms ** 2)[:, None, None]
        H += Spre.reshape(P * 4, N).T @ (Hn @ Spre).reshape(P * 4, N)
    return H
