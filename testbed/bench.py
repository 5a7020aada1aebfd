"""`tfr-hil bench mpc`: the thesis NLPs of mpc-benchmark.md, solved side by side.

Instances (docs/mpc-benchmark.md sect. 1-2): A_i, A_ii, A_iii
(6DOF, Table 6.2), B_i, B_ii (3DOF, Table 6.5, thesis sin attitude error),
B_ii_guess (B_ii from U0 = umax [0.5, 0.5, 0]); all others start from U = 0.
Solvers on the identical NLP: the project's SQP (groundstation.mpc),
scipy SLSQP with finite-difference derivatives (on z = U/umax), and CasADi's
IPOPT (exact Hessian; L-BFGS) and sqpmethod (qrqp, exact Hessian) (optional:
skipped with a message if casadi is not importable). ``comparison`` gives per
instance the ratio to the fastest reference solver that converged (feasible, at
the best-known optimum). CasADi traces the project's own ``sim_plant.dynamics.f``
(object arrays of SX scalars), so there is still one copy of the equations of
motion. Also thesis Table 5.1: Rosenbrock s.t. x1^2 + x2^2 <= 1.5 from [-1.5, 0].
The solvers of one instance are timed in interleaved rounds (``_interleaved``), so
that load from other processes on the VM affects their ratio as little as possible.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from groundstation.mpc.blas import single_thread_blas
from groundstation.mpc.model import AttitudeError
from groundstation.mpc.problem import MPCProblem
from groundstation.mpc.sqp import Evaluation, HessianKind, SQPOptions, sqp
from sim_plant.dynamics import f as eom
from sim_plant.vehicle import load_vehicle

# Best-known optima, mpc-benchmark.md "Best known optima".
BEST = {"A_i": 30.6496, "A_ii": 45.0893, "A_iii": 10.4634, "B_i": 69.3769, "B_ii": 411.452,
        "B_ii_guess": 411.452}
# Reference values at fixed inputs, mpc-benchmark.md "Reference values" (J and x_p).
REFERENCE = {
    ("A_iii", "zero"): (9.151581972038771, [0.4000000000000001] * 3 + [0.02] * 3 +
                        [0.0, 0.0, 0.1494381324730842, 0.9887710779361202, 0.0, 0.0, 0.01]),
    ("A_iii", "sin"): (869.2772720293268, [1.7081102671629433, 0.5124414456484898, -1.0535435003274434,
                                           0.13915699288350356, 0.030256033949256037, -0.13028338669454337,
                                           -0.030786195127075474, 0.09219207302330155, 0.10543603398722975,
                                           -0.9896646273350925, -0.5904798391808553, -0.15908954834417982,
                                           1.5553911024942293]),
    ("B_i", "zero"): (180.0, [0.0] * 6),
    ("B_i", "sin"): (200.50617623213375, [0.06313892619817045, 0.05987838580518934, 0.0075013109176764285,
                                          -0.00026182597082915083, 0.7306473394640526, 0.05398843270345055]),
}


@dataclass
class Instance:
    name: str
    problem: MPCProblem
    x0: np.ndarray
    x_ref: np.ndarray
    U0: np.ndarray


def instances() -> list[Instance]:
    v6, v3 = load_vehicle("6dof"), load_vehicle("3dof")
    r0 = np.array([-.3, -.3, -.3, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0])
    ref6 = np.array([.3, .3, .3, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0])
    mid = np.array([0, 0, 0, .02, .02, .02, 0, 0, np.sin(.05), np.cos(.05), 0, 0, .01])
    z3, ref3 = np.zeros(6), np.array([.3, .3, 0, 0, 0, 0])
    a_nom, a_f = MPCProblem.thesis(v6), MPCProblem.thesis(v6, v6.mask([9]))
    kw = dict(attitude_error=AttitudeError.SINE)
    b_nom, b_f = MPCProblem.thesis(v3, **kw), MPCProblem.thesis(v3, v3.mask([5]), **kw)
    guess = np.tile(0.04 * np.array([0.5, 0.5, 0.0]), (10, 1))
    return [Instance("A_i", a_nom, r0, ref6, np.zeros((5, 6))),
            Instance("A_ii", a_f, r0, ref6, np.zeros((5, 6))),
            Instance("A_iii", a_f, mid, ref6, np.zeros((5, 6))),
            Instance("B_i", b_nom, z3, ref3, np.zeros((10, 3))),
            Instance("B_ii", b_f, z3, ref3, np.zeros((10, 3))),
            Instance("B_ii_guess", b_f, z3, ref3, guess)]


def check_reference() -> dict:
    """Max |error| of J and x_p against the benchmark's reference values."""
    out = {}
    for inst in instances():
        for kind in ("zero", "sin"):
            if (inst.name, kind) not in REFERENCE:
                continue
            J_ref, xp_ref = REFERENCE[(inst.name, kind)]
            pr = inst.problem
            U = np.zeros(inst.U0.size) if kind == "zero" else pr.umax * np.sin(np.arange(inst.U0.size) + 1.0)
            mdl = pr.model(inst.x0, inst.x_ref)
            r, _, _, _, X = mdl.evaluate(U / pr.umax, False)
            out[f"{inst.name}/U={kind}"] = {"J_error": abs(float(r @ r) - J_ref),
                                            "x_p_error": float(np.max(np.abs(X[-1] - np.asarray(xp_ref))))}
    return out


# ------------------------------------------------------------------ solvers
def _nlp(inst: Instance):
    """Scaled NLP callbacks shared by SLSQP: (J(z), e_p(z), bounds)."""
    pr = inst.problem
    mdl = pr.model(inst.x0, inst.x_ref)
    cache = {}

    def ev(z):
        key = z.tobytes()
        if key not in cache:
            cache.clear()
            r, _, c, _, _ = mdl.evaluate(z, False)
            cache[key] = (float(r @ r), c)
        return cache[key]

    P = pr.horizon
    return ev, list(zip(np.tile(pr.lo, P) / pr.umax, np.tile(pr.hi, P) / pr.umax, strict=True))


def solve_sqp(inst: Instance) -> dict:
    r = inst.problem.solve(inst.x0, inst.x_ref, warm_start=inst.U0)
    return {"cost": r.cost, "max_violation": r.violation, "iterations": r.iterations, "status": r.status.value}


def solve_slsqp(inst: Instance) -> dict:
    from scipy.optimize import minimize

    ev, bounds = _nlp(inst)
    res = minimize(lambda z: ev(z)[0], inst.U0.ravel() / inst.problem.umax, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "eq", "fun": lambda z: ev(z)[1]}],
                   options={"maxiter": 200, "ftol": 1e-10})
    J, c = ev(res.x)
    return {"cost": J, "max_violation": float(np.max(np.abs(c))), "iterations": int(res.nit),
            "status": "converged" if res.success else f"failed: {res.message}"}


def _casadi_nlp(inst: Instance):
    import casadi as ca

    try:
        ca.GlobalOptions.setNumpyMode(-1)       # keep legacy object-array behaviour, silently
    except AttributeError:
        pass

    def obj(v):
        return np.array([v[i] for i in range(len(v))], dtype=object)

    pr = inst.problem
    P, m, nx = pr.horizon, pr.n_controls, pr.vehicle.nx
    z = ca.SX.sym("z", P * m)
    x = np.array([ca.SX(v) for v in inst.x0], dtype=object)
    h, n = pr.step_length / pr.substeps, pr.substeps
    mdl = pr.model(inst.x0, inst.x_ref)
    J = 0
    xr = inst.x_ref
    for j in range(P):
        u = np.array([pr.umax * z[j * m + i] for i in range(m)], dtype=object)
        for _ in range(n):                      # RK4 of the project's f, traced symbolically
            k1 = obj(eom(0, x, u, pr.params))
            k2 = obj(eom(0, obj(x + h / 2 * k1), u, pr.params))
            k3 = obj(eom(0, obj(x + h / 2 * k2), u, pr.params))
            k4 = obj(eom(0, obj(x + h * k3), u, pr.params))
            x = obj(x + h / 6 * (obj(k1) + 2 * obj(k2) + 2 * obj(k3) + obj(k4)))
        if nx == 13:
            nq = ca.sqrt(x[6] ** 2 + x[7] ** 2 + x[8] ** 2 + x[9] ** 2)
            x = obj([x[i] / nq if 6 <= i < 10 else x[i] for i in range(13)])
            q, qr = x[6:10], xr[6:10]
            qe = [q[3] * qr[i] - qr[3] * q[i] + (qr[(i + 1) % 3] * q[(i + 2) % 3] - qr[(i + 2) % 3] * q[(i + 1) % 3])
                  for i in range(3)]
            e = [x[i] - xr[i] for i in range(6)] + qe + [x[10 + i] - xr[10 + i] for i in range(3)]
        else:
            e = [x[i] - xr[i] for i in range(6)]
            e[4] = ca.sin(xr[4] - x[4])
        J = J + sum(mdl.sqrtQ[i] ** 2 * e[i] ** 2 for i in range(len(e)))
        J = J + sum(pr.R[i] * u[i] ** 2 for i in range(m))
    g = ca.vertcat(*[e[i] for i in mdl.rows])
    return ca, {"x": z, "f": J, "g": g}


# CasADi reference solvers on the identical NLP (mpc-benchmark.md's columns): IPOPT with
# the exact Hessian and with L-BFGS, and CasADi's own SQP (sqpmethod) with its active-set
# QP qrqp and the exact Hessian (no convexification).
_QUIET_IPOPT = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-10,
                "ipopt.max_iter": 500, "show_eval_warnings": False}
CASADI_SOLVERS = {
    "ipopt": ("ipopt", _QUIET_IPOPT),
    "ipopt_lbfgs": ("ipopt", {**_QUIET_IPOPT, "ipopt.hessian_approximation": "limited-memory"}),
    "sqpmethod_qrqp": ("sqpmethod", {"qpsol": "qrqp", "max_iter": 100, "print_time": False, "print_header": False,
                                     "show_eval_warnings": False,
                                     "print_iteration": False, "print_status": False, "error_on_fail": False,
                                     "qpsol_options": {"print_iter": False, "print_header": False,
                                                       "print_info": False, "error_on_fail": False}}),
}


def solve_casadi(inst: Instance, kind: str, solver_cache: dict) -> dict:
    """One solve of ``inst`` with the CasADi solver ``kind`` (CASADI_SOLVERS); the solver
    is built once per (instance, kind) and cached (graph and derivatives outside the timing)."""
    key = (inst.name, kind)
    if key not in solver_cache:
        ca, nlp = _casadi_nlp(inst)
        plugin, opts = CASADI_SOLVERS[kind]
        solver_cache[key] = (ca.nlpsol("s", plugin, nlp, opts), nlp["g"].shape[0])
    S, ng = solver_cache[key]
    pr = inst.problem
    P = pr.horizon
    sol = S(x0=inst.U0.ravel() / pr.umax, lbx=np.tile(pr.lo, P) / pr.umax, ubx=np.tile(pr.hi, P) / pr.umax,
            lbg=np.zeros(ng), ubg=np.zeros(ng))
    st = S.stats()
    return {"cost": float(sol["f"]), "max_violation": float(np.max(np.abs(np.array(sol["g"])))),
            "iterations": int(st.get("iter_count", -1)), "status": st.get("return_status", "?")}


def rosenbrock(hessian: HessianKind) -> dict:
    """Thesis Table 5.1 / eq. 5.4 with the project's SQP."""
    def ev(x, der):
        r = np.array([1 - x[0], 10 * (x[1] - x[0] ** 2)])
        c = np.array([x[0] ** 2 + x[1] ** 2 - 1.5])
        if not der:
            return Evaluation(float(r @ r), c_in=c)
        Jr = np.array([[-1.0, 0.0], [-20 * x[0], 10.0]])
        return Evaluation(float(r @ r), 2 * Jr.T @ r, c_in=c, J_in=np.array([[2 * x[0], 2 * x[1]]]), Jr=Jr)
    res = sqp(ev, np.array([-1.5, 0.0]), np.full(2, -np.inf), np.full(2, np.inf),
              SQPOptions(hessian=hessian, max_iter=200))
    return {"cost": res.f, "max_violation": max(res.violation, 0.0), "iterations": res.iterations,
            "status": res.status.value, "x": res.x.tolist()}


def rosenbrock_slsqp() -> dict:
    from scipy.optimize import minimize

    res = minimize(lambda x: (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2, [-1.5, 0.0], method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda x: 1.5 - x[0] ** 2 - x[1] ** 2}],
                   options={"ftol": 1e-12, "maxiter": 200})
    return {"cost": float(res.fun), "max_violation": max(0.0, float(res.x @ res.x - 1.5)),
            "iterations": int(res.nit), "status": "converged" if res.success else res.message, "x": res.x.tolist()}


# ------------------------------------------------------------------ runner
def _timed(fn, reps: int) -> dict:
    times, out = [], None
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t) * 1e3)
    out = dict(out)
    out["median_ms"] = float(np.median(times))
    out["p95_ms"] = float(np.percentile(times, 95))
    out["repeats"] = reps
    return out


def _interleaved(fns: dict, reps: dict) -> dict:
    """Time several solvers on one instance in interleaved rounds (round k runs every
    solver that still has repetitions left), so that a change of machine load during
    the run hits all of them alike; per solver as ``_timed``."""
    times = {s: [] for s in fns}
    out = {}
    for k in range(max(reps.values())):
        for s, fn in fns.items():
            if k < reps[s]:
                t = time.perf_counter()
                out[s] = fn()
                times[s].append((time.perf_counter() - t) * 1e3)
    rows = {}
    for s in fns:
        row = dict(out[s])
        row["median_ms"] = float(np.median(times[s]))
        row["p95_ms"] = float(np.percentile(times[s], 95))
        row["repeats"] = reps[s]
        rows[s] = row
    return rows


# A reference solution counts as converged when it is feasible and at the best-known optimum
# (mpc-benchmark.md lists the optima to 6 significant digits).
CONVERGED_REL = 1e-5
CONVERGED_VIOL = 1e-6


def converged(row: dict) -> bool:
    """Feasible (max |e_p| <= 1e-6) and at the best-known optimum (relative 1e-5)."""
    return bool(row["max_violation"] <= CONVERGED_VIOL and row["rel_error_vs_best"] <= CONVERGED_REL)


def _repeats(fn, cap: int, budget_s: float) -> int:
    """A first call (builds the solver), a timed second one; then as many repetitions as
    fit in budget_s (<= cap; 3 at least if a solve takes under budget_s / 3, else 1)."""
    fn()
    t = time.perf_counter()
    fn()
    dt = time.perf_counter() - t
    return max(1 if 3 * dt > budget_s else min(cap, 3), min(cap, int(budget_s / max(dt, 1e-9))))


def run(reps: int = 20, slow_reps: int = 1, ipopt_reps: int = 10, budget_s: float = 1.0, progress=None) -> dict:
    """Every instance with every solver, interleaved (``_interleaved``). Repetitions: ``reps``
    for the project's SQP, ``slow_reps`` for SLSQP, up to ``ipopt_reps`` for each CasADi
    solver but no more than fit in ``budget_s`` (a solver taking ~1 s, sqpmethod diverging
    on B_ii, gets 1), so that the whole run stays under a minute on 2 cores. Each count >= 1 (a median
    needs a solve); ValueError naming the flag otherwise."""
    for flag, n in (("--repeats", reps), ("--slow-repeats", slow_reps), ("--ipopt-repeats", ipopt_reps)):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"bench mpc {flag} {n}: must be an integer >= 1 (solves per instance)")
    # single-threaded BLAS as the controller uses it (groundstation.mpc.blas) and as the
    # reference run did (mpc-benchmark.md); 2 OpenBLAS threads on these 30 x 30 matrices
    # only add wake-up latency, and badly so when another process loads the second core
    single_thread_blas()
    try:
        import casadi  # noqa: F401
        have_casadi = True
    except ImportError:
        have_casadi = False
    insts = instances()
    result: dict = {"instances": {}, "reference_check": check_reference(), "comparison": {},
                    "skipped": [] if have_casadi else ["casadi solvers: casadi not importable (pip install casadi)"]}
    cache: dict = {}
    total = len(insts) + 1
    for n, inst in enumerate(insts):
        if progress:
            progress(n, total, inst.name)
        fns = {"sqp": lambda i=inst: solve_sqp(i), "slsqp_fd": lambda i=inst: solve_slsqp(i)}
        nrep = {"sqp": reps, "slsqp_fd": slow_reps}
        if have_casadi:
            for kind in CASADI_SOLVERS:
                fns[kind] = lambda i=inst, k=kind: solve_casadi(i, k, cache)
                nrep[kind] = _repeats(fns[kind], ipopt_reps, budget_s)
        rows = _interleaved(fns, nrep)
        for row in rows.values():
            row["rel_error_vs_best"] = abs(row["cost"] - BEST[inst.name]) / BEST[inst.name]
            if not np.isfinite(row["rel_error_vs_best"]):
                row["rel_error_vs_best"] = float("inf")
            row["converged"] = converged(row)
        result["instances"][inst.name] = rows
        result["comparison"][inst.name] = compare(rows)
    if progress:
        progress(len(insts), total, "rosenbrock")
    result["rosenbrock"] = {
        "sqp_bfgs": _timed(lambda: rosenbrock(HessianKind.BFGS), reps),
        "sqp_gauss_newton": _timed(lambda: rosenbrock(HessianKind.GAUSS_NEWTON), reps),
        "slsqp": _timed(rosenbrock_slsqp, reps)}
    if progress:
        progress(total, total, "done")
    return result


def compare(rows: dict) -> dict:
    """The project's SQP against the fastest converging reference solver of one instance:
    {sqp_ms, sqp_converged, fastest_reference (None if no reference converged),
    reference_ms, ratio = reference_ms / sqp_ms (> 1: the SQP is faster)}."""
    refs = {s: r for s, r in rows.items() if s != "sqp" and r["converged"]}
    sqp_ms = rows["sqp"]["median_ms"]
    out = {"sqp_ms": sqp_ms, "sqp_converged": rows["sqp"]["converged"], "fastest_reference": None,
           "reference_ms": None, "ratio": None}
    if refs:
        best = min(refs, key=lambda s: refs[s]["median_ms"])
        out.update(fastest_reference=best, reference_ms=refs[best]["median_ms"],
                   ratio=refs[best]["median_ms"] / sqp_ms)
    return out


def _table(res: dict):
    from rich.table import Table

    t = Table(title="tfr-hil bench mpc (median / p95 ms, iterations, cost, max |e_p|, status)")
    for col in ("instance", "solver", "median ms", "p95 ms", "iter", "cost", "rel.err vs best", "max viol",
                "status", "speed-up of sqp"):
        t.add_column(col)
    for name, rows in res["instances"].items():
        base = rows["sqp"]["median_ms"]
        for s, r in rows.items():
            t.add_row(name, s, f"{r['median_ms']:.1f}", f"{r['p95_ms']:.1f}", str(r["iterations"]),
                      f"{r['cost']:.6f}", f"{r['rel_error_vs_best']:.1e}", f"{r['max_violation']:.1e}",
                      str(r["status"])[:28], "" if s == "sqp" else f"{r['median_ms'] / base:.1f}x")
    for s, r in res["rosenbrock"].items():
        t.add_row("rosenbrock", s, f"{r['median_ms']:.2f}", f"{r['p95_ms']:.2f}", str(r["iterations"]),
                  f"{r['cost']:.9f}", "", f"{r['max_violation']:.1e}", str(r["status"])[:28], "")
    return t


def _comparison_table(res: dict):
    from rich.table import Table

    t = Table(title="project SQP vs the fastest converging reference solver (same run, median ms)")
    for col in ("instance", "sqp ms", "sqp converged", "fastest converging reference", "its ms", "ratio"):
        t.add_column(col)
    for name, c in res["comparison"].items():
        ref = c["fastest_reference"]
        t.add_row(name, f"{c['sqp_ms']:.2f}", "yes" if c["sqp_converged"] else "NO", ref or "none converged",
                  "" if ref is None else f"{c['reference_ms']:.2f}",
                  "" if ref is None else f"{c['ratio']:.1f}x")
    return t


def _finite(o):
    """The result with NaN / inf floats as null (strict JSON; a diverged solver's cost)."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    if isinstance(o, float | np.floating) and not np.isfinite(o):
        return None
    return o


def cmd_bench(a) -> int:
    from rich.console import Console
    from rich.progress import Progress

    err = Console(stderr=True, width=170)
    with Progress(console=err, transient=True) as prog:
        task = prog.add_task("bench mpc", total=1)

        def progress(i, n, what):
            prog.update(task, total=n, completed=i, description=f"bench mpc: {what}")
        res = run(reps=a.repeats, slow_reps=a.slow_repeats, ipopt_reps=a.ipopt_repeats, progress=progress)
    for msg in res["skipped"]:
        err.print(f"[yellow]skipped[/yellow] {msg}")
    err.print(_table(res))
    err.print(_comparison_table(res))
    ref = res["reference_check"]
    err.print("reference values (J, x_p) max abs error: "
              + ", ".join(f"{k}: {max(v.values()):.1e}" for k, v in ref.items()))
    if a.json:
        print(json.dumps(_finite(res), default=float))
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks")
    bs = p.add_subparsers(dest="bench", required=True)
    m = bs.add_parser("mpc", help="MPC NLPs (mpc-benchmark.md): project SQP vs SLSQP, IPOPT, CasADi sqpmethod")
    m.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    m.add_argument("--repeats", type=int, default=20, help="solves per instance for the project SQP")
    m.add_argument("--slow-repeats", type=int, default=1,
                   help="solves per instance for SLSQP (finite differences: 0.4-2.6 s a solve)")
    m.add_argument("--ipopt-repeats", type=int, default=10,
                   help="solves per instance for each CasADi solver (at most; fewer when slow)")
    m.set_defaults(func=cmd_bench)
    c = bs.add_parser("console", help="operator-action latency of the live console on a paced run (click to ack)")
    c.add_argument("--cycles", type=int, default=5,
                   help="action cycles (safe, mpc, controller piecewise, mpc, pause, resume)")
    c.add_argument("--factor", type=float, default=2.0, help="paced clock factor (sim s per wall s)")
    c.add_argument("--satellite", choices=("emulated", "firmware"), default="emulated")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--out", type=Path, help="the run's out directory (default: a temporary one)")
    c.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    c.set_defaults(func=cmd_bench_console)


def cmd_bench_console(a) -> int:
    from rich.console import Console
    from rich.table import Table

    from testbed.console.latency import measure

    if a.cycles < 1:
        raise ValueError(f"bench console --cycles {a.cycles}: must be an integer >= 1 (action cycles)")
    if not (np.isfinite(a.factor) and 0 < a.factor <= 20):
        raise ValueError(f"bench console --factor {a.factor:g}: must be in (0, 20] (sim s per wall s)")
    err = Console(stderr=True, width=170)
    try:
        res = measure(a.cycles, a.factor, a.satellite, a.seed, a.out,
                      progress=lambda i, n: err.print(f"action {i}/{n}", end="\r"))
    except RuntimeError as e:  # the run did not come up: its log is in its out directory
        print(f"tfr-hil bench console: error: {e}", file=sys.stderr)
        return 1
    t = Table(title=f"console action latency, click to confirmation [ms wall], paced x{a.factor:g} "
                    f"(period {res['period_wall_s'] * 1e3:.0f} ms wall), {a.satellite} satellite")
    for col in ("action", "n", "median", "p95", "max"):
        t.add_column(col, justify="right")
    for k, r in res["actions"].items():
        t.add_row(k, str(r["n"]), f"{r['median_ms']:.0f}", f"{r['p95_ms']:.0f}", f"{r['max_ms']:.0f}")
    err.print(t)
    for r in res["not_confirmed"]:
        err.print(f"[red]not confirmed[/red] {r.get('action')}: {r.get('status')} {r.get('result')}")
    if a.json:
        print(json.dumps(res))
    return 1 if res["not_confirmed"] else 0


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="tfr-hil")
    add_parser(ap.add_subparsers(dest="cmd", required=True))
    a = ap.parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
