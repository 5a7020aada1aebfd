"""Build of the compiled kernels (groundstation/mpc/_qpcore.c: the active-set QP loop,
_rollcore.c: MPC rollouts; sim_plant/_plantcore.c: the 6DOF plant's period integration);
everything else is declared in pyproject.toml. ``pip install -e .`` (scripts/setup.sh) builds it."""

from setuptools import Extension, setup

FLAGS = ["-O3", "-std=c11", "-Wall", "-Wextra", "-Werror"]
# the plant kernel reproduces numpy's rounding step by step: no contraction into fused multiply-adds
# other than the ones it asks for (fma())
EXACT = FLAGS + ["-ffp-contract=off"]
setup(ext_modules=[Extension(f"groundstation.mpc.{name}", [f"groundstation/mpc/{name}.c"], extra_compile_args=FLAGS)
                   for name in ("_qpcore", "_rollcore")]
      + [Extension("sim_plant._plantcore", ["sim_plant/_plantcore.c"], extra_compile_args=EXACT,
                   libraries=["m"])])
