"""Build of the compiled kernels (groundstation/mpc/_qpcore.c: the active-set QP loop,
_rollcore.c: MPC rollouts); everything
else is declared in pyproject.toml. ``pip install -e .`` (scripts/setup.sh) builds it."""

from setuptools import Extension, setup

FLAGS = ["-O3", "-std=c11", "-Wall", "-Wextra", "-Werror"]
setup(ext_modules=[Extension(f"groundstation.mpc.{name}", [f"groundstation/mpc/{name}.c"], extra_compile_args=FLAGS)
                   for name in ("_qpcore", "_rollcore")])
