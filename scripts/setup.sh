#!/usr/bin/env bash
# Idempotent set-up shared by the two README commands: Debian packages when
# missing, the virtual environment, Python packages, code generation and the
# firmware build. Safe to run again; skips what is already up to date.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

need_apt=()
command -v gcc  >/dev/null 2>&1 || need_apt+=(build-essential)
command -v make >/dev/null 2>&1 || need_apt+=(make)
python3 -c 'import ensurepip, venv' >/dev/null 2>&1 || need_apt+=(python3-venv)
[ -f /usr/include/cmocka.h ] || need_apt+=(libcmocka-dev)   # C firmware unit tests (make -C satellite_fw test)
# Python.h for the compiled kernels (groundstation/mpc/*.c, sim_plant/*.c, satellite_fw/gnc/*.c,
# built by pip install -e)
python3 -c 'import os, sysconfig; assert os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h"))' \
  >/dev/null 2>&1 || need_apt+=(python3-dev)
# libFuzzer targets and the ASan/UBSan firmware (make -C satellite_fw fuzz / asan)
command -v clang >/dev/null 2>&1 || need_apt+=(clang)
dpkg -s libfuzzer-14-dev >/dev/null 2>&1 || need_apt+=(libfuzzer-14-dev)
[ -x /usr/bin/chromium ] || need_apt+=(chromium)            # the console's browser tests (Playwright drives it)
command -v socat >/dev/null 2>&1 || need_apt+=(socat)       # serial-radio runs: pty pairs (tfr-hil run --radio serial)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need_apt[*]}" >&2
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
  $SUDO apt-get update -qq >&2
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >&2
fi

[ -x .venv/bin/python ] || { echo "setup: creating .venv" >&2; python3 -m venv .venv; }
stamp=.setup-stamp
# the editable install also compiles the C extension in place: redo it when its source changes
want=$(cat pyproject.toml setup.py groundstation/mpc/*.c sim_plant/*.c satellite_fw/gnc/*.c | sha256sum | cut -d' ' -f1)
built=1
for c in groundstation/mpc/*.c sim_plant/*.c satellite_fw/gnc/*.c; do compgen -G "${c%.c}*.so" >/dev/null || built=0; done
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ] || [ $built -eq 0 ]; then
  echo "setup: installing Python packages (pip install -e .[test,bench])" >&2
  .venv/bin/python -m pip install -q --upgrade pip >&2
  .venv/bin/python -m pip install -q -e '.[test,bench]' >&2
  echo "$want" > "$stamp"
fi

# MAVProxy, the real MAVLink client of tests/test_mavproxy.py, without its GUI dependencies (vtk, opencv,
# wx): headless it needs only pymavlink, pyserial and numpy, installed above with the project.
.venv/bin/python -c 'import MAVProxy' >/dev/null 2>&1 || .venv/bin/python -m pip install -q --no-deps MAVProxy==1.8.75 >&2

# Generated bindings (MAVLink Python/C, CAN C pack/unpack) from the one XML/DBC.
if [ -f protocol/codegen.py ]; then .venv/bin/python -m protocol.codegen >&2; fi
# The C firmware (gcc -Wall -Wextra -Werror).
if [ -f satellite_fw/Makefile ]; then make -s -C satellite_fw PYTHON="$ROOT/.venv/bin/python" >&2; fi
