#!/usr/bin/env bash
# The README's test command: set-up, lint, firmware build and unit tests, bounded fuzz runs, the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "== ruff check" >&2
.venv/bin/ruff check .
echo "== firmware unit tests (cmocka)" >&2
make -s -C satellite_fw test PYTHON="$PWD/.venv/bin/python"
echo "== fuzz targets, 20 s each (libFuzzer, ASan + UBSan; a crash fails)" >&2
make -s -C satellite_fw fuzz-run FUZZ_TIME=20 PYTHON="$PWD/.venv/bin/python"
echo "== pytest" >&2
set +e
.venv/bin/python -m pytest "$@"
rc=$?
set -e
if [ $rc -eq 5 ]; then echo "test.sh: pytest collected no tests: failing loudly" >&2; exit 1; fi
exit $rc
