"""The C firmware built under ASan + UBSan (``make -C satellite_fw asan``) flies a HIL run without a report.

``tfr-hil run --satellite firmware`` with ``TFR_FIRMWARE`` naming the sanitizer build runs the real
processes (plant, relay, ground MPC, firmware). The sanitizers halt on the first error with exit code
SAN_EXIT and print ``==PID==ERROR: AddressSanitizer ...`` / ``... runtime error: ...`` and a ``SUMMARY:``
line to the firmware's stderr, which the orchestrator keeps in ``logs/satellite.log``; the test fails on
any such line. ``atexit=1`` makes ASan print its exit statistics when the process ends normally: their
presence shows that the instrumented binary ran and exited through the runtime (and LeakSanitizer ran).
The detector itself is checked on real reports of a small program with a heap overflow and a signed
overflow, built with the same sanitizer flags as the firmware (the Makefile's SAN variable).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from testbed.hil import orchestrator
from testbed.hil import scenario as scn
from testbed.hil.orchestrator import FIRMWARE_ENV, run_hil

ROOT = Path(__file__).resolve().parents[1]
FW_DIR = ROOT / "satellite_fw"
ASAN_FW = FW_DIR / "build" / "asan" / "tfr_fw"
SAN_EXIT = 86
"""Exit code of a sanitizer report (ASan and UBSan share the runtime flag ``exitcode``)."""
SAN_ENV = {"ASAN_OPTIONS": f"halt_on_error=1:exitcode={SAN_EXIT}:detect_leaks=1:atexit=1",
           "UBSAN_OPTIONS": f"halt_on_error=1:print_stacktrace=1:exitcode={SAN_EXIT}"}
REPORT = re.compile(r"^(?:==\d+==ERROR: \w+Sanitizer|.*runtime error:|SUMMARY: \w+Sanitizer).*$", re.M)


def sanitizer_reports(text: str) -> list[str]:
    """Lines of ``text`` that belong to a sanitizer report (ASan, LSan, UBSan)."""
    return [m.group(0) for m in REPORT.finditer(text)]


def _make(*args: str) -> str:
    res = subprocess.run(["make", "-s", "-C", str(FW_DIR), f"PYTHON={sys.executable}", *args],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, f"make {' '.join(args)} failed (clang from scripts/setup.sh?):\n{res.stderr}"
    return res.stdout


@pytest.fixture(scope="module")
def asan_fw() -> Path:
    _make("asan")
    return ASAN_FW


def test_detector_sees_real_asan_and_ubsan_reports(tmp_path, asan_fw):
    """A heap overflow and a signed overflow, built with the firmware's sanitizer flags: exit SAN_EXIT, reported."""
    san = _make("--eval=print-san: ; @echo $(SAN)", "print-san").split()
    assert "-fsanitize=address,undefined" in san
    src = tmp_path / "bug.c"
    src.write_text("#include <limits.h>\n#include <stdlib.h>\n"
                   "int main(int argc, char **argv) {\n    (void)argv;\n"
                   "    if (argc > 2) { int x = INT_MAX - 1 + argc; return x; }\n"
                   "    char *p = malloc(4); p[4 + argc - 2] = 1; free(p); return 0;\n}\n")
    exe = tmp_path / "bug"
    subprocess.run(["clang", "-g", "-O1", *san, str(src), "-o", str(exe)], check=True, timeout=120)
    env = {**os.environ, **SAN_ENV}
    heap = subprocess.run([str(exe), "a"], capture_output=True, text=True, env=env, timeout=60)
    ub = subprocess.run([str(exe), "a", "b"], capture_output=True, text=True, env=env, timeout=60)
    assert heap.returncode == SAN_EXIT and ub.returncode == SAN_EXIT
    assert any("AddressSanitizer: heap-buffer-overflow" in r for r in sanitizer_reports(heap.stderr)), heap.stderr
    assert any("runtime error:" in r for r in sanitizer_reports(ub.stderr)), ub.stderr
    assert sanitizer_reports("tfr_fw: 6dof, CAN /dev/pts/3 ...\ntfr_fw: signal 15, exiting\n") == []


def test_hil_run_with_sanitizer_firmware_has_no_report(tmp_path, asan_fw):
    """`tfr-hil run --satellite firmware --duration 20` with TFR_FIRMWARE = the ASan/UBSan build."""
    out = tmp_path / "run"
    env = {**os.environ, **SAN_ENV, FIRMWARE_ENV: str(asan_fw)}
    argv = [sys.executable, "-m", "testbed.cli", "run", "--satellite", "firmware", "--duration", "20", "--json",
            "--out", str(out)]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
                         start_new_session=True)
    try:
        stdout, stderr = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 0, stderr
    summary = json.loads(stdout)
    assert summary["satellite"] == "firmware"
    log = (out / "logs" / "satellite.log").read_text(errors="replace")
    assert sanitizer_reports(log) == [], log
    assert "AddressSanitizer exit stats" in log, "the satellite was not the ASan build, or did not exit normally"
    sat = json.loads((out / "satellite.json").read_text())
    assert sat["firmware"]["periods"] >= 20  # 20 s at the 1 s period: every period went through the firmware
    assert sat["schedules"].get("ACCEPTED", 0) > 0  # the signed schedule path ran under the sanitizers


def test_firmware_env_naming_no_executable_gives_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv(FIRMWARE_ENV, str(tmp_path / "no_such_tfr_fw"))
    three = scn.load(scn.SCENARIO_DIR / "3dof_thr5.toml")
    with pytest.raises(orchestrator.HilError, match=f"{FIRMWARE_ENV}=.*no_such_tfr_fw is not an executable file"):
        run_hil(replace(three, satellite=replace(three.satellite, kind="firmware")), tmp_path)
