"""Build of the compiled kernels: groundstation/mpc/_qpcore.c (the active-set QP loop) and
_rollcore.c (MPC rollouts); sim_plant/_plantcore.c (the 6DOF plant's period integration) and
satellite_fw/gnc/_filtercore.c (the MEKF propagation). Everything else is declared in
pyproject.toml. ``pip install -e .`` (scripts/setup.sh) builds it."""

from setuptools import Extension, setup

FLAGS = ["-O3", "-std=c11", "-Wall", "-Wextra", "-Werror"]
# the plant and filter kernels reproduce numpy's rounding step by step: no contraction into fused
# multiply-adds other than the ones they ask for (fma())
EXACT = FLAGS + ["-ffp-contract=off"]
MPC = [Extension(f"groundstation.mpc.{name}", [f"groundstation/mpc/{name}.c"], extra_compile_args=FLAGS)
       for name in ("_qpcore", "_rollcore")]
SIM = [Extension(f"{pkg}.{name}", [f"{pkg.replace('.', '/')}/{name}.c"], extra_compile_args=EXACT, libraries=["m"])
       for pkg, name in (("sim_plant", "_plantcore"), ("satellite_fw.gnc", "_filtercore"))]
setup(ext_modules=MPC + SIM)
