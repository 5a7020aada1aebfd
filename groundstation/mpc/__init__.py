"""Nonlinear MPC for thruster-failure recovery (thesis sect. 4.4 and ch. 5).

problem.py (declarative MPC problem, solve), model.py (error coordinates,
least-squares residuals and their analytic Jacobians), qp.py (active-set QP),
sqp.py (SQP with exact (default), Gauss-Newton or damped BFGS Hessian, l1 merit line search,
deadline), controller.py (delay compensation, warm start by shifting).
"""
