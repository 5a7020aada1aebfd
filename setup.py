"""Build of the compiled active-set QP loop (groundstation/mpc/_qpcore.c); everything
else is declared in pyproject.toml. ``pip install -e .`` (scripts/setup.sh) builds it."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("groundstation.mpc._qpcore", ["groundstation/mpc/_qpcore.c"],
                             extra_compile_args=["-O2", "-std=c11", "-Wall", "-Wextra", "-Werror"])])
